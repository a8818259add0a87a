"""The physical closed loop's per-step work, compiled with numba.

At the physics rate, calling the numpy modules one function at a time costs
about 0.9 ms per step whatever N (some fifty small-array calls; MuJoCo's own
step is 10 us at N = 4: see docs/performance.md). So one compiled call per
physics step does all of it for the whole swarm: the reference generator's
step (controllers/reference.py), the scoring of the step just taken, the
control law (controllers/lqr.py or controllers/pid.py), the mixer
(controllers/mixer.py) and the rotors' wrench and lag (swarm_mj/sim/rotors.py).

The numpy modules stay the definitions, readable and tested against closed
forms; this module is a transcription of them, line for line, and
tests/test_kernels.py holds the two equal (to 1e-12) on random states.

`fly` goes further: a whole planner period in one call, MuJoCo's own C
`mj_step` called from compiled code between the steps (through its address in
the library the bindings loaded), back in Python only for what needs it: a
contact, a failure, the 50 Hz record. Where that address cannot be found the
loop calls `step` once per physics step instead.

Every array the kernel keeps is allocated once per run by `FlightLoop`; the
per-agent state sits in the columns of one (N, STATE_COLUMNS) array, named by
the offsets below, so that a call unboxes a dozen arrays, not fifty (each
costs about 0.1 us). Compiled once per machine and cached beside the module
(numba's cache=True): the first run on a fresh install compiles for about
10 s, later processes load it in well under one.
"""

from __future__ import annotations

import ctypes
import functools
import math
import os

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

from controllers import lqr, mixer, pid
from controllers.reference import ReferenceGenerator
from controllers.vehicle import VehicleParams

# Columns of the per-agent state (N, STATE_COLUMNS).
REF_P, REF_V, REF_A = 0, 3, 6  # the reference now
P0, V0, P1, V1 = 9, 12, 15, 18  # the path's Hermite segment
INTEGRAL = 21  # position-error integral (LQR: m s; PID: m s, its own units)
HELD_ACC, B3_DES = 24, 27  # PID: held output of the position loop
LAST_RATE, LAST_VZ = 30, 33  # PID: last gyro reading, last vertical velocity
THRUST = 34  # (4) actual rotor thrusts, N
EFFICIENCY = 38  # (4) thrust delivered per commanded newton (degraded motor < 1)
ERROR = 42  # (3) position - reference after the last step
LIVE = 45  # 1.0 for a vehicle in the swarm, 0.0 for a lost one (motors stopped)
STATE_COLUMNS = 46

# Entries of the run's scalars (the accumulators of `swarm_mj.sim.physical`).
S_TIME = 0  # s, time along the path segment
S_PID_STEPS = 1  # physics steps the PID has run (its position loop runs every few)
S_FIRST = 2  # 1.0 before the controller's first step (no last gyro reading yet)
S_SQ_ERR, S_FAR, S_SAMPLES = 3, 4, 5
SCALARS = 6

# Rows of the per-rotor constants (ROTOR_ROWS, 4).
R_LO, R_HI, R_BLEND = 0, 1, 2
R_TORQUE = 3  # 3 rows: rotor thrusts -> body torque
R_INV = 6  # 4 rows: inverse allocation, row c = column c of inv (T, tx, ty, tz -> rotors)
R_ALLOC = 10  # 4 rows: allocation (T, tx, ty, tz = A @ rotor thrusts)
R_HOVER, R_THRUST_PER_ACC, R_COLLECTIVE_SHARE = 14, 15, 16
ROTOR_ROWS = 17

# Rows of the per-axis constants (AXIS_ROWS, 3): the PID's.
A_KP, A_KD, A_KI, A_KA, A_KR, A_ALPHA, A_BRAKE = 0, 1, 2, 3, 4, 5, 6
A_INERTIA = 7  # 3 rows
AXIS_ROWS = 10

# Entries of the scalar constants.
(
    C_DT,
    C_GRAVITY,
    C_MASS,
    C_PERIOD,
    C_REF_KP,
    C_REF_KV,
    C_REF_KA,
    C_MAX_SPEED,
    C_MAX_ACC,
    C_INTEGRAL_TIME,
    C_LAT_LIMIT,
    C_VERT_LIMIT,
    C_POSITION_EVERY,
    C_KDD,
    C_KDD_Z,
    C_FAR_SQ,
    C_RUNAWAY_SPEED_SQ,
    C_RUNAWAY_DISTANCE_SQ,
) = range(18)
CONSTANTS = 18

# Codes `step` returns.
OK, UNSTABLE, FLIPPED, RUNAWAY = 0, 1, 2, 3
LQR, PID = 0, 1

# Every function below is compiled with numpy's error model: a division by zero
# gives inf or nan as in the numpy modules, with no check and branch per
# division (Python's model, numba's default, made the step twice as slow); and
# cached on disk. The per-agent helpers are inlined into their callers.
_compiled = numba.njit(error_model="numpy", cache=True)
_inlined = numba.njit(error_model="numpy", cache=True, inline="always")
WORK_ROWS = 25  # scratch rows of `step`: reference 0-6, laws 7-14, mixer 15-17, loop 18-24
# The laws' limits as plain floats: numba freezes module-level numbers, not dicts.
_LQR_POSITION = lqr.ERROR_LIMITS["position"]
_LQR_VELOCITY = lqr.ERROR_LIMITS["velocity"]
_LQR_ACCELERATION = lqr.ERROR_LIMITS["acceleration"]
_LQR_INTEGRAL_SPEED, _LQR_INTEGRAL_LIMIT = lqr.INTEGRAL_SPEED, lqr.INTEGRAL_LIMIT
_PID_VELOCITY = pid.ERROR_LIMITS["velocity"]
_PID_FEEDFORWARD = pid.ERROR_LIMITS["feedforward"]
_PID_TILT = pid.ERROR_LIMITS["tilt_acceleration"]
_PID_INTEGRAL_SPEED, _PID_INTEGRAL_LIMIT = pid.INTEGRAL_SPEED, pid.INTEGRAL_LIMIT
# MuJoCo's warnings of a state gone bad (it resets the state when it sees one).
_BAD_QACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
_BAD_QVEL = int(mujoco.mjtWarning.mjWARN_BADQVEL)
_BAD_QPOS = int(mujoco.mjtWarning.mjWARN_BADQPOS)


@_inlined
def _row_scale(x, y, z, limit):
    """clip_rows' factor for one row (controllers/rows.py)."""
    norm = math.sqrt(x * x + y * y + z * z)
    return min(1.0, limit / max(norm, 1e-12))


@_inlined
def _clip(v, lo, hi):
    return min(max(v, lo), hi)


@_inlined
def _reference_step(st, i, c, t, work):
    """ReferenceGenerator.step for agent i at segment time t (after the increment)."""
    period, dt = c[C_PERIOD], c[C_DT]
    vmax, amax = c[C_MAX_SPEED], c[C_MAX_ACC]
    pp = work[0]
    vp = work[1]
    ap = work[2]
    if t > period * (1 + 1e-9):
        for a in range(3):
            pp[a] = st[i, P1 + a]
            vp[a] = 0.0
            ap[a] = 0.0
    else:
        s = max(t / period, 0.0)
        s2, s3 = s * s, s * s * s
        for a in range(3):
            x0, dx0 = st[i, P0 + a], period * st[i, V0 + a]
            x1, dx1 = st[i, P1 + a], period * st[i, V1 + a]
            pp[a] = (
                (2 * s3 - 3 * s2 + 1) * x0
                + (s3 - 2 * s2 + s) * dx0
                + (-2 * s3 + 3 * s2) * x1
                + (s3 - s2) * dx1
            )
            vp[a] = (
                (6 * s2 - 6 * s) * x0
                + (3 * s2 - 4 * s + 1) * dx0
                + (-6 * s2 + 6 * s) * x1
                + (3 * s2 - 2 * s) * dx1
            ) / period
            ap[a] = (
                (12 * s - 6) * x0 + (6 * s - 4) * dx0 + (-12 * s + 6) * x1 + (6 * s - 2) * dx1
            ) / (period * period)
    k = _row_scale(vp[0], vp[1], vp[2], vmax)
    for a in range(3):
        vp[a] *= k
    k = _row_scale(ap[0], ap[1], ap[2], amax)
    for a in range(3):
        ap[a] *= k
    vc = work[3]
    for a in range(3):
        vc[a] = vp[a] + c[C_REF_KP] * (pp[a] - st[i, REF_P + a])
    k = _row_scale(vc[0], vc[1], vc[2], vmax)
    ac = work[4]
    for a in range(3):
        vc[a] *= k
        ac[a] = ap[a] + c[C_REF_KV] * (vc[a] - st[i, REF_V + a])
    k = _row_scale(ac[0], ac[1], ac[2], amax)
    acc = work[5]
    for a in range(3):
        ac[a] *= k
        acc[a] = st[i, REF_A + a] + c[C_REF_KA] * (ac[a] - st[i, REF_A + a]) * dt
    k = _row_scale(acc[0], acc[1], acc[2], amax)
    v = work[6]
    for a in range(3):
        v[a] = st[i, REF_V + a] + acc[a] * k * dt
    k = _row_scale(v[0], v[1], v[2], vmax)
    for a in range(3):
        v[a] *= k
        # Where the speed bound cut, the acceleration is what really happened.
        st[i, REF_A + a] = (v[a] - st[i, REF_V + a]) / dt
        st[i, REF_V + a] = v[a]
        st[i, REF_P + a] = st[i, REF_P + a] + v[a] * dt


@_inlined
def _rotation(q, rot):
    """quat_to_mat (swarm_mj/sim/rotors.py) for one quaternion w, x, y, z."""
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    rot[0, 0] = 1.0 - 2.0 * (yy + zz)
    rot[0, 1] = 2.0 * (xy - wz)
    rot[0, 2] = 2.0 * (xz + wy)
    rot[1, 0] = 2.0 * (xy + wz)
    rot[1, 1] = 1.0 - 2.0 * (xx + zz)
    rot[1, 2] = 2.0 * (yz - wx)
    rot[2, 0] = 2.0 * (xz - wy)
    rot[2, 1] = 2.0 * (yz + wx)
    rot[2, 2] = 1.0 - 2.0 * (xx + yy)


@_inlined
def _lqr(st, i, c, rc, gain, pos, q, vel, rate, out, work):
    """lqr_commands then integrate_position_error for agent i; rotor thrusts into out."""
    g = c[C_GRAVITY]
    lim_p = _LQR_POSITION
    lim_v = _LQR_VELOCITY
    lim_a = _LQR_ACCELERATION * g
    ra = work[7]
    k = _row_scale(st[i, REF_A], st[i, REF_A + 1], st[i, REF_A + 2], lim_a)
    for a in range(3):
        ra[a] = st[i, REF_A + a] * k
    ep = work[8]
    ev = work[9]
    kp = _row_scale(
        pos[0] - st[i, REF_P], pos[1] - st[i, REF_P + 1], pos[2] - st[i, REF_P + 2], lim_p
    )
    kv = _row_scale(
        vel[0] - st[i, REF_V], vel[1] - st[i, REF_V + 1], vel[2] - st[i, REF_V + 2], lim_v
    )
    for a in range(3):
        # (ref + clip(x - ref)) - ref, as the numpy law computes it
        ep[a] = (st[i, REF_P + a] + (pos[a] - st[i, REF_P + a]) * kp) - st[i, REF_P + a]
        ev[a] = (st[i, REF_V + a] + (vel[a] - st[i, REF_V + a]) * kv) - st[i, REF_V + a]
        ep[a] += st[i, INTEGRAL + a] / c[C_INTEGRAL_TIME]
    # The rotation vector, the short way round.
    sign = -1.0 if q[0] < 0.0 else 1.0
    vx, vy, vz = sign * q[1], sign * q[2], sign * q[3]
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    angle = 2.0 * math.atan2(s, sign * q[0])
    scale = angle / s if s > 1e-12 else 2.0
    dev = work[10]
    ref_angle = (-ra[1] / g, ra[0] / g, 0.0)
    rv = (vx * scale, vy * scale, vz * scale)
    for a in range(3):
        dev[a] = ep[a]
        dev[3 + a] = rv[a] - ref_angle[a]
        dev[6 + a] = ev[a]
        dev[9 + a] = rate[a]
    ref_thrust = work[11]
    for r in range(4):
        ref_thrust[r] = rc[R_HOVER, r] + ra[2] * rc[R_THRUST_PER_ACC, r]
        dev[12 + r] = st[i, THRUST + r] - ref_thrust[r]
    ncol = gain.shape[1]
    collective = 0.0
    for r in range(4):
        acc = 0.0
        for j in range(ncol):
            acc += dev[j] * gain[r, j]
        out[r] = ref_thrust[r] - acc
        collective += out[r]
    zup = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
    extra = collective * (1.0 / _clip(zup, 0.5, 1.0) - 1.0)
    for r in range(4):
        out[r] += extra * rc[R_COLLECTIVE_SHARE, r]
    # The integral, from the raw (unclipped) errors.
    e = work[12]
    for a in range(3):
        e[a] = pos[a] - st[i, REF_P + a]
    small = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) < lim_p
    bound = _LQR_INTEGRAL_LIMIT * c[C_INTEGRAL_TIME]
    for a in range(3):
        value = st[i, INTEGRAL + a]
        if small and abs(vel[a] - st[i, REF_V + a]) < _LQR_INTEGRAL_SPEED:
            value = value + e[a] * c[C_DT]
        st[i, INTEGRAL + a] = _clip(value, -bound, bound)
    # To the mixer as a wrench.
    wrench = work[13]
    for row in range(4):
        acc = 0.0
        for r in range(4):
            acc += out[r] * rc[R_ALLOC + row, r]
        wrench[row] = acc
    for r in range(4):
        out[r] = wrench[r]


@_inlined
def _pid_position_loop(st, i, c, ax, pos, vel, first, work):
    """PIDController._position_loop for agent i."""
    g = c[C_GRAVITY]
    lat, vert = c[C_LAT_LIMIT], c[C_VERT_LIMIT]
    e = work[7]
    for a in range(3):
        e[a] = st[i, REF_P + a] - pos[a]
    inside_xy = math.sqrt(e[0] * e[0] + e[1] * e[1]) < lat
    inside = (inside_xy, inside_xy, abs(e[2]) < vert)
    k = min(1.0, lat / max(math.sqrt(e[0] * e[0] + e[1] * e[1]), 1e-12))
    e[0] *= k
    e[1] *= k
    e[2] = _clip(e[2], -vert, vert)
    de = work[8]
    for a in range(3):
        de[a] = st[i, REF_V + a] - vel[a]
    k = _row_scale(de[0], de[1], de[2], _PID_VELOCITY)
    period = c[C_POSITION_EVERY] * c[C_DT]
    for a in range(3):
        de[a] *= k
        integral = st[i, INTEGRAL + a]
        if inside[a] and abs(de[a]) < _PID_INTEGRAL_SPEED:
            integral = integral + e[a] * period
        bound = _PID_INTEGRAL_LIMIT * g / ax[A_KI, a]
        st[i, INTEGRAL + a] = _clip(integral, -bound, bound)
    k = _row_scale(st[i, REF_A], st[i, REF_A + 1], st[i, REF_A + 2], _PID_FEEDFORWARD * g)
    ff = work[9]
    acc = work[10]
    for a in range(3):
        ff[a] = st[i, REF_A + a] * k
        acc[a] = (
            ff[a] + ax[A_KP, a] * e[a] + ax[A_KD, a] * de[a] + ax[A_KI, a] * st[i, INTEGRAL + a]
        )
    # The measured vertical acceleration, from the velocity over one period.
    a_z = 0.0 if first else (vel[2] - st[i, LAST_VZ]) / period
    st[i, LAST_VZ] = vel[2]
    acc[2] += c[C_KDD_Z] * (ff[2] - a_z)
    tilt = _PID_TILT * g
    k = min(1.0, tilt / max(math.sqrt(acc[0] * acc[0] + acc[1] * acc[1]), 1e-12))
    acc[0] *= k
    acc[1] *= k
    acc[2] = max(acc[2], -0.9 * g)
    b = (acc[0], acc[1], acc[2] + g)
    norm = math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
    for a in range(3):
        st[i, HELD_ACC + a] = acc[a]
        st[i, B3_DES + a] = b[a] / norm


@_inlined
def _pid(st, i, c, ax, pos, rot, vel, rate, run_position, first, out, work):
    """PIDController.update for agent i: the wrench (T, tx, ty, tz) into out."""
    if run_position:
        _pid_position_loop(st, i, c, ax, pos, vel, first, work)
    g = c[C_GRAVITY]
    thrust = c[C_MASS] * (
        st[i, HELD_ACC] * rot[0, 2]
        + st[i, HELD_ACC + 1] * rot[1, 2]
        + (st[i, HELD_ACC + 2] + g) * rot[2, 2]
    )
    # Tilt-prioritised attitude error (pid._attitude_error).
    b3 = (rot[0, 2], rot[1, 2], rot[2, 2])
    d = (st[i, B3_DES], st[i, B3_DES + 1], st[i, B3_DES + 2])
    axis = (
        b3[1] * d[2] - b3[2] * d[1],
        b3[2] * d[0] - b3[0] * d[2],
        b3[0] * d[1] - b3[1] * d[0],
    )
    sin = math.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    cos = b3[0] * d[0] + b3[1] * d[1] + b3[2] * d[2]
    k = math.atan2(sin, cos) / max(sin, 1e-12)
    err = work[11]
    for a in range(2):
        err[a] = (rot[0, a] * axis[0] + rot[1, a] * axis[1] + rot[2, a] * axis[2]) * k
    err[2] = -math.atan2(rot[1, 0], rot[0, 0])
    alpha = work[12]
    for a in range(3):
        # pid._sqrt_controller
        gain, accel = ax[A_KA, a], ax[A_BRAKE, a]
        linear = accel / gain**2
        mag = abs(err[a])
        if mag <= linear:
            rate_cmd = gain * err[a]
        else:
            rate_cmd = math.copysign(1.0, err[a]) * math.sqrt(
                2.0 * accel * max(mag - 0.5 * linear, 0.0)
            )
        last = rate[a] if first else st[i, LAST_RATE + a]
        value = ax[A_KR, a] * (rate_cmd - rate[a]) - c[C_KDD] * (rate[a] - last) / c[C_DT]
        alpha[a] = _clip(value, -ax[A_ALPHA, a], ax[A_ALPHA, a])
        st[i, LAST_RATE + a] = rate[a]
    jw = work[13]
    ja = work[14]
    for a in range(3):
        jw[a] = 0.0
        ja[a] = 0.0
        for b in range(3):
            jw[a] += ax[A_INERTIA + a, b] * rate[b]
            ja[a] += ax[A_INERTIA + a, b] * alpha[b]
    out[0] = max(thrust, 0.0)
    out[1] = ja[0] + (rate[1] * jw[2] - rate[2] * jw[1])
    out[2] = ja[1] + (rate[2] * jw[0] - rate[0] * jw[2])
    out[3] = ja[2] + (rate[0] * jw[1] - rate[1] * jw[0])


@_inlined
def _collective_range(scale, d_rp, rc):
    lo, hi = -np.inf, np.inf
    for r in range(4):
        d = scale * d_rp[r]
        w = rc[R_INV, r]
        lo = max(lo, (rc[R_LO, r] - d) / w)
        hi = min(hi, (rc[R_HI, r] - d) / w)
    return lo, hi


@_inlined
def _mix(wrench, rc, out, work):
    """controllers/mixer.py's mix for one vehicle: rotor thrusts into out."""
    d_rp = work[15]
    d_yaw = work[16]
    for r in range(4):
        d_rp[r] = wrench[1] * rc[R_INV + 1, r] + wrench[2] * rc[R_INV + 2, r]
        d_yaw[r] = wrench[3] * rc[R_INV + 3, r]
    scale = 1.0
    c_lo, c_hi = _collective_range(scale, d_rp, rc)
    if c_lo > c_hi:
        a, b = 0.0, 1.0
        for _ in range(mixer.BISECTIONS):
            mid = (a + b) / 2
            m_lo, m_hi = _collective_range(mid, d_rp, rc)
            if m_lo <= m_hi:
                a = mid
            else:
                b = mid
        scale = a
        c_lo, c_hi = _collective_range(scale, d_rp, rc)
    collective = _clip(wrench[0], c_lo, max(c_lo, c_hi))
    room = np.inf
    base = work[17]
    for r in range(4):
        base[r] = collective * rc[R_INV, r] + scale * d_rp[r]
        if d_yaw[r] > 0:
            room = min(room, (rc[R_HI, r] - base[r]) / d_yaw[r])
        elif d_yaw[r] < 0:
            room = min(room, (rc[R_LO, r] - base[r]) / d_yaw[r])
    yaw = _clip(room, 0.0, 1.0)
    for r in range(4):
        out[r] = _clip(base[r] + yaw * d_yaw[r], rc[R_LO, r], rc[R_HI, r])


@_compiled
def step(
    qpos,
    qvel,
    xfrc,
    adr,
    measured,
    st,
    sc,
    c,
    rc,
    ax,
    gain,
    warnings,
    score,
    control,
    use_measured,
    check,
    controller,
):
    """One physics step of the closed loop for the whole swarm.

    score: the step just taken: advance the reference and add the squared
    errors of live vehicles; check: also look for a failed vehicle; control:
    the commands for the next step, into xfrc_applied, and advance the rotor
    lag. `measured` (N, 6): the sensed position and velocity, used instead of
    the true state when `use_measured`. Returns (code, agent): OK, UNSTABLE
    (MuJoCo flagged bad qacc, qvel or qpos and reset the state), FLIPPED or
    RUNAWAY and the first vehicle it happened to.
    """
    # Scratch rows for the helpers (0-17) and the step (18-24), allocated once
    # per call: an allocation per agent would cost more than the arithmetic.
    work = np.empty((WORK_ROWS, 16))
    rot = np.empty((3, 3))
    return _step(
        qpos, qvel, xfrc, adr, measured, st, sc, c, rc, ax, gain, warnings,
        score, control, use_measured, check, controller, work, rot,
    )  # fmt: skip


@_inlined
def _step(
    qpos, qvel, xfrc, adr, measured, st, sc, c, rc, ax, gain, warnings,
    score, control, use_measured, check, controller, work, rot,
):  # fmt: skip
    """`step`'s body, on the caller's scratch arrays. The helpers are inlined:
    a call passing a dozen arrays costs their reference counts."""
    n = st.shape[0]
    code, agent = OK, -1
    pos, vel, rate, q = work[18], work[19], work[20], work[21]
    cmd, thrusts, torque = work[22], work[23], work[24]
    if score:
        if warnings[_BAD_QACC] or warnings[_BAD_QVEL] or warnings[_BAD_QPOS]:
            return UNSTABLE, -1
        sc[S_TIME] += c[C_DT]
        t = sc[S_TIME]
        flipped, runaway = -1, -1
        for i in range(n):
            _reference_step(st, i, c, t, work)
            pa, va = adr[i, 0], adr[i, 1]
            err_sq = 0.0
            for a in range(3):
                e = qpos[pa + a] - st[i, REF_P + a]
                st[i, ERROR + a] = e
                err_sq += e * e
            if st[i, LIVE] > 0.0:
                sc[S_SQ_ERR] += err_sq
                if err_sq > c[C_FAR_SQ]:
                    sc[S_FAR] += 1.0
                sc[S_SAMPLES] += 1.0
                if check:
                    qx, qy = qpos[pa + 4], qpos[pa + 5]
                    if flipped < 0 and 1.0 - 2.0 * (qx * qx + qy * qy) < 0.0:
                        flipped = i
                    v_sq = qvel[va] ** 2 + qvel[va + 1] ** 2 + qvel[va + 2] ** 2
                    if runaway < 0 and (
                        v_sq > c[C_RUNAWAY_SPEED_SQ] or err_sq > c[C_RUNAWAY_DISTANCE_SQ]
                    ):
                        runaway = i
        if flipped >= 0:
            code, agent = FLIPPED, flipped
        elif runaway >= 0:
            code, agent = RUNAWAY, runaway
    if not control:
        return code, agent
    run_position = int(sc[S_PID_STEPS]) % int(c[C_POSITION_EVERY]) == 0
    first = sc[S_FIRST] > 0.0
    for i in range(n):
        pa, va, body = adr[i, 0], adr[i, 1], adr[i, 2]
        for a in range(3):
            if use_measured:
                pos[a] = measured[i, a]
                vel[a] = measured[i, 3 + a]
            else:
                pos[a] = qpos[pa + a]
                vel[a] = qvel[va + a]
            rate[a] = qvel[va + 3 + a]
        for a in range(4):
            q[a] = qpos[pa + 3 + a]
        _rotation(q, rot)
        if controller == LQR:
            _lqr(st, i, c, rc, gain, pos, q, vel, rate, cmd, work)
        else:
            _pid(st, i, c, ax, pos, rot, vel, rate, run_position, first, cmd, work)
        _mix(cmd, rc, cmd, work)
        # The rotors' wrench from their present thrust, then the lag towards the command.
        total = 0.0
        for r in range(4):
            thrusts[r] = st[i, THRUST + r] * st[i, EFFICIENCY + r]
            total += thrusts[r]
        for a in range(3):
            torque[a] = 0.0
            for r in range(4):
                torque[a] += rc[R_TORQUE + a, r] * thrusts[r]
        for a in range(3):
            xfrc[body, a] = rot[a, 2] * total
            xfrc[body, 3 + a] = (
                rot[a, 0] * torque[0] + rot[a, 1] * torque[1] + rot[a, 2] * torque[2]
            )
        for r in range(4):
            target = _clip(cmd[r], rc[R_LO, r], rc[R_HI, r]) if st[i, LIVE] > 0.0 else 0.0
            st[i, THRUST + r] += rc[R_BLEND, r] * (target - st[i, THRUST + r])
    sc[S_PID_STEPS] += 1.0
    sc[S_FIRST] = 0.0
    return code, agent


@_compiled
def new_waypoint(st, sc, waypoint, period, max_speed):
    """ReferenceGenerator.new_waypoint: the next path segment, towards `waypoint` (N, 3)."""
    for i in range(st.shape[0]):
        d = np.empty(3)
        for a in range(3):
            st[i, P0 + a] = st[i, P1 + a]
            st[i, V0 + a] = st[i, V1 + a]
            st[i, P1 + a] = waypoint[i, a]
            d[a] = (st[i, P1 + a] - st[i, P0 + a]) / period
        k = _row_scale(d[0], d[1], d[2], max_speed)
        for a in range(3):
            st[i, V1 + a] = d[a] * k
    sc[S_TIME] = 0.0


@intrinsic
def _call_mj_step(typingctx, function, model, data):
    """Call `void mj_step(const mjModel*, mjData*)` at the address `function`
    (all three int64 addresses): MuJoCo's step from compiled code."""

    def codegen(context, builder, signature, args):
        address, m, d = args
        pointer = ir.IntType(8).as_pointer()
        signature_ = ir.FunctionType(ir.VoidType(), [pointer, pointer])
        target = builder.inttoptr(address, signature_.as_pointer())
        builder.call(target, [builder.inttoptr(m, pointer), builder.inttoptr(d, pointer)])
        return context.get_dummy_value()

    return types.void(types.int64, types.int64, types.int64), codegen


@_compiled
def fly(
    qpos, qvel, xfrc, adr, measured, st, sc, c, rc, ax, gain, warnings,
    contacts, wind, bodies, mj_step, model, data,
    first, steps, step0, record_every, touching, check, controller,
):  # fmt: skip
    """Physics steps `first`, first + 1, ... of a planner period of `steps`, each
    `mj_step` (through its C address, with the model's and data's) then `step`'s
    scoring and the next step's commands (none after the last), all here.

    Stops after the step that needs the caller: MuJoCo flagged a bad state, a
    vehicle failed (when `check`), a contact exists now or did at the last step
    (`touching`; `contacts` is the scene's contact-count sensor), a record is
    due (every `record_every`-th step of the run, `step0` + s + 1 the step's
    number) or the period ends. `wind` (steps, N, 3): forces added to the
    rotor wrench of `bodies` before each step (empty: calm). Returns (s, code,
    agent): the last step taken and `step`'s code for it.
    """
    work = np.empty((WORK_ROWS, 16))
    rot = np.empty((3, 3))
    last = steps - 1
    for s in range(first, steps):
        if wind.shape[0]:
            for i in range(bodies.shape[0]):
                for a in range(3):
                    xfrc[bodies[i], a] += wind[s, i, a]
        _call_mj_step(mj_step, model, data)
        code, agent = _step(
            qpos, qvel, xfrc, adr, measured, st, sc, c, rc, ax, gain, warnings,
            True, s < last, False, check, controller, work, rot,
        )  # fmt: skip
        if code != OK or contacts[0] > 0 or touching or (step0 + s + 1) % record_every == 0:
            return s, code, agent
    return last, OK, -1


@functools.cache
def mj_step_address() -> int | None:
    """The C address of `mj_step` in the MuJoCo library the bindings loaded (the
    same file opened again is the same library), or None where it cannot be
    found: then the loop steps MuJoCo from Python."""
    folder = os.path.dirname(mujoco.__file__)
    for name in sorted(os.listdir(folder)):
        if not name.startswith(("libmujoco", "mujoco")) or not (
            ".so" in name or name.endswith((".dylib", ".dll"))
        ):
            continue
        try:
            library = ctypes.CDLL(os.path.join(folder, name))
            return ctypes.cast(library.mj_step, ctypes.c_void_p).value
        except (OSError, AttributeError):
            continue
    return None


class FlightLoop:
    """The buffers of one physical run and the compiled step over them.

    Args:
      controller: "lqr" or "pid"; design: its `LQRDesign` or `PIDGains`.
      params: the vehicle's parameters; start (N, 3): where the vehicles
        hover; adr (N, 3): each vehicle's qpos address, qvel address and root
        body id; dt: the physics step; period, max_speed, max_acceleration:
        the reference generator's (controllers/reference.py).
    """

    def __init__(
        self,
        controller: str,
        design,
        params: VehicleParams,
        start: np.ndarray,
        adr: np.ndarray,
        dt: float,
        period: float,
        max_speed: float | None,
        max_acceleration: float | None,
        *,
        far: float,
        runaway_speed: float,
        runaway_distance: float,
    ):
        n = len(start)
        self.controller = LQR if controller == "lqr" else PID
        self.adr = np.ascontiguousarray(adr, dtype=np.int64)
        ref = ReferenceGenerator(start, period, dt, max_speed, max_acceleration)
        self.max_speed = np.inf if max_speed is None else float(max_speed)
        self.period = period
        st = np.zeros((n, STATE_COLUMNS))
        for col in (REF_P, P0, P1):
            st[:, col : col + 3] = start
        st[:, THRUST : THRUST + 4] = params.hover_rotor_thrusts
        st[:, EFFICIENCY : EFFICIENCY + 4] = 1.0
        st[:, B3_DES + 2] = 1.0
        st[:, LIVE] = 1.0
        self.state = st
        self.scalars = np.zeros(SCALARS)
        self.scalars[S_FIRST] = 1.0
        self.measured = np.zeros((n, 6))

        tau = params.motor_tau
        blend = np.where(tau > 0, -np.expm1(-dt / np.where(tau > 0, tau, 1.0)), 1.0)
        alloc = params.allocation
        inv = np.linalg.inv(alloc)
        rc = np.zeros((ROTOR_ROWS, 4))
        rc[R_LO], rc[R_HI], rc[R_BLEND] = params.thrust_min, params.thrust_max, blend
        rc[R_TORQUE : R_TORQUE + 3] = alloc[1:]
        rc[R_INV : R_INV + 4] = inv.T
        rc[R_ALLOC : R_ALLOC + 4] = alloc
        c = np.zeros(CONSTANTS)
        c[C_DT], c[C_GRAVITY], c[C_MASS], c[C_PERIOD] = dt, params.gravity, params.mass, period
        c[C_REF_KP], c[C_REF_KV], c[C_REF_KA] = ref._kp, ref._kv, ref._ka
        c[C_MAX_SPEED] = self.max_speed
        c[C_MAX_ACC] = np.inf if max_acceleration is None else max_acceleration
        c[C_FAR_SQ] = far**2
        c[C_RUNAWAY_SPEED_SQ] = runaway_speed**2
        c[C_RUNAWAY_DISTANCE_SQ] = runaway_distance**2
        c[C_POSITION_EVERY] = 1.0
        ax = np.zeros((AXIS_ROWS, 3))
        if self.controller == LQR:
            rc[R_HOVER] = design.hover_command
            rc[R_THRUST_PER_ACC] = design.thrust_per_acceleration
            rc[R_COLLECTIVE_SHARE] = design.collective_share
            c[C_INTEGRAL_TIME] = design.integral_time
            gain = np.ascontiguousarray(design.gain, dtype=float)
        else:
            gains = design
            controller_ = pid.PIDController(gains, n, dt)
            ax[A_KP], ax[A_KD], ax[A_KI] = controller_._kp, controller_._kd, controller_._ki
            ax[A_KA], ax[A_KR] = gains.attitude, gains.rate
            ax[A_ALPHA] = gains.angular_acceleration_limit
            ax[A_BRAKE] = pid.BRAKE_SHARE * gains.angular_acceleration_limit
            ax[A_INERTIA : A_INERTIA + 3] = params.inertia
            c[C_LAT_LIMIT], c[C_VERT_LIMIT] = controller_.position_limit
            c[C_POSITION_EVERY] = controller_.position_every
            c[C_KDD], c[C_KDD_Z] = gains.rate_derivative, gains.vertical_acceleration
            c[C_INTEGRAL_TIME] = 1.0
            gain = np.zeros((4, 12))
        self.rotor_constants, self.constants, self.axis_constants, self.gain = rc, c, ax, gain

    # Named views of the state, for the code around the loop.
    @property
    def thrust(self) -> np.ndarray:
        return self.state[:, THRUST : THRUST + 4]

    @property
    def efficiency(self) -> np.ndarray:
        return self.state[:, EFFICIENCY : EFFICIENCY + 4]

    @property
    def error(self) -> np.ndarray:
        """(N, 3) position - reference after the last scored step."""
        return self.state[:, ERROR : ERROR + 3]

    @property
    def reference(self) -> np.ndarray:
        return self.state[:, REF_P : REF_P + 3]

    def set_live(self, live: np.ndarray) -> None:
        self.state[:, LIVE] = live

    def accumulators(self) -> tuple[float, int, int]:
        """(sum of squared errors, samples, samples far from the reference)."""
        s = self.scalars
        return float(s[S_SQ_ERR]), int(s[S_SAMPLES]), int(s[S_FAR])

    def restore_accumulators(self, saved: tuple[float, int, int]) -> None:
        self.scalars[[S_SQ_ERR, S_SAMPLES, S_FAR]] = saved

    def new_waypoint(self, waypoint: np.ndarray) -> None:
        new_waypoint(
            self.state,
            self.scalars,
            np.ascontiguousarray(waypoint, dtype=float),
            self.period,
            self.max_speed,
        )

    def bind(self, qpos, qvel, xfrc_applied, warnings) -> None:
        """The arrays of mjData the step reads and writes (views, taken once):
        qpos, qvel, xfrc_applied and the warning counts (`data.warning.number`)."""
        self._arrays = (
            qpos,
            qvel,
            xfrc_applied,
            self.adr,
            self.measured,
            self.state,
            self.scalars,
            self.constants,
            self.rotor_constants,
            self.axis_constants,
            self.gain,
            warnings,
        )
        # Compile (first use on this machine) or load the cached code now, in
        # the set-up, not in the first step of the loop.
        step(*self._arrays, False, False, False, False, self.controller)

    def step(self, score: bool, control: bool, measured: bool, check: bool) -> tuple[int, int]:
        """The compiled `step` on the bound arrays (see there)."""
        return step(*self._arrays, score, control, measured, check, self.controller)

    def bind_mujoco(self, model, data, contacts: np.ndarray, bodies: np.ndarray) -> bool:
        """Let `fly` step MuJoCo itself: the compiled model and data, the view of
        the scene's contact-count sensor and the vehicles' body ids. False (and
        `fly` unavailable) where MuJoCo's C step cannot be reached."""
        address = mj_step_address()
        if address is None or not hasattr(model, "_address") or not hasattr(data, "_address"):
            return False
        self._mujoco = (
            contacts,
            np.ascontiguousarray(bodies, dtype=np.int64),
            address,
            model._address,
            data._address,
        )
        self._calm = np.zeros((0, len(bodies), 3))
        self.fly(0, 0, 0, 1, False, False)  # compile or load it now, in the set-up
        return True

    def fly(
        self,
        first: int,
        steps: int,
        step0: int,
        record_every: int,
        touching: bool,
        check: bool,
        wind: np.ndarray | None = None,
    ) -> tuple[int, int, int]:
        """The compiled `fly` on the bound arrays (see there); `wind` (steps, N, 3)
        or None."""
        contacts, bodies, address, model, data = self._mujoco
        forces = self._calm if wind is None else wind
        return fly(
            *self._arrays, contacts, forces, bodies, address, model, data,
            first, steps, step0, record_every, touching, check, self.controller,
        )  # fmt: skip
