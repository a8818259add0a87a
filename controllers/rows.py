"""Row-wise helpers on (N, k) arrays shared by the controllers and the runner."""

from __future__ import annotations

import numpy as np


def clip_rows(v: np.ndarray, limit: float | None) -> np.ndarray:
    """Each row of `v` (N, k) scaled down to norm at most `limit` (None: unchanged)."""
    if limit is None:
        return v
    norm = np.sqrt(np.einsum("ni,ni->n", v, v))[:, None]
    return v * np.minimum(1.0, limit / np.maximum(norm, 1e-12))


def body_z_up(quat_wxyz: np.ndarray) -> np.ndarray:
    """(N,) world z component of each body's z axis (cos of its tilt; < 0 upside
    down), from unit quaternions (N, 4) in MuJoCo's w, x, y, z order."""
    xy = quat_wxyz[:, 1:3]
    return 1.0 - 2.0 * np.einsum("ni,ni->n", xy, xy)
