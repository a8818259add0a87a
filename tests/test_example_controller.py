"""examples/pd_attitude.py, a user's controller written against the public
interface, flies the built-in formation in the physical model."""

from pathlib import Path

import swarm_mj
from swarm_mj.common.userclass import import_class

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_pd_attitude_example_flies_formation_square(monkeypatch):
    """No contact, no flip, at most 5% of samples beyond 0.15 m of the
    reference (the acceptance bound of issue 15), status ok."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    cls = import_class("pd_attitude:PDAttitude", "controller")
    m = swarm_mj.simulate("formation-square", "physical", controller=cls).metrics
    assert m["status"] == "ok", m["status"]
    c = m["collisions"]
    assert c["agent_agent"] == c["agent_obstacle"] == c["ground"] == 0
    assert m["far_from_reference_share"] <= 0.05
    assert m["iterations_completed"] == m["iterations"]
