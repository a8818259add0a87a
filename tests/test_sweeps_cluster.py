"""A sweep on a Ray cluster of two nodes on this machine (a head and a worker,
one CPU each, `ray.cluster_utils.Cluster`), joined with `--address HOST:PORT`:
the cluster path, not only the local instance."""

import subprocess
import sys

import pytest

import swarm_mj
from swarm_mj.studies import sweeps


@pytest.mark.xdist_group("ray")
def test_a_sweep_on_a_two_node_cluster(tmp_path):
    from ray.cluster_utils import Cluster

    cluster = Cluster(
        initialize_head=True,
        connect=False,
        head_node_args={"num_cpus": 1, "include_dashboard": False},
    )
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        out = tmp_path / "c"
        command = [sys.executable, "-m", "swarm_mj.cli.main", "sweep", "formation-triangle"]
        command += ["--seeds", "0:6", "--grid", "swarm.comm_range=5,8", "--out", str(out)]
        done = subprocess.run(
            [*command, "--address", cluster.address],
            capture_output=True,
            text=True,
            timeout=300,
        )
    finally:
        cluster.shutdown()
    assert done.returncode == 0, done.stderr
    assert "12 runs (12 run now, 0 already done), 12 ok" in done.stdout
    rows = sweeps.read_table(out / "results.csv")
    assert len({r["node"] for r in rows}) == 2  # both nodes ran some (SPREAD)
    for row in rows[::5]:
        sets = [f"swarm.comm_range={row['swarm.comm_range']}"]
        result = swarm_mj.simulate("formation-triangle", seed=row["seed"], overrides=sets)
        expected = sweeps.row_from_metrics(result.metrics)
        assert {k: row[k] for k in expected if k not in ("wall_time_s", "node")} == {
            k: v for k, v in expected.items() if k not in ("wall_time_s", "node")
        }
