"""A run's random streams, one per purpose, from its seed."""

from __future__ import annotations

import numpy as np

# Independent random streams, by purpose, so adding one never shifts another
# (SeedSequence.spawn's i-th child does not depend on how many are spawned).
STREAM_START, STREAM_LEADER, STREAM_LINKS, STREAM_NOISE, STREAM_WIND, STREAM_PLANNER = range(6)
_STREAMS = 6  # STREAM_PLANNER: the planning method's own (its constructor's rng)


def random_streams(seed: int) -> list[np.random.Generator]:
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(_STREAMS)]
