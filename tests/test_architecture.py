"""The layout's rules, read from the source (ast), with no module imported:

- the rooms of `swarm_mj` are layered; a module imports only its own room and
  the rooms below it (function-level imports included);
- `swarm_mj/planning` imports neither MuJoCo, nor numba, nor `controllers`,
  nor any other room;
- `controllers` imports nothing from `swarm_mj`;
- there are no import circles between modules.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Lowest first. `swarm_mj/__init__.py` is the public door above them all.
ROOMS = ["common", "planning", "scenario", "sim", "outputs", "env", "studies", "cli"]
PLANNING_FORBIDDEN = ("mujoco", "numba", "dm_control", "controllers")


def modules() -> dict[str, Path]:
    """Dotted module name -> file, for swarm_mj and controllers."""
    out = {}
    for top in ("swarm_mj", "controllers"):
        for path in (ROOT / top).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = modules()


def _runtime_nodes(tree: ast.AST):
    """Every node, less the bodies of `if TYPE_CHECKING:` (annotations only)."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        yield node
        yield from _runtime_nodes(node)


def imports(path: Path, name: str | None = None) -> set[str]:
    """Every module `path` imports at run time, anywhere in it (absolute names)."""
    name = name or ".".join(path.relative_to(ROOT).with_suffix("").parts)
    package = name.rsplit(".", 1)[0] if path.name != "__init__.py" else name[: -len(".__init__")]
    found = set()
    for node in _runtime_nodes(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                module = f"{base}.{node.module}" if node.module else base
            else:
                module = node.module
            found.add(module)
            # `from swarm_mj.sim import kernels` imports the module swarm_mj.sim.kernels
            found.update(
                f"{module}.{alias.name}"
                for alias in node.names
                if f"{module}.{alias.name}" in MODULES
            )
    return found


def local(names: set[str]) -> set[str]:
    return {n for n in names if n in MODULES}


def room(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] == "controllers":
        return "controllers"
    return parts[1] if len(parts) > 1 and parts[1] in ROOMS else None


def test_every_module_of_swarm_mj_is_in_a_room():
    stray = [m for m in MODULES if m.startswith("swarm_mj.") and room(m) is None]
    assert not stray, f"modules outside the rooms {ROOMS}: {stray}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if room(m) in ROOMS))
def test_a_room_imports_only_itself_and_the_rooms_below(module):
    mine = ROOMS.index(room(module))
    upward = sorted(
        n
        for n in local(imports(MODULES[module]))
        if n == "swarm_mj" or (room(n) in ROOMS and ROOMS.index(room(n)) > mine)
    )
    assert not upward, f"{module} imports rooms above it: {upward}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if room(m) == "planning"))
def test_planning_imports_no_physics_and_no_other_room(module):
    names = imports(MODULES[module])
    bad = sorted(
        n
        for n in names
        if n.split(".")[0] in PLANNING_FORBIDDEN
        or (n.startswith("swarm_mj") and room(n) != "planning" and n in MODULES)
    )
    assert not bad, f"{module} imports {bad}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if room(m) == "controllers"))
def test_controllers_import_nothing_of_swarm_mj(module):
    bad = sorted(n for n in imports(MODULES[module]) if n.split(".")[0] == "swarm_mj")
    assert not bad, f"{module} imports {bad}"


def test_no_import_circles():
    graph = {m: local(imports(p)) - {m} for m, p in MODULES.items()}
    # A package's __init__ re-exporting its own modules is not a circle.
    for m in graph:
        graph[m] = {n for n in graph[m] if not m.startswith(n + ".")}
    state: dict[str, int] = {}
    circles = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                circles.append(path[path.index(n) :] + [n] if n in path else [m, n])
            elif n not in state:
                visit(n, [*path, n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


def test_the_checker_reads_every_form_of_import(tmp_path):
    """The checker itself, on a module written here: plain, from, relative and
    function-level imports are seen; an annotation-only import is not."""
    fake = tmp_path / "fake.py"
    fake.write_text(
        "from typing import TYPE_CHECKING\n"
        "import mujoco\n"
        "from swarm_mj.sim import kernels\n"
        "from . import metrics\n"
        "def f():\n"
        "    from swarm_mj.studies.sweeps import sweep\n"
        "if TYPE_CHECKING:\n"
        "    from swarm_mj.cli.main import main\n"
    )
    found = imports(fake, "swarm_mj.common.fake")
    assert {"mujoco", "swarm_mj.sim.kernels", "swarm_mj.common"} <= found
    assert "swarm_mj.studies.sweeps" in found
    assert "swarm_mj.cli.main" not in found
