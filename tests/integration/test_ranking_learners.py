"""The ranking learners through the command line on the tiny preset, from a ladder."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def _cli(*args: str, stderr: list[str] | None = None) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, "-m", "drive_il", *args, "--quiet", "--json"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    if stderr is not None:
        stderr.append(out.stderr)
    return json.loads(out.stdout)


def test_collect_a_ladder_reports_rungs_and_returns(tmp_path):
    res = _cli(
        "collect", "--expert", "ladder-fast", "--preset", "tiny", "--episodes", "3",
        "--seed", "200000", "--out", str(tmp_path / "d"),
    )  # fmt: skip
    rows = res["demonstrations"]
    assert [r["rung"] for r in rows] == ["random", "fast-eps-0.9", "fast-eps-0.7"]
    assert res["best_return"] == max(r["return"] for r in rows)
    assert all(r["length"] <= 18 for r in rows)


def test_train_trex_from_a_ladder_then_eval(tmp_path):
    model = tmp_path / "trex.pt"
    res = _cli(
        "train", "trex", "--expert", "ladder-fast", "--episodes", "6", "--preset", "tiny",
        "--pairs", "64", "--heldout-pairs", "32", "--snippet-length", "3", "--epochs", "2",
        "--planner-lookahead-steps", "1", "--out", str(model),
    )  # fmt: skip
    assert res["ensemble"] == 3 and 0 <= res["heldout_accuracy"] <= 1
    ev = _cli("eval", str(model), "--preset", "tiny", "--episodes", "1", "--seed", "200000")
    assert ev["policy"] == "trex" and np.isfinite(ev["return"])


def test_the_preference_peer_trains_quietly_with_quiet(tmp_path):
    """imitation's reward trainer draws a progress bar each round; ``--quiet`` hides it."""
    err: list[str] = []
    res = _cli(
        "train", "imitation-preferences", "--expert", "ladder-fast", "--episodes", "6",
        "--preset", "tiny", "--fragment-length", "4", "--comparisons", "50",
        "--out", str(tmp_path / "p.pt"), stderr=err,
    )  # fmt: skip
    assert res["algo"] == "imitation-preferences" and "Training reward model" not in err[0]


def test_imitation_reward_net_becomes_the_planners_reward():
    """The peer's reward as the planner sees it equals imitation's BasicRewardNet."""
    import gymnasium as gym
    import torch
    from imitation.rewards.reward_nets import BasicRewardNet

    from drive_il.algos.peers.preferences import to_learned_reward
    from drive_il.spaces import N_ACTIONS, N_FEATURES

    phi = np.random.default_rng(0).normal(size=(50, N_FEATURES))
    for hidden in ((), (8, 4)):
        torch.manual_seed(0)
        net = BasicRewardNet(
            gym.spaces.Box(-np.inf, np.inf, shape=(N_FEATURES,), dtype=np.float32),
            gym.spaces.Discrete(N_ACTIONS),
            use_state=True, use_action=False, use_next_state=False, use_done=False,
            hid_sizes=hidden,
        )  # fmt: skip
        with torch.no_grad():
            want = net.mlp(torch.as_tensor(phi, dtype=torch.float32)).double().numpy()
        got = to_learned_reward(net, N_FEATURES)(phi)
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
