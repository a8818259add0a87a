"""Formation patterns for any number of agents, as (N, 3) slot offsets in metres.

All patterns are planar (the horizontal plane, z = 0) and centred on their
centroid; `spacing` is the distance between neighbouring slots (the paper's
d_ij = 2 m). Agent i is assigned slot i.
"""

from __future__ import annotations

import math

import numpy as np

PATTERNS = ("snake", "triangle", "square", "polygon", "v", "grid", "offsets", "none")


def pattern_offsets(
    name: str,
    agents: int,
    spacing: float,
    *,
    offsets: np.ndarray | None = None,
    columns: int | None = None,
    v_angle_deg: float = 30.0,
) -> np.ndarray:
    """Slot offsets (agents, 3) of the named pattern, centred on their centroid."""
    if agents < 1:
        raise ValueError(f"agents must be >= 1, got {agents}")
    if name == "offsets":
        if offsets is None:
            raise ValueError("formation 'offsets' needs explicit offsets")
        slots = np.asarray(offsets, dtype=float).reshape(agents, 3)
    elif name == "snake":
        slots = np.column_stack([np.arange(agents) * spacing, np.zeros(agents), np.zeros(agents)])
    elif name in ("square", "grid"):
        cols = columns if (name == "grid" and columns) else math.ceil(math.sqrt(agents))
        idx = np.arange(agents)
        slots = np.column_stack([(idx % cols) * spacing, (idx // cols) * spacing, np.zeros(agents)])
    elif name == "triangle":
        slots = _triangle(agents, spacing)
    elif name == "polygon":
        if agents < 3:
            slots = pattern_offsets("snake", agents, spacing)
        else:
            radius = spacing / (2.0 * math.sin(math.pi / agents))
            angle = 2.0 * math.pi * np.arange(agents) / agents
            slots = np.column_stack(
                [radius * np.cos(angle), radius * np.sin(angle), np.zeros(agents)]
            )
    elif name == "v":
        # Apex first, then alternating right/left arms trailing behind it.
        k = np.arange(agents)
        rank = (k + 1) // 2
        side = np.where(k % 2 == 1, -1.0, 1.0)
        half = math.radians(v_angle_deg)
        slots = np.column_stack(
            [-rank * spacing * math.cos(half), side * rank * spacing * math.sin(half), 0 * k]
        )
    elif name == "none":
        slots = np.zeros((agents, 3))
    else:
        raise ValueError(f"unknown formation {name!r}; expected one of {', '.join(PATTERNS)}")
    return slots - slots.mean(axis=0)


def _triangle(agents: int, spacing: float) -> np.ndarray:
    """Rows of a triangular lattice from the apex, the last row filled from its
    middle. Four agents (the paper's case) fly the common triangle of three
    vertices around a centre agent, `spacing` from each."""
    if agents == 4:
        angle = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
        ring = np.column_stack([spacing * np.cos(angle), spacing * np.sin(angle), np.zeros(3)])
        return np.vstack([np.zeros(3), ring])
    h = spacing * math.sqrt(3.0) / 2.0
    slots, row = [], 0
    while len(slots) < agents:
        take = min(row + 1, agents - len(slots))
        first = (row + 1 - take) // 2
        slots += [((c - row / 2.0) * spacing, -row * h, 0.0) for c in range(first, first + take)]
        row += 1
    return np.asarray(slots, dtype=float)


def desired_distances(slots: np.ndarray) -> np.ndarray:
    """(N, N) desired inter-agent distances d_ij = ||p_i - p_j|| of a pattern."""
    diff = slots[:, None, :] - slots[None, :, :]
    return np.linalg.norm(diff, axis=-1)


def column_offsets(order: np.ndarray, spacing: float, heading: np.ndarray) -> np.ndarray:
    """Single-file slots behind the leader along `heading` (3,), for narrow passages.

    `order[r]` is the agent at rank r (rank 0 = the leader). Offsets are relative
    to the leader, not centred.
    """
    n = order.size
    slots = np.zeros((n, 3))
    slots[order] = -np.arange(n)[:, None] * spacing * heading[None, :]
    return slots
