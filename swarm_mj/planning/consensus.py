"""Leader-following consensus: aggregation (eq 3-4) and displacement-based formation.

Leader: x_l(k+1) = x*_l(k+1), its known target (eq 3).
Aggregation follower (eq 4): x_i(k+1) = x_i(k) - mean_{j in M_i}(x_i(k) - x_j(k)),
i.e. the mean of its neighbours. Formation follower (displacement-based): the
same law on x - p, with p the agent's slot in the pattern, so agents agree on a
common reference instead of a common point. Agents without neighbours stay put
(eq 2).
"""

from __future__ import annotations

import math

import numpy as np

from swarm_mj.planning.topology import Graph, as_graph


def delayed_gain_bound(delay: float, response=None) -> float:
    """The largest gain g for which x(k+1) = x(k) - g y(k) is stable, an agent
    that corrects by g the error of y, its position seen d = `delay` iterations
    late (d >= 0) and, with `response`, through a filter whose frequency
    response that is: a callable of omega (rad per iteration, an array in
    (0, pi]) giving complex values. Without one: 2 sin(pi / (2 (2 d + 1))),
    d = 0: 2; d = 1: 1; d = 2: 0.62; d = 3: 0.45 (the roots of
    z^(d+1) - z^d + g reach the unit circle). With one: the loop's gain
    margin, 1 / |L| where the phase of L = e^(-j omega d) response / (e^(j omega) - 1)
    first reaches -pi (the same closed form where the response is 1)."""
    if response is None:
        return 2.0 * math.sin(math.pi / (2.0 * (2.0 * delay + 1.0)))
    omega = np.linspace(math.pi / 4096, math.pi, 4096)
    r = np.asarray(response(omega), dtype=complex)
    phase = -0.5 * math.pi - 0.5 * omega - omega * delay + np.unwrap(np.angle(r))
    gain = 2.0 * np.sin(0.5 * omega) / np.abs(r)  # |e^(j omega) - 1| / |response|
    past = np.flatnonzero(phase <= -math.pi)
    if past.size == 0:  # the phase never reaches -pi: bounded at the Nyquist frequency
        return float(gain[-1])
    i = past[0]
    if i == 0:
        return float(gain[0])
    # Linear between the grid points either side of the crossing.
    u = (-math.pi - phase[i - 1]) / (phase[i] - phase[i - 1])
    return float(gain[i - 1] + u * (gain[i] - gain[i - 1]))


def neighbour_mean(
    values: np.ndarray, neighbours: np.ndarray | Graph
) -> tuple[np.ndarray, np.ndarray]:
    """Mean over each agent's neighbours of `values` (N, K), and a has-neighbours mask (N,).

    `neighbours`: an (N, N) bool matrix or a `Graph` (summed over its edges).
    """
    g = as_graph(neighbours)
    count = g.degree()
    mean = g.sum(values[g.dst]) / np.maximum(count, 1.0)[:, None]
    return mean, count > 0


def aggregation_step(
    positions: np.ndarray,
    neighbours: np.ndarray | Graph,
    leader: int,
    leader_target: np.ndarray,
) -> np.ndarray:
    """One iteration of eq 3-4 for every agent, (N, 3)."""
    mean, connected = neighbour_mean(positions, neighbours)
    nxt = np.where(connected[:, None], mean, positions)
    nxt[leader] = leader_target
    return nxt


def formation_consensus_step(
    positions: np.ndarray,
    slots: np.ndarray,
    neighbours: np.ndarray | Graph,
    leader: int,
    leader_target: np.ndarray,
    *,
    gain: float = 1.0,
) -> np.ndarray:
    """Displacement-based leader-following consensus, (N, 3).

    Follower i moves a fraction `gain` (0, 1] of the way to where its neighbours
    say it should be: mean_j (x_j + p_i - p_j). gain = 1 is the jump of eq 4.
    """
    mean, connected = neighbour_mean(positions - slots, neighbours)
    return formation_consensus_update(
        positions, slots, mean, connected, leader, leader_target, gain=gain
    )


def formation_consensus_update(
    positions: np.ndarray,
    slots: np.ndarray,
    mean: np.ndarray,
    connected: np.ndarray,
    leader: int,
    leader_target: np.ndarray,
    *,
    gain: float = 1.0,
) -> np.ndarray:
    """`formation_consensus_step` from `neighbour_mean(positions - slots, ...)`,
    for a caller that takes that mean in one pass with other values."""
    wanted = mean + slots
    nxt = np.where(connected[:, None], positions + gain * (wanted - positions), positions)
    nxt[leader] = leader_target
    return nxt
