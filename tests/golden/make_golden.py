"""Writes tests/golden/metrics.json: the metrics of every built-in scenario
(ideal; physical with each built-in controller, 40 iterations) and of two fault
scenarios, as this code computes them. tests/test_golden.py recomputes them and
compares. Regenerate only for a change that is meant to change behaviour, and
say in the commit which values changed and why:

    .venv/bin/python tests/golden/make_golden.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "metrics.json"
PHYSICAL_ITERATIONS = 40
# Timings differ run to run; versions differ between machines.
UNSTABLE_KEYS = ("wall_time_s", "setup_time_s", "versions")

# (label, scenario, model, controller, overrides)
FAULT_CASES = [
    (
        "tracking-sinusoidal noisy, windy, delayed",
        "tracking-sinusoidal",
        "physical",
        "lqr",
        {
            "faults.position_noise": 0.02,
            "faults.velocity_noise": 0.02,
            "faults.measurement_delay": 0.02,
            "faults.wind.force": [0.03, 0.0, 0.0],
            "faults.wind.gust_std": 0.01,
            "iterations": PHYSICAL_ITERATIONS,
        },
    ),
    (
        "formation-square lossy links, blackout, weak motor",
        "formation-square",
        "physical",
        "pid",
        {
            "faults.link_drop_probability": 0.3,
            "faults.blackout": [{"start": 10, "length": 10}],
            "faults.motor_degradation": [{"agent": 1, "motor": 0, "factor": 0.8}],
            "iterations": PHYSICAL_ITERATIONS,
        },
    ),
]


def cases():
    """Every (label, scenario, model, controller, overrides) the golden file holds."""
    from swarm_mj import builtin_scenarios

    out = []
    for name in builtin_scenarios():
        out.append((f"{name} ideal", name, "ideal", "lqr", {}))
        for controller in ("lqr", "pid"):
            out.append(
                (
                    f"{name} physical {controller}",
                    name,
                    "physical",
                    controller,
                    {"iterations": PHYSICAL_ITERATIONS},
                )
            )
    return out + FAULT_CASES


def stable(metrics: dict) -> dict:
    """The metrics without the values that legitimately differ between runs."""
    return json.loads(json.dumps({k: v for k, v in metrics.items() if k not in UNSTABLE_KEYS}))


def compute(label, name, model, controller, overrides) -> dict:
    from swarm_mj import simulate

    return stable(simulate(name, model, overrides=overrides, controller=controller).metrics)


def main() -> int:
    golden = {case[0]: compute(*case) for case in cases()}
    GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(golden)} cases to {GOLDEN}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
