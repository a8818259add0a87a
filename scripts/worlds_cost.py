"""Where a block of worlds' time goes (issue 17; docs/performance.md "Many
worlds per process"), each part timed in one run:

  compose   the physics scene of N vehicles: the first composed by dm_control
            and copied (`scene._copies`), against every one composed
  block     K worlds of formation-square (5 s each) in one block: its set-up,
            its flight, and the compiled loop's share of the flight
  threads   two such blocks one after the other, then in two threads

    python scripts/worlds_cost.py
    python scripts/worlds_cost.py --worlds 22 --agents 4 --compose 5,128
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from swarm_mj.common.paths import vehicle_path  # noqa: E402
from swarm_mj.scenario import load_scenario  # noqa: E402
from swarm_mj.sim import kernels, worlds  # noqa: E402
from swarm_mj.sim.models import model as get_model  # noqa: E402
from swarm_mj.sim.scene import build_swarm_scene  # noqa: E402
from swarm_mj.sim.simulate import start_of  # noqa: E402


def compose_s(n: int, copies: bool) -> float:
    start = np.column_stack([np.arange(n) * 1.0, np.zeros(n), np.ones(n)])
    t = time.perf_counter()
    build_swarm_scene(vehicle_path("crazyflie"), start, visual=False, copy_vehicles=copies)
    return time.perf_counter() - t


class _Timed:
    """kernels.fly, timed (the compiled loop's share of a block's flight)."""

    def __init__(self):
        self.seconds, self.real = 0.0, kernels.FlightLoop.fly

    def __enter__(self):
        real, timed = self.real, self

        def fly(loop, *args, **kwargs):
            t = time.perf_counter()
            out = real(loop, *args, **kwargs)
            timed.seconds += time.perf_counter() - t
            return out

        kernels.FlightLoop.fly = fly
        return self

    def __exit__(self, *exc):
        kernels.FlightLoop.fly = self.real


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", type=int, default=22)
    parser.add_argument("--agents", type=int, default=4)
    parser.add_argument("--compose", default="5,128", help="swarm sizes for the composition")
    args = parser.parse_args(argv)
    compose_s(2, True)  # warm-up: imports, the vehicle file
    print("| N | composed each, s | first copied, s |\n|---|---|---|")
    for n in (int(v) for v in args.compose.split(",")):
        print(f"| {n} | {compose_s(n, False):.3f} | {compose_s(n, True):.3f} |")

    base = load_scenario("formation-square", {"iterations": 50, "swarm.agents": args.agents})
    entry = get_model("physical")
    prepared = [start_of(base.replace(seed=s), entry) for s in range(args.worlds)]
    worlds.fly_worlds([p[0] for p in prepared[:2]])  # warm-up: compiled code loaded
    t = time.perf_counter()
    block = worlds._Block(prepared, "lqr")
    setup = time.perf_counter() - t
    with _Timed() as loop:
        t = time.perf_counter()
        block.fly()
        flight = time.perf_counter() - t
    print(
        f"\nblock of {args.worlds} worlds x {args.agents}: set-up {setup:.3f} s, "
        f"flight {flight:.3f} s, of which the compiled loop {loop.seconds:.3f} s"
    )

    blocks = [worlds._Block(prepared, "lqr") for _ in range(2)]
    t = time.perf_counter()
    for b in blocks:
        b.fly()
    sequential = time.perf_counter() - t
    blocks = [worlds._Block(prepared, "lqr") for _ in range(2)]
    t = time.perf_counter()
    with ThreadPoolExecutor(2) as pool:
        list(pool.map(lambda b: b.fly(), blocks))
    threaded = time.perf_counter() - t
    print(f"two blocks: one after the other {sequential:.3f} s, in two threads {threaded:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
