"""The environments' compiled per-step work (numba, as the closed loop's laws:
controllers/compiled.py). In numpy, the local observations of 16 agents cost
more than a third of an ideal-model iteration, in the per-call overhead of
their small arrays."""

from __future__ import annotations

import numpy as np

from controllers.compiled import decorators

compiled, _ = decorators(__file__)

OWN = 13  # columns of an agent's own block: position, velocity, leader flag, target, place
NEIGHBOUR = 7  # columns per neighbour: relative position, relative velocity, 1


@compiled
def local_view(x, v, leader, target, slots, links, live, out):  # pragma: no cover - compiled
    """Fill `out` (N, OWN + NEIGHBOUR k), zeroed, with each live agent's own
    block and its k nearest linked agents (nearest first; ties: the lower
    index; zeros where fewer are linked).

    Own block: position x_i (3), velocity v_i (3), 1 for the leader, the
    leader target relative to x_i (3), the agent's place (the target shifted
    by its slot's offset from the leader's slot) relative to x_i (3).
    x, v (N, 3) as measured; target (3,); slots (N, 3); links (L, 2) the
    pairs that carried messages; live (N,) bool.
    """
    n = x.shape[0]
    k = (out.shape[1] - OWN) // NEIGHBOUR
    d = np.full((n, n), np.inf)
    for e in range(links.shape[0]):
        i, j = links[e, 0], links[e, 1]
        gap = np.sqrt(np.sum((x[i] - x[j]) ** 2))
        d[i, j] = gap
        d[j, i] = gap
    for i in range(n):
        if not live[i]:
            continue
        for a in range(3):
            out[i, a] = x[i, a]
            out[i, 3 + a] = v[i, a]
            out[i, 7 + a] = target[a] - x[i, a]
            out[i, 10 + a] = target[a] + slots[i, a] - slots[leader, a] - x[i, a]
        out[i, 6] = 1.0 if i == leader else 0.0
        if k == 0:
            continue
        order = np.argsort(d[i], kind="mergesort")  # stable
        for s in range(min(k, n)):
            j = order[s]
            if not np.isfinite(d[i, j]):
                break
            c = OWN + NEIGHBOUR * s
            for a in range(3):
                out[i, c + a] = x[j, a] - x[i, a]
                out[i, c + 3 + a] = v[j, a] - v[i, a]
            out[i, c + 6] = 1.0


@compiled
def distance_terms(x, active, pairs, nearest):  # pragma: no cover - compiled
    """Fill `pairs` (N, N) with the agents' distances (m) and `nearest` (N,)
    with each one's distance to the nearest other active agent (inf: none)."""
    n = x.shape[0]
    for i in range(n):
        pairs[i, i] = 0.0
        nearest[i] = np.inf
    for i in range(n):
        for j in range(i + 1, n):
            gap = np.sqrt(np.sum((x[i] - x[j]) ** 2))
            pairs[i, j] = gap
            pairs[j, i] = gap
            if active[j] and gap < nearest[i]:
                nearest[i] = gap
            if active[i] and gap < nearest[j]:
                nearest[j] = gap


@compiled
def shaping_terms(x, place, before, flown, nearest, clearance_to_obstacle, safety, max_step,
                  out):  # pragma: no cover - compiled  # fmt: skip
    """Fill the rows clearance, progress, effort of `out` (3, N) (docs/rl.md):
    minus the shortfall below `safety` of the distance to the nearest agent
    and of the clearance to the nearest obstacle, in units of `safety`; the
    approach to the agent's `place` (N, 3) from the distance `before` (N,),
    in units of `max_step`; minus the squared step `flown` (N, 3), in units
    of `max_step`."""
    n = x.shape[0]
    for i in range(n):
        short = max(0.0, safety - nearest[i]) + max(0.0, safety - clearance_to_obstacle[i])
        out[0, i] = -short / safety
        out[1, i] = (before[i] - np.sqrt(np.sum((x[i] - place[i]) ** 2))) / max_step
        out[2, i] = -np.sum(flown[i] ** 2) / max_step**2
