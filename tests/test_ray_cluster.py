"""The Ray engine when workers and nodes die (common/evaluation.py): a local instance whose
worker is killed in a run, and a two-node cluster on this machine's loopback, joined with
token authentication through `app.py eval --ray ADDRESS`, whose worker node is killed in
the middle of the batch. Both lose no row."""
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from common.evaluation import comparable, evaluate, spec_key
from common.paths import REPO
from common.pool import TEST_KILL_KEY, TEST_KILL_ONCE

pytestmark = pytest.mark.slow
RAY = Path(sys.executable).with_name("ray")
HEAD_IP, WORKER_IP = "127.0.0.2", "127.0.0.3"  # loopback; Ray turns 127.0.0.1 into the machine's address
EVAL = ["eval", "fetch/pick_place", "--seeds", "0:6", "--agent", "expert", "--max-steps", "1", "--workers", "2"]


def toy_worker(spec: dict) -> dict:
    time.sleep(0.2)
    return {"success": spec["seed"] % 2 == 0, "value": 1.5 * spec["seed"], "wall_time": 0.01 * os.getpid()}


def specs(n=4):
    return [{"robot": "toy", "scenario": "toy/a", "seed": s} for s in range(n)]


def test_ray_retries_a_run_whose_worker_was_killed_and_records_one_that_dies_every_time(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    clean = [comparable(r) for r in evaluate(specs(), toy_worker, in_process=True, progress=False)["runs"]]
    monkeypatch.setenv(TEST_KILL_KEY, spec_key(specs()[1]))
    monkeypatch.setenv(TEST_KILL_ONCE, str(tmp_path / "killed"))
    rows = evaluate(specs(), toy_worker, workers=2, engine="ray", progress=False)["runs"]
    assert (tmp_path / "killed").exists()
    assert [comparable(r) for r in rows] == clean

    monkeypatch.delenv(TEST_KILL_ONCE)
    rows = evaluate(specs(), toy_worker, workers=2, engine="ray", progress=False)["runs"]
    assert rows[1]["runner_error"].startswith("worker died (")
    assert [comparable(r) for i, r in enumerate(rows) if i != 1] == [r for i, r in enumerate(clean) if i != 1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], check=False, capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _title(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _raylet(group: int) -> int | None:
    """The raylet among the processes of a `ray start --block` process group."""
    for pid in _children(group):
        if "raylet/raylet" in _title(pid):
            return pid
    return None


class LoopbackCluster:
    """A head (HEAD_IP) and a worker node (WORKER_IP) of 1 CPU each, started with `ray start
    --block` in their own process groups, token authentication on (RAY_AUTH_MODE=token, the
    token in a file named by RAY_AUTH_TOKEN_PATH: what every node and client needs)."""

    def __init__(self):
        self.dir = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # Ray's socket paths are short
        token = self.dir / "token"
        token.write_text(secrets.token_hex(32))
        self.env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(token),
                    "RAY_USAGE_STATS_ENABLED": "0"}
        self.port = _free_port()
        self.address = f"{HEAD_IP}:{self.port}"
        common = ["--num-cpus", "1", "--disable-usage-stats", "--block",
                  "--dashboard-agent-listen-port", None, "--metrics-export-port", None]
        self.head = self.worker = None
        try:
            self._start_nodes(common)
        except BaseException:
            self.stop()
            raise

    def _start_nodes(self, common):
        self.head = self._start(["--head", "--node-ip-address", HEAD_IP, "--port", str(self.port),
                                 "--temp-dir", str(self.dir / "t"), "--include-dashboard", "false",
                                 "--dashboard-port", str(_free_port())] + common, "head")
        self.worker = self._start(["--address", self.address, "--node-ip-address", WORKER_IP] + common, "worker")

    def _start(self, args, name, timeout=120):
        args = [str(_free_port()) if a is None else a for a in args]
        with open(self.dir / f"{name}.log", "w") as log:
            p = subprocess.Popen([str(RAY), "start", *args], env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                 start_new_session=True)
        t0 = time.time()
        while "--block" not in (self.dir / f"{name}.log").read_text():  # printed once the node runs
            if p.poll() is not None or time.time() - t0 > timeout:
                if p.poll() is None:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
                raise RuntimeError(f"ray start ({name}) failed:\n{(self.dir / f'{name}.log').read_text()[-2000:]}")
            time.sleep(0.5)
        return p

    def worker_node_task_pids(self) -> list[int]:
        """The worker node's Ray workers that are executing a run now."""
        raylet = _raylet(self.worker.pid)
        return [p for p in _children(raylet) if "ray::_ray_task" in _title(p)] if raylet else []

    def kill_worker_node(self):
        """SIGKILL to the worker node: its `ray start`, its raylet and the Ray workers."""
        raylet = _raylet(self.worker.pid)
        workers = _children(raylet) if raylet else []
        os.killpg(self.worker.pid, signal.SIGKILL)
        for pid in workers:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.worker.wait()

    def stop(self):
        for p in (self.worker, self.head):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)  # `ray start --block` stops its node's processes
                try:
                    p.wait(60)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture(scope="module")
def cluster():
    pytest.importorskip("ray")
    c = LoopbackCluster()
    yield c
    c.stop()


def test_eval_names_the_token_when_the_cluster_refuses_the_client(cluster, tmp_path, capsys, monkeypatch):
    import app

    for k in ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH"):
        monkeypatch.delenv(k, raising=False)
    code = app.main(EVAL[:-2] + ["--ray", cluster.address, "--out", str(tmp_path / "r.json")])
    err = capsys.readouterr().err
    assert code == 2 and "RAY_AUTH_MODE=token" in err and cluster.address in err


def test_eval_joins_a_two_node_cluster_with_a_token_and_loses_no_row_when_its_worker_node_dies(cluster, tmp_path):
    import app

    pooled = tmp_path / "pool.json"
    assert app.main(EVAL + ["--out", str(pooled)]) == 0
    out = tmp_path / "ray.json"
    env = {**cluster.env, "PYTHONPATH": str(REPO)}
    driver = subprocess.Popen([sys.executable, "app.py", *EVAL, "--ray", cluster.address, "--out", str(out)],
                              cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    t0, killed = time.time(), None
    while driver.poll() is None and time.time() - t0 < 600:
        rows = json.loads(out.read_text())["runs"] if out.exists() else []
        busy = cluster.worker_node_task_pids()
        if killed is None and rows and busy:  # a run finished, and one is running on the worker node
            cluster.kill_worker_node()
            killed = (len(rows), busy)
        time.sleep(0.2)
    text = driver.communicate(timeout=60)[0]
    assert killed, f"the worker node never ran a run while rows were being written:\n{text[-3000:]}"
    assert driver.returncode == 0, text[-3000:]
    report = json.loads(out.read_text())
    assert report["engine"] == "ray" and report["ray_address"] == cluster.address
    rows = report["runs"]
    assert not [r for r in rows if r.get("runner_error")]
    assert [comparable(r) for r in rows] == [comparable(r) for r in json.loads(pooled.read_text())["runs"]]
    assert killed[0] < len(rows)  # killed mid-batch
