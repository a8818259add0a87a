"""From collective thrust and body torques to rotor thrusts, within the rotor limits.

When the request does not fit, thrust and roll/pitch come before yaw (yaw is
the weakest and least urgent axis of a quadrotor): first roll/pitch torques are
scaled down just enough that some collective thrust fits them, the collective
is then brought as close as possible to the request, and finally as much of
the yaw torque is added as the remaining headroom allows.
"""

from __future__ import annotations

import numpy as np

BISECTIONS = 40  # halvings of the roll/pitch scale: 2^-40 is far below any rotor's resolution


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
    inv = np.linalg.inv(allocation)  # (R, 4): columns map T, tx, ty, tz to rotors
    w = inv[:, 0]  # per-rotor share of collective thrust, > 0 for a quadrotor
    d_rp = torque[:, :2] @ inv[:, 1:3].T  # (N, R)
    d_yaw = torque[:, 2:3] * inv[:, 3]  # (N, R)
    lo = np.broadcast_to(thrust_min, d_rp.shape)
    hi = np.broadcast_to(thrust_max, d_rp.shape)

    # Largest roll/pitch scale in [0, 1] for which a feasible collective exists.
    scale = np.ones(thrust.shape)
    c_lo, c_hi = _collective_range(scale, d_rp, lo, hi, w)
    tight = c_lo > c_hi
    if np.any(tight):
        a, b = np.zeros(tight.sum()), np.ones(tight.sum())
        for _ in range(BISECTIONS):
            mid = (a + b) / 2
            m_lo, m_hi = _collective_range(mid, d_rp[tight], lo[tight], hi[tight], w)
            ok = m_lo <= m_hi
            a, b = np.where(ok, mid, a), np.where(ok, b, mid)
        scale[tight] = a
        c_lo, c_hi = _collective_range(scale, d_rp, lo, hi, w)
    collective = np.clip(thrust, c_lo, np.maximum(c_lo, c_hi))
    base = collective[:, None] * w + scale[:, None] * d_rp

    # As much yaw as fits in the headroom left.
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(
            d_yaw > 0, (hi - base) / d_yaw, np.where(d_yaw < 0, (lo - base) / d_yaw, np.inf)
        )
    yaw = np.clip(room.min(axis=1), 0.0, 1.0)
    return np.clip(base + yaw[:, None] * d_yaw, lo, hi)


def _collective_range(scale, d_rp, lo, hi, w):
    """Collective thrusts (N,) that keep every rotor in [lo, hi] given scaled roll/pitch."""
    d = scale[:, None] * d_rp
    return ((lo - d) / w).max(axis=1), ((hi - d) / w).min(axis=1)
