"""From collective thrust and body torques to rotor thrusts, within the rotor limits.

When the request does not fit, thrust and roll/pitch come before yaw (yaw is
the weakest and least urgent axis of a quadrotor): first roll/pitch torques are
scaled down just enough that some collective thrust fits them, the collective
is then brought as close as possible to the request, and finally as much of
the yaw torque is added as the remaining headroom allows.
"""

from __future__ import annotations

import numpy as np

from controllers.compiled import WORK_COLUMNS, WORK_ROWS, decorators
from controllers.rows import clip

compiled, inlined = decorators(__file__)

BISECTIONS = 40  # halvings of the roll/pitch scale: 2^-40 is far below any rotor's resolution

# The mixer's constants (one record, R = 4 rotors): the allocation A (T, tx,
# ty, tz = A @ rotor thrusts) and its inverse by rows (row c = column c of
# inv(A): the rotor thrusts per unit of T, tx, ty, tz).
# BISECTIONS as it is when the record is filled.
CONSTANTS = [
    ("mix_allocation", "f8", (4, 4)),
    ("mix_inverse", "f8", (4, 4)),
    ("mix_bisections", "i8"),
]


def fill_constants(record, allocation: np.ndarray) -> None:
    """Write the mixer's `CONSTANTS` into `record` (any record that has them)."""
    record["mix_allocation"] = allocation
    record["mix_inverse"] = np.linalg.inv(allocation).T
    record["mix_bisections"] = BISECTIONS


@inlined
def to_wrench(c, rotor, wrench):
    """The wrench (T, tx, ty, tz) into `wrench` (4,) of the rotor thrusts `rotor` (4,)."""
    for row in range(4):
        acc = 0.0
        for r in range(4):
            acc += rotor[r] * c.mix_allocation[row, r]
        wrench[row] = acc


@inlined
def _collective_range(scale, d_rp, inv, lo, hi):
    """Collective thrusts that keep every rotor in [lo, hi] given scaled roll/pitch."""
    c_lo, c_hi = -np.inf, np.inf
    for r in range(4):
        d = scale * d_rp[r]
        w = inv[0, r]
        c_lo = max(c_lo, (lo[r] - d) / w)
        c_hi = min(c_hi, (hi[r] - d) / w)
    return c_lo, c_hi


@inlined
def mix_one(wrench, c, lo, hi, out, work):
    """Rotor thrusts (4,) into `out` (may be `wrench`) in [lo, hi] (4,) for the
    wrench (T, tx, ty, tz) (4,); scratch rows 15-17 of `work`."""
    inv = c.mix_inverse
    d_rp = work[15]
    d_yaw = work[16]
    for r in range(4):
        d_rp[r] = wrench[1] * inv[1, r] + wrench[2] * inv[2, r]
        d_yaw[r] = wrench[3] * inv[3, r]
    # Largest roll/pitch scale in [0, 1] for which a feasible collective exists.
    scale = 1.0
    c_lo, c_hi = _collective_range(scale, d_rp, inv, lo, hi)
    if c_lo > c_hi:
        a, b = 0.0, 1.0
        for _ in range(c.mix_bisections):
            mid = (a + b) / 2
            m_lo, m_hi = _collective_range(mid, d_rp, inv, lo, hi)
            if m_lo <= m_hi:
                a = mid
            else:
                b = mid
        scale = a
        c_lo, c_hi = _collective_range(scale, d_rp, inv, lo, hi)
    collective = clip(wrench[0], c_lo, max(c_lo, c_hi))
    # As much yaw as fits in the headroom left.
    room = np.inf
    base = work[17]
    for r in range(4):
        base[r] = collective * inv[0, r] + scale * d_rp[r]
        if d_yaw[r] > 0:
            room = min(room, (hi[r] - base[r]) / d_yaw[r])
        elif d_yaw[r] < 0:
            room = min(room, (lo[r] - base[r]) / d_yaw[r])
    yaw = clip(room, 0.0, 1.0)
    for r in range(4):
        out[r] = clip(base[r] + yaw * d_yaw[r], lo[r], hi[r])


@compiled
def _mix(wrench, constants, lo, hi, out):
    c = constants[0]
    work = np.empty((WORK_ROWS, WORK_COLUMNS))
    for i in range(wrench.shape[0]):
        mix_one(wrench[i], c, lo[i], hi[i], out[i], work)


def mix(
    thrust: np.ndarray,
    torque: np.ndarray,
    allocation: np.ndarray,
    thrust_min: np.ndarray,
    thrust_max: np.ndarray,
) -> np.ndarray:
    """Rotor thrusts (N, R) in [thrust_min, thrust_max].

    thrust (N,) N collective; torque (N, 3) N m in the body frame;
    allocation (4, R) from `VehicleParams.allocation` (R = 4);
    thrust_min, thrust_max (R,) or (N, R) N.
    """
    wrench = np.ascontiguousarray(np.column_stack([thrust, torque]), dtype=float)
    constants = np.zeros(1, np.dtype(CONSTANTS))
    fill_constants(constants[0], allocation)
    n = len(wrench)
    lo = np.ascontiguousarray(np.broadcast_to(thrust_min, (n, 4)), dtype=float)
    hi = np.ascontiguousarray(np.broadcast_to(thrust_max, (n, 4)), dtype=float)
    out = np.empty((n, 4))
    _mix(wrench, constants, lo, hi, out)
    return out
