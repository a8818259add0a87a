"""Every kind of bad input in tests/bad_inputs.py: one line naming the file and
field, exit status 2, no traceback, and the folder left as it was."""

import pytest
from bad_inputs import CASES, run_case


def test_there_are_at_least_thirty_kinds():
    assert len({case.what for case in CASES}) >= 30


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_gets_one_line_exit_2_and_writes_nothing(tmp_path, case):
    status, out, err, unchanged = run_case(case, tmp_path)
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm-mj: error: "), err
    assert "Traceback" not in err and out == ""
    for word in case.words:
        assert word in lines[0], lines[0]
    assert unchanged, "the command wrote something"
