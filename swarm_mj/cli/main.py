"""The `swarm-mj` command line.

    swarm-mj list
    swarm-mj show SCENARIO [--set KEY=VALUE ...] [--annotated]
    swarm-mj run SCENARIO [--model ideal|physical] [--controller lqr|pid|se3] [--seed N]
                 [--set KEY=VALUE ...] [--out DIR [--video]] [--json]
    swarm-mj compare SCENARIO [--controller lqr|pid|se3|both] [--seed N]
                 [--set KEY=VALUE ...] [--out DIR] [--video]
    swarm-mj render RUN_DIR [--out FILE.mp4] [video options]
    swarm-mj bench [--agents 4,16,64,256] [--seconds S] [--repeats R] [--against crazyflow]
                   [--env] [--worlds K] [--json]
    swarm-mj sweep SCENARIO --seeds 0:100 [--grid KEY=V1,V2,... ...] [--set KEY=VALUE ...]
                 [--model ideal|physical] [--controller lqr|pid|se3] [--out DIR]
                 [--address auto|HOST:PORT] [--workers N] [--force]

Video options (run, compare, render): --camera chase|overview|both, --size WxH,
--fps N, --speed X (simulated seconds per second of video).

User errors (a bad scenario, flag or path) print one line on stderr and exit
with status 2; nothing is written. Unexpected errors exit 1 and leave the
traceback in a log file.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from pathlib import Path

from controllers import CONTROLLERS
from swarm_mj.common.files import check_replaceable, staged_folder
from swarm_mj.outputs.render import CAMERAS, VideoOptions, video_name
from swarm_mj.scenario import (
    ScenarioError,
    builtin_scenarios,
    load_scenario,
    read_toml,
    resolve_path,
)
from swarm_mj.sim.models import MODELS
from swarm_mj.sim.models import model as get_model
from swarm_mj.sim.simulate import Interrupted, simulate, status_detail
from swarm_mj.studies.peers import PEERS

EXIT_USER_ERROR = 2


class Parser(argparse.ArgumentParser):
    """argparse, but with our one-line error format."""

    def error(self, message: str):
        raise SystemExit(fail(f"{message} (see '{self.prog} --help')"))


def fail(message: str) -> int:
    print(f"swarm-mj: error: {message}", file=sys.stderr)
    return EXIT_USER_ERROR


def non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {value}")
    return value


class ControllerChoices(tuple):
    """`--controller`'s choices: the registry's names (listed by --help and by
    argparse's one-line error), and any `package.module:ClassName` (a user's
    controller, imported when the run begins)."""

    def __contains__(self, value) -> bool:
        return tuple.__contains__(self, value) or (isinstance(value, str) and ":" in value)


CONTROLLER_CHOICES = ControllerChoices(CONTROLLERS)
CONTROLLER_HELP = "physical model only: a built-in or package.module:ClassName; default: lqr"


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="swarm-mj", description="Consensus-based control of quadrotor swarms.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    sub.add_parser("list", help="list the built-in scenarios")

    show = sub.add_parser("show", help="print a scenario, fully resolved, as JSON")
    show.add_argument("scenario", help="built-in name or path to a TOML file")
    show.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    show.add_argument(
        "--annotated",
        action="store_true",
        help="print it as TOML, each field with its unit and doc (docs/scenario.md)",
    )

    run = sub.add_parser("run", help="run a scenario and report its metrics")
    run.add_argument("scenario", help="built-in name or path to a TOML file")
    run.add_argument("--model", choices=MODELS, default="ideal", help="default: ideal")
    run.add_argument(
        "--controller", choices=CONTROLLER_CHOICES, default="lqr", help=CONTROLLER_HELP
    )
    run.add_argument("--seed", type=non_negative_int, help="replace the scenario's seed")
    run.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. --set swarm.agents=6 (repeatable)",
    )
    run.add_argument("--out", type=Path, help="write metrics.json and trajectory.npz here")
    run.add_argument("--force", action="store_true", help="replace an existing --out folder")
    run.add_argument("--json", action="store_true", help="print the metrics as JSON on stdout")
    add_video_arguments(run, "render video.mp4 into --out after the run (default: no video)")

    ren = sub.add_parser("render", help="render a video of a saved run (a --out folder)")
    ren.add_argument("run", type=Path, help="folder with metrics.json and trajectory.npz")
    ren.add_argument(
        "--out", type=Path, help="video file (default: RUN/video.mp4, RUN/video-overview.mp4)"
    )
    ren.add_argument("--force", action="store_true", help="replace an existing video")
    add_video_arguments(ren, argparse.SUPPRESS, video=True)

    cmp = sub.add_parser(
        "compare", help="run the ideal and the physical model(s) and report their differences"
    )
    cmp.add_argument("scenario", help="built-in name or path to a TOML file")
    cmp.add_argument(
        "--controller",
        choices=(*CONTROLLERS, "both"),
        default="both",
        help="physical model's controller(s); default: both",
    )
    cmp.add_argument("--seed", type=non_negative_int, help="replace the scenario's seed")
    cmp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    cmp.add_argument(
        "--out", type=Path, help="output folder (default: compare-NAME in the current folder)"
    )
    cmp.add_argument("--force", action="store_true", help="replace an existing --out folder")
    cmp.add_argument("--json", action="store_true", help="print comparison.json on stdout")
    add_video_arguments(cmp, "render a video of every run (default: no video)")

    bench = sub.add_parser(
        "bench", help="time the physical closed loop against bare MuJoCo, and the planner"
    )
    bench.add_argument(
        "--agents",
        type=agent_counts,
        default=[4, 16, 64, 256],
        help="comma-separated swarm sizes (default: 4,16,64,256)",
    )
    bench.add_argument(
        "--seconds",
        type=bounded(float, 0.1, 600),
        default=1.0,
        help="simulated seconds per timed run (default: 1)",
    )
    bench.add_argument(
        "--repeats", type=bounded(int, 1, 50), default=3, help="timed runs per size (median)"
    )
    bench.add_argument(
        "--planner-agents",
        type=agent_counts,
        default=[4, 16, 64, 256, 1024],
        help="swarm sizes for the planner alone (default: 4,16,64,256,1024)",
    )
    bench.add_argument(
        "--controller",
        choices=CONTROLLER_CHOICES,
        default="lqr",
        help="a built-in or package.module:ClassName; default: lqr",
    )
    bench.add_argument(
        "--against",
        action="append",
        default=[],
        choices=PEERS,
        help="also time a peer's closed loop on the same grid and rate (needs .[peers])",
    )
    bench.add_argument(
        "--env",
        action="store_true",
        help="also time the RL environments against the loop they wrap (needs .[rl])",
    )
    bench.add_argument(
        "--env-agents",
        type=agent_counts,
        default=[4, 16],
        help="swarm sizes for --env (default: 4,16)",
    )
    bench.add_argument(
        "--worlds",
        type=bounded(int, 1, 1000),
        default=None,
        help="also time K worlds of --world-agents vehicles, one at a time and in blocks",
    )
    bench.add_argument(
        "--world-agents", type=bounded(int, 1, 256), default=4, help="vehicles per world (4)"
    )
    bench.add_argument("--json", action="store_true", help="print the numbers as JSON")

    swp = sub.add_parser(
        "sweep", help="run a scenario over seeds and a grid of values on Ray (resumable)"
    )
    swp.add_argument("scenario", help="built-in name or path to a TOML file")
    swp.add_argument(
        "--seeds", required=True, help="START:STOP (STOP excluded) or a comma list, e.g. 0:100"
    )
    swp.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a swept scenario value, e.g. --grid swarm.comm_range=3,5,8 (repeatable: product)",
    )
    swp.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a scenario value for every run (repeatable)",
    )
    swp.add_argument("--model", choices=MODELS, default="ideal", help="default: ideal")
    swp.add_argument(
        "--controller", choices=CONTROLLERS, default="lqr", help="physical model only; default: lqr"
    )
    swp.add_argument(
        "--out", type=Path, help="sweep folder (default: sweep-NAME-MODEL in the current folder)"
    )
    swp.add_argument(
        "--address",
        help="join a running Ray cluster: auto, or HOST:PORT (default: start a local instance)",
    )
    swp.add_argument(
        "--workers",
        type=bounded(int, 1, 100000),
        help="local instance: worker processes (default: one per core); "
        "with --address: most runs in flight",
    )
    swp.add_argument(
        "--force", action="store_true", help="start over: replace the --out folder's sweep"
    )
    return parser


def agent_counts(text: str) -> list[int]:
    try:
        counts = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected sizes like 4,16,64, got {text!r}") from None
    if not counts or min(counts) < 2 or max(counts) > 2048:
        raise argparse.ArgumentTypeError(f"expected sizes from 2 to 2048, got {text!r}")
    return counts


def video_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT, e.g. 1280x720, got {text!r}"
        ) from None
    if w < 16 or h < 16 or w % 2 or h % 2 or w > 7680 or h > 4320:
        raise argparse.ArgumentTypeError(
            f"expected an even width and height from 16 to 7680x4320, got {text!r}"
        )
    return w, h


def bounded(kind, low: float, high: float):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected {low:g} to {high:g}, got {text}")
        return value

    return parse


def add_video_arguments(
    parser, help_text: str, *, video: bool = False, camera: str = "chase", speed: float = 1.0
) -> None:
    """The video flags (--video/--no-video, --camera, --size, --fps, --speed);
    the others are refused without --video (see `video_options`)."""
    group = parser.add_argument_group("video")
    group.add_argument(
        "--video", action=argparse.BooleanOptionalAction, default=video, help=help_text
    )
    group.add_argument("--camera", choices=(*CAMERAS, "both"), help=f"default: {camera}")
    group.add_argument("--size", type=video_size, help="default: 1280x720")
    group.add_argument("--fps", type=bounded(int, 1, 240), help="default: 30")
    group.add_argument(
        "--speed",
        type=bounded(float, 0.01, 100),
        help=f"simulated seconds per second of video (default: {speed:g})",
    )
    parser.set_defaults(video_defaults={"camera": camera, "speed": speed})


VIDEO_FLAGS = ("camera", "size", "fps", "speed", "video_of")


def video_options(args) -> list[VideoOptions]:
    """The VideoOptions the video flags ask for (one per camera; none without
    --video, where a video flag is an error rather than silently ignored)."""
    if not args.video:
        for flag in VIDEO_FLAGS:
            if getattr(args, flag, None) is not None:
                name = "--" + flag.replace("_", "-")
                raise ScenarioError(f"{name}: has no effect without --video")
        return []
    defaults = args.video_defaults
    camera = args.camera or defaults["camera"]
    cameras = CAMERAS if camera == "both" else (camera,)
    w, h = args.size or (1280, 720)
    fps = args.fps or 30
    speed = args.speed or defaults["speed"]
    return [VideoOptions(width=w, height=h, fps=fps, camera=c, speed=speed) for c in cameras]


def _list() -> int:
    for name in builtin_scenarios():
        raw = read_toml(resolve_path(name))
        print(f"{name:<22} {raw.get('description', '')}")
    return 0


def _show(args) -> int:
    scenario = load_scenario(args.scenario, args.set)
    if args.annotated:
        from swarm_mj.scenario.reference import annotated

        print(annotated(scenario), end="")
    else:
        from swarm_mj.scenario.reference import generated_obstacles

        shown = scenario.to_dict()
        if scenario.obstacle_fields:  # shown, not input: the fields make them
            shown["generated_obstacles"] = generated_obstacles(scenario)
        print(json.dumps(shown, indent=2))
    return 0


SUMMARY = (
    ("status", "{}"),
    ("formation_error_final", "{:.4g}"),
    ("convergence_iteration", "{}"),
    ("min_interagent_distance", "{:.3f} m"),
    ("min_obstacle_clearance", "{:.3f} m"),
    ("goal_reached", "{}"),
    ("leader_goal_error", "{:.3f} m"),
    ("sim_time_s", "{:.1f} s"),
    ("wall_time_s", "{:.3f} s"),
)
# Printed for physical runs only.
PHYSICAL_SUMMARY = (
    ("tracking_rmse", "{:.3f} m"),
    ("far_from_reference_share", "{:.1%}"),
)


def check_out(out: Path | None, force: bool) -> None:
    """Refuse an --out that cannot be written before spending time on the run."""
    if out is None:
        return
    check_replaceable(out)
    if out.exists():
        if not out.is_dir():
            raise ScenarioError(f"--out {out}: exists and is not a folder")
        if not force:
            raise ScenarioError(f"--out {out}: already exists (use --force to replace it)")
    parent = out.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ScenarioError(f"--out {out}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ScenarioError(f"--out {out}: {parent} is not writable")


def _run(args) -> int:
    if args.video and args.out is None:
        raise ScenarioError("--video: needs --out (the video is written into it)")
    videos = video_options(args)
    check_out(args.out, args.force)
    try:
        result = simulate(
            args.scenario,
            args.model,
            seed=args.seed,
            overrides=args.set,
            controller=args.controller,
            progress=True,
        )
    except Interrupted as stop:
        return _keep_partial(stop.result, args)
    if args.out is not None:
        with staged_folder(args.out, force=args.force) as tmp:
            result.write(tmp)
            if videos:
                label = get_model(result.model).label(args.controller, sep=" ")
                for opt in videos:
                    _render(result, tmp / video_name(opt), opt, label)
    if args.json:
        print(json.dumps(result.metrics))
        return 0
    m = result.metrics
    entry = get_model(m["model"])
    model = entry.label(m.get("controller"), sep=" ")
    print(f"{m['scenario']} ({model}, {m['method']}, seed {m['seed']}, {m['agents']} agents)")
    rows = SUMMARY + (PHYSICAL_SUMMARY if entry.controlled else ())
    for key, fmt in rows:
        value = m[key]
        text = "-" if value is None else fmt.format(value)
        if key == "status" and value != "ok":  # say where and when it went wrong
            text += f" ({status_detail(m)})"
        print(f"  {key:<25} {text}")
    c = m["collisions"]
    print(
        f"  {'collisions':<25} agent-agent {c['agent_agent']}, "
        f"agent-obstacle {c['agent_obstacle']}, ground {c['ground']}"
    )
    for warning in m["warnings"]:
        print(f"  warning: {warning}")
    if args.out is not None:
        print(f"  written to {args.out}/")
    return 0


def _keep_partial(result, args) -> int:
    """Ctrl-C during `run`: keep the partial run (status "interrupted") in --out."""
    if result is None or args.out is None:
        print("swarm-mj: interrupted", file=sys.stderr)
        return 130
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the save
    try:
        with staged_folder(args.out, force=args.force) as tmp:
            result.write(tmp)
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    m = result.metrics
    print(
        f"swarm-mj: interrupted after {m['iterations_completed']} of {m['iterations']} "
        f"iterations; the partial run (status interrupted) is in {args.out}/",
        file=sys.stderr,
    )
    return 130


def _render(result, path: Path, options: VideoOptions, label: str) -> None:
    from swarm_mj.outputs.render import render_video

    start = time.perf_counter()
    frames = render_video(
        result.scenario, result.trajectory, path, options, label=label, progress=True
    )
    seconds = time.perf_counter() - start
    print(
        f"rendered {path.name}: {frames} frames, {options.width}x{options.height}, "
        f"in {seconds:.1f} s ({1000 * seconds / frames:.0f} ms per frame)",
        file=sys.stderr,
    )


def _render_saved(args) -> int:
    from swarm_mj.sim.simulate import Result

    if not args.video:
        raise ScenarioError("--no-video: render makes nothing but a video")
    result = Result.load(args.run)
    options = video_options(args)
    if args.out is not None and len(options) > 1:
        raise ScenarioError("--out: one file, but --camera both makes two videos")
    paths = [args.out] if args.out is not None else [args.run / video_name(o) for o in options]
    for path in paths:
        if path.suffix.lower() != ".mp4":
            raise ScenarioError(f"--out {path}: expected an .mp4 file")
        if path.exists() and not args.force:
            raise ScenarioError(f"{path}: already exists (use --force to replace it)")
    m = result.metrics
    label = get_model(m["model"]).label(m.get("controller", ""), sep=" ").strip()
    for path, opt in zip(paths, options, strict=True):
        _render(result, path, opt, label)
    return 0


def _compare(args) -> int:
    from swarm_mj.studies.compare import compare, report_markdown, run_label

    out = args.out if args.out is not None else Path(f"compare-{Path(args.scenario).stem}")
    options = video_options(args)
    check_out(out, args.force)
    controllers = tuple(CONTROLLERS) if args.controller == "both" else (args.controller,)
    comparison = compare(
        args.scenario, controllers, seed=args.seed, overrides=args.set, progress=True
    )
    videos = {}
    if args.video:
        labels = ["ideal"] + [run_label("physical", c) for c in controllers]
        videos = {label: options for label in labels}
    comparison.write(out, force=args.force, videos=videos, progress=True)
    if args.json:
        print((out / "comparison.json").read_text(), end="")
        return 0
    data = json.loads((out / "comparison.json").read_text())
    text = report_markdown(data)
    print(text[: text.index("## Figures")].rstrip())
    print(f"\nwritten to {out}/ (report.md, comparison.json, figures, one folder per run)")
    return 0


def _bench(args) -> int:
    from swarm_mj.studies import bench, peers

    against = tuple(dict.fromkeys(args.against))
    for name in against:
        peers.check_available(name)
    if args.env:
        bench.check_env_available()
    info = bench.machine()
    rows = []
    for n in args.agents:
        print(f"bench: {n} agents ...", file=sys.stderr, flush=True)
        rows += bench.run([n], args.seconds, args.repeats, args.controller, against)
    print("bench: planner alone ...", file=sys.stderr, flush=True)
    planner = bench.planner_rows(tuple(args.planner_agents), repeats=args.repeats)
    env_rows = []
    if args.env:
        print("bench: RL environments ...", file=sys.stderr, flush=True)
        env_rows = bench.env_rows(
            args.env_agents, seconds=max(args.seconds, 5.0), repeats=args.repeats,
            controller=args.controller,
        )  # fmt: skip
    worlds = None
    if args.worlds:
        print(f"bench: {args.worlds} worlds ...", file=sys.stderr, flush=True)
        worlds = bench.worlds_row(
            args.worlds, args.world_agents, max(args.seconds, 5.0), args.repeats, args.controller
        )
    if args.json:
        out = {
            "machine": info,
            "controller": args.controller,
            "seconds": args.seconds,
            "repeats": args.repeats,
            "against": list(against),
            "rows": [r.to_json() for r in rows],
            "planner_ms_per_iteration": planner,
            "env": [r.to_json() for r in env_rows],
            "worlds": None if worlds is None else worlds.to_json(),
        }
        print(json.dumps(out, indent=1))
        return 0
    print(
        f"{info['cpu']}, {info['cores']} cores; Python {info['python']}, numpy {info['numpy']}, "
        f"MuJoCo {info['mujoco']}; {args.controller}, {args.seconds:g} s simulated per run, "
        f"median of {args.repeats}"
    )
    print(bench.table(rows, planner))
    if env_rows:
        print()
        print(bench.env_table(env_rows))
    if worlds is not None:
        print()
        print(bench.worlds_table(worlds))
    return 0


def _sweep(args) -> int:
    from swarm_mj.studies import sweeps

    command = " ".join(["swarm-mj", *(sys.argv[1:] if args.argv is None else args.argv)])
    try:
        result = sweeps.sweep(
            args.scenario,
            seeds=args.seeds,
            grid=args.grid,
            model=args.model,
            controller=args.controller,
            overrides=args.set,
            out=args.out,
            address=args.address,
            workers=args.workers,
            force=args.force,
            command=command,
        )
    except sweeps.SweepInterrupted as stop:
        print(
            f"swarm-mj: interrupted after {stop.done} of {stop.total} runs; they are in "
            f"{stop.out / sweeps.TABLE_FILE}: run the same command again to finish",
            file=sys.stderr,
        )
        return 130
    for note in result.notes:
        print(f"swarm-mj: note: {note}", file=sys.stderr)
    print(result.summary, end="")
    print(f"\n{sweeps.progress_note(result)}; summary {result.out / sweeps.SUMMARY_FILE}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = argv
    commands = {
        "list": lambda a: _list(),
        "show": _show,
        "compare": _compare,
        "run": _run,
        "render": _render_saved,
        "bench": _bench,
        "sweep": _sweep,
    }
    return guarded(commands[args.command], args)


def guarded(command, args) -> int:
    """Run `command(args)`: user errors become one line on stderr and exit 2;
    an unexpected error a short message, exit 1, and the traceback in a log."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _interrupt)  # clean up as for Ctrl-C
    try:
        return command(args)
    except (ScenarioError, FileExistsError) as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"{exc.filename or ''}: {exc.strerror or exc}".lstrip(": "))
    except KeyboardInterrupt:
        print("swarm-mj: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the output was piped into a command that stopped reading
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # noqa: BLE001 - the last resort: short message, log the rest
        log = _write_log(getattr(args, "out", None))
        where = f" (traceback in {log})" if log else ""
        print(f"swarm-mj: internal error: {type(exc).__name__}: {exc}{where}", file=sys.stderr)
        return 1


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _write_log(out: Path | None) -> Path | None:
    """Keep the traceback in the output folder: `OUT/error.log` when OUT did not
    exist (it then holds only the log), beside an existing one (whose results
    are left as they were), or in the temp folder without --out."""
    places = []
    if out is not None:
        places.append(out.parent / f"{out.name}-error.log" if out.exists() else out / "error.log")
    places.append(Path(tempfile.gettempdir()) / "swarm-mj-error.log")
    for log in places:
        try:
            log.parent.mkdir(parents=True, exist_ok=True)
            log.write_text(traceback.format_exc())
            return log
        except OSError:
            continue
    return None


if __name__ == "__main__":
    raise SystemExit(main())
