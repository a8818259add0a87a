"""Row-wise helpers shared by the control laws: the norm clip of a vector,
the clip of a number, a body's vertical, Euler's rigid-body torque, the turn
of the thrust axis the reference's jerk asks for; compiled
(controllers/compiled.py), with the numpy forms over (N, k) arrays running the
same functions."""

from __future__ import annotations

import math

import numpy as np

from controllers.compiled import decorators

compiled, inlined = decorators(__file__)


# m (or m/s, ...): a norm below this counts as this, so a zero vector's scale is finite.
NORM_FLOOR = 1e-12
# g/s: the reference's jerk fed forward as a body rate (`jerk_rate`, the PID's
# and the SE(3) law's) is clipped to this; the rate is then at most about
# 1 rad/s. It passes the smooth paths (the sinusoid's jerk is 0.2 g/s) and
# cuts the spikes of a hand-over, which the feedback handles. Unclipped, those
# put every SE(3) vehicle on the ground; with no feedforward (0) SE(3) left
# 3.2% of samples beyond 0.15 m in formation-square against 1.4%, 0.5 and 2
# gave 2.6% and 1.0%. The PID's cascade without it lagged the reference on
# slow-tilting vehicles: generated vehicles 36 and 99 (2.9 and 1.5 kg, 0.4 m
# arms, 51-56 ms lag) left 6.3% and 7.0% of samples beyond 0.15 m in
# tracking-sinusoidal, 3.3% and 1.5% with it. At 0.3 g/s (on a first version
# of the PID's) the Crazyflie's swarms tracked a little closer but vehicle 99
# failed (5.4%); see docs/limitations.md.
JERK_LIMIT = 1.0


@inlined
def norm_scale(norm, limit):
    """The factor that brings a vector of `norm` down to at most `limit`."""
    return min(1.0, limit / max(norm, NORM_FLOOR))


@inlined
def row_scale(x, y, z, limit):
    """`norm_scale` of the vector (x, y, z); z = 0.0 for a plane vector.

    A vector inside its bound (the usual case) gets 1.0 without the root and
    the division, which are most of a reference step's time: exactly
    `norm_scale`'s 1.0, since the root of a square below limit^2 rounds to at
    most `limit` (for a limit at least NORM_FLOOR)."""
    square = x * x + y * y + z * z
    if square < limit * limit and limit >= NORM_FLOOR:
        return 1.0
    return norm_scale(math.sqrt(square), limit)


@inlined
def clip(v, lo, hi):
    return min(max(v, lo), hi)


@inlined
def z_up(q):
    """World z component of the body z axis of the unit quaternion q (w, x, y, z)."""
    return 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])


@compiled
def _clip_rows(v, limit, out):
    for i in range(v.shape[0]):
        sq = 0.0
        for j in range(v.shape[1]):
            sq += v[i, j] * v[i, j]
        k = norm_scale(math.sqrt(sq), limit)
        for j in range(v.shape[1]):
            out[i, j] = v[i, j] * k


@compiled
def _z_ups(q, out):
    for i in range(q.shape[0]):
        out[i] = z_up(q[i])


def clip_rows(v: np.ndarray, limit: float | None) -> np.ndarray:
    """Each row of `v` (N, k) scaled down to norm at most `limit` (None: unchanged)."""
    if limit is None:
        return v
    v = np.ascontiguousarray(v, dtype=float)
    out = np.empty_like(v)
    _clip_rows(v, float(limit), out)
    return out


def body_z_up(quat_wxyz: np.ndarray) -> np.ndarray:
    """(N,) world z component of each body's z axis (cos of its tilt; < 0 upside
    down), from unit quaternions (N, 4) in MuJoCo's w, x, y, z order."""
    q = np.ascontiguousarray(quat_wxyz, dtype=float)
    out = np.empty(len(q))
    _z_ups(q, out)
    return out


@inlined
def body_torque(inertia, rate, alpha, out, jw, ja):
    """Euler's equation, tau = J alpha + w x (J w), into out[1:4] (body frame):
    the torque that gives angular acceleration `alpha` at body rate `rate`;
    jw and ja: scratch rows of 3."""
    for a in range(3):
        jw[a] = 0.0
        ja[a] = 0.0
        for b in range(3):
            jw[a] += inertia[a, b] * rate[b]
            ja[a] += inertia[a, b] * alpha[b]
    out[1] = ja[0] + (rate[1] * jw[2] - rate[2] * jw[1])
    out[2] = ja[1] + (rate[2] * jw[0] - rate[0] * jw[2])
    out[3] = ja[2] + (rate[0] * jw[1] - rate[1] * jw[0])


@inlined
def jerk_rate(ref_a, last_ref_a, scale, dt, first, b3, limit, lift, out):
    """The world-frame rate (3,) into `out` at which the thrust axis b3 (3,)
    turns as the fed-forward acceleration changes (Mellinger and Kumar 2011's
    h_omega, the SE(3) law's W_d): out = b3 x j / lift. j = scale (ref_a -
    last_ref_a) / dt, the reference's jerk as fed forward (zero on the
    `first` step), clipped to `limit` (m/s^3); lift: |a + g| of the law's
    acceleration (m/s^2). Only j's part across b3 turns it. Sets last_ref_a
    to ref_a."""
    jx = 0.0 if first else scale * (ref_a[0] - last_ref_a[0]) / dt
    jy = 0.0 if first else scale * (ref_a[1] - last_ref_a[1]) / dt
    jz = 0.0 if first else scale * (ref_a[2] - last_ref_a[2]) / dt
    for a in range(3):
        last_ref_a[a] = ref_a[a]
    k = row_scale(jx, jy, jz, limit) / lift
    out[0] = k * (b3[1] * jz - b3[2] * jy)
    out[1] = k * (b3[2] * jx - b3[0] * jz)
    out[2] = k * (b3[0] * jy - b3[1] * jx)
