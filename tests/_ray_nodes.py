"""Ray nodes for the cluster tests: ``ray start --block`` on localhost in a session of its own,
so that the node's processes are those of the session, killed (and only they) by process id.
``ray stop`` would stop every Ray node of the machine, other people's included."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from agents import records

RAY = Path(sys.executable).parent / "ray"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _node_ports() -> list[str]:
    # two nodes on one machine: no default port may be shared (the dashboard agent's is fixed)
    return [arg for name in ("--node-manager-port", "--object-manager-port", "--metrics-export-port",
                             "--dashboard-agent-listen-port", "--dashboard-agent-grpc-port",
                             "--runtime-env-agent-port")
            for arg in (name, str(free_port()))]


def _session_of(pid: int):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[3])
    except (OSError, IndexError, ValueError):
        return None


class Node:
    """One ``ray start --block`` in a new session: its processes are those of the session."""

    def __init__(self, args, env, log: Path):
        self.log = log
        self.proc = subprocess.Popen([str(RAY), "start", "--block", "--node-ip-address", "127.0.0.1",
                                      "--disable-usage-stats", *_node_ports(), *args],
                                     env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT,
                                     start_new_session=True)
        deadline = time.monotonic() + 180
        while "Ray runtime started" not in log.read_text():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.kill()
                raise RuntimeError(f"ray start {' '.join(args)} did not start:\n{log.read_text()[-3000:]}")
            time.sleep(0.2)

    def pids(self) -> list[int]:
        return [int(p) for p in os.listdir("/proc") if p.isdigit() and _session_of(int(p)) == self.proc.pid]

    def holding(self, folder: Path) -> dict:
        """{run folder: pid} of this node's processes that hold a run folder's lock under ``folder``."""
        out = {}
        for pid in self.pids():
            try:
                targets = [os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")]
            except OSError:
                continue
            for target in targets:
                if target.endswith("/" + records.LOCK) and target.startswith(str(folder)):
                    out[Path(target).parent] = pid
        return out

    def kill(self, spare=()) -> None:
        """SIGKILL every process of the node (but ``spare``), as a preempted machine would."""
        for _ in range(20):
            pids = [p for p in self.pids() if p not in spare]
            if not pids:
                break
            for pid in pids:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            time.sleep(0.1)
        if not spare:
            self.proc.wait(timeout=30)
