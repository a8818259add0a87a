"""From one planner waypoint per period to a smooth reference for the controllers.

The planner hands each vehicle one waypoint per period, to be reached at the
end of it. Two stages turn them into a reference the vehicle can fly,
vectorised over N vehicles:

1. A path through the waypoints: each period a cubic Hermite segment from the
   end of the last one (position and velocity) to the new waypoint, arriving
   with the segment's average velocity (within the speed bound). It reaches
   every waypoint on time, so the closed loop sees the integrator the planner
   was designed for; but after a jump (the start, a leader hand-over) its
   speed and acceleration can be far beyond what a vehicle can do.
2. A bounded tracking filter on that path, stepped at the physics rate: a
   cascade of three first-order loops (poles at -w) with the path's velocity
   and acceleration fed forward,

       v_cmd = clip(v_path + w/3 (p_path - p), max_speed)
       a_cmd = clip(a_path + w (v_cmd - v), max_acceleration)
       jerk  = 3 w (a_cmd - a)

   Where the path is within the bounds the reference follows it closely;
   where it is not, the bounds engage inside the cascade, where they cannot
   wind up, and the reference catches up at the vehicle's limits.

The reference is continuous in position and velocity, bounded in speed and
acceleration, and consistent step by step: p[k+1] = p[k] + dt v[k+1] and
v[k+1] = v[k] + dt a[k+1].
"""

from __future__ import annotations

import numpy as np

from controllers.rows import clip_rows

# Share of the vehicle's acceleration authority the reference may use; the
# rest is left for the feedback that corrects the errors. 0.5 made the
# reference lag the waypoints after every hand-over, and the planner's closed
# loop with it (formation error after convergence 0.06 instead of 0.003 on
# formation-snake, see README).
REFERENCE_AUTHORITY = 0.8


def acceleration_limit(params) -> float:
    """The largest acceleration (m/s^2) a reference should ask of the vehicle.

    Downwards it can do at most g (rotors off), upwards sum(thrust_max)/m - g;
    the reference uses `REFERENCE_AUTHORITY` of the smaller, from the compiled
    model's mass and thrust range.
    """
    up = float(np.sum(params.thrust_max)) / params.mass - params.gravity
    return REFERENCE_AUTHORITY * min(params.gravity, up)


class ReferenceGenerator:
    """Position, velocity and acceleration references (N, 3) between waypoints.

    Args:
      start: (N, 3) m, where the references begin (at rest).
      period: s, the planner period; waypoints arrive this often.
      dt: s, the step of `step()` (the physics step).
      max_speed: m/s, bound on the reference speed (None: none).
      max_acceleration: m/s^2, bound on the reference acceleration (None: none).
      bandwidth: rad/s, w of the tracking filter; default 2 / period. Slower
        filters lag the waypoints, which the planner's closed loop pays for
        (measured on the paper scenarios: see README); faster ones pass the
        path's transients on to the vehicle.
    """

    def __init__(
        self,
        start: np.ndarray,
        period: float,
        dt: float,
        max_speed: float | None = None,
        max_acceleration: float | None = None,
        bandwidth: float | None = None,
    ):
        if not 0 < dt <= period:
            raise ValueError(f"dt must be in (0, period], got dt={dt!r}, period={period!r}")
        self.position = np.array(start, dtype=float)
        self.velocity = np.zeros_like(self.position)
        self.acceleration = np.zeros_like(self.position)
        self.period, self.dt = period, dt
        self.max_speed, self.max_acceleration = max_speed, max_acceleration
        w = bandwidth if bandwidth is not None else 2.0 / period
        # (s + w)^3 = s^3 + ka s^2 + ka kv s + ka kv kp: three poles at -w.
        self._kp, self._kv, self._ka = w / 3.0, w, 3.0 * w
        # The path's Hermite segment: (p0, v0) -> (p1, v1) over one period.
        self.p0 = self.position.copy()
        self.v0 = np.zeros_like(self.position)
        self.p1, self.v1 = self.p0.copy(), self.v0.copy()
        self._t = 0.0

    def new_waypoint(self, waypoint: np.ndarray) -> None:
        """Start the path segment towards `waypoint` (N, 3) from the end of the last one."""
        self.p0, self.v0 = self.p1, self.v1
        self.p1 = np.array(waypoint, dtype=float)
        self.v1 = clip_rows((self.p1 - self.p0) / self.period, self.max_speed)
        self._t = 0.0

    def path(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The path's position, velocity and acceleration at time t of the segment;
        past its end the path holds the waypoint."""
        T = self.period
        if t > T * (1 + 1e-9):
            zero = np.zeros_like(self.p1)
            return self.p1, zero, zero
        s = max(t / T, 0.0)
        s2, s3 = s * s, s * s * s
        terms = (self.p0, T * self.v0, self.p1, T * self.v1)
        bases = (
            (2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2),
            (6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s),
            (12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2),
        )
        return tuple(
            sum(c * x for c, x in zip(basis, terms, strict=True)) / T**order
            for order, basis in enumerate(bases)
        )

    def step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one dt; returns the reference (position, velocity, acceleration)."""
        self._t += self.dt
        p_path, v_path, a_path = self.path(self._t)
        v_path = clip_rows(v_path, self.max_speed)
        a_path = clip_rows(a_path, self.max_acceleration)
        v_cmd = clip_rows(v_path + self._kp * (p_path - self.position), self.max_speed)
        a_cmd = clip_rows(a_path + self._kv * (v_cmd - self.velocity), self.max_acceleration)
        a = clip_rows(
            self.acceleration + self._ka * (a_cmd - self.acceleration) * self.dt,
            self.max_acceleration,
        )
        v = clip_rows(self.velocity + a * self.dt, self.max_speed)
        # Where the speed bound cut, the acceleration is what really happened.
        self.acceleration = (v - self.velocity) / self.dt
        self.velocity = v
        self.position = self.position + v * self.dt
        return self.position, self.velocity, self.acceleration
