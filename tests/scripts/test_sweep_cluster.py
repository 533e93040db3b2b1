"""
scripts/sweep.py --address on a real two-node Ray cluster started by the test (``ray.cluster_utils.Cluster``): the path
of a sweep beyond one machine, except that both nodes are processes of this machine.
"""

from collections.abc import Iterator

import pandas as pd
import pytest
from ray.cluster_utils import Cluster

from sb3_hmp.zoo.variants import VARIANTS_ENV_VAR
from tests.zoo_runs import TASK, run_python, tiny_variants_file

# One CPU per node and one CPU per trial: two trials at once cannot share a node, so the sweep must use both.
NODE_ARGUMENTS = {"num_cpus": 1, "object_store_memory": 100 * 1024**2}
# A guard against a hang, not a speed test: on two shared cores a Ray node's processes can take minutes to start.
NODE_START_TIMEOUT_S = 300


@pytest.fixture
def cluster(monkeypatch: pytest.MonkeyPatch) -> Iterator[Cluster]:
    """A head and a worker node of one CPU each, shut down (all their processes) however the test ends."""
    # The nodes' processes inherit this environment: without the variable, only the sweep can hand the trials theirs.
    monkeypatch.delenv(VARIANTS_ENV_VAR, raising=False)
    # No token authentication: it would create ~/.ray/auth_token, which outlives the test.
    cluster = Cluster(enable_token_auth=False)
    try:
        cluster.add_node(include_dashboard=False, **NODE_ARGUMENTS)
        cluster.add_node(**NODE_ARGUMENTS)
        cluster.wait_for_nodes(timeout=NODE_START_TIMEOUT_S)
        yield cluster
    finally:
        cluster.shutdown()


def test_sweep_on_a_cluster_runs_its_trials_on_both_nodes(cluster, tmp_path):
    logs = tmp_path / "sweep"
    result = run_python(
        [
            *("scripts/sweep.py", "--algos", "hmp_tiny", "--tasks", TASK, "--seeds", "0", "1", "--steps", "200"),
            *("--eval-freq", "200", "--eval-episodes", "1", "-f", str(logs), "--address", cluster.address),
        ],
        # The nodes were started without $SB3_HMP_VARIANTS, so hmp_tiny reaches the trials only if the sweep passes
        # the variants file on to the cluster.
        tiny_variants_file(tmp_path),
        timeout=800,  # a hang guard, as for the local sweep: about 30 s alone here, a minute beside other work
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Ray: 2 CPUs; 2 trials" in result.stdout
    table = pd.read_csv(logs / "sweep_results.csv")
    assert sorted(table["seed"]) == [0, 1]
    assert set(table["status"]) == {0}
    assert (table["timesteps"] == 200).all()
    assert table["final_return"].notna().all()
    # Each trial ran on its own node of this cluster. The node ids tell the nodes apart; their IPs cannot, since the
    # nodes of a test cluster share this machine's address.
    assert sorted(table["node_id"]) == sorted(node.node_id for node in cluster.list_all_nodes())
    assert sorted(path.name for path in (logs / "hmp_tiny").iterdir()) == [f"{TASK}_1", f"{TASK}_2"]
    # The report names where each trial ran.
    assert f"| {cluster.head_node.node_ip_address} |" in (logs / "sweep_results.md").read_text()
