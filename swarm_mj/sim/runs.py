"""A model's run, iteration by iteration, and the loop that flies it.

Each model (swarm_mj/sim/models.py) opens a run that follows one protocol:

    run = entry.open(scenario, x0, streams, controller, method)
    obs = run.observe()          # the planner's Observation at iteration run.done
    stopped = run.advance(wps)   # the waypoints proposed for it (N, 3) m; True: the run ended
    run.stop(error=None)         # Ctrl-C, or a user's code raised (UserCodeError)
    trajectory, planner, status, contacts, extra = run.outcome()

and what a caller may read between iterations: `run.position`,
`run.velocity` (N, 3), the true state, not as measured; `run.poses()` (N, 7)
x y z qw qx qy qz; `run.contacts`, the physics' `ContactCounter` (None in
the ideal model, whose collisions are counted from the trajectory).

`run.planner` is the runner (planning/planner.py) that guards whatever is
proposed: `fly` proposes the method's waypoints (`simulate`); an RL
environment proposes its policy's (swarm_mj/env). Both are the same run.
"""

from __future__ import annotations

from swarm_mj.common.errors import UserCodeError
from swarm_mj.sim.planners import ask


def fly(run, iterations: int, progress=None) -> None:
    """Every iteration with the planning method's waypoints, up to a stop,
    Ctrl-C or a user's code that raised (the run keeps what it completed)."""
    try:
        for k in range(run.done, iterations):
            if progress is not None:
                progress.update(k)
            if run.advance(ask(run.planner, run.observe())):
                break
    except KeyboardInterrupt:
        run.stop()
    except UserCodeError as exc:  # a user's planner or controller raised
        run.stop(exc)
    if progress is not None:
        progress.update(run.done)
