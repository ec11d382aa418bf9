"""The path to a real Ray cluster: ``ray start --head`` on localhost, then
``devoevo evolve --executor ray --address 127.0.0.1:PORT`` against it, as the
README's cluster commands do; the records equal a local run's."""

import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd
import pytest

pytest.importorskip("ray")

from agents import records  # noqa: E402

BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_evolve_on_a_cluster_started_with_ray_start(tmp_path):
    port = _free_port()
    # Ray's token authentication: the cluster and its driver share a fresh token
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", MPLBACKEND="Agg", RAY_AUTH_MODE="token",
               RAY_AUTH_TOKEN=secrets.token_hex(32))
    ray = [str(BIN / "ray")]
    ray_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")      # short: Ray's socket paths have a length limit
    subprocess.run(ray + ["start", "--head", "--port", str(port), "--node-ip-address", "127.0.0.1",
                          "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats",
                          "--temp-dir", ray_dir],
                   check=True, env=env, capture_output=True, timeout=300)
    try:
        common = ["evolve", "--schedule", "muscle:0.5@3", "--generations", "3", "--seeds", "1-2",
                  "--population", "2+3", "--episode-time", "12", "--quiet"]
        on_cluster = subprocess.run([str(BIN / "devoevo"), *common, "--executor", "ray",
                                     "--address", f"127.0.0.1:{port}", "--out", str(tmp_path / "cluster")],
                                    env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
        assert on_cluster.returncode == 0, on_cluster.stderr
    finally:
        subprocess.run(ray + ["stop", "--force"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(ray_dir, ignore_errors=True)
    local = subprocess.run([str(BIN / "devoevo"), *common, "--out", str(tmp_path / "local")],
                           env=env, capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert local.returncode == 0, local.stderr
    cluster, here = (records.load_records(tmp_path / name).drop(columns="condition") for name in ("cluster", "local"))
    assert len(cluster) == 2 * 3 * 5
    pd.testing.assert_frame_equal(cluster, here)
