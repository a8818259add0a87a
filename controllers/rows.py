"""Row-wise helpers on (N, k) arrays shared by the controllers."""

from __future__ import annotations

import numpy as np


def clip_rows(v: np.ndarray, limit: float | None) -> np.ndarray:
    """Each row of `v` (N, k) scaled down to norm at most `limit` (None: unchanged)."""
    if limit is None:
        return v
    norm = np.sqrt(np.einsum("ni,ni->n", v, v))[:, None]
    return v * np.minimum(1.0, limit / np.maximum(norm, 1e-12))
