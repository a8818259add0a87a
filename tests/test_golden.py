"""Behaviour held bit for bit: every built-in scenario (ideal; physical with each
built-in controller) and two fault scenarios give the metrics recorded in
tests/golden/metrics.json (timings and versions aside). A change meant to
change behaviour regenerates the file (tests/golden/make_golden.py) and says
which values changed and why."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "golden"))
import make_golden  # noqa: E402

GOLDEN = json.loads(make_golden.GOLDEN.read_text())
CASES = make_golden.cases()


def test_the_golden_file_holds_every_case():
    assert sorted(GOLDEN) == sorted(case[0] for case in CASES)


@pytest.mark.parametrize("case", CASES, ids=[case[0] for case in CASES])
def test_metrics_equal_the_golden_file(case):
    got = make_golden.compute(*case)
    want = GOLDEN[case[0]]
    changed = sorted(k for k in set(got) | set(want) if got.get(k) != want.get(k))
    assert not changed, f"{case[0]}: changed: {changed}"
