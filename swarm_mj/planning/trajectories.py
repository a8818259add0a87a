"""Leader references: the trajectory a tracking leader follows (eq 22), and the
bounded step of a leader that knows only a target point.

Trajectories run from `start` to `end` at `speed` (m/s) along the straight
line between them, with a lateral offset in the horizontal plane:

- linear:      none
- sinusoidal:  amplitude * sin(2 pi t / period)
- sawtooth:    a zig-zag (triangle wave) of the given amplitude and period; the
               paper's "saw-tooth" path, kept continuous so a vehicle can fly it

The period is adjusted to fit a whole number of times into the path (see
`fitted_period`), so every path ends exactly at `end`; after that the
reference stays there.
"""

from __future__ import annotations

import numpy as np

TRAJECTORIES = ("linear", "sawtooth", "sinusoidal")


def lateral_axis(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Horizontal unit vector perpendicular to the path (the +y axis if the path is vertical)."""
    along = np.asarray(end, float) - np.asarray(start, float)
    side = np.array([-along[1], along[0], 0.0])
    norm = np.linalg.norm(side)
    return side / norm if norm > 1e-12 else np.array([0.0, 1.0, 0.0])


def duration(start: np.ndarray, end: np.ndarray, speed: float) -> float:
    """Seconds the reference takes to cover the path at `speed`."""
    return float(np.linalg.norm(np.asarray(end, float) - np.asarray(start, float)) / speed)


def trajectory_point(
    kind: str,
    t: np.ndarray | float,
    *,
    start: np.ndarray,
    end: np.ndarray,
    speed: float,
    amplitude: float = 0.0,
    period: float = 1.0,
) -> np.ndarray:
    """Reference position(s) (..., 3) at time(s) t (s)."""
    start = np.asarray(start, float)
    end = np.asarray(end, float)
    t_end = duration(start, end, speed)
    t = np.clip(np.asarray(t, dtype=float), 0.0, t_end)
    frac = t / t_end if t_end > 0 else np.ones_like(t)
    base = start + frac[..., None] * (end - start)
    phase = t / fitted_period(t_end, period)
    if kind == "linear":
        lateral = np.zeros_like(t)
    elif kind == "sinusoidal":
        lateral = amplitude * np.sin(2.0 * np.pi * phase)
    elif kind == "sawtooth":
        # Triangle wave starting at 0, rising to +A at a quarter period:
        # (2 / pi) arcsin(sin(2 pi phase)) in closed form. numpy's arcsin
        # rounds differently on CPUs with AVX-512 (its SIMD path) than on
        # those without; mod, abs and arithmetic round the same everywhere.
        u = np.mod(phase + 0.25, 1.0)
        lateral = amplitude * (1.0 - 4.0 * np.abs(u - 0.5))
    else:
        raise ValueError(f"unknown trajectory {kind!r}; expected one of {', '.join(TRAJECTORIES)}")
    return base + lateral[..., None] * lateral_axis(start, end)


def fitted_period(t_end: float, period: float) -> float:
    """The period (s) nearest to `period` that fits a whole number of times into
    the path's duration, so sawtooth and sinusoidal paths end exactly at `end`."""
    if t_end <= 0:
        return period
    return t_end / max(1, round(t_end / period))


def step_towards(position: np.ndarray, goal: np.ndarray, max_step: float) -> np.ndarray:
    """The point at most `max_step` metres from `position` on the way to `goal`."""
    delta = np.asarray(goal, float) - position
    dist = np.linalg.norm(delta)
    if dist <= max_step:
        return np.asarray(goal, float).copy()
    return position + delta * (max_step / dist)
