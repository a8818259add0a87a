"""Where the physics scene's cost over MuJoCo's floor goes (issue 17).

For each swarm size, the bench's hovering grid (`swarm_mj.studies.bench`) as
the physical model flies it, beside variants that each change one thing, all
timed in turns in one run (median of --repeats, microseconds per `mj_step`):

  scene           what `swarm-mj run --model physical` flies
  fused inertia   the root inertia left on the vehicle's body, as before
                  b14c379: fusing re-diagonalises it (not a "simple" body)
  euler           MuJoCo's Euler instead of the integrator the file declares
  no sensor       without the contact-count sensor
  dense           the dense Jacobian instead of MuJoCo's choice (sparse here)
  no contacts     contacts disabled
  plain           `bench.plain_model`: free boxes, no sensors, Euler

    python scripts/scene_cost.py
    python scripts/scene_cost.py --agents 256 --steps 1000 --repeats 7
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controllers.vehicle import load_vehicle  # noqa: E402
from swarm_mj.common.paths import vehicle_path  # noqa: E402
from swarm_mj.sim import scene as scenes  # noqa: E402
from swarm_mj.studies import bench  # noqa: E402


def us_per_step(model, bodies, force, steps: int) -> float:
    return 1e6 / bench.hovering_steps_per_second(model, bodies, force, steps * model.opt.timestep)


def variants(agents: int):
    """name -> (model, vehicle body ids, hover force N)."""
    scenario = bench.hover_scenario(agents, 1.0)
    path = vehicle_path(scenario.swarm.vehicle)
    hover = load_vehicle(path).hover_thrust
    start = np.asarray(scenario.swarm.start)
    flown = scenes.build_swarm_scene(path, start, scenario.all_obstacles, visual=False)
    on_frame = scenes._inertia_on_frame
    scenes._inertia_on_frame = lambda frame, root_body: None  # the root keeps its inertial
    try:
        fused = scenes.build_swarm_scene(path, start, scenario.all_obstacles, visual=False)
    finally:
        scenes._inertia_on_frame = on_frame

    def edited(change, xml=flown.xml):
        model = mujoco.MjModel.from_xml_string(xml)
        change(model)
        return model

    def euler(m):
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER

    def dense(m):
        m.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE

    def no_contacts(m):
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT

    sensorless = flown.xml.replace("<sensor>", "<!--").replace("</sensor>", "-->")
    plain, plain_bodies = bench.plain_model(scenario)
    ids = flown.body_ids
    return {
        "scene": (flown.model, ids, hover),
        "fused inertia": (fused.model, fused.body_ids, hover),
        "euler": (edited(euler), ids, hover),
        "no sensor": (edited(lambda m: None, sensorless), ids, hover),
        "dense": (edited(dense), ids, hover),
        "no contacts": (edited(no_contacts), ids, hover),
        "plain": (plain, plain_bodies, hover),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", default="4,16,64,256")
    parser.add_argument("--steps", type=int, default=500, help="physics steps per timing")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    names = None
    for n in (int(a) for a in args.agents.split(",")):
        cases = variants(n)
        times = {name: [] for name in cases}
        for _ in range(args.repeats + 1):  # the first round warms up
            for name, (model, bodies, force) in cases.items():
                times[name].append(us_per_step(model, bodies, force, args.steps))
        med = {name: statistics.median(t[1:]) for name, t in times.items()}
        if names is None:
            names = list(cases)
            print("| N | " + " | ".join(f"{k} us" for k in names) + " | scene / plain |")
            print("|---" * (len(names) + 2) + "|")
        cells = " | ".join(f"{med[k]:.1f}" for k in names)
        print(f"| {n} | {cells} | {med['scene'] / med['plain']:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
