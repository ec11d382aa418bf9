"""The path to a real Ray cluster: ``ray start --head`` on localhost, then
``devoevo evolve --executor ray --address 127.0.0.1:PORT`` against it, as the
README's cluster commands do; the records equal a local run's."""

import os
import secrets
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd
import pytest

pytest.importorskip("ray", reason="the Ray cluster test needs ray (pip install 'devoevo-gym[ray]')")

from _ray_nodes import Node, free_port  # noqa: E402
from agents import records  # noqa: E402

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_evolve_on_a_cluster_started_with_ray_start(tmp_path):
    port = free_port()
    # Ray's token authentication: the cluster and its driver share a fresh token; the driver and
    # the cluster's workers import this checkout
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", MPLBACKEND="Agg", RAY_AUTH_MODE="token",
               RAY_AUTH_TOKEN=secrets.token_hex(32),
               PYTHONPATH=os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]))
    ray_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")      # short: Ray's socket paths have a length limit
    head = None
    try:
        head = Node(["--head", "--port", str(port), "--num-cpus", "2", "--include-dashboard", "false",
                     "--ray-client-server-port", str(free_port()), "--temp-dir", ray_dir],
                    env, Path(ray_dir) / "head.out")
        common = ["evolve", "--schedule", "muscle:0.5@3", "--generations", "3", "--seeds", "1-2",
                  "--population", "2+3", "--episode-time", "12", "--quiet"]
        on_cluster = subprocess.run([str(BIN / "devoevo"), *common, "--executor", "ray",
                                     "--address", f"127.0.0.1:{port}", "--out", str(tmp_path / "cluster")],
                                    env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
        assert on_cluster.returncode == 0, on_cluster.stderr
    finally:
        if head is not None:
            head.kill()          # its processes only: `ray stop` would stop every cluster on the machine
        shutil.rmtree(ray_dir, ignore_errors=True)
    local = subprocess.run([str(BIN / "devoevo"), *common, "--out", str(tmp_path / "local")],
                           env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert local.returncode == 0, local.stderr
    cluster, here = (records.load_records(tmp_path / name).drop(columns="condition") for name in ("cluster", "local"))
    assert len(cluster) == 2 * 3 * 5
    pd.testing.assert_frame_equal(cluster, here)
