"""From one planner waypoint per period to a smooth reference for the controllers.

Each planner period the reference runs along a cubic Hermite segment from where
it is (position and velocity) to the new waypoint, arriving with the average
velocity of the segment, so position and velocity stay continuous across
periods and the acceleration stays bounded. Vectorised over N vehicles.
"""

from __future__ import annotations

import numpy as np


class ReferenceGenerator:
    """Position, velocity and acceleration references (N, 3) between waypoints.

    Args:
      start: (N, 3) m, where the references begin (at rest).
      period: s, the planner period; waypoints arrive this often.
      max_speed: m/s, bound on the arrival velocity of each segment (None: none).
    """

    def __init__(self, start: np.ndarray, period: float, max_speed: float | None = None):
        self.p0 = np.array(start, dtype=float)
        self.v0 = np.zeros_like(self.p0)
        self.p1 = self.p0.copy()
        self.v1 = np.zeros_like(self.p0)
        self.period = period
        self.max_speed = max_speed

    def new_waypoint(self, waypoint: np.ndarray) -> None:
        """Start the segment towards `waypoint` (N, 3) from the end of the last one."""
        self.p0, self.v0 = self.p1, self.v1
        self.p1 = np.array(waypoint, dtype=float)
        v = (self.p1 - self.p0) / self.period
        if self.max_speed is not None:
            speed = np.linalg.norm(v, axis=1, keepdims=True)
            v = v * np.minimum(1.0, self.max_speed / np.maximum(speed, 1e-12))
        self.v1 = v

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference (position, velocity, acceleration) at time t in [0, period] of the segment."""
        T = self.period
        s = min(max(t / T, 0.0), 1.0)
        s2, s3 = s * s, s * s * s
        h = (2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2)
        dh = (6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s)
        ddh = (12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2)
        terms = (self.p0, T * self.v0, self.p1, T * self.v1)
        pos = sum(c * x for c, x in zip(h, terms, strict=True))
        vel = sum(c * x for c, x in zip(dh, terms, strict=True)) / T
        acc = sum(c * x for c, x in zip(ddh, terms, strict=True)) / T**2
        return pos, vel, acc
