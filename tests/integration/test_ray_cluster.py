"""``--backend ray`` against a real Ray cluster on this machine: a head node and a worker node
started with ``ray start`` (not Ray's local mode), ``RAY_ADDRESS`` set. The smoke sweep gives the
process pool's ``results.csv`` byte for byte, also when a Ray worker is killed mid-sweep (Ray
retries the task; the runs it had finished are stored already). Skipped where Ray is absent;
CI installs the ``ray`` extra, so it runs there."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")

RAY = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))
SWEEP = ("bench", "--preset", "smoke", "--learners", "bc", "--workers", "2", "--quiet")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for_nodes(env: dict[str, str], address: str, n: int, timeout: float = 120) -> None:
    code = (
        f"import ray; ray.init(address={address!r}, log_to_driver=False); "
        "print(sum(1 for x in ray.nodes() if x['Alive']))"
    )
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
        if p.returncode == 0 and p.stdout.strip() and int(p.stdout.split()[-1]) >= n:
            return
        time.sleep(2)
    raise RuntimeError(f"the Ray cluster at {address} did not reach {n} nodes")


@pytest.fixture(scope="module")
def ray_cluster():
    """A head node and one worker node, one CPU each; stopped (only these) afterwards."""
    port = _free_port()
    address = f"127.0.0.1:{port}"
    tmp = tempfile.mkdtemp(prefix="ray-", dir="/tmp")  # Ray's socket paths must stay short
    env = {
        **os.environ,
        "RAY_USAGE_STATS_ENABLED": "0",
        "RAY_AUTH_MODE": "disabled",  # a throwaway cluster on localhost; see docs/ray.md
    }
    common = ["--num-cpus", "1", "--object-store-memory", "100000000", "--block"]
    head = subprocess.Popen(
        [RAY, "start", "--head", "--port", str(port), "--temp-dir", tmp,
         "--include-dashboard=false", "--disable-usage-stats", *common],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    nodes = [head]
    try:
        _wait_for_nodes(env, address, 1)
        worker = subprocess.Popen(
            [RAY, "start", "--address", address, *common],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        )  # fmt: skip
        nodes.append(worker)
        _wait_for_nodes(env, address, 2)
        yield {**env, "RAY_ADDRESS": address}
    finally:
        for p in reversed(nodes):
            with_group(p, signal.SIGTERM)
        for p in reversed(nodes):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                with_group(p, signal.SIGKILL)
        shutil.rmtree(tmp, ignore_errors=True)


def with_group(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        pass


def _bench(env: dict[str, str], out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "drive_il", *SWEEP, *extra, "--out", str(out)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _ray_workers() -> list[int]:
    p = subprocess.run(["pgrep", "-f", "ray::execute"], capture_output=True, text=True)
    return [int(x) for x in p.stdout.split()]


def test_ray_cluster_sweep_equals_the_process_pool_even_with_a_worker_killed(ray_cluster, tmp_path):
    local = _bench({**os.environ}, tmp_path / "local")
    ray = _bench(ray_cluster, tmp_path / "ray", "--backend", "ray")
    killed = None
    t0 = time.monotonic()
    while killed is None and ray.poll() is None and time.monotonic() - t0 < 300:
        pids = _ray_workers()
        if pids:
            os.kill(pids[0], signal.SIGKILL)  # a Ray worker dies in the middle of a run
            killed = pids[0]
        time.sleep(0.5)
    out_ray, err_ray = ray.communicate(timeout=900)
    out_local, err_local = local.communicate(timeout=900)
    assert local.returncode == 0, err_local[-2000:]
    assert ray.returncode == 0, err_ray[-2000:]
    assert killed is not None, "no Ray worker was seen running a task"
    a = (tmp_path / "local" / "results.csv").read_bytes()
    b = (tmp_path / "ray" / "results.csv").read_bytes()
    assert a == b
