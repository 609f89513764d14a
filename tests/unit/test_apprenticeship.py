"""Apprenticeship learning: the closed-form math against hand-computed cases, input checks."""

from __future__ import annotations

import argparse
import dataclasses
import types

import numpy as np
import pytest

from drive_il.algos.base import Demos, Result
from drive_il.algos.registry import load_model, policy_from_checkpoint
from drive_il.algos.reward.apprenticeship import (
    Apprentice,
    ApprenticeshipConfig,
    IterationRecord,
    for_budget,
    load_policy,
    train,
)
from drive_il.algos.reward.feature_matching import (
    max_margin_weights,
    mixture_weights,
    projection_step,
)
from drive_il.algos.reward.model import feature_columns, full_weights
from drive_il.algos.reward.planner_policy import (
    PlannerMixture,
    discounted_sum,
    feature_expectations,
    rollout_seeds,
)
from drive_il.cli.options import pairs
from drive_il.errors import DriveILError
from drive_il.planners.ttc_vi import TTCPlanner
from drive_il.spaces import FEATURE_INDEX, N_FEATURES


# -- projection ----------------------------------------------------------------------------------
def test_projection_step_hand_computed_2d():
    # mu_bar = (0, 0), mu_i = (2, 0), mu_E = (1, 1):
    # c = (2, 0) . (1, 1) / ||(2, 0)||^2 = 2 / 4 = 0.5 -> mu_bar' = (1, 0), w = (0, 1), t = 1.
    mu_bar, w, t, c = projection_step(np.zeros(2), np.array([2.0, 0.0]), np.array([1.0, 1.0]))
    np.testing.assert_allclose(mu_bar, [1.0, 0.0])
    np.testing.assert_allclose(w, [0.0, 1.0])
    assert t == pytest.approx(1.0)
    assert c == pytest.approx(0.5)


def test_projection_step_is_orthogonal_projection_onto_segment():
    rng = np.random.default_rng(1)
    a, b, e = rng.normal(size=(3, 5))
    mu_bar, w, t, c = projection_step(a, b, e)
    # Interior solution: the residual is orthogonal to the segment direction.
    if 0 < c < 1:
        assert abs(w @ (b - a)) < 1e-10
    np.testing.assert_allclose(np.linalg.norm(e - mu_bar), t)
    grid = [np.linalg.norm(e - (a + s * (b - a))) for s in np.linspace(0, 1, 1001)]
    assert t <= min(grid) + 1e-12


def test_projection_step_clips_to_segment_and_handles_no_move():
    # mu_E "behind" mu_bar: c would be negative -> 0; mu_E beyond mu_i -> 1.
    _, _, _, c = projection_step(np.zeros(2), np.array([1.0, 0.0]), np.array([-1.0, 0.0]))
    assert c == 0.0
    mu_bar, _, t, c = projection_step(np.zeros(2), np.array([1.0, 0.0]), np.array([3.0, 0.0]))
    assert c == 1.0
    np.testing.assert_allclose(mu_bar, [1.0, 0.0])
    assert t == pytest.approx(2.0)
    _, _, _, c = projection_step(np.ones(2), np.ones(2), np.zeros(2))
    assert c == 0.0


# -- max-margin ----------------------------------------------------------------------------------
def test_max_margin_single_policy_is_normalized_difference():
    # One policy: w = (mu_E - mu_0) / ||.||, t = ||mu_E - mu_0|| = 5.
    w, t = max_margin_weights(np.array([3.0, 4.0]), np.zeros((1, 2)))
    np.testing.assert_allclose(w, [0.6, 0.8], atol=1e-6)
    assert t == pytest.approx(5.0, rel=1e-6)


def test_max_margin_known_answer_two_policies():
    # mu_0 = (2, 0), mu_1 = (0, 2), mu_E = (2, 2): closest hull point (1, 1),
    # w = (1, 1)/sqrt 2, t = sqrt 2; the bound scales w and t.
    mus = np.array([[2.0, 0.0], [0.0, 2.0]])
    w, t = max_margin_weights(np.array([2.0, 2.0]), mus)
    np.testing.assert_allclose(w, [2**-0.5, 2**-0.5], atol=1e-6)
    assert t == pytest.approx(2**0.5, rel=1e-6)
    w2, t2 = max_margin_weights(np.array([2.0, 2.0]), mus, bound=3.0)
    np.testing.assert_allclose(w2, 3 * w, atol=1e-5)
    assert t2 == pytest.approx(3 * t, rel=1e-6)


def test_max_margin_expert_inside_hull_has_zero_margin():
    mus = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    _, t = max_margin_weights(np.array([0.5, 0.5]), mus)
    assert abs(t) < 1e-6


def test_max_margin_equals_hull_distance_random():
    rng = np.random.default_rng(0)
    for _ in range(10):
        n = int(rng.integers(1, 8))
        mus, mu_e = rng.normal(size=(n, 6)) * 5, rng.normal(size=6) * 5
        w, t = max_margin_weights(mu_e, mus)
        _, d = mixture_weights(mus, mu_e)
        assert t == pytest.approx(d, rel=1e-4, abs=1e-6)
        assert np.linalg.norm(w) <= 1 + 1e-6
        assert ((mu_e - mus) @ w).min() >= t - 1e-6


def test_max_margin_solver_failure_raises():
    rng = np.random.default_rng(3)
    mus, mu_e = rng.normal(size=(6, 11)), rng.normal(size=11)
    with pytest.raises(DriveILError, match="NNLS\\) failed"):
        max_margin_weights(mu_e, mus, maxiter=1)


def test_max_margin_degenerate_instances_are_solved_and_certified():
    # What the loop produces: duplicate policies, speed one-hots with a constant sum, a crash
    # indicator that is mostly 0, mu_E inside / on / just outside the hull.
    rng = np.random.default_rng(7)
    for trial in range(300):
        n = int(rng.integers(1, 16))
        mus = rng.uniform(0, 8, size=(n, 11))
        mus[:, 2:5] = rng.dirichlet(np.ones(3), size=n) * 7.7
        mus[:, 0] = rng.choice([0.0, 0.0, 0.9], size=n)
        if n > 2:
            mus[1] = mus[0]
        mu_e = rng.dirichlet(np.ones(n)) @ mus
        mu_e += rng.normal(size=11) * (0.0, 1e-3, 0.5)[trial % 3]
        w, t = max_margin_weights(mu_e, mus)
        lam, d = mixture_weights(mus, mu_e)
        scale = np.abs(mu_e - mus).max()
        assert lam.min() >= 0 and lam.sum() == pytest.approx(1.0)
        if t == 0.0:
            assert d <= 1e-6 * scale
        else:
            assert t == pytest.approx(d, rel=1e-4)
            assert np.linalg.norm(w) == pytest.approx(1.0)
            assert ((mu_e - mus) @ w).min() == pytest.approx(t)


def test_wrong_solver_answer_is_caught(monkeypatch):
    """A solver that returns a non-optimal point must raise, not give a silently wrong w."""
    from scipy import optimize

    mus = np.array([[2.0, 0.0], [0.0, 2.0], [0.0, 0.0]])
    monkeypatch.setattr(optimize, "nnls", lambda a, b, maxiter=None: (np.ones(a.shape[1]), 0.0))
    with pytest.raises(DriveILError, match="KKT"):
        max_margin_weights(np.array([2.0, 2.0]), mus)
    with pytest.raises(DriveILError, match="KKT"):
        mixture_weights(mus, np.array([2.0, 2.0]))


def test_max_margin_bad_input_raises():
    with pytest.raises(DriveILError, match="non-finite"):
        max_margin_weights(np.array([np.nan, 1.0]), np.zeros((1, 2)))
    with pytest.raises(DriveILError, match="mu_E"):
        max_margin_weights(np.ones(2), np.zeros((0, 2)))
    with pytest.raises(DriveILError, match="mu_E"):
        max_margin_weights(np.ones(2), np.zeros((1, 3)))
    with pytest.raises(DriveILError, match="bound"):
        max_margin_weights(np.ones(2), np.zeros((1, 2)), bound=0.0)


# -- mixture weights -----------------------------------------------------------------------------
def test_mixture_weights_recover_point_inside_hull():
    mus = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    lam, d = mixture_weights(mus, np.array([0.5, 0.5]))
    np.testing.assert_allclose(lam, [0.5, 0.25, 0.25], atol=1e-6)
    assert d < 1e-6
    assert lam.min() >= 0 and lam.sum() == pytest.approx(1.0)


def test_mixture_weights_outside_hull_projects_on_face():
    mus = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    lam, d = mixture_weights(mus, np.array([2.0, 2.0]))
    np.testing.assert_allclose(lam, [0.0, 0.5, 0.5], atol=1e-6)
    assert d == pytest.approx(2**0.5, rel=1e-6)


def test_mixture_weights_failure_raises():
    rng = np.random.default_rng(4)
    with pytest.raises(DriveILError, match="NNLS\\) failed"):
        mixture_weights(rng.normal(size=(6, 11)), rng.normal(size=11), maxiter=1)


# -- feature expectations ------------------------------------------------------------------------
def test_feature_expectations_discounted_mean():
    f1 = np.zeros((3, N_FEATURES))
    f1[:, 2] = 1.0  # speed 1 for three steps
    f2 = np.zeros((1, N_FEATURES))
    f2[0, 0] = 1.0  # crash at the first step
    np.testing.assert_allclose(discounted_sum(f1, 0.5)[2], 1 + 0.5 + 0.25)
    cols = feature_columns(["collision", "speed"])
    mu = feature_expectations([f1, f2], 0.5, cols, np.array([10.0, 1.0]))
    np.testing.assert_allclose(mu, [10.0 * 0.5, 1.75 / 2])


def test_feature_width_mismatch_raises():
    with pytest.raises(DriveILError, match=f"expected \\(T, {N_FEATURES}\\)"):
        feature_expectations([np.zeros((4, N_FEATURES - 2))], 0.99)
    demo = types.SimpleNamespace(features=np.zeros((4, 7)), seed=0, obs_type="features")
    with pytest.raises(DriveILError, match="features have shape"):
        train(ApprenticeshipConfig.fast(), Demos((demo,), preset="tiny"), seed=0)  # type: ignore[arg-type]


def test_feature_subset_validation():
    with pytest.raises(DriveILError, match="collision"):
        feature_columns(["speed", "right_lane"])
    with pytest.raises(DriveILError, match="unknown reward feature"):
        feature_columns(["collision", "warp_speed"])
    with pytest.raises(DriveILError, match="duplicate"):
        feature_columns(["collision", "speed", "speed"])
    with pytest.raises(DriveILError, match="variant"):
        ApprenticeshipConfig(variant="gradient").validate()  # type: ignore[arg-type]
    with pytest.raises(DriveILError, match="choose from mixture, best"):
        ApprenticeshipConfig(policy="worst").validate()  # type: ignore[arg-type]
    bad_planner = dataclasses.replace(ApprenticeshipConfig().planner, lookahead_steps=-1)
    with pytest.raises(DriveILError, match="lookahead_steps"):
        ApprenticeshipConfig(planner=bad_planner).validate()
    with pytest.raises(DriveILError, match="empty"):
        train(ApprenticeshipConfig.fast(), Demos(preset="tiny"), seed=0)


def test_full_weights_maps_subset_into_reward_features():
    cols = feature_columns(["collision", "speed"])
    w = full_weights(np.array([-3.0, 4.0]), cols, np.array([10.0, 1.0]), bound=1.0)
    expected = np.zeros(N_FEATURES)
    expected[FEATURE_INDEX["collision"]] = -0.6 * 10.0
    expected[FEATURE_INDEX["speed"]] = 0.8
    np.testing.assert_allclose(w, expected)


def test_feature_scales_parse_and_bad_input():
    """``--feature-scales`` parses with the command line's one NAME=VALUE parser; every bad
    value is refused, by the parser or by the config."""
    assert pairs("") == ()
    assert pairs(" collision=26, speed=0.5 ") == (("collision", 26.0), ("speed", 0.5))
    for bad in ("collision", "collision=", "collision=abc", "=2", "speed=inf", "speed=nan"):
        with pytest.raises(argparse.ArgumentTypeError):
            pairs(bad)
    with pytest.raises(DriveILError, match="positive"):
        ApprenticeshipConfig(feature_scales=pairs("collision=-1")).validate()
    with pytest.raises(DriveILError, match="twice"):
        ApprenticeshipConfig(feature_scales=pairs("collision=2,collision=3")).validate()
    cfg = ApprenticeshipConfig(feature_scales=pairs("collision=26"))
    cfg.validate()
    assert cfg.scales()[list(cfg.features).index("collision")] == 26.0
    with pytest.raises(DriveILError, match="not in use"):
        ApprenticeshipConfig(feature_scales=(("on_road", 2.0),)).validate()
    with pytest.raises(DriveILError, match="finite"):
        ApprenticeshipConfig(feature_scales=(("collision", float("nan")),)).validate()


def test_defaults_are_the_validated_settings():
    """Projection, collision scaled by 26, 12 rollouts per mu estimate, at most 12 policies,
    the per-step mixture saved (``reports/apprenticeship-fast-collision26-12``); the bench
    pairs no more rollouts than demonstrations."""
    cfg = ApprenticeshipConfig()
    assert (cfg.variant, cfg.iterations, cfg.episodes, cfg.policy) == (
        "projection", 12, 12, "mixture"
    )  # fmt: skip
    assert cfg.feature_scales == (("collision", 26.0),)
    assert for_budget(cfg, 4).episodes == 4 and for_budget(cfg, 50).episodes == 12


def test_cli_bad_feature_scale_fails_before_any_rollout(tmp_path, monkeypatch, capsys):
    from drive_il.cli import main
    from drive_il.data import rollout

    def no_rollouts(*a, **k):
        raise AssertionError("collected before validating the configuration")

    monkeypatch.setattr(rollout, "collect", no_rollouts)
    out = tmp_path / "m.pt"
    argv = ["train", "apprenticeship", "--expert", "fast", "--episodes", "2", "--preset", "tiny",
            "--feature-scales", "lane_width=2", "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    assert "not in use" in capsys.readouterr().err
    assert not out.exists()


def test_rollout_seeds_paired_then_fresh_and_never_eval_range():
    seeds = rollout_seeds([5, 6, 5], 4, seed=0)
    assert seeds[:2] == [5, 6] and len(seeds) == 4 and len(set(seeds)) == 4
    assert max(seeds) < 1_000_000
    with pytest.raises(DriveILError, match="evaluation range"):
        rollout_seeds([1_000_001], 4, seed=0)


# -- policies and checkpoints --------------------------------------------------------------------
def _result(default: str = "mixture") -> Result:
    cfg = dataclasses.replace(ApprenticeshipConfig.fast(), policy=default)
    cols = feature_columns(cfg.features)
    recs = []
    for i, w in enumerate(np.eye(len(cols))[:3]):
        pw = full_weights(w, cols, cfg.scales())
        recs.append(
            IterationRecord(
                index=i, w=list(w), planner_w=list(pw), margin=float("nan"),
                mu=[float(i)] * len(cols), distance=3.0 - i, rel_distance=0.1 * (3 - i),
                margin_after=1.0, hull_distance=1.0, crash_rate=0.0, mean_return=1.0,
                wall_time_s=0.1,
            )
        )  # fmt: skip
    best = int(np.argmin([r.distance for r in recs]))
    lambdas = np.array([0.0, 0.25, 0.75])
    app = Apprentice(np.array([r.planner_w for r in recs]), lambdas, best, cfg.planner)
    model = {**app.model(), "policy": default, "mu_expert": [1.0] * len(cols),
             "mixture_mu": [1.0] * len(cols), "rollout_seeds": [1, 2]}  # fmt: skip
    return Result(
        algo="apprenticeship", policy=app.policy(default), config=cfg, model=model,
        train_time_s=1.0, demos=2, records=[dataclasses.asdict(r) for r in recs],
    )  # fmt: skip


def test_checkpoint_round_trip_weights_only(tmp_path):
    import torch

    res = _result()
    path = res.save(tmp_path / "app.pt")
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["kind"] == "apprenticeship"
    pol = policy_from_checkpoint(ckpt, name="m")
    assert isinstance(pol, PlannerMixture) and pol.name == "m"
    # The zero-weight component is dropped; the others keep their relative weights.
    np.testing.assert_allclose(pol.lambdas, [0.25, 0.75])
    want = [res.records[1]["planner_w"], res.records[2]["planner_w"]]
    np.testing.assert_allclose(pol.weights, want)
    best = load_model(_result("best").save(tmp_path / "b.pt"))
    assert isinstance(best, TTCPlanner)
    np.testing.assert_allclose(best.reward.w, res.records[2]["planner_w"])
    from drive_il.policies import load_policy as load_any

    assert isinstance(load_any(str(path)), PlannerMixture)
    with pytest.raises(DriveILError, match="choose from mixture, best"):
        load_policy({**res.model, "policy": "worst"}, "c")


def test_episode_mixture_is_the_mixture_policys_components_as_planners():
    app = Apprentice.from_model(_result().model)
    comps = app.episode_mixture("app")
    mix = app.mixture_policy()
    assert [lam for lam, _ in comps] == pytest.approx(list(mix.lambdas))  # zero weight dropped
    assert all(isinstance(p, TTCPlanner) for _, p in comps)
    np.testing.assert_allclose([p.reward.w for _, p in comps], mix.weights)
    assert [p.name for _, p in comps] == ["app-component0", "app-component1"]


def test_corrupt_checkpoint_raises():
    model = dict(_result().model)
    del model["rewards"]
    with pytest.raises(DriveILError, match="corrupt apprenticeship"):
        policy_from_checkpoint({"kind": "apprenticeship", "model": model}, "m")
    model = dict(_result().model)
    model["rewards"] = [dict(r) for r in model["rewards"]]
    model["rewards"][0]["features"] = model["rewards"][0]["features"][:-1]
    with pytest.raises(DriveILError, match="other reward features"):
        policy_from_checkpoint({"kind": "apprenticeship", "model": model}, "m")


def test_mixture_policy_validates_weights():
    with pytest.raises(DriveILError, match="do not match"):
        PlannerMixture(np.zeros((2, N_FEATURES)), np.ones(3), ApprenticeshipConfig().planner)
    with pytest.raises(DriveILError, match="invalid weights"):
        PlannerMixture(np.zeros((1, N_FEATURES)), -np.ones(1), ApprenticeshipConfig().planner)


def test_cli_unknown_style_raises(tmp_path, capsys):
    from drive_il.cli import main

    out = tmp_path / "m.pt"
    argv = ["train", "apprenticeship", "--expert", "no_such_style", "--episodes", "2",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 2
    assert "unknown expert" in capsys.readouterr().err
    assert not out.exists()
