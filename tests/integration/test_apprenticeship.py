"""Apprenticeship learning end to end on the tiny preset (a few seconds per test)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from drive_il.algos.base import Demos
from drive_il.algos.registry import policy_from_checkpoint
from drive_il.algos.reward.apprenticeship import Apprentice, ApprenticeshipConfig, train
from drive_il.algos.reward.model import feature_columns
from drive_il.algos.reward.planner_policy import (
    PlannerMixture,
    feature_expectations,
    multi_q_values,
    planner_policy,
)
from drive_il.envs import make_env
from drive_il.planners.ttc_vi import PlannerConfig
from drive_il.spaces import N_FEATURES


@pytest.fixture(scope="module")
def demos(tiny_expert_episodes):
    return Demos(tuple(e.trajectory for e in tiny_expert_episodes[:2]), preset="tiny")


@pytest.mark.parametrize("variant", ["projection", "max-margin"])
def test_train_fast_config_on_tiny(demos, variant, tmp_path):
    # unscaled features: each planner reward then has norm weight_bound
    cfg = dataclasses.replace(ApprenticeshipConfig.fast(), variant=variant, feature_scales=())
    res = train(cfg, demos, seed=0)
    n = len(res.records)
    assert 1 <= n <= cfg.iterations and res.stats["iterations"] == n
    assert res.stats["stop_reason"] in ("converged", "iteration cap", "no progress")
    seeds = [d.seed for d in demos.trajectories]
    assert res.model["rollout_seeds"] == seeds  # paired with the demonstrations
    norm_e = np.linalg.norm(res.model["mu_expert"])
    for r in res.records:
        assert len(r["mu"]) == len(cfg.features) and len(r["planner_w"]) == N_FEATURES
        assert r["rel_distance"] == pytest.approx(r["distance"] / norm_e)
        # The planner gets w_i rescaled to ||w|| = weight_bound, in the same direction.
        np.testing.assert_allclose(np.linalg.norm(r["planner_w"]), cfg.weight_bound, rtol=1e-6)
        pw = np.asarray(r["planner_w"])[feature_columns(cfg.features)]
        np.testing.assert_allclose(pw, np.asarray(r["w"]) / np.linalg.norm(r["w"]), atol=1e-12)
    # Hull distance never grows; the mixture is on the simplex and no worse than the best pi_i.
    hulls = [r["hull_distance"] for r in res.records]
    assert all(b <= a + 1e-9 for a, b in zip(hulls, hulls[1:]))
    lambdas = Apprentice.from_model(res.model).lambdas
    assert lambdas.min() >= 0 and lambdas.sum() == pytest.approx(1.0)
    assert res.stats["mixture_distance"] <= min(r["distance"] for r in res.records) + 1e-9
    assert res.model["mixture_mu"] is not None
    # env steps: one rollout per seed per iteration, plus the mixture's (if it has several)
    assert res.env_steps >= n * len(seeds) and res.expert_labels == demos.steps
    # Save -> load (weights_only) -> act.
    path = res.save(tmp_path / "app.pt")
    pol = policy_from_checkpoint(torch.load(path, weights_only=True), "app")
    env = make_env("tiny")
    obs, _ = env.reset(seed=1_000_000)
    p = pol.action_probs(obs, env)
    assert p.shape == (5,) and p.sum() == pytest.approx(1.0) and (p >= 0).all()
    a = pol.act(obs, env, np.random.default_rng(0))
    assert p[a] > 0


def test_feature_scales_enter_mu_and_the_planner_reward_alike(demos):
    """With collision scaled by s, mu_E's collision entry is s times the unscaled one and each
    planner gets s times the (unit-norm) collision weight: the expert stays realizable."""
    s = 26.0
    cfg = dataclasses.replace(ApprenticeshipConfig.fast(), feature_scales=(("collision", s),))
    res = train(cfg, demos, seed=0)
    cols = feature_columns(cfg.features)
    unscaled = feature_expectations([d.features for d in demos.trajectories], cfg.gamma, cols)
    np.testing.assert_allclose(res.model["mu_expert"], unscaled * cfg.scales(), rtol=1e-12)
    for r in res.records:
        w = np.asarray(r["w"]) / np.linalg.norm(r["w"])
        np.testing.assert_allclose(np.asarray(r["planner_w"])[cols], w * cfg.scales(), atol=1e-12)


def test_mixture_shares_lookahead_but_matches_separate_planners():
    """multi_q_values == TTCPlanner.q_values reward by reward; mixture probs are the
    lambda-weighted component distributions."""
    rng = np.random.default_rng(0)
    w = rng.normal(size=(3, N_FEATURES))
    w[:, 0] = -5.0
    cfg = PlannerConfig(lookahead_radius=50.0)
    env = make_env("tiny")
    obs, _ = env.reset(seed=7)
    for _ in range(3):
        q = multi_q_values(env, w, cfg)
        for k in range(3):
            np.testing.assert_allclose(
                q[k], planner_policy(w[k], cfg, "p").q_values(env), rtol=0, atol=1e-10
            )
        mix = PlannerMixture(w, np.array([0.2, 0.3, 0.5]), cfg)
        comp = np.stack([planner_policy(w[k], cfg, "p").action_probs(obs, env) for k in range(3)])
        np.testing.assert_allclose(mix.action_probs(obs, env), [0.2, 0.3, 0.5] @ comp)
        obs, _, term, trunc, _ = env.step(int(q[0].argmax()))
        if term or trunc:
            break


def test_cli_run_collects_trains_and_saves(tmp_path, capsys):
    from drive_il.cli import build_parser

    out = tmp_path / "m.pt"
    args = build_parser().parse_args(
        ["train", "apprenticeship", "--expert", "fast", "--variant", "max-margin",
         "--iterations", "2", "--episodes", "2", "--mu-episodes", "2", "--preset", "tiny",
         "--out", str(out), "--seed", "10"]
    )  # fmt: skip
    summary = args.func(args)
    assert out.is_file() and summary["out"] == str(out)
    assert summary["variant"] == "max-margin" and summary["iterations"] <= 2
    assert "iter 0" in capsys.readouterr().err  # per-iteration margin and distance on stderr
    from drive_il.policies import load_policy

    assert isinstance(load_policy(str(out)), PlannerMixture)


def test_bench_with_feature_scales_and_its_confirmation_rebuild(load_script, tmp_path):
    """bench_apprenticeship with --feature-scales on tiny, then confirm_apprenticeship rebuilds
    the mixtures from the report (its own check: they reproduce the report's held-out figures)
    and evaluates them on other seeds."""
    import pandas as pd

    bench, confirm = load_script("bench_apprenticeship"), load_script("confirm_apprenticeship")
    out = tmp_path / "rep"
    argv = ["--out", str(out), "--styles", "fast", "--variants", "projection", "--episodes", "2",
            "--iterations", "2", "--eval-episodes", "2", "--quiet",
            "--feature-scales", "collision=8"]  # fmt: skip
    assert bench.main(argv) == 0
    assert "feature scales: collision=8" in (out / "summary.md").read_text()
    csv = tmp_path / "fresh.csv"
    argv = [str(out), "--first-seed", "1000100", "--episodes", "1", "--workers", "1"]
    assert confirm.main([*argv, "--out", str(csv)]) == 0
    df = pd.read_csv(csv)
    assert list(df["policy"]) == ["expert", "projection-mixture"]
    assert (df["episodes"] == 1).all() and df["lane_tv"].iloc[1] >= 0
