"""The offline learners through the command line: ``drive-il train NAME --logged PATH`` on a
small log, the model loaded as a POLICY (``eval``), its checkpoints kept."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

SMALL = ("--steps", "30", "--checkpoint-every", "10", "--hidden-sizes", "16", "16")
OPTIONS = {
    "fqi": SMALL,
    "cql": (*SMALL, "--alpha", "0.5"),
    "bcq": (*SMALL, "--tau", "0.2"),
    "filtered-bc": ("--share", "0.5", "--epochs", "3", "--hidden-sizes", "16", "16"),
}


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "drive_il", *args], capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def log(tiny_expert_episodes, tmp_path_factory):
    from drive_il.data import save_dataset

    path = tmp_path_factory.mktemp("log") / "log"
    trajs = [e.trajectory for e in tiny_expert_episodes[:3]]
    save_dataset(path, trajs, {"preset": "tiny", "obs_type": "features", "expert": "fast"})
    return path


@pytest.mark.parametrize("name", list(OPTIONS))
def test_train_logged_then_eval(name, log, tmp_path):
    from drive_il.algos.registry import load_model
    from drive_il.checkpoints import load_checkpoint

    out = tmp_path / f"{name}.pt"
    p = run("train", name, "--logged", str(log), "--out", str(out), *OPTIONS[name], "--quiet",
            "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert summary["algo"] == name and summary["demos"] == 3
    ckpt = load_checkpoint(out)
    if name != "filtered-bc":
        assert [r["step"] for r in ckpt["records"]] == [10, 20, 30]
        assert len(ckpt["model"]["checkpoints"]) == 3
    else:
        assert summary["kept_episodes"] == 2
    policy = load_model(out)
    probs = policy.batch_probs(np.zeros((2, 125), dtype=np.float32))
    np.testing.assert_allclose(probs.sum(1), 1.0)
    p = run("eval", str(out), "--preset", "tiny", "--episodes", "1", "--json")
    assert p.returncode == 0, p.stderr
