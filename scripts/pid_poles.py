"""The search behind the PID's lateral pole pattern (controllers/pid.py).

The linearised lateral cascade (position -> tilt -> rate -> lagged rotors) has
five poles whose real parts sum to LAG_SPEEDUP / tau. Among random patterns
of one real pole and two complex pairs, each with a damping ratio of at least
--min-damping, this keeps the one with the shortest 2% settling time of a unit
step under --max-overshoot, and prints it normalised to real parts of mean 1
(the form `LATERAL_POLES` takes) with its settling time for the Crazyflie's tau.

    python scripts/pid_poles.py                      # the pattern in controllers/pid.py
    python scripts/pid_poles.py --min-damping 0.7 --samples 20000
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from scipy import signal

from controllers.pid import LAG_SPEEDUP


def step_metrics(pattern: np.ndarray, pole_sum: float, horizon: float = 4.0):
    """(overshoot, 2% settling time in s, poles) of the unit-gain step response."""
    poles = -pattern * pole_sum / pattern.real.sum()
    den = np.real(np.poly(poles))
    t = np.linspace(0.0, horizon, 2001)
    _, y = signal.step(([den[-1]], den), T=t)
    outside = np.flatnonzero(np.abs(y - 1.0) > 0.02)
    return y.max() - 1.0, t[outside[-1]] if outside.size else 0.0, poles


def search(tau: float, samples: int, min_damping: float, max_overshoot: float, seed: int):
    rng = np.random.default_rng(seed)
    best = None
    for _ in range(samples):
        real, a1, a2 = rng.uniform(0.3, 3.0), *rng.uniform(0.3, 2.0, 2)
        b1, b2 = rng.uniform(0.0, 2.0, 2)
        pattern = np.array([real, a1 + 1j * b1, a1 - 1j * b1, a2 + 1j * b2, a2 - 1j * b2])
        if (pattern.real / np.abs(pattern)).min() < min_damping:
            continue
        overshoot, settling, poles = step_metrics(pattern, LAG_SPEEDUP / tau)
        if overshoot < max_overshoot and (best is None or settling < best[0]):
            best = (settling, overshoot, pattern / pattern.real.mean(), poles)
    return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tau", type=float, default=0.072, help="s, motor lag (Crazyflie)")
    parser.add_argument("--samples", type=int, default=4000)
    parser.add_argument("--min-damping", type=float, default=0.5)
    parser.add_argument("--max-overshoot", type=float, default=0.05)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.tau <= 0 or args.samples < 1:
        print("error: --tau and --samples must be positive", file=sys.stderr)
        return 2
    best = search(args.tau, args.samples, args.min_damping, args.max_overshoot, args.seed)
    if best is None:
        print("no pattern met the bounds; try more --samples", file=sys.stderr)
        return 1
    settling, overshoot, pattern, poles = best
    print(f"pattern (mean real part 1): {np.round(pattern, 2)}")
    print(f"poles for tau = {args.tau} s: {np.round(poles, 2)}")
    print(f"linear step: 2% settling {settling:.3f} s, overshoot {overshoot:.2%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
