"""Demonstration sufficiency's pieces without the simulator: the stopping rule on a constructed
VaR sequence, the likelihood data of demonstrations added one at a time, warm-started chains
and the config's bad values."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drive_il.algos.reward import birl, sufficiency
from drive_il.algos.reward.mcmc import metropolis_hastings
from drive_il.algos.reward.model import subset_scales
from drive_il.algos.reward.posterior import SamplerConfig, run_sampler
from drive_il.errors import DriveILError
from drive_il.planners.config import PlannerConfig


def _assess(vars_: list[float]):
    calls: list[int] = []

    def assess(n: int) -> dict:
        calls.append(n)
        return {"demos": n, "nevd_var": vars_[n - 1]}

    return assess, calls


def test_the_loop_stops_at_the_first_var_below_the_threshold():
    assess, calls = _assess([0.4, 0.2, 0.049, 0.01, 0.0])
    records, reason = sufficiency.stop_loop(assess, 1, 5, 0.05)
    assert reason == "threshold" and calls == [1, 2, 3]
    assert [r["demos"] for r in records] == [1, 2, 3]
    assert [r["sufficient"] for r in records] == [False, False, True]
    # exactly at the threshold is not below it; NaN never is
    assess, calls = _assess([0.05, float("nan"), 0.3])
    records, reason = sufficiency.stop_loop(assess, 1, 3, 0.05)
    assert reason == "max_demos" and calls == [1, 2, 3]
    assert not any(r["sufficient"] for r in records)
    # the first check comes after initial_demos
    assess, calls = _assess([0.0, 0.0, 0.3, 0.01])
    records, reason = sufficiency.stop_loop(assess, 3, 4, 0.05)
    assert calls == [3, 4] and reason == "threshold" and records[-1]["demos"] == 4


def test_stacked_likelihood_data_gives_the_stacked_action_values(synthetic_grid):
    planner = PlannerConfig(gamma=0.9, lookahead_steps=3)
    cols, sc = subset_scales(birl.STYLE_FEATURES, (("collision", 10.0),))
    parts = [
        birl.boltzmann_data(synthetic_grid(n, seed=s), cols, sc, planner, "lookahead")
        for n, s in ((2, 0), (3, 1))
    ]
    both = parts[0].concat(parts[1])
    assert both.n_states == 5
    w = np.random.default_rng(2).standard_normal((3, len(cols)))
    want = np.concatenate([birl.q_values(p, w) for p in parts], axis=1)
    np.testing.assert_allclose(birl.q_values(both, w), want, rtol=1e-6)
    ll = birl.boltzmann_log_likelihood(both, 2.0)(w)
    np.testing.assert_allclose(
        ll, sum(birl.boltzmann_log_likelihood(p, 2.0)(w) for p in parts), rtol=1e-6
    )
    grid_only = birl.boltzmann_data(synthetic_grid(2, 0), cols, sc, planner, "grid")
    with pytest.raises(DriveILError, match="cannot join likelihood data"):
        parts[0].concat(grid_only)


def test_warm_started_chains_continue_where_the_earlier_ones_ended(rng):
    """A warm start begins at the earlier chains' final states with their adapted steps and,
    for the adaptive proposal, keeps their learned covariance (no re-estimation)."""
    target = np.array([0.6, 0.8, 0.0])

    def log_density(w: np.ndarray) -> np.ndarray:
        return 20.0 * (w @ target)

    cfg = SamplerConfig(chains=2, samples=400, burn_in=200, proposal="adaptive")
    first = run_sampler(log_density, 3, cfg, rng, False, "t")
    assert first.chol is not None and first.last_state is not None
    assert first.last_state.shape == (2, 3)
    np.testing.assert_allclose(
        first.samples[:, -1], first.last_state / np.linalg.norm(first.last_state, axis=1)[:, None]
    )
    still = dataclasses.replace(cfg, samples=3, burn_in=0, adapt=False)
    tiny = dataclasses.replace(first, step=np.full(2, 1e-9))
    again = run_sampler(log_density, 3, still, rng, False, "t", warm=tiny)
    np.testing.assert_allclose(again.samples[:, 0], first.samples[:, -1], atol=1e-6)
    warm = run_sampler(log_density, 3, dataclasses.replace(cfg, samples=300, burn_in=100), rng,
                       False, "t", warm=first)  # fmt: skip
    np.testing.assert_array_equal(warm.chol, first.chol)  # carried, not re-learned
    assert np.isfinite(warm.samples).all()
    with pytest.raises(DriveILError, match="init_chol"):
        metropolis_hastings(
            log_density, np.eye(2, 3), iterations=3, burn_in=0, rng=rng, init_chol=np.eye(3)
        )
    with pytest.raises(DriveILError, match="init_step"):
        metropolis_hastings(
            log_density, np.eye(2, 3), iterations=3, burn_in=0, rng=rng, init_step=np.zeros(2)
        )


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"threshold": 0.0}, "threshold must lie in (0, 1)"),
        ({"threshold": 1.0}, "threshold must lie in (0, 1)"),
        ({"threshold": float("nan")}, "threshold must be finite"),
        ({"alpha": 1.0}, "alpha must lie in (0, 1)"),
        ({"alpha": 0.0}, "alpha must lie in (0, 1)"),
        ({"delta": 1.5}, "delta must lie in (0, 1)"),
        ({"max_demos": 0}, "max_demos must be >= 1"),
        ({"initial_demos": 0}, "initial_demos must lie in 1 .. max_demos"),
        ({"initial_demos": 21}, "initial_demos must lie in 1 .. max_demos"),
        ({"rollouts": 0}, "rollouts must be >= 1"),
        ({"warm_samples": 0}, "warm_samples must be >= 1"),
        ({"warm_burn_in": 2000}, "warm_burn_in must lie in 0 .. warm_samples - 1"),
        ({"warm_burn_in": -1}, "warm_burn_in must lie in 0 .. warm_samples - 1"),
        ({"reference": "expert"}, "unknown reference 'expert'"),
        ({"reference_samples": 0}, "reference_samples must be >= 1"),
    ],
)
def test_bad_config_values_are_one_line_errors(changes, needle):
    cfg = dataclasses.replace(sufficiency.SufficiencyConfig(), **changes)
    with pytest.raises(DriveILError, match=None) as e:
        cfg.validate()
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_default_and_fast_configs_validate_and_the_budget_sizes_the_loop():
    sufficiency.SufficiencyConfig().validate()
    fast = sufficiency.SufficiencyConfig.fast()
    fast.validate()
    assert fast.birl.policy == "map" and sufficiency.SufficiencyConfig().birl.policy == "map"
    sized = sufficiency.for_budget(dataclasses.replace(fast, initial_demos=2), 1)
    assert sized.max_demos == 1 and sized.initial_demos == 1
    sized.validate()
    bad = dataclasses.replace(fast, birl=dataclasses.replace(fast.birl, random_episodes=0))
    with pytest.raises(DriveILError, match="random_episodes must be >= 1"):
        bad.validate()


@pytest.fixture(scope="module")
def script(load_script):
    return load_script("bayes_sufficiency")


def _run(seed: int, used: int, short: float, fixed: float | None) -> dict:
    run = {
        "seed": seed,
        "demos_used": used,
        "stop_reason": "threshold",
        "records": [{"demos": used, "nevd_var": 0.01}],
        "stopped": {"shortfall": short, "normalized": 1 - short, "crash_rate": 0.0},
    }
    if fixed is not None:
        run["fixed"] = {"shortfall": fixed, "normalized": 1 - fixed, "crash_rate": 0.05}
    return run


def test_sufficiency_script_summary_counts_runs_within_the_target(script):
    assert script.shortfall(20.0, 10.0, 30.0) == pytest.approx(0.5)
    runs = [_run(0, 3, 0.01, 0.0), _run(1, 5, 0.08, 0.02), _run(2, 1, 0.05, 0.06)]
    s = script.summarize(runs, 20)
    assert s["demos_used"] == [3, 5, 1] and s["demos_used_mean"] == pytest.approx(3.0)
    assert s["within_target"] == 2 and s["fixed_within_target"] == 2  # 0.05 counts as within
    assert s["shortfall_mean"] == pytest.approx(0.14 / 3) and s["fewer_demos_than_fixed"]
    refs = {"episodes": 5, "first_seed": 3_500_000, "expert_return": 26.0, "random_return": 8.0}
    cfg = {
        "threshold": 0.05,
        "alpha": 0.95,
        "paired": True,
        "rollouts": 10,
        "birl": {"policy": "map"},
    }
    text = script.summary_markdown(runs, s, refs, cfg)
    assert text.count("\n| ") == 4 and "2 of 3" in text  # header + 3 runs
    assert script.summarize([_run(0, 20, 0.0, None)], 20)["fewer_demos_than_fixed"] is False


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--threshold", "1.5"], "threshold must lie in (0, 1)"),
        (["--max-demos", "0"], "max_demos must be >= 1"),
        (["--seeds", "0", "0"], "repeats a seed"),
        (["--seeds", "99999"], "training seed 99999 is out of range"),
        (["--eval-seed", "0"], "evaluation"),
        (["--fixed-budget", "30"], "--fixed-budget must lie in 0 .. --max-demos"),
        (["--demos", "zero=/x"], "--demos must be SEED=PATH"),
        (["--fixed-model", "0=/no/such.pt"], "does not exist"),
        (["--demos", "0=/no/such/dir"], "does not exist"),
    ],
)
def test_sufficiency_script_bad_input_is_one_line_before_any_work(
    script, argv, needle, tmp_path, capsys
):
    from drive_il.cli.common import exit_code

    out = tmp_path / "out"
    code = exit_code(lambda: script.main([*argv, "--out", str(out)]), "bayes_sufficiency")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and needle in err[0], err
    assert not out.exists()


def test_optimal_reference_evd_by_hand(monkeypatch):
    """Each sample's EVD against its own planner's feature expectations, normalized by that
    planner's margin over random: w_j . (mu_j - mu_pi) / w_j . (mu_j - mu_random)."""
    from drive_il.algos.reward import planner_policy as pp
    from drive_il.algos.reward.posterior import RewardPosterior

    samples = np.array([[-1.0, 0.0], [0.0, 1.0], [-0.6, 0.8]])
    post = RewardPosterior(
        features=("collision", "speed"),
        scales=np.ones(2),
        samples=samples,
        log_post=np.zeros(3),
        mu_demo=np.array([0.0, 2.0]),
        value_gamma=1.0,
        mu_random=np.array([-1.0, 0.0]),
    )
    mus = {(-1.0, 0.0): [0.0, 1.0], (0.0, 1.0): [-0.5, 3.0], (-0.6, 0.8): [0.0, 2.0]}
    seen: list[list[int]] = []

    def fake_policy(weights, cfg, name):
        return tuple(float(x) for x in np.asarray(weights)[post.columns])

    def fake_mu(policy, preset, seeds, gamma, columns, scales, **kw):
        seen.append(list(seeds))
        return np.array(mus[policy]), []

    monkeypatch.setattr(pp, "planner_policy", fake_policy)
    monkeypatch.setattr(pp, "rollout_mu", fake_mu)
    mu_pi, mu_r = np.array([0.0, 1.0]), np.array([-1.0, 0.0])
    b = birl.BIRLConfig.fast()
    nevd, evd, steps = sufficiency.optimal_reference_evd(post, mu_pi, mu_r, b, [7, 8], "tiny", 3)
    # sample 0 drives like pi (EVD 0); sample 1: (3 - 1) / 3; sample 2: 0.8 / (-0.6 + 1.6)
    np.testing.assert_allclose(evd, [0.0, 2.0, 0.8])
    np.testing.assert_allclose(nevd, [0.0, 2.0 / 3.0, 0.8 / 1.0], atol=1e-12)
    assert seen == [[7, 8]] * 3 and steps == 0
    two, _, _ = sufficiency.optimal_reference_evd(post, mu_pi, mu_r, b, [7], "tiny", 2)
    assert len(two) == 2  # spread: the first and the last sample
    with pytest.raises(DriveILError, match="random policy"):
        sufficiency.optimal_reference_evd(post, mu_pi, None, b, [7], "tiny", 2)
