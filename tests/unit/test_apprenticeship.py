"""Apprenticeship learning: the closed-form math against hand-computed cases, input checks."""

from __future__ import annotations

import argparse
import types

import numpy as np
import pytest

from drive_il.algos.apprenticeship import (
    ApprenticeshipConfig,
    ApprenticeshipResult,
    IterationRecord,
    MixturePolicy,
    discounted_sum,
    feature_columns,
    feature_expectations,
    full_weights,
    max_margin_weights,
    mixture_weights,
    parse_feature_scales,
    policy_from_checkpoint,
    projection_step,
    rollout_seeds,
    train,
)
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
    demo = types.SimpleNamespace(features=np.zeros((4, 7)), seed=0)
    with pytest.raises(DriveILError, match="features have shape"):
        train(ApprenticeshipConfig.fast(), [demo], seed=0)  # type: ignore[list-item]


def test_feature_subset_validation():
    with pytest.raises(DriveILError, match="collision"):
        feature_columns(["speed", "right_lane"])
    with pytest.raises(DriveILError, match="unknown reward feature"):
        feature_columns(["collision", "warp_speed"])
    with pytest.raises(DriveILError, match="duplicate"):
        feature_columns(["collision", "speed", "speed"])
    with pytest.raises(DriveILError, match="variant"):
        ApprenticeshipConfig(variant="gradient").validate()
    with pytest.raises(DriveILError, match="preset"):
        ApprenticeshipConfig(preset="nope").validate()
    with pytest.raises(DriveILError, match="empty"):
        train(ApprenticeshipConfig.fast(), [], seed=0)


def test_full_weights_maps_subset_into_reward_features():
    cols = feature_columns(["collision", "speed"])
    w = full_weights(np.array([-3.0, 4.0]), cols, np.array([10.0, 1.0]), bound=1.0)
    expected = np.zeros(N_FEATURES)
    expected[FEATURE_INDEX["collision"]] = -0.6 * 10.0
    expected[FEATURE_INDEX["speed"]] = 0.8
    np.testing.assert_allclose(w, expected)


def test_parse_feature_scales_and_bad_input():
    assert parse_feature_scales("") == ()
    assert parse_feature_scales(" collision=26, speed=0.5 ") == (
        ("collision", 26.0),
        ("speed", 0.5),
    )
    for bad in ("collision", "collision=", "collision=abc", "collision=-1", "=2", "speed=inf"):
        with pytest.raises(DriveILError, match="bad feature scale"):
            parse_feature_scales(bad)
    with pytest.raises(DriveILError, match="twice"):
        ApprenticeshipConfig(
            feature_scales=parse_feature_scales("collision=2,collision=3")
        ).validate()
    cfg = ApprenticeshipConfig(feature_scales=parse_feature_scales("collision=26"))
    cfg.validate()
    assert cfg.scales()[list(cfg.features).index("collision")] == 26.0
    with pytest.raises(DriveILError, match="not in use"):
        ApprenticeshipConfig(feature_scales=(("on_road", 2.0),)).validate()


def test_cli_bad_feature_scale_fails_before_any_rollout(tmp_path, monkeypatch):
    from drive_il.algos import apprenticeship as ap
    from drive_il.data import rollout

    def no_rollouts(*a, **k):
        raise AssertionError("collected before validating the configuration")

    monkeypatch.setattr(rollout, "collect", no_rollouts)
    p = argparse.ArgumentParser()
    ap.add_arguments(p)
    args = p.parse_args(["--feature-scales", "lane_width=2", "--out", str(tmp_path / "m.pt")])
    with pytest.raises(DriveILError, match="not in use"):
        ap.run(args)
    assert not (tmp_path / "m.pt").exists()


def test_rollout_seeds_paired_then_fresh_and_never_eval_range():
    demos = [types.SimpleNamespace(seed=s) for s in (5, 6, 5)]
    cfg = ApprenticeshipConfig(episodes=4)
    seeds = rollout_seeds(cfg, demos, seed=0)  # type: ignore[arg-type]
    assert seeds[:2] == [5, 6] and len(seeds) == 4 and len(set(seeds)) == 4
    assert max(seeds) < 1_000_000
    with pytest.raises(DriveILError, match="evaluation range"):
        rollout_seeds(cfg, [types.SimpleNamespace(seed=1_000_001)], seed=0)  # type: ignore[list-item]


# -- policies and checkpoints --------------------------------------------------------------------
def _result(default: str = "mixture") -> ApprenticeshipResult:
    cfg = ApprenticeshipConfig.fast()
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
    return ApprenticeshipResult(
        config=cfg, mu_expert=np.ones(len(cols)), records=recs, stop_reason="iteration cap",
        lambdas=np.array([0.0, 0.25, 0.75]), mixture_distance=0.5, rollout_seeds=[1, 2],
        n_demos=2, wall_time_s=1.0, seed=0, mixture_mu=np.ones(len(cols)),
        default_policy=default,
    )  # fmt: skip


def test_checkpoint_round_trip_weights_only(tmp_path):
    import torch

    res = _result()
    path = res.save(tmp_path / "app.pt")
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["kind"] == "apprenticeship"
    pol = policy_from_checkpoint(ckpt, name="m")
    assert isinstance(pol, MixturePolicy) and pol.name == "m"
    # The zero-weight component is dropped; the others keep their relative weights.
    np.testing.assert_allclose(pol.lambdas, [0.25, 0.75])
    np.testing.assert_allclose(pol.weights, [res.records[1].planner_w, res.records[2].planner_w])
    best = policy_from_checkpoint(torch.load(res.save(tmp_path / "b.pt", policy="best")))
    assert isinstance(best, TTCPlanner)
    np.testing.assert_allclose(best.reward.w, res.records[2].planner_w)
    from drive_il.policies import load_policy

    assert isinstance(load_policy(str(path)), MixturePolicy)
    with pytest.raises(DriveILError, match="mixture or best"):
        res.save(tmp_path / "c.pt", policy="worst")


def test_episode_mixture_is_the_mixture_policys_components_as_planners():
    res = _result()
    comps = res.episode_mixture("app")
    mix = res.mixture_policy()
    assert [lam for lam, _ in comps] == pytest.approx(list(mix.lambdas))  # zero weight dropped
    assert all(isinstance(p, TTCPlanner) for _, p in comps)
    np.testing.assert_allclose([p.reward.w for _, p in comps], mix.weights)
    assert [p.name for _, p in comps] == ["app-component0", "app-component1"]


def test_corrupt_checkpoint_raises():
    ckpt = _result().payload()
    del ckpt["records"]
    with pytest.raises(DriveILError, match="corrupt apprenticeship checkpoint"):
        policy_from_checkpoint(ckpt)
    ckpt = _result().payload()
    ckpt["reward_features"] = ckpt["reward_features"][:-1]
    with pytest.raises(DriveILError, match="other reward features"):
        policy_from_checkpoint(ckpt)


def test_mixture_policy_validates_weights():
    with pytest.raises(DriveILError, match="do not match"):
        MixturePolicy(np.zeros((2, N_FEATURES)), np.ones(3), ApprenticeshipConfig().planner)
    with pytest.raises(DriveILError, match="invalid weights"):
        MixturePolicy(np.zeros((1, N_FEATURES)), -np.ones(1), ApprenticeshipConfig().planner)


def test_cli_unknown_style_raises(tmp_path):
    from drive_il.algos.apprenticeship import add_arguments, run

    p = argparse.ArgumentParser()
    add_arguments(p)
    args = p.parse_args(["--expert", "no_such_style", "--out", str(tmp_path / "m.pt")])
    with pytest.raises(DriveILError, match="unknown expert"):
        run(args)
    # Shared flags already on the caller's parser are not added twice.
    q = argparse.ArgumentParser()
    q.add_argument("--quiet", action="store_true")
    add_arguments(q)
