"""Contacts counted from MuJoCo's contact list: onsets per kind, debounced,
with the first events kept for the metrics (`ContactCounter`)."""

from __future__ import annotations

import numpy as np

CONTACT_DEBOUNCE = 0.02  # s: a contact lost for less than this and found again is the same one


class ContactCounter:
    """Contact onsets from MuJoCo: agent-agent, agent-obstacle, agent-ground.

    Contacts of lost vehicles (motors stopped: falling, or lying on the floor)
    are counted apart, as `lost_vehicle`: they are not collisions of the swarm.
    Vectorised over the step's contacts: a swarm resting on the floor touches
    it every step.
    """

    def __init__(self, scene, dt: float, steps_per_iteration: int = 1):
        self.geom_agent = np.asarray(scene.geom_agent)
        self.obstacle = np.zeros(scene.model.ngeom, dtype=bool)
        self.obstacle[scene.obstacle_geoms] = True
        self.floor = scene.floor_geom
        self.dt = dt
        self.previous = False  # any contact at the last step
        # Last step each contact was seen: one that flickers (a vehicle resting on
        # the floor, a grazing wall) is one contact, not one per reappearance.
        # Per agent for the ground and obstacles; per pair (rare) in a dict.
        agents = int(self.geom_agent.max(initial=-1)) + 1
        self.last_ground = np.full(agents, -np.inf)
        self.last_obstacle = np.full(agents, -np.inf)
        self.last_pair: dict[tuple[int, int], int] = {}
        self.debounce = max(1, round(CONTACT_DEBOUNCE / dt))
        self.steps = steps_per_iteration
        self.counts = {"agent_agent": 0, "agent_obstacle": 0, "ground": 0, "lost_vehicle": 0}
        self.events: list[dict] = []
        # (N,) the live vehicles that began a contact since their reader last
        # cleared it (the RL environments end an agent's episode on one).
        self.touched = np.zeros(agents, dtype=bool)

    def update(self, data, step: int, live: np.ndarray | None = None) -> None:
        """Count the contacts of physics step `step`; `live`: (N,) the vehicles
        still in the swarm (default: all)."""
        ncon = data.ncon
        self.previous = ncon > 0
        if ncon == 0:
            return
        g0, g1 = data.contact.geom[:ncon].T
        a, b = self.geom_agent[g0], self.geom_agent[g1]
        pair = (a >= 0) & (b >= 0) & (a != b)
        single = ~pair & ((a >= 0) | (b >= 0))
        agent = np.where(a >= 0, a, b)
        other = np.where(a >= 0, g1, g0)
        ground = single & (other == self.floor)
        wall = single & ~ground & self.obstacle[other]
        onsets = []  # (contact index, kind, agents), in the order MuJoCo lists them
        for kind, mask, last in (
            ("ground", ground, self.last_ground),
            ("agent_obstacle", wall, self.last_obstacle),
        ):
            index = np.flatnonzero(mask)
            if index.size:
                # Each agent once, at its first contact of this step.
                agents, first = np.unique(agent[index], return_index=True)
                new = step - last[agents] > self.debounce
                last[agents] = step
                onsets += [
                    (int(c), kind, (int(i),))
                    for c, i in zip(index[first][new], agents[new], strict=True)
                ]
        for c in np.flatnonzero(pair):
            key = (int(min(a[c], b[c])), int(max(a[c], b[c])))
            seen = self.last_pair.get(key)
            if seen != step and (seen is None or step - seen > self.debounce):
                onsets.append((int(c), "agent_agent", key))
            self.last_pair[key] = step
        for c, kind, agents in sorted(onsets):
            if live is not None and not live[list(agents)].any():
                self.counts["lost_vehicle"] += 1  # only lost vehicles involved
                continue
            self.counts[kind] += 1
            self.touched[list(agents)] = True
            if len(self.events) < 50:
                self.events.append(
                    {
                        "kind": kind,
                        "iteration": (step - 1) // self.steps,
                        "time_s": round(step * self.dt, 9),
                        "agents": list(agents),
                        "position": [float(v) for v in data.contact.pos[c]],
                    }
                )

    def checkpoint(self) -> tuple:
        return (
            dict(self.counts),
            len(self.events),
            self.previous,
            self.last_ground.copy(),
            self.last_obstacle.copy(),
            dict(self.last_pair),
        )

    def restore(self, checkpoint: tuple) -> None:
        counts, events, self.previous, ground, obstacle, pairs = checkpoint
        self.counts = dict(counts)
        del self.events[events:]
        self.last_ground, self.last_obstacle, self.last_pair = (
            ground.copy(),
            obstacle.copy(),
            dict(pairs),
        )

    def summary(self) -> dict:
        return {**self.counts, "events": self.events}
