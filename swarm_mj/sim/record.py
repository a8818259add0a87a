"""What a run records at each planner iteration, shared by the ideal and physical models."""

from __future__ import annotations

import numpy as np

from swarm_mj.planning.planner import PlannerStep


class IterationRecord:
    """Arrays over the planner iterations of one run (K iterations, N agents)."""

    def __init__(self, iterations: int, agents: int, dt: float, x0: np.ndarray):
        self.dt = dt
        self.positions = np.empty((iterations + 1, agents, 3))  # m, x(k) (measured)
        self.active = np.ones((iterations + 1, agents), dtype=bool)
        self.waypoints = np.empty((iterations, agents, 3))  # m, the planner's x(k+1)
        self.leader = np.empty(iterations, dtype=np.int64)
        self.leader_target = np.empty((iterations, 3))  # m
        self.connected = np.empty(iterations, dtype=bool)
        self.links = np.empty(iterations, dtype=np.int64)
        self.single_file = np.empty(iterations, dtype=bool)
        self.links_up = np.empty(iterations, dtype=np.int64)
        self.delivered: list[np.ndarray] = []  # per iteration, (links_up, 2) agent pairs
        # False where the union graph over the connectivity horizon was disconnected.
        self.jointly_connected = np.empty(iterations, dtype=bool)
        self.positions[0] = x0

    def step(self, k: int, out: PlannerStep) -> None:
        """Keep what the planner produced at iteration k."""
        self.waypoints[k] = out.positions
        self.leader[k], self.leader_target[k] = out.leader, out.leader_target
        self.connected[k], self.links[k], self.single_file[k] = (
            out.connected,
            out.links,
            out.single_file,
        )
        self.links_up[k] = out.links_up
        pairs = () if out.delivered is None else out.delivered
        self.delivered.append(np.asarray(pairs, dtype=np.int32).reshape(-1, 2))
        self.jointly_connected[k] = out.jointly_connected is not False

    def reached(self, k: int, positions: np.ndarray, active: np.ndarray) -> None:
        """Keep x(k+1), where the agents are after iteration k."""
        self.positions[k + 1], self.active[k + 1] = positions, active

    def hold(self, k: int) -> None:
        """Freeze the record from iteration k on (a run that stopped there)."""
        self.positions[k + 1 :] = self.positions[k]
        self.active[k + 1 :] = self.active[k]
        for arr in (
            self.waypoints,
            self.leader,
            self.leader_target,
            self.connected,
            self.links,
            self.single_file,
            self.links_up,
            self.jointly_connected,
        ):
            arr[k + 1 :] = arr[k]
        held = self.delivered[k]
        self.delivered[k + 1 :] = []
        self.delivered += [held] * (self.waypoints.shape[0] - k - 1)

    def as_dict(self, slots: np.ndarray, iterations: int | None = None) -> dict[str, np.ndarray]:
        """The arrays; `iterations`: only the first ones (a run stopped early)."""
        k = self.waypoints.shape[0] if iterations is None else iterations
        per_iteration = {
            "waypoints": self.waypoints,
            "leader": self.leader,
            "leader_target": self.leader_target,
            "connected": self.connected,
            "links": self.links,
            "links_up": self.links_up,
            "jointly_connected": self.jointly_connected,
            "single_file": self.single_file,
        }
        pairs = self.delivered[:k]
        return {
            "time_s": np.arange(k + 1) * self.dt,
            "positions": self.positions[: k + 1],
            "active": self.active[: k + 1],
            **{key: value[:k] for key, value in per_iteration.items()},
            # The links that carried messages, iteration after iteration:
            # iteration k's are the links_up[k] rows after those of iterations < k.
            "delivered_links": np.concatenate(pairs) if pairs else np.zeros((0, 2), np.int32),
            "slots": slots,
        }


class StateRecord:
    """The physical model's full state at RECORD_HZ, for videos: each
    sample's poses (S, N, 7: x y z qw qx qy qz), tracking errors (S, N, 3)
    and time (S,), and the number written (`count`, an array: the compiled
    loop writes samples itself, kernels.fly)."""

    def __init__(self, samples: int, agents: int):
        self.poses = np.zeros((samples, agents, 7))
        self.errors = np.zeros((samples, agents, 3))
        self.times = np.zeros(samples)
        self.count = np.zeros(1, dtype=np.int64)

    def add(self, poses: np.ndarray, time: float, errors: np.ndarray) -> None:
        """One sample, written by Python (the per-step path)."""
        i = int(self.count[0])
        self.poses[i], self.times[i], self.errors[i] = poses, time, errors
        self.count[0] = i + 1  # last: Ctrl-C cannot leave half a sample counted

    def until(self, end: float) -> None:
        """Forget the samples after time `end` (s): an interrupted run's."""
        self.count[0] = int(np.searchsorted(self.times[: int(self.count[0])], end, side="right"))

    def arrays(self, agents: slice | None = None, end: float | None = None) -> tuple:
        """(times, poses, errors) of the samples written (up to time `end`), of
        the vehicles `agents` (default all)."""
        n = int(self.count[0])
        if end is not None:
            n = int(np.searchsorted(self.times[:n], end, side="right"))
        a = slice(None) if agents is None else agents
        return self.times[:n].copy(), self.poses[:n, a].copy(), self.errors[:n, a].copy()
