"""Bad input of every kind the CLI must refuse: one line on stderr that names the
file and the field, exit status 2, no traceback, nothing written.

`tests/test_bad_input.py` runs every case; `python tests/bad_inputs.py` prints
the table of cases and the messages they get (markdown).
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

BASE = 'name = "t"\niterations = 30\n[swarm]\nagents = 4\n'
TRACKING = "[mission]\nkind = 'tracking'\ntrajectory = 'linear'\nend = [5, 0, 2]\n"
NO_ROTORS = """<mujoco><worldbody><body name="box" pos="0 0 1"><freejoint/>
<geom type="box" size="0.05 0.05 0.01" mass="0.03"/></body></worldbody></mujoco>"""
NOT_COMPILING = "<mujoco><worldbody><body><geom type='nonsense'/></body></worldbody></mujoco>"


@dataclass(frozen=True)
class Case:
    id: str
    what: str  # the kind of bad input, for the table
    args: tuple[str, ...]  # after `swarm-mj`
    words: tuple[str, ...]  # the message must hold each
    files: dict[str, str | bytes] = field(default_factory=dict)  # written before the run


def scenario(id_, what, body, words, *, model="ideal") -> Case:
    args = ("run", "s.toml", "--out", "out") + (("--model", model) if model != "ideal" else ())
    return Case(id_, what, args, ("s.toml", *words), {"s.toml": body})


CASES = [
    # --------------------------------------------------------------- the file itself
    scenario("not-toml", "not TOML", "name = 't'\n[swarm\nagents = 4\n", ("not valid TOML",)),
    scenario("not-utf8", "not UTF-8", b'name = "caf\xe9"\niterations = 3\n', ("not UTF-8",)),
    Case(
        "no-such-file",
        "a file that does not exist",
        ("run", "nosuch.toml"),
        ("nosuch.toml", "no such scenario"),
    ),
    Case(
        "builtin-typo",
        "a misspelt built-in name",
        ("run", "coridor"),
        ("coridor", "did you mean 'corridor'"),
    ),
    # --------------------------------------------------------------- keys and types
    scenario(
        "unknown-key",
        "unknown key",
        BASE + "formaton = 'square'\n",
        ("swarm.formaton", "did you mean 'formation'"),
    ),
    scenario(
        "unknown-table", "unknown table", BASE + "[planer]\n", ("planer", "did you mean 'planner'")
    ),
    scenario(
        "missing-name", "missing required value", "iterations = 3\n[swarm]\nagents = 4\n", ("name",)
    ),
    scenario(
        "missing-agents",
        "missing required value",
        'name = "t"\niterations = 3\n',
        ("swarm.agents",),
    ),
    scenario(
        "wrong-type",
        "wrong type",
        BASE.replace("agents = 4", "agents = 'four'"),
        ("swarm.agents", "expected an integer"),
    ),
    scenario(
        "bool-for-number",
        "wrong type",
        BASE + "spacing = true\n",
        ("swarm.spacing", "expected a number"),
    ),
    # --------------------------------------------------------------- ranges
    scenario(
        "one-agent",
        "agents < 2",
        BASE.replace("agents = 4", "agents = 1"),
        ("swarm.agents", ">= 2"),
    ),
    scenario(
        "absurd-agents",
        "absurd swarm size",
        BASE.replace("agents = 4", "agents = 100000"),
        ("swarm.agents", "<= 2048"),
    ),
    scenario(
        "negative-spacing",
        "negative spacing",
        BASE + "spacing = -2.0\n",
        ("swarm.spacing", "> 0"),
    ),
    scenario(
        "zero-comm-range", "zero comm range", BASE + "comm_range = 0\n", ("swarm.comm_range", "> 0")
    ),
    scenario(
        "negative-timestep",
        "negative timestep",
        BASE + "[physics]\ntimestep = -0.002\n",
        ("physics.timestep", "> 0"),
    ),
    scenario("zero-dt", "zero planner period", BASE + "[planner]\ndt = 0\n", ("planner.dt", "> 0")),
    scenario(
        "zero-speed",
        "zero speed",
        BASE + TRACKING + "speed = 0\n",
        ("mission.speed", "> 0"),
    ),
    scenario(
        "absurd-speed",
        "absurd speed",
        BASE + "[planner]\nmax_speed = 1e9\n",
        ("planner.max_speed", "<= 1000"),
    ),
    scenario(
        "zero-iterations",
        "zero iterations",
        BASE.replace("iterations = 30", "iterations = 0"),
        ("iterations", ">= 1"),
    ),
    scenario("nan", "NaN", BASE + "comm_range = nan\n", ("swarm.comm_range", "finite")),
    scenario("inf", "inf", BASE + "safety_distance = inf\n", ("swarm.safety_distance", "finite")),
    # --------------------------------------------------------------- formations and starts
    scenario(
        "unknown-formation",
        "unknown formation",
        BASE + "formation = 'hexagon'\n",
        ("swarm.formation", "not one of"),
    ),
    scenario(
        "formation-out-of-range",
        "formation that does not fit the comm range",
        BASE.replace("agents = 4", "agents = 6") + "formation = 'snake'\ncomm_range = 1.5\n",
        ("swarm.comm_range", "connected graph"),
    ),
    scenario(
        "too-many-columns",
        "grid wider than the swarm",
        BASE + "formation = 'grid'\ncolumns = 9\n",
        ("swarm.columns", "more columns (9) than agents (4)"),
    ),
    scenario(
        "offsets-count",
        "offsets of the wrong number",
        BASE + "formation = 'offsets'\noffsets = [[0,0,0],[2,0,0]]\n",
        ("swarm.offsets", "expected 4 rows"),
    ),
    scenario(
        "offsets-shape",
        "offsets of the wrong shape",
        BASE + "formation = 'offsets'\noffsets = [[0,0],[2,0],[0,2],[2,2]]\n",
        ("swarm.offsets", "3 numbers"),
    ),
    scenario(
        "start-count",
        "start positions of the wrong number",
        BASE + "start = [[0,0,1],[3,0,1]]\n",
        ("swarm.start", "expected 4 positions"),
    ),
    scenario(
        "start-too-close",
        "start closer than the safety distance",
        BASE + "start = [[0,0,1],[0.1,0,1],[3,0,1],[0,3,1]]\n",
        ("swarm.start", "agents 0 and 1", "safety_distance"),
    ),
    scenario(
        "start-in-obstacle",
        "start inside an obstacle",
        BASE
        + "start = [[0,0,1],[2,0,1],[4,0,1],[6,0,1]]\n"
        + "[[obstacles]]\nkind = 'box'\ncenter = [4,0,1]\nsize = [1,1,1]\n",
        ("swarm.start", "agent 2", "obstacles[0]"),
    ),
    scenario(
        "start-below-floor",
        "start below the floor",
        BASE + "start = [[0,0,-1],[2,0,1],[4,0,1],[6,0,1]]\n",
        ("swarm.start", "agent 0", "below the floor"),
    ),
    scenario(
        "safety-below-diameter",
        "safety distance below the vehicle's size",
        BASE + "safety_distance = 0.05\nspacing = 0.5\n",
        ("swarm.safety_distance", "diameter"),
    ),
    scenario(
        "leader-id",
        "leader id out of range",
        BASE + "[leader]\nid = 4\n",
        ("leader.id", "< swarm.agents (4)"),
    ),
    scenario(
        "mission-key-unused",
        "a key the mission does not use",
        BASE + "[mission]\nkind = 'goal'\ngoal = [1,0,1]\nend = [3,0,1]\n",
        ("mission.end", "only used with"),
    ),
    # --------------------------------------------------------------- obstacles
    scenario(
        "obstacle-kind",
        "obstacle of unknown kind",
        BASE + "[[obstacles]]\nkind = 'sphere'\ncenter = [0,0,1]\n",
        ("obstacles[0].kind", "not one of"),
    ),
    scenario(
        "obstacle-flat",
        "degenerate obstacle",
        BASE + "[[obstacles]]\nkind = 'box'\ncenter = [0,0,1]\nsize = [1,0,1]\n",
        ("obstacles[0].size", "> 0"),
    ),
    scenario(
        "obstacle-missing-size",
        "obstacle without its size",
        BASE + "[[obstacles]]\nkind = 'cylinder'\ncenter = [0,0,1]\nheight = 2\n",
        ("obstacles[0].radius", "missing"),
    ),
    # --------------------------------------------------------------- vehicles
    scenario(
        "vehicle-missing",
        "vehicle MJCF that does not exist",
        BASE + "vehicle = 'no/such/drone.xml'\n",
        ("swarm.vehicle", "no such vehicle"),
    ),
    Case(
        "vehicle-not-compiling",
        "vehicle MJCF that does not compile",
        ("run", "s.toml", "--out", "out"),
        ("s.toml", "swarm.vehicle", "bad.xml"),
        {"s.toml": BASE + "vehicle = 'bad.xml'\n", "bad.xml": NOT_COMPILING},
    ),
    Case(
        "vehicle-no-rotors",
        "vehicle MJCF without rotors",
        ("run", "s.toml", "--model", "physical", "--out", "out"),
        ("s.toml", "swarm.vehicle", "expected 4 rotor actuators"),
        {"s.toml": BASE + "vehicle = 'box.xml'\n", "box.xml": NO_ROTORS},
    ),
    scenario(
        "dt-not-physics-steps",
        "planner period not a whole number of physics steps",
        BASE + "[planner]\ndt = 0.1005\n",
        ("planner.dt", "whole number of physics steps"),
        model="physical",
    ),
    # --------------------------------------------------------------- faults
    scenario(
        "drop-probability",
        "probability above 1",
        BASE + "[faults]\nlink_drop_probability = 1.5\n",
        ("faults.link_drop_probability", "<= 1"),
    ),
    scenario(
        "blackout-late",
        "blackout after the run",
        BASE + "[faults.blackout]\nstart = 40\nlength = 5\n",
        ("faults.blackout[0].start", "< iterations (30)"),
    ),
    scenario(
        "blackout-incomplete",
        "blackout without its length",
        BASE + "[faults.blackout]\nstart = 4\n",
        ("faults.blackout[0].length", "missing"),
    ),
    scenario(
        "motor-agent",
        "degraded motor on a vehicle that does not exist",
        BASE + "[faults.motor_degradation]\nagent = 7\nmotor = 0\nfactor = 0.5\n",
        ("faults.motor_degradation[0].agent", "< swarm.agents (4)"),
    ),
    scenario(
        "motor-index",
        "a motor the vehicle does not have",
        BASE + "[faults.motor_degradation]\nagent = 1\nmotor = 4\nfactor = 0.5\n",
        ("faults.motor_degradation[0].motor", "must be < 4", "got 4"),
        model="physical",
    ),
    scenario(
        "motor-factor",
        "motor factor above 1",
        BASE + "[faults.motor_degradation]\nagent = 1\nmotor = 0\nfactor = 1.5\n",
        ("faults.motor_degradation[0].factor", "<= 1"),
    ),
    scenario(
        "wind-shape",
        "wind force of the wrong shape",
        BASE + "[faults.wind]\nforce = [0.03, 0]\n",
        ("faults.wind.force", "3 numbers"),
    ),
    scenario(
        "wind-key",
        "unknown key in a nested table",
        BASE + "[faults.wind]\ngusts = 0.01\n",
        ("faults.wind.gusts", "did you mean 'gust_std'"),
    ),
    scenario(
        "absurd-wind",
        "absurd wind",
        BASE + "[faults.wind]\nforce = [1e12, 0, 0]\n",
        ("faults.wind.force", "within +-1000"),
    ),
    Case(
        "set-nested-typo",
        "--set of a nested table that does not exist",
        ("run", "formation-square", "--set", "faults.wnd.gust_std=0.01"),
        ("faults.wnd", "did you mean 'wind'"),
    ),
    scenario(
        "negative-delay",
        "negative delay",
        BASE + "[faults]\nmeasurement_delay = -0.01\n",
        ("faults.measurement_delay", ">= 0"),
    ),
    # --------------------------------------------------------------- CLI flags
    Case(
        "seed-negative",
        "negative --seed",
        ("run", "formation-square", "--seed", "-1"),
        ("--seed", "non-negative"),
    ),
    Case(
        "model-unknown",
        "unknown --model",
        ("run", "formation-square", "--model", "hybrid"),
        ("--model", "invalid choice"),
    ),
    Case(
        "size-odd", "bad --size", ("run", "formation-square", "--size", "10x10"), ("--size", "even")
    ),
    Case("fps-zero", "bad --fps", ("render", "run", "--fps", "0"), ("--fps", "1 to 240")),
    Case(
        "set-no-equals",
        "--set without =",
        ("run", "formation-square", "--set", "swarm.agents"),
        ("KEY=VALUE",),
    ),
    Case(
        "set-unknown",
        "--set of an unknown key",
        ("run", "formation-square", "--set", "swarm.agnets=6"),
        ("swarm.agnets", "did you mean 'agents'"),
    ),
    Case(
        "set-out-of-range",
        "--set out of range",
        ("run", "formation-square", "--set", "swarm.agents=0"),
        ("swarm.agents", ">= 2"),
    ),
    Case(
        "video-without-out",
        "--video without --out",
        ("run", "formation-square", "--video"),
        ("--video", "needs --out"),
    ),
    Case(
        "camera-without-video",
        "a video flag without --video",
        ("run", "formation-square", "--out", "out", "--camera", "overview"),
        ("--camera", "without --video"),
    ),
    Case(
        "out-exists",
        "an existing --out without --force",
        ("run", "formation-square", "--out", "old"),
        ("old", "already exists", "--force"),
        {"old/keep.txt": "results of an earlier run\n"},
    ),
    Case(
        "out-is-cwd",
        "--out that holds the current folder",
        ("run", "formation-square", "--out", ".", "--force"),
        ("current folder",),
    ),
    Case("unknown-command", "unknown command", ("fly", "formation-square"), ("invalid choice",)),
    Case(
        "bench-agents",
        "bad --agents",
        ("bench", "--agents", "1,4"),
        ("--agents", "from 2 to 2048"),
    ),
    Case(
        "bench-against",
        "an unknown --against peer",
        ("bench", "--against", "pybullet"),
        ("--against", "invalid choice", "crazyflow"),
    ),
    Case("sweep-no-seeds", "sweep without --seeds", ("sweep", "formation-square"), ("--seeds",)),
    Case(
        "sweep-seeds-empty",
        "an empty --seeds range",
        ("sweep", "formation-square", "--seeds", "10:5"),
        ("--seeds", "empty range"),
    ),
    Case(
        "sweep-seeds-text",
        "--seeds that is not a range or list",
        ("sweep", "formation-square", "--seeds", "all"),
        ("--seeds", "START:STOP"),
    ),
    Case(
        "sweep-grid-no-equals",
        "--grid without =",
        ("sweep", "formation-square", "--seeds", "0:2", "--grid", "swarm.agents"),
        ("--grid", "KEY=V1,V2"),
    ),
    Case(
        "sweep-grid-unknown",
        "--grid of an unknown key",
        ("sweep", "formation-square", "--seeds", "0:2", "--grid", "swarm.comm_rang=3,5"),
        ("swarm.comm_rang", "did you mean 'comm_range'"),
    ),
    Case(
        "sweep-grid-bad-value",
        "a --grid value out of range",
        ("sweep", "formation-square", "--seeds", "0:2", "--grid", "swarm.agents=4,1"),
        ("swarm.agents=1", ">= 2"),
    ),
    Case(
        "sweep-grid-and-set",
        "the same key in --grid and --set",
        ("sweep", "formation-square", "--seeds", "0:2", "--grid", "swarm.agents=4,6")
        + ("--set", "swarm.agents=5"),
        ("swarm.agents", "--set"),
    ),
    Case(
        "sweep-other-sweep",
        "a sweep --out that holds another sweep",
        ("sweep", "formation-square", "--seeds", "0:2", "--out", "old", "--model", "physical"),
        ("old", "another model", "--force"),
        {"old/sweep.json": '{"model": "ideal"}\n', "old/results.csv": "seed,status\n"},
    ),
    Case(
        "sweep-out-not-a-sweep",
        "a sweep --out that holds something else",
        ("sweep", "formation-square", "--seeds", "0:2", "--out", "old"),
        ("old", "does not hold a sweep"),
        {"old/keep.txt": "results of an earlier run\n"},
    ),
    Case(
        "sweep-force-not-a-sweep",
        "sweep --force on a folder that holds no sweep",
        ("sweep", "formation-square", "--seeds", "0:2", "--out", "old", "--force"),
        ("old", "holds none"),
        {"old/keep.txt": "results of an earlier run\n"},
    ),
    Case(
        "sweep-grid-seed",
        "seed as a --grid key",
        ("sweep", "formation-square", "--seeds", "0:2", "--grid", "seed=1,2"),
        ("--grid seed", "--seeds"),
    ),
    Case(
        "sweep-address-unreachable",
        "a --address where no cluster answers",
        ("sweep", "formation-square", "--seeds", "0:2", "--address", "127.0.0.1:1"),
        ("--address 127.0.0.1:1", "no Ray cluster answers"),
    ),
    Case(
        "render-not-a-run",
        "render of a folder that is not a run",
        ("render", "empty"),
        ("empty", "no metrics.json"),
        {"empty/notes.txt": "nothing\n"},
    ),
]


def _listing(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def run_case(case: Case, folder: Path) -> tuple[int, str, str, bool]:
    """Run `swarm-mj ARGS` in-process in `folder`: (exit status, stdout, stderr,
    whether the folder is as it was)."""
    from swarm_mj.cli.main import main

    for name, content in case.files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    before = _listing(folder)
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main(list(case.args))
            except SystemExit as stop:
                status = stop.code
    finally:
        os.chdir(here)
    return status, out.getvalue(), err.getvalue(), _listing(folder) == before


def table() -> str:
    rows = [
        "| # | bad input | command | message (stderr) | exit | written |",
        "|---|---|---|---|---|---|",
    ]
    for i, case in enumerate(CASES, 1):
        with tempfile.TemporaryDirectory() as tmp:
            status, _, err, unchanged = run_case(case, Path(tmp))
        message = err.strip().replace("|", "\\|").replace(tmp, "TMP")
        command = "swarm-mj " + " ".join(case.args)
        rows.append(
            f"| {i} | {case.what} | `{command}` | `{message}` | {status} | "
            f"{'nothing' if unchanged else 'SOMETHING'} |"
        )
    return "\n".join(rows)


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    print(table())
