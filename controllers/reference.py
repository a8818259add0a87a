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

import functools
import math
from dataclasses import dataclass

import numpy as np

from controllers.compiled import WORK_COLUMNS, WORK_ROWS, decorators
from controllers.rows import row_scale
from controllers.vehicle import tilt_time

compiled, inlined = decorators(__file__)

# Share of the vehicle's acceleration authority the reference may use; the
# rest is left for the feedback that corrects the errors. 0.5 made the
# reference lag the waypoints after every hand-over, and the planner's closed
# loop with it (formation error after convergence 0.06 instead of 0.003 on
# formation-snake, see README).
REFERENCE_AUTHORITY = 0.8

# The tracking filter's bandwidth times the square of the vehicle's tilt time
# (s), at most: a filter faster than the vehicle can tilt asks for
# accelerations it cannot follow yet, and the error a vehicle builds behind a
# change of the reference's acceleration grows with the square of its tilt
# time (about da T^2 / 2 for a change faster than T). Calibrated on the
# Crazyflie (T = 0.174 s), whose filter of 2 / period (20 rad/s) was measured
# best (README): it keeps that, and so does every vehicle that tilts as fast.
# Measured on the heaviest generated vehicles: docs/physical.md, "Tracking filter".
TILT_SQUARED_BANDWIDTH = 0.61

# Per vehicle: the reference now (position, velocity, acceleration) and the
# path's Hermite segment (p0, v0) -> (p1, v1).
STATE = [
    ("ref_p", "f8", 3),
    ("ref_v", "f8", 3),
    ("ref_a", "f8", 3),
    ("p0", "f8", 3),
    ("v0", "f8", 3),
    ("p1", "f8", 3),
    ("v1", "f8", 3),
]
# The generator's constants (one record): the filter's gains, the period and
# step, the bounds (inf: none).
CONSTANTS = [
    ("ref_kp", "f8"),
    ("ref_kv", "f8"),
    ("ref_ka", "f8"),
    ("ref_period", "f8"),
    ("ref_dt", "f8"),
    ("ref_max_speed", "f8"),
    ("ref_max_acceleration", "f8"),
]


def acceleration_limit(params) -> float:
    """The largest acceleration (m/s^2) a reference should ask of the vehicle.

    Downwards it can do at most g (rotors off), upwards sum(thrust_max)/m - g;
    the reference uses `REFERENCE_AUTHORITY` of the smaller, from the compiled
    model's mass and thrust range.
    """
    up = float(np.sum(params.thrust_max)) / params.mass - params.gravity
    return REFERENCE_AUTHORITY * min(params.gravity, up)


@dataclass(frozen=True)
class ReferenceGains:
    """The tracking filter's gains: (s + w)^3 = s^3 + ka s^2 + ka kv s + ka kv kp,
    three poles at -w."""

    kp: float  # 1/s, position error -> velocity command
    kv: float  # 1/s, velocity error -> acceleration command
    ka: float  # 1/s, acceleration error -> jerk

    @classmethod
    def for_bandwidth(cls, w: float) -> ReferenceGains:
        return cls(w / 3.0, w, 3.0 * w)


def reference_bandwidth(period: float, params) -> float:
    """rad/s: w of the tracking filter for a vehicle fed waypoints `period`
    (s) apart: 2 / period, or TILT_SQUARED_BANDWIDTH over the square of the
    vehicle's tilt time to the reference's acceleration bound where that is
    slower (from the compiled model: `controllers.vehicle.tilt_time`)."""
    tilt = tilt_time(params, acceleration_limit(params))
    return min(2.0 / period, TILT_SQUARED_BANDWIDTH / tilt**2)


def fill_constants(
    record,
    gains: ReferenceGains,
    period: float,
    dt: float,
    max_speed: float | None,
    max_acceleration: float | None,
) -> None:
    """Write the generator's `CONSTANTS` into `record` (any record that has them)."""
    record["ref_kp"], record["ref_kv"], record["ref_ka"] = gains.kp, gains.kv, gains.ka
    record["ref_period"], record["ref_dt"] = period, dt
    record["ref_max_speed"] = np.inf if max_speed is None else max_speed
    record["ref_max_acceleration"] = np.inf if max_acceleration is None else max_acceleration


@inlined
def hermite(s, c, t, pp, vp, ap):
    """The path of vehicle `s` at time t of its segment into pp, vp, ap (3,):
    position, velocity, acceleration; past its end the path holds the waypoint."""
    period = c.ref_period
    if t > period * (1 + 1e-9):
        for a in range(3):
            pp[a] = s.p1[a]
            vp[a] = 0.0
            ap[a] = 0.0
        return
    u = max(t / period, 0.0)
    u2, u3 = u * u, u * u * u
    for a in range(3):
        x0, dx0 = s.p0[a], period * s.v0[a]
        x1, dx1 = s.p1[a], period * s.v1[a]
        pp[a] = (
            (2 * u3 - 3 * u2 + 1) * x0
            + (u3 - 2 * u2 + u) * dx0
            + (-2 * u3 + 3 * u2) * x1
            + (u3 - u2) * dx1
        )
        vp[a] = (
            (6 * u2 - 6 * u) * x0
            + (3 * u2 - 4 * u + 1) * dx0
            + (-6 * u2 + 6 * u) * x1
            + (3 * u2 - 2 * u) * dx1
        ) / period
        ap[a] = ((12 * u - 6) * x0 + (6 * u - 4) * dx0 + (-12 * u + 6) * x1 + (6 * u - 2) * dx1) / (
            period * period
        )


@inlined
def reference_step(s, c, t, work):
    """One step of the tracking filter for vehicle `s` at segment time t (after
    the increment); scratch rows 0-6 of `work`."""
    dt = c.ref_dt
    vmax, amax = c.ref_max_speed, c.ref_max_acceleration
    pp = work[0]
    vp = work[1]
    ap = work[2]
    hermite(s, c, t, pp, vp, ap)
    k = row_scale(vp[0], vp[1], vp[2], vmax)
    for a in range(3):
        vp[a] *= k
    k = row_scale(ap[0], ap[1], ap[2], amax)
    for a in range(3):
        ap[a] *= k
    vc = work[3]
    for a in range(3):
        vc[a] = vp[a] + c.ref_kp * (pp[a] - s.ref_p[a])
    k = row_scale(vc[0], vc[1], vc[2], vmax)
    ac = work[4]
    for a in range(3):
        vc[a] *= k
        ac[a] = ap[a] + c.ref_kv * (vc[a] - s.ref_v[a])
    k = row_scale(ac[0], ac[1], ac[2], amax)
    acc = work[5]
    for a in range(3):
        ac[a] *= k
        acc[a] = s.ref_a[a] + c.ref_ka * (ac[a] - s.ref_a[a]) * dt
    k = row_scale(acc[0], acc[1], acc[2], amax)
    v = work[6]
    for a in range(3):
        v[a] = s.ref_v[a] + acc[a] * k * dt
    k = row_scale(v[0], v[1], v[2], vmax)
    for a in range(3):
        v[a] *= k
        # Where the speed bound cut, the acceleration is what really happened.
        s.ref_a[a] = (v[a] - s.ref_v[a]) / dt
        s.ref_v[a] = v[a]
        s.ref_p[a] = s.ref_p[a] + v[a] * dt


@inlined
def new_segment(s, c, waypoint):
    """Vehicle `s`'s next path segment: from the end of the last one to
    `waypoint` (3,), arriving with its average velocity (within the speed bound)."""
    period = c.ref_period
    for a in range(3):
        s.p0[a] = s.p1[a]
        s.v0[a] = s.v1[a]
        s.p1[a] = waypoint[a]
    d0 = (s.p1[0] - s.p0[0]) / period
    d1 = (s.p1[1] - s.p0[1]) / period
    d2 = (s.p1[2] - s.p0[2]) / period
    k = row_scale(d0, d1, d2, c.ref_max_speed)
    s.v1[0] = d0 * k
    s.v1[1] = d1 * k
    s.v1[2] = d2 * k


@compiled
def _steps(st, constants, t):
    c = constants[0]
    work = np.empty((WORK_ROWS, WORK_COLUMNS))
    for i in range(st.shape[0]):
        reference_step(st[i], c, t, work)


@compiled
def _new_segments(st, constants, waypoint):
    c = constants[0]
    for i in range(st.shape[0]):
        new_segment(st[i], c, waypoint[i])


@compiled
def _paths(st, constants, t, out):
    c = constants[0]
    for i in range(st.shape[0]):
        hermite(st[i], c, t, out[0, i], out[1, i], out[2, i])


class ReferenceGenerator:
    """Position, velocity and acceleration references (N, 3) between waypoints.

    Args:
      start: (N, 3) m, where the references begin (at rest).
      period: s, the planner period; waypoints arrive this often.
      dt: s, the step of `step()` (the physics step).
      max_speed: m/s, bound on the reference speed (None: none).
      max_acceleration: m/s^2, bound on the reference acceleration (None: none).
      bandwidth: rad/s, w of the tracking filter; default 2 / period (the
        flight loop flies `reference_bandwidth`, slower for a vehicle that
        tilts slowly). Slower filters lag the waypoints, which the planner's
        closed loop pays for (measured on the paper scenarios: see README);
        faster ones pass the path's transients on to the vehicle.

    The state lives in `state` (N,), a structured array of `STATE`, and the
    constants in `constants` (1,) of `CONSTANTS`; `step` and `new_waypoint`
    run the compiled law that the physical loop runs.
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
        start = np.array(start, dtype=float)
        self.period, self.dt = period, dt
        self.max_speed, self.max_acceleration = max_speed, max_acceleration
        self.gains = ReferenceGains.for_bandwidth(
            bandwidth if bandwidth is not None else 2.0 / period
        )
        self.state = np.zeros(len(start), np.dtype(STATE))
        for name in ("ref_p", "p0", "p1"):
            self.state[name] = start
        self.constants = np.zeros(1, np.dtype(CONSTANTS))
        fill_constants(self.constants[0], self.gains, period, dt, max_speed, max_acceleration)
        self._t = 0.0

    # Copies: the state changes in place at every step.
    @property
    def position(self) -> np.ndarray:
        return self.state["ref_p"].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.state["ref_v"].copy()

    @property
    def acceleration(self) -> np.ndarray:
        return self.state["ref_a"].copy()

    def new_waypoint(self, waypoint: np.ndarray) -> None:
        """Start the path segment towards `waypoint` (N, 3) from the end of the last one."""
        _new_segments(self.state, self.constants, np.ascontiguousarray(waypoint, dtype=float))
        self._t = 0.0

    def path(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The path's position, velocity and acceleration at time t of the segment;
        past its end the path holds the waypoint."""
        out = np.empty((3, len(self.state), 3))
        _paths(self.state, self.constants, float(t), out)
        return out[0], out[1], out[2]

    def step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one dt; returns the reference (position, velocity, acceleration)."""
        self._t += self.dt
        _steps(self.state, self.constants, self._t)
        return self.position, self.velocity, self.acceleration


def sampled_response(period: float, dt: float, bandwidth: float, omega: np.ndarray) -> np.ndarray:
    """The tracking filter's frequency response (complex, like `omega`, in rad
    per period) from the waypoints to where its reference is as each next
    waypoint arrives, within its bounds (linear there): the transform of its
    impulse response (`impulse_response`). One for an integrator that
    reaches each waypoint."""
    impulse = np.array(impulse_response(period, dt, bandwidth))
    omega = np.asarray(omega, dtype=float)
    return np.exp(-1j * np.outer(omega, np.arange(len(impulse)))) @ impulse


@functools.lru_cache(maxsize=64)
def impulse_response(period: float, dt: float, bandwidth: float) -> tuple[float, ...]:
    """Where the tracking filter's reference is as each waypoint arrives, for a
    waypoint of 1 followed by zeros (within its bounds, so linear), flown by
    the compiled law until its poles at -w leave e^(-40) of it (64 periods
    at least)."""
    ref = ReferenceGenerator(np.zeros((1, 3)), period, dt, bandwidth=bandwidth)
    out = []
    for k in range(max(64, math.ceil(40.0 / (bandwidth * period)))):
        ref.new_waypoint(np.array([[1.0 if k == 0 else 0.0, 0.0, 0.0]]))
        for _ in range(round(period / dt)):
            ref.step()
        out.append(float(ref.state["ref_p"][0, 0]))
    return tuple(out)
