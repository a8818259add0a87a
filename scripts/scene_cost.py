"""Where the physics scene's cost over MuJoCo's floor goes (issue 17).

For each swarm size, the bench's hovering grid (`swarm_mj.studies.bench`) as
the physical model flies it, beside variants that each change one thing, all
timed in turns in one run (median of --repeats, microseconds per `mj_step`):

  scene           what `swarm-mj run --model physical` flies
  fused inertia   the root inertia left on the vehicle's body, as before
                  b14c379: fusing re-diagonalises it (not a "simple" body)
  sites           the vehicle's sites kept (rotor and IMU markers; nothing
                  in the flight reads them)
  implicitfast    MuJoCo's implicitfast instead of the integrator the file
                  declares (Euler for our vehicles; implicitfast before)
  no sensor       without the contact-count sensor
  dense           the dense Jacobian instead of MuJoCo's choice (sparse here)
  no contacts     contacts disabled
  plain           `bench.plain_model`: free boxes, no sensors, Euler

    python scripts/scene_cost.py
    python scripts/scene_cost.py --agents 256 --steps 1000 --repeats 7
    python scripts/scene_cost.py --agents 256 --timers   # MuJoCo's own timers, us a step
    python scripts/scene_cost.py --agents 16 --motion    # implicitfast against Euler
    python scripts/scene_cost.py --accuracy --vehicle research_quad  # each integrator's error
    python scripts/scene_cost.py --laws          # the compiled step alone, ns a vehicle

`--laws` times the closed loop's compiled step (`kernels.step`) alone, for
each built-in controller, called from Python on a hovering run's bound arrays
with no MuJoCo step between: its scoring half (reference step, tracking
error, failure checks) and its control half (law, mixer, rotor wrench and
lag), less the cost of the call itself (boxing its arrays), in nanoseconds a
vehicle (best of --repeats rounds of 4 x --steps calls).

`--accuracy` flies one vehicle of the scene tumbling free (no gravity, no
forces) for 1 s from a few spin rates, at the scene's physics step with
Euler, implicitfast and RK4, and prints each one's largest quaternion and
position error against RK4 at 1e-5 s.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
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
    drop_sites = scenes._drop_sites
    scenes._drop_sites = lambda vehicle: None  # the vehicle's sites kept, as before
    try:
        sited = scenes.build_swarm_scene(path, start, scenario.all_obstacles, visual=False)
    finally:
        scenes._drop_sites = drop_sites

    def edited(change, xml=flown.xml):
        model = mujoco.MjModel.from_xml_string(xml)
        change(model)
        return model

    def implicitfast(m):
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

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
        "sites": (sited.model, sited.body_ids, hover),
        "implicitfast": (edited(implicitfast), ids, hover),
        "no sensor": (edited(lambda m: None, sensorless), ids, hover),
        "dense": (edited(dense), ids, hover),
        "no contacts": (edited(no_contacts), ids, hover),
        "plain": (plain, plain_bodies, hover),
    }


def timers(model, bodies, force, steps: int) -> dict[str, float]:
    """MuJoCo's per-stage timers (`mjData.timer`), us a step, after a warm-up."""
    data = mujoco.MjData(model)
    data.xfrc_applied[bodies, 2] = force
    mujoco.mj_step(model, data, nstep=50)
    for t in data.timer:
        t.duration, t.number = 0.0, 0
    mujoco.mj_step(model, data, nstep=steps)
    stages = [name for name in dir(mujoco.mjtTimer) if name.startswith("mjTIMER_")]
    out = {}
    for name in stages:
        timer = data.timer[getattr(mujoco.mjtTimer, name)]
        if timer.number:
            out[name.removeprefix("mjTIMER_").lower()] = 1e6 * timer.duration / steps
    return out


SPINS = ((10.0, 2.0, 1.0), (2.0, 40.0, 3.0), (30.0, 5.0, 20.0))  # rad/s, body-frame start rates
INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
}


def motion_gap(xml: str, bodies, force, steps: int = 3000, seed: int = 0) -> float:
    """Largest qpos difference (m, or quaternion units) between the scene `xml`
    flown with implicitfast and with Euler, after `steps` of the same random
    wrenches: thrust 30% about `force` (N), torques of 1e-4 force N m."""
    ends = []
    for integrator in (INTEGRATORS["implicitfast"], INTEGRATORS["Euler"]):
        model = mujoco.MjModel.from_xml_string(xml)
        model.opt.integrator = integrator
        data = mujoco.MjData(model)
        rng = np.random.default_rng(seed)
        for _ in range(steps):
            data.xfrc_applied[bodies, 2] = force * (1 + 0.3 * rng.standard_normal(len(bodies)))
            data.xfrc_applied[bodies, 3:] = 1e-4 * force * rng.standard_normal((len(bodies), 3))
            mujoco.mj_step(model, data)
        ends.append(data.qpos.copy())
    return float(np.abs(ends[0] - ends[1]).max())


def tumble(xml: str, integrator, dt: float, spin, seconds: float = 1.0) -> np.ndarray:
    """qpos of the one free vehicle of scene `xml` after `seconds` of free
    flight (gravity off) from angular velocity `spin` and 0.3 m/s sideways."""
    model = mujoco.MjModel.from_xml_string(xml)
    model.opt.integrator, model.opt.timestep = integrator, dt
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)
    data.qvel[:3] = (0.3, 0.1, 0.0)
    data.qvel[3:6] = spin
    mujoco.mj_step(model, data, nstep=round(seconds / dt))
    return data.qpos.copy()


def accuracy(vehicle: str) -> list[str]:
    """Markdown rows: each integrator's error on a tumbling `vehicle` (see the top)."""
    path = vehicle_path(vehicle)
    scene = scenes.build_swarm_scene(path, np.array([[0.0, 0.0, 1.0]]), visual=False)
    dt = scene.model.opt.timestep
    rows = ["| spin rad/s | integrator | quaternion error | position error m |"]
    rows.append("|---|---|---|---|")
    for spin in SPINS:
        truth = tumble(scene.xml, INTEGRATORS["RK4"], 1e-5, spin)
        for name, integrator in INTEGRATORS.items():
            q = tumble(scene.xml, integrator, dt, spin)
            quat = min(np.abs(q[3:] - truth[3:]).max(), np.abs(q[3:] + truth[3:]).max())
            where = np.abs(q[:3] - truth[:3]).max()
            rows.append(f"| {spin} | {name} | {quat:.2e} | {where:.1e} |")
    return rows


def law_costs(agents: int, controller: str, calls: int, repeats: int) -> dict[str, float]:
    """ns a vehicle of `kernels.step`'s halves for `agents` hovering vehicles
    flown by `controller`, and us of the call itself."""
    from swarm_mj.sim.models import model as get_model
    from swarm_mj.sim.planners import ask
    from swarm_mj.sim.simulate import open_run

    run = open_run(bench.hover_scenario(agents, 1.0), get_model("physical"), controller)
    run.advance(ask(run.planner, run.observe()))  # one iteration: a live reference
    loop = run.loop

    def us(**flags) -> float:
        loop.step(measured=False, **flags)
        best = np.inf
        for _ in range(repeats):
            start = time.perf_counter()
            for _ in range(calls):
                loop.step(measured=False, **flags)
            best = min(best, (time.perf_counter() - start) / calls)
        return 1e6 * best

    call = us(score=False, control=False, check=False)
    score = us(score=True, control=False, check=True)
    control = us(score=False, control=True, check=False)
    return {
        "call us": call,
        "scoring ns": 1e3 * (score - call) / agents,
        "control ns": 1e3 * (control - call) / agents,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", default="4,16,64,256")
    parser.add_argument("--steps", type=int, default=500, help="physics steps per timing")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--timers", action="store_true", help="MuJoCo's stage timers instead")
    parser.add_argument("--motion", action="store_true", help="implicitfast against Euler instead")
    parser.add_argument("--accuracy", action="store_true", help="each integrator's error instead")
    parser.add_argument("--vehicle", default="crazyflie", help="for --accuracy")
    parser.add_argument("--laws", action="store_true", help="the compiled step alone instead")
    args = parser.parse_args(argv)
    if args.laws:
        print("| N | controller | call us | scoring ns a vehicle | control ns a vehicle |")
        print("|---|---|---|---|---|")
        for n in (int(a) for a in args.agents.split(",")):
            for controller in ("lqr", "pid", "se3"):
                c = law_costs(n, controller, args.steps * 4, args.repeats)
                print(
                    f"| {n} | {controller} | {c['call us']:.1f} | {c['scoring ns']:.0f} | "
                    f"{c['control ns']:.0f} |",
                    flush=True,
                )
        return 0
    if args.accuracy:
        print(f"{args.vehicle}, 1 s tumbling, against RK4 at 1e-5 s:")
        print("\n".join(accuracy(args.vehicle)))
        return 0
    if args.timers or args.motion:
        for n in (int(a) for a in args.agents.split(",")):
            cases = variants(n)
            if args.motion:
                _, ids, force = cases["scene"]
                scenario = bench.hover_scenario(n, 1.0)
                path = vehicle_path(scenario.swarm.vehicle)
                start = np.asarray(scenario.swarm.start)
                xml = scenes.build_swarm_scene(path, start, visual=False).xml
                gap = motion_gap(xml, ids, force)
                print(f"N = {n}: implicitfast against Euler, 3000 steps: {gap:.2e}")
                continue
            for name in ("scene", "fused inertia", "sites", "implicitfast", "plain"):
                stages = timers(*cases[name], args.steps)
                cells = ", ".join(f"{k} {v:.1f}" for k, v in stages.items() if v >= 0.5)
                print(f"N = {n}, {name} (us a step): {cells}")
        return 0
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
