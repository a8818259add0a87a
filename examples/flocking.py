"""Olfati-Saber flocking as a user planner for swarm-mj.

R. Olfati-Saber, "Flocking for multi-agent dynamic systems: algorithms and
theory", IEEE Trans. Automatic Control 51(3), 2006: Algorithm 3 (eq 59-60),
alpha-agents (the vehicles: a lattice of spacing d and velocity consensus),
beta-agents (their projections on the known obstacles) and a gamma-agent (the
navigational feedback), for double-integrator agents q'' = u, discretised
here as waypoints: v(k+1) = v(k) + u dt, x(k+1) = x(k) + v(k+1) dt, with
|v| at most the speed bound. The swarm's leader is the informed agent: it
steps to the mission's target (`obs.leader_target`), and it is the gamma-agent
the others follow.

Fly it through the built-in corridor in the physical model, from this folder:

    swarm-mj run corridor --model physical --set planner.method=flocking:OlfatiSaber

or `python examples/flocking.py` (from anywhere), which prints the metrics.
"""

from __future__ import annotations

import numpy as np

from swarm_mj.planning.interface import Observation, SwarmPlanner
from swarm_mj.planning.obstacles import nearest_points


def sigma_norm(z: np.ndarray, eps: float) -> np.ndarray:
    """||z||_sigma = (sqrt(1 + eps ||z||^2) - 1) / eps (eq 8), over the last axis."""
    return (np.sqrt(1.0 + eps * np.sum(z * z, axis=-1)) - 1.0) / eps


def sigma_grad(z: np.ndarray, eps: float) -> np.ndarray:
    """sigma_eps(z) = z / sqrt(1 + eps ||z||^2), the gradient of the sigma-norm
    (eq 9); n_ij of eq 23."""
    return z / np.sqrt(1.0 + eps * np.sum(z * z, axis=-1, keepdims=True))


def bump(z: np.ndarray, h: float) -> np.ndarray:
    """rho_h(z) (eq 10): 1 on [0, h), a cosine down to 0 on [h, 1], 0 beyond."""
    z = np.asarray(z, dtype=float)
    out = np.where(z < h, 1.0, 0.5 * (1.0 + np.cos(np.pi * (z - h) / (1.0 - h))))
    return np.where((z >= 0.0) & (z <= 1.0), out, 0.0)


def sigma_1(z: np.ndarray) -> np.ndarray:
    """sigma_1(z) = z / sqrt(1 + z^2) (eq 15), elementwise."""
    return z / np.sqrt(1.0 + z * z)


def sigma_1_vec(z: np.ndarray) -> np.ndarray:
    """sigma_1 of a vector, z / sqrt(1 + ||z||^2) (the gamma term of eq 59)."""
    return z / np.sqrt(1.0 + np.sum(z * z, axis=-1, keepdims=True))


class OlfatiSaber(SwarmPlanner):
    """Algorithm 3 of Olfati-Saber (2006) on the swarm's (N, 3) arrays.

    Params (`[planner.params]`, all optional):
      d: m, the lattice spacing (default `swarm.spacing`); r = kappa d the
        interaction range (kappa 1.2, as in the paper's simulations).
      d_beta: m, the distance kept from obstacles (default 1.5 x
        `swarm.safety_distance`); r_beta = kappa d_beta.
      a, b: the action function's gains (eq 15), 0 < a <= b.
      h_alpha, h_beta: the bump functions' plateaus (paper: 0.2 and 0.9).
      eps: the sigma-norm's parameter (paper: 0.1).
      c1_alpha, c1_beta, c1_gamma: position gains, c1_alpha < c1_gamma < c1_beta
        as the paper advises; the velocity gains are c2 = 2 sqrt(c1).
    """

    holds_orientation = False  # the lattice keeps distances, not the slots

    def __init__(self, scenario, initial_positions, rng, **params):
        super().__init__(scenario, initial_positions, rng)
        sw = scenario.swarm
        p = dict(
            d=sw.spacing,
            kappa=1.2,
            d_beta=1.5 * sw.safety_distance,
            a=5.0,
            b=5.0,
            h_alpha=0.2,
            h_beta=0.9,
            eps=0.1,
            c1_alpha=1.0,
            c1_beta=4.0,
            c1_gamma=1.5,
        )
        unknown = set(params) - set(p)
        if unknown:
            raise ValueError(f"unknown params {sorted(unknown)}; known: {sorted(p)}")
        p.update(params)
        for key, value in p.items():
            if not isinstance(value, (int, float)) or isinstance(value, bool) or value <= 0:
                raise ValueError(f"{key} must be a number > 0, got {value!r}")
        if p["a"] > p["b"] or p["h_alpha"] >= 1 or p["h_beta"] >= 1:
            raise ValueError("need 0 < a <= b and h_alpha, h_beta < 1")
        self.p = p
        eps = p["eps"]
        # Distances in sigma-norm (eq 8): d_alpha, r_alpha, d_beta, r_beta.
        self.d_a = float(sigma_norm(np.array(p["d"]), eps))
        self.r_a = float(sigma_norm(np.array(p["kappa"] * p["d"]), eps))
        self.d_b = float(sigma_norm(np.array(p["d_beta"]), eps))
        self.r_b = float(sigma_norm(np.array(p["kappa"] * p["d_beta"]), eps))
        self.c2 = {k: 2.0 * np.sqrt(p[f"c1_{k}"]) for k in ("alpha", "beta", "gamma")}
        self.trail: list[np.ndarray] = []  # the leader's positions since it took the lead
        self.trail_leader = -1

    # ------------------------------------------------------------ the terms

    def phi_alpha(self, z: np.ndarray) -> np.ndarray:
        """phi_alpha(z) = rho_h(z / r_alpha) phi(z - d_alpha) (eq 15), with
        phi(z) = ((a + b) sigma_1(z + c) + (a - b)) / 2, c = |a - b| / sqrt(4ab)."""
        a, b = self.p["a"], self.p["b"]
        c = abs(a - b) / np.sqrt(4.0 * a * b)
        phi = 0.5 * ((a + b) * sigma_1(z - self.d_a + c) + (a - b))
        return bump(z / self.r_a, self.p["h_alpha"]) * phi

    def alpha(self, q: np.ndarray, v: np.ndarray, obs: Observation) -> np.ndarray:
        """u_alpha (N, 3): the lattice gradient term and velocity consensus over
        the neighbours within r that carried messages (eq 59, first two sums)."""
        eps, u = self.p["eps"], np.zeros_like(q)
        i, j = obs.links[:, 0], obs.links[:, 1]
        zij = q[j] - q[i]
        dist = np.linalg.norm(zij, axis=1)
        near = dist < self.p["kappa"] * self.p["d"]
        i, j, zij = i[near], j[near], zij[near]
        if not i.size:
            return u
        s = sigma_norm(zij, eps)
        grad = self.phi_alpha(s)[:, None] * sigma_grad(zij, eps)  # along n_ij (eq 23)
        a_ij = bump(s / self.r_a, self.p["h_alpha"])[:, None]  # adjacency, eq 11
        cons = a_ij * (v[j] - v[i])
        f = self.p["c1_alpha"] * grad + self.c2["alpha"] * cons
        np.add.at(u, i, f)  # the pair's term acts on both agents, oppositely
        np.add.at(u, j, -f)
        return u

    def beta(self, q: np.ndarray, v: np.ndarray, obs: Observation) -> np.ndarray:
        """u_beta (N, 3): repulsion from, and velocity matching with, the
        beta-agents, each agent's projection on every known obstacle (eq 59,
        with the beta-agent of a box as for a wall, Lemma 4: q_hat the nearest
        surface point, p_hat = P p, P = I - a a^T)."""
        if not obs.obstacles.count:
            return np.zeros_like(q)
        eps, h = self.p["eps"], self.p["h_beta"]
        q_hat, _ = nearest_points(q, obs.obstacles)  # (N, M, 3)
        z = q_hat - q[:, None, :]
        normal = -z / np.maximum(np.linalg.norm(z, axis=-1, keepdims=True), 1e-9)
        p_hat = v[:, None, :] - np.sum(v[:, None, :] * normal, axis=-1, keepdims=True) * normal
        s = sigma_norm(z, eps)
        neighbour = s < self.r_b
        phi_b = bump(s / self.d_b, h) * (sigma_1(s - self.d_b) - 1.0)  # eq 54
        b_ik = bump(s / self.d_b, h)  # eq 55
        grad = (phi_b * neighbour)[..., None] * sigma_grad(z, eps)
        cons = (b_ik * neighbour)[..., None] * (p_hat - v[:, None, :])
        return (self.p["c1_beta"] * grad + self.c2["beta"] * cons).sum(axis=1)

    def gamma(self, q: np.ndarray, v: np.ndarray, q_r: np.ndarray, p_r: np.ndarray):
        """u_gamma = -c1 sigma_1(q - q_r) - c2 (p - p_r) (eq 59, last term)."""
        return -self.p["c1_gamma"] * sigma_1_vec(q - q_r) - self.c2["gamma"] * (v - p_r)

    # ------------------------------------------------------------ one iteration

    def step(self, obs: Observation) -> np.ndarray:
        q, v, dt, lead = obs.positions, obs.velocities, obs.dt, obs.leader
        q_r, p_r = self.gamma_agents(obs)
        u = self.alpha(q, v, obs) + self.beta(q, v, obs) + self.gamma(q, v, q_r, p_r)
        v_next = v + u * dt
        if obs.max_step is not None:  # the speed bound, as a velocity
            speed = np.linalg.norm(v_next, axis=1, keepdims=True)
            v_next *= np.minimum(1.0, obs.max_step / dt / np.maximum(speed, 1e-12))
        waypoints = q + v_next * dt
        waypoints[lead] = obs.leader_target  # the informed agent goes where the mission says
        return waypoints

    def gamma_agents(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        """Each agent's gamma-agent (position (N, 3), velocity (N, 3)).

        The paper's gamma-agent is one virtual leader for all. Here the leader
        is real and may be past a gap that others face from beside it: pulled
        straight at it they press against the wall (a local minimum of the
        potential). So each follower tracks a point that moves with the
        leader, one lattice spacing along the leader's path ahead of the
        path's point nearest to it (pure pursuit): it passes where the leader
        passed. The path restarts when the lead changes hands."""
        q, lead, dt = obs.positions, obs.leader, obs.dt
        if lead != self.trail_leader:
            self.trail, self.trail_leader = [q[lead].copy()], lead
        else:
            self.trail.append(q[lead].copy())
        path = np.vstack([*self.trail, obs.leader_target])  # oldest first, to the target
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        nearest = np.argmin(np.linalg.norm(q[:, None, :] - path[None], axis=2), axis=1)
        ahead = np.minimum(arc[nearest] + self.p["d"], arc[-1])
        q_r = np.column_stack([np.interp(ahead, arc, path[:, i]) for i in range(3)])
        p_r = np.broadcast_to((obs.leader_target - q[lead]) / dt, q.shape)
        return q_r, p_r


def main() -> dict:
    """Fly the corridor in the physical model with this planner; print the metrics."""
    import sys
    from pathlib import Path

    import swarm_mj

    sys.path.insert(0, str(Path(__file__).resolve().parent))  # `flocking` importable
    result = swarm_mj.simulate(
        "corridor",
        "physical",
        overrides={"planner.method": "flocking:OlfatiSaber"},
        progress=True,
    )
    m = result.metrics
    keys = (
        "status",
        "goal_reached",
        "leader_goal_error",
        "swarm_spread",
        "min_interagent_distance",
        "min_obstacle_clearance",
        "tracking_rmse",
        "far_from_reference_share",
    )
    for key in keys:
        print(f"{key:<26} {m[key]}")
    c = m["collisions"]
    print(f"{'collisions':<26} {c['agent_agent']} agent-agent, {c['agent_obstacle']} obstacle")
    return m


if __name__ == "__main__":
    main()
