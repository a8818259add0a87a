"""Faults of sensing and environment injected from a scenario's `[faults]` table:
measurement noise and delay, and wind.

The others live where they act: link drops, blackouts and joint connectivity
in the planning layer (`swarm_mj.planning.topology`), the leader's loss in the
planner, a degraded motor in `swarm_mj.sim.rotors`. Each fault draws from its own
random stream (`swarm_mj.sim.streams.random_streams`), so switching one on never
changes the draws of another.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_mj.scenario import WindSpec


class Sensor:
    """Measured positions and velocities (N, 3): the true values of `delay`
    samples ago plus white Gaussian noise of the given standard deviations.

    Before the run has `delay` samples, the initial state is read (the
    vehicles were holding it). Without noise and delay, the true arrays are
    returned as they are.
    """

    def __init__(
        self,
        position: np.ndarray,
        velocity: np.ndarray | None,
        *,
        position_noise: float,
        velocity_noise: float,
        delay: int,
        rng: np.random.Generator,
    ):
        self.position_noise, self.velocity_noise = position_noise, velocity_noise
        self.delay, self.rng = delay, rng
        self.clean = position_noise == 0 and velocity_noise == 0 and delay == 0
        self.count = 0
        depth = delay + 1  # ring buffers: this sample and `delay` older ones
        self.positions = np.repeat(np.asarray(position, float)[None], depth, axis=0)
        self.velocities = (
            None
            if velocity is None
            else np.repeat(np.asarray(velocity, float)[None], depth, axis=0)
        )

    def read(
        self, position: np.ndarray, velocity: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Take the true values of this sample; return the measured ones."""
        if self.clean:
            return position, velocity
        depth = self.delay + 1
        self.positions[self.count % depth] = position
        if velocity is not None:
            self.velocities[self.count % depth] = velocity
        self.count += 1
        oldest = self.count % depth  # the sample `delay` reads ago
        p = self.positions[oldest].copy()
        if self.position_noise > 0:
            p += self.position_noise * self.rng.standard_normal(p.shape)
        v = None
        if velocity is not None:
            v = self.velocities[oldest].copy()
            if self.velocity_noise > 0:
                v += self.velocity_noise * self.rng.standard_normal(v.shape)
        return p, v


class Wind:
    """Force (N, 3) in newtons on every vehicle: a steady part plus gusts.

    Each gust component, per vehicle, is a first-order Gauss-Markov
    (Ornstein-Uhlenbeck) process with standard deviation `gust_std` and
    correlation time `gust_time`: the one-pole form of the Dryden turbulence
    spectrum (MIL-F-8785C), applied as a force rather than an airspeed.
    It is integrated exactly at the physics step and starts from its
    stationary distribution. Gusts are independent between vehicles, the
    harder case for a formation than one gust for all.
    """

    def __init__(self, spec: WindSpec, agents: int, dt: float, rng: np.random.Generator):
        self.steady = np.asarray(spec.force, float)
        self.std = spec.gust_std
        self.rng = rng
        self.decay = math.exp(-dt / spec.gust_time)
        self.kick = spec.gust_std * math.sqrt(1.0 - self.decay**2)
        self.gust = spec.gust_std * rng.standard_normal((agents, 3)) if self.std > 0 else None
        self.force = np.broadcast_to(self.steady, (agents, 3)).copy()

    def step(self) -> np.ndarray:
        """The force of this physics step (advances the gusts)."""
        if self.gust is not None:
            self.gust *= self.decay
            self.gust += self.kick * self.rng.standard_normal(self.gust.shape)
            np.add(self.steady, self.gust, out=self.force)
        return self.force

    @property
    def calm(self) -> bool:
        return self.gust is None and not self.steady.any()
