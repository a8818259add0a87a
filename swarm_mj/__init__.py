"""swarm-mj: consensus-based control of quadrotor swarms, from the paper's
integrator model to MuJoCo quadrotors.

    import swarm_mj
    scenario = swarm_mj.load_scenario("formation-square", {"swarm.agents": 6})
    result = swarm_mj.simulate(scenario, model="ideal")
    result.metrics["formation_error_final"]
    result.save("runs/square")
    swarm_mj.sweep("formation-square", seeds=range(100), grid={"swarm.comm_range": [3, 5, 8]})

A planner or controller of your own derives from (or follows) `SwarmPlanner`
or `SwarmController` (docs/extending.md).
"""

import os

# Headless rendering (EGL) unless the user chose a backend: MuJoCo picks it when
# it is first imported, so this comes before anything that imports it.
os.environ.setdefault("MUJOCO_GL", "egl")

from controllers.interface import References, SwarmController, VehicleState
from swarm_mj.common.version import __version__
from swarm_mj.planning.interface import Observation, SwarmPlanner
from swarm_mj.scenario import Scenario, ScenarioError, builtin_scenarios, load_scenario
from swarm_mj.sim.simulate import Result, simulate
from swarm_mj.studies.sweeps import sweep

__all__ = [
    "__version__",
    "Observation",
    "References",
    "Result",
    "Scenario",
    "ScenarioError",
    "builtin_scenarios",
    "load_scenario",
    "SwarmController",
    "SwarmPlanner",
    "VehicleState",
    "simulate",
    "sweep",
]
