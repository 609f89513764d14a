"""Pure helpers of the benchmark scripts (the scripts themselves run in their own reports)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats


@pytest.fixture(scope="module")
def realizability(load_script):
    return load_script("bench_realizability")


@pytest.fixture(scope="module")
def bench_ope(load_script):
    return load_script("bench_ope")


@pytest.fixture(scope="module")
def bench_apprenticeship(load_script):
    return load_script("bench_apprenticeship")


def _episode(make_trajectory, lane: int, steps: int, crashed: bool, speed: float):
    from drive_il.data.rollout import Episode
    from drive_il.spaces import FEATURE_INDEX, N_FEATURES

    f = np.zeros((steps, N_FEATURES))
    f[:, FEATURE_INDEX[("lane_leftmost", "lane_middle", "lane_rightmost")[lane]]] = 1.0
    f[0, FEATURE_INDEX["lane_change"]] = 1.0
    f[:, FEATURE_INDEX["speed"]] = speed / 30
    tr = make_trajectory(
        np.zeros((steps + 1, 3)), features=f, terminated=crashed, truncated=not crashed
    )
    stats = {"return": float(steps), "crashed": crashed, "mean_speed": speed}
    return Episode(tr, stats)


def test_episode_mixture_figures_are_the_lambda_weighted_expectation(
    bench_apprenticeship, make_trajectory
):
    from drive_il.algos.reward.apprenticeship import ApprenticeshipConfig

    cfg = ApprenticeshipConfig()
    a = _episode(make_trajectory, 0, 10, False, 20.0)
    b = _episode(make_trajectory, 2, 4, True, 30.0)
    # weights (2, 1) are the expectation over a draw that picks a twice as often as b
    weighted = bench_apprenticeship.behaviour([a, b], cfg, weights=np.array([2.0, 1.0]))
    repeated = bench_apprenticeship.behaviour([a, a, b], cfg)
    for key in ("return", "crash_rate", "mean_speed", "lane_change_rate", "share_leftmost",
                "share_rightmost"):  # fmt: skip
        assert weighted[key] == pytest.approx(repeated[key], rel=1e-12), key
    np.testing.assert_allclose(weighted["mu"], repeated["mu"], rtol=1e-12)
    assert weighted["crash_rate"] == pytest.approx(1 / 3)
    assert weighted["share_leftmost"] == pytest.approx(20 / 24)  # steps pooled: 2*10 of 2*10+4


def test_regret_is_zero_on_equivalent_actions_that_accuracy_counts_as_errors(realizability):
    q = np.array([[1.0, 2.0, 2.0, 0.0, -3.0], [0.5, 0.5, 0.5, 2.0, 0.5]])
    expert = np.array([1, 3])
    s = realizability.scores(q, expert, np.array([2, 1]))
    assert s["accuracy"] == 0.0
    assert s["regret"] == pytest.approx((0.0 + 1.5) / 2)
    assert s["costly"] == pytest.approx(0.5)
    assert realizability.scores(q, expert, expert) == {
        "accuracy": 1.0,
        "regret": 0.0,
        "costly": 0.0,
    }


def test_folds_partition_the_episodes_reproducibly(realizability):
    f = realizability.folds(23, 5, seed=3)
    assert sorted(np.concatenate(f).tolist()) == list(range(23))
    assert [len(x) for x in f] == [5, 5, 5, 4, 4]
    assert all((a == b).all() for a, b in zip(f, realizability.folds(23, 5, seed=3)))


def test_repeated_log_metrics_count_coverage_over_logs(bench_ope):
    est = pd.DataFrame(
        {
            "log": [0, 0, 1, 1],
            "policy": ["a", "b", "a", "b"],
            "estimator": ["wpdis"] * 4,
            "ci_covers_truth": [True, False, True, True],
            "ess_over_n": [0.5, 0.01, 0.4, 0.02],
            "rel_error": [0.02, 0.5, 0.04, 0.3],
        }
    )
    ranks = pd.DataFrame({"estimator": ["wpdis", "wpdis"], "spearman": [1.0, 0.5], "log": [0, 1]})
    r = bench_ope.repeated_log_metrics(est, ranks).iloc[0]
    assert r["logs"] == 2
    assert r["coverage"] == pytest.approx(0.75)
    assert r["reliable_pairs"] == 2
    assert r["coverage_reliable"] == 1.0
    assert r["max_rel_error_reliable"] == pytest.approx(0.04)
    assert (r["spearman_mean"], r["spearman_min"]) == (0.75, 0.5)


def test_per_target_over_logs_averages_each_estimator_over_the_logs(bench_ope):
    est = pd.DataFrame(
        {
            "log": [0, 0, 1, 1, 0, 1],
            "policy": ["a", "a", "a", "a", "b", "b"],
            "estimator": ["dr", "pdis", "dr", "pdis", "dr", "dr"],
            "value": [1.0, 5.0, 3.0, 7.0, 10.0, 10.0],
            "truth": [2.0] * 4 + [9.0] * 2,
            "ess_over_n": [0.2, 0.2, 0.4, 0.4, 0.1, 0.3],
        }
    )
    t = bench_ope.per_target_over_logs(est, ("pdis", "wpdis", "dr")).set_index("policy")
    assert list(t.columns) == ["truth", "ess_over_n", "pdis_mean", "pdis_std", "dr_mean", "dr_std"]
    assert t.loc["a", "dr_mean"] == 2.0 and t.loc["a", "dr_std"] == pytest.approx(np.sqrt(2))
    assert (t.loc["a", "pdis_mean"], t.loc["a", "truth"]) == (6.0, 2.0)
    assert t.loc["a", "ess_over_n"] == pytest.approx(0.3)
    assert (t.loc["b", "dr_std"], t.loc["b", "truth"]) == (0.0, 9.0)
    assert np.isnan(t.loc["b", "pdis_mean"])  # not estimated for b


def test_truth_rank_ceiling_tracks_how_far_apart_the_targets_are(bench_ope):
    truth = pd.DataFrame({"truth": [1.0, 2.0, 3.0, 4.0, 5.0], "truth_se": [0.01] * 5})
    assert bench_ope.truth_rank_ceiling(truth) == pytest.approx((1.0, 1.0, 1.0))  # SE << gaps
    # Two targets 0.1 apart with SE 1: their order is a coin flip, the others stay put. Swapping
    # one adjacent pair of 5 costs 6 * 2 / (5 * 24) = 0.1 of Spearman.
    tied = truth.assign(truth=[1.0, 2.0, 3.0, 10.0, 10.1], truth_se=[0.01, 0.01, 0.01, 1.0, 1.0])
    mean, lo, hi = bench_ope.truth_rank_ceiling(tied, draws=4000)
    assert (lo, hi) == pytest.approx((0.9, 1.0))
    p_swap = 1 - stats.norm.cdf(0.1 / np.sqrt(2))  # P(noise reverses a 0.1 gap, SE 1 each)
    assert mean == pytest.approx(1 - 0.1 * p_swap, abs=0.01)
    assert bench_ope.truth_rank_ceiling(tied, draws=4000) == (mean, lo, hi)  # seeded


def test_exit_code_turns_bad_input_into_one_line_and_code_2(capsys):
    from drive_il.cli import exit_code
    from drive_il.errors import DriveILError

    def bad() -> int:
        raise DriveILError("unknown expert 'nope'")

    assert exit_code(bad, "bench_x") == 2
    assert capsys.readouterr().err == "bench_x: error: unknown expert 'nope'\n"
    assert exit_code(lambda: None) == 0
    assert exit_code(lambda: 3) == 3


def test_script_bad_input_exits_2_without_traceback(realizability, capsys):
    from drive_il.cli import exit_code

    assert exit_code(lambda: realizability.main(["--episodes", "1", "--folds", "2"])) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1


@pytest.mark.parametrize(
    ("flags", "match"),
    [
        (["--variants", "projection, nope"], "unknown variant 'nope'"),
        (["--styles", " , "], "--styles and --variants each need one or more names"),
        (["--styles", "fast, nope"], "nope"),
    ],
)
def test_bench_apprenticeship_checks_its_lists_before_writing(
    bench_apprenticeship, capsys, tmp_path, flags, match
):
    from drive_il.cli import exit_code

    out = tmp_path / "out"
    argv = ["--preset", "tiny", "--out", str(out), *flags]
    assert exit_code(lambda: bench_apprenticeship.main(argv)) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err and err.count("\n") == 1
    assert not out.exists()


@pytest.fixture(scope="module")
def diagnose_crashes(load_script):
    return load_script("diagnose_crashes")


def test_target_lane_view_reads_the_lane_an_action_leads_into(diagnose_crashes):
    from drive_il.spaces import OBS_DIM, OBS_LANE_FIELDS, OBS_STATE_DIM

    obs = np.zeros(OBS_DIM)
    left = OBS_STATE_DIM + OBS_LANE_FIELDS  # the current lane's block comes first
    obs[left : left + 7] = [1, 1, 0.5, 0.0, 1, 0.02, -0.1]  # a follower 2 m behind
    obs[9] = 0.3  # ttc_risk_left
    view = diagnose_crashes.target_lane_view(obs, 0)
    assert view == {"target_lane_exists": True, "alongside_in_view": True, "target_ttc_risk": 0.3}
    obs[left + 5] = 0.2  # 20 m behind: not alongside
    assert not diagnose_crashes.target_lane_view(obs, 0)["alongside_in_view"]
    right = diagnose_crashes.target_lane_view(obs, 2)  # no right lane in this observation
    assert right == {
        "target_lane_exists": False,
        "alongside_in_view": False,
        "target_ttc_risk": None,
    }
    assert diagnose_crashes.target_lane_view(obs, 1)["target_lane_exists"] is None  # IDLE
    assert diagnose_crashes.target_lane_view(np.zeros(8), 0)["alongside_in_view"] is None


def test_crash_summary_counts_per_step_and_last_actions(diagnose_crashes):
    rows = []
    for seed, (a, avoid, along) in enumerate([("LANE_LEFT", True, True), ("SLOWER", False, None)]):
        rows.append(
            {
                "seed": seed,
                "k": 1,
                "action": a,
                "regret": 6.0 if avoid else 0.5,
                "expert_crashes_from_here": not avoid,
                "target_lane_exists": None if along is None else True,
                "alongside_in_view": along,
            }
        )
        rows.append(
            {
                "seed": seed,
                "k": 2,
                "action": "IDLE",
                "regret": 0.0,
                "expert_crashes_from_here": False,
                "target_lane_exists": None,
                "alongside_in_view": None,
            }
        )
    text = diagnose_crashes.summarize(pd.DataFrame(rows), episodes=10, crashes=2)
    assert text.startswith("2 crashes in 10 episodes (20.0%)")
    k1 = next(line for line in text.splitlines() if line.startswith("|   1 |"))
    assert [float(x) for x in k1.strip("|").split("|")] == [1, 2, 3.25, 0.5, 0.5]
    assert "Last actions: LANE_LEFT 1, SLOWER 1." in text
    assert "Of the 1 last actions that are lane changes, 1 lead into a lane" in text
    assert diagnose_crashes.summarize(pd.DataFrame(), episodes=5, crashes=0).startswith("0 crashes")


@pytest.mark.parametrize(
    ("flags", "match"),
    [
        (["--policy", "nope.pt"], "nope.pt"),
        (["--policy", "random", "--lookback", "0"], "--lookback must be >= 1"),
        (["--policy", "random", "--expert", "nope"], "nope"),
    ],
)
def test_diagnose_crashes_bad_input_exits_2_before_writing(
    diagnose_crashes, capsys, tmp_path, flags, match
):
    from drive_il.cli import exit_code

    out = tmp_path / "out"
    assert exit_code(lambda: diagnose_crashes.main([*flags, "--out", str(out)])) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err and err.count("\n") == 1
    assert not out.exists()


@pytest.fixture(scope="module")
def compounding(load_script):
    return load_script("compounding")


def _steps(learner: str, slope: float, rng, seeds=(0, 1, 2), episodes=30, horizon=40):
    """Episodes whose per-step disagreement is Bernoulli(0.1 + slope * t)."""
    rows = []
    for s in seeds:
        for e in range(episodes):
            for t in range(1, horizon + 1):
                p = min(max(0.1 + slope * t, 0.0), 1.0)
                rows.append({"learner": learner, "train_seed": s, "episode": e, "t": t,
                             "disagree": float(rng.random() < p), "crash": 0.0})  # fmt: skip
    return pd.DataFrame(rows)


def test_compounding_slope_is_least_squares_and_its_interval_covers_it(compounding, rng):
    df = _steps("bc", 0.01, rng)
    st, strata = compounding.episode_stats(df, "disagree")
    assert len(st) == 90 and set(strata) == {0, 1, 2}
    ols = stats.linregress(df["t"], df["disagree"]).slope
    assert compounding.slope_of(st.sum(0)) == pytest.approx(ols)
    table, _ = compounding.slopes(pd.concat([df, _steps("dagger", 0.0, rng)]), seed=0)
    bc = table.query("learner == 'bc' and quantity == 'disagree'").iloc[0]
    assert bc["lo"] < 0.01 < bc["hi"] and bc["lo"] < bc["slope"] < bc["hi"]


def test_compounding_tells_a_steeper_learner_apart_and_says_so(compounding, rng):
    df = pd.concat([_steps("bc", 0.01, rng), _steps("dagger", 0.0, rng)])
    _, diff = compounding.slopes(df, seed=0)
    d = diff.query("quantity == 'disagree'").iloc[0]
    assert d["lo"] > 0 and d["difference"] == "bc - dagger"
    text = compounding.verdict(diff.query("quantity == 'disagree'"), "bc", "dagger")
    assert "bc's per-step disagreement grows faster than dagger's" in text
    same = pd.concat([_steps("bc", 0.0, rng), _steps("dagger", 0.0, rng)])
    _, diff = compounding.slopes(same, seed=1)
    assert "not told apart" in compounding.verdict(
        diff.query("quantity == 'disagree'"), "bc", "dagger"
    )


@pytest.fixture(scope="module")
def offline_select(load_script):
    load_script("offline_rl")  # what offline_select imports its rollout helpers from
    return load_script("offline_select")


def test_checkpoint_selection_scores_the_pick_by_its_true_value(offline_select, tmp_path):
    """Each estimator picks the checkpoint it values most; its regret is the best checkpoint's
    true normalized score minus the pick's, its gain the pick's minus the last one's."""
    refs = {"random": {"return": 10.0}, "expert": {"return": 30.0}}
    true_returns, fqe, wdr = [20.0, 28.0, 24.0], [5.0, 4.0, 6.0], [1.0, 9.0, float("nan")]
    run = {
        "learner": "cql",
        "seed": 0,
        "checkpoints": [
            {"return": r, "estimates": {"fqe": f, "wdr": w}}
            for r, f, w in zip(true_returns, fqe, wdr)
        ],
    }
    sel = offline_select.selection(run, refs)
    assert (sel["best"], sel["best_index"], sel["last"]) == (0.9, 1, 0.7)
    assert sel["fqe"]["index"] == 2 and sel["fqe"]["regret"] == pytest.approx(0.2)
    assert sel["fqe"]["over_last"] == pytest.approx(0.0)
    assert sel["wdr"]["index"] == 1 and sel["wdr"]["regret"] == 0.0  # a NaN estimate is skipped
    (tmp_path / "results.json").write_text(json.dumps({"runs": [{**run, "selection": sel}]}))
    text = offline_select.table([tmp_path])
    assert "| cql | 0 | 0.900 (1) | 0.700 | 2, 0.700, 0.200 | 1, 0.900, 0.000 |" in text
    assert "fqe: mean regret 0.200" in text


@pytest.fixture(scope="module")
def ppo_curve(load_script):
    return load_script("ppo_curve")


def test_ppo_curve_averages_each_budget_over_its_models(ppo_curve):
    """One table row per (label, env steps): the mean normalized score over the models that
    kept that round, each model's score, the mean crash rate and demonstration agreement."""
    rows = [
        {
            "label": "gail",
            "model": m,
            "env_steps": n,
            "normalized": x,
            "crash_rate": c,
            "demo_agreement": a,
        }  # fmt: skip
        for m, n, x, c, a in [
            ("a.pt", 1024, 0.5, 0.2, 0.1),
            ("b.pt", 1024, 0.7, 0.0, 0.3),
            ("a.pt", 2048, 0.9, 0.1, 0.2),
        ]
    ]
    assert ppo_curve.curves(rows) == {"gail": {1024: [0.5, 0.7], 2048: [0.9]}}
    text = ppo_curve.table(rows)
    assert "| gail | 1,024 | 2 | 0.600 | 0.50 / 0.70 | 10% | 0.20 |" in text
    assert "| gail | 2,048 | 1 | 0.900 | 0.90 | 10% | 0.20 |" in text


@pytest.mark.parametrize(
    ("flags", "match"),
    [
        (["--model", "nolabel.pt"], "use LABEL:PATH"),
        (["--model", "gail:/no/such/model.pt"], "is not a file"),
        (["--model", "gail:{m}", "--episodes", "0"], "--episodes must be >= 1"),
        (["--model", "gail:{m}", "--model", "x:{m}"], "given twice"),
    ],
)
def test_ppo_curve_bad_input_is_one_line_before_any_work(ppo_curve, tmp_path, capsys, flags, match):
    from drive_il.cli import exit_code

    model = tmp_path / "m.pt"
    model.write_bytes(b"")
    argv = [f.format(m=model) for f in flags] + ["--out", str(tmp_path / "out")]
    assert exit_code(lambda: ppo_curve.main(argv), "ppo_curve") == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("flags", "match"),
    [
        (["--workers", "0"], "--workers must be >= 1"),
        (["--candidate", "expert:nosuch"], "unknown expert"),
        (["--candidate", "rung:ladder-fast/nope"], "has no rung 'nope'"),
        (["--weightings", "own,mine"], "unknown weighting 'mine'"),
    ],
)
def test_bench_ope_loggers_checks_its_options_before_reading_the_pool(
    load_script, tmp_path, capsys, flags, match
):
    from drive_il.cli import exit_code

    script = load_script("bench_ope_loggers")
    argv = ["--pool", str(tmp_path / "no-pool"), "--truth", str(tmp_path / "no.csv"), *flags]
    argv += ["--out", str(tmp_path / "out")]
    assert exit_code(lambda: script.main(argv), "bench_ope_loggers") == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_offline_rl_sets_replace_one_learners_field_and_refuse_the_rest(load_script):
    from drive_il.errors import DriveILError

    script = load_script("offline_rl")
    sets = script.parse_sets(["cql.alpha=0.3"], ["bc", "cql"])
    assert sets == {"cql.alpha": 0.3}
    assert script.config_for("cql", 100, sets).alpha == 0.3
    assert script.config_for("cql", 100, sets).q.steps == 100
    assert not hasattr(script.config_for("bc", 100, sets), "alpha")
    for bad, match in [
        ("cql.alpha", "use LEARNER.FIELD=NUMBER"),
        ("bcq.tau=0.1", "use LEARNER.FIELD=NUMBER"),  # not among the learners that run
        ("cql.nope=1", "no numeric field 'nope'"),
        ("cql.alpha=x", "'x' is not a number"),
    ]:
        with pytest.raises(DriveILError, match=match):
            script.parse_sets([bad], ["bc", "cql"])
    with pytest.raises(DriveILError, match="alpha"):
        script.config_for("cql", 100, {"cql.alpha": -1.0})


def test_offline_rl_names_each_loggers_sub_log_after_its_style(load_script):
    script = load_script("offline_rl")
    assert script.split_name("expert:fast") == "clean"  # the reports' name for it
    assert script.split_name("expert:cautious") == "cautious"
    assert script.split_name("expert:nasty") == "nasty"
    assert script.plan_item("cautious#2:2") == ("cautious#2", None, 2)


def test_bench_ope_loggers_counts_candidates_worse_than_own_with_paired_errors(load_script):
    """Candidate a: balance's error above own's on both logs (by 1 and 3: mean 2, SE 1, not
    2 SE above 0); candidate b: below. One worse, none by 2 standard errors."""
    script = load_script("bench_ope_loggers")
    rows = [
        {"log": k, "policy": p, "estimator": "wpdis", "weighting": w, "abs_error": e}
        for k, p, w, e in [
            (0, "a", "balance", 2.0), (0, "a", "own", 1.0), (1, "a", "balance", 4.0),
            (1, "a", "own", 1.0), (0, "b", "balance", 0.5), (0, "b", "own", 1.0),
            (1, "b", "balance", 0.5), (1, "b", "own", 2.0),
        ]
    ]  # fmt: skip
    est = pd.DataFrame(rows + [{**rows[0], "weighting": "model", "estimator": "model"}])
    table = script.against_own(est).set_index("weighting")
    assert table.loc["balance", "candidates"] == 2
    assert table.loc["balance", "at_most_own"] == 1
    assert table.loc["balance", "worse_by_2se"] == 0
    assert table.loc["balance", "worse_on"] == "a +2.00 ± 1.00"


def test_bayes_coverage_bad_input_is_one_line_before_any_work(load_script, tmp_path, capsys):
    from drive_il.cli import exit_code

    script = load_script("bayes_coverage")
    csv = tmp_path / "policies.csv"
    pd.DataFrame({"policy": ["expert:fast", "random"]}).to_csv(csv, index=False)
    for argv, match in [
        (["--model", "nameonly"], "expected NAME=PATH"),
        (["--model", "a=x.pt"], "give --policy"),
        (["--model", "a=x.pt", "--policies", str(csv), "--policy", "bc.pt"], "no row for"),
    ]:
        argv = [*argv, "--out", str(tmp_path / "out")]
        assert exit_code(lambda a=argv: script.main(a), "bayes_coverage") == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1 and "Traceback" not in err
        assert not (tmp_path / "out").exists()


def test_ope_model_probe_bad_input_is_one_line_before_any_work(load_script, tmp_path, capsys):
    from drive_il.cli import exit_code

    script = load_script("ope_model_probe")
    bad_csv = tmp_path / "truth.csv"
    pd.DataFrame({"policy": ["random"], "value": [1.0]}).to_csv(bad_csv, index=False)
    base = ["--pool", str(tmp_path / "no-pool"), "--candidate", "random"]
    for argv, match in [
        (["--truth", str(bad_csv), "--logs", "0"], "--logs, --log-episodes"),
        (["--truth", str(bad_csv), "--epochs", "-1"], "must be >= 1"),
        (["--truth", str(tmp_path / "none.csv")], "no truth CSV"),
        (["--truth", str(bad_csv)], "needs the columns policy and truth"),
    ]:
        argv = [*base, *argv, "--out", str(tmp_path / "out")]
        assert exit_code(lambda a=argv: script.main(a), "ope_model_probe") == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1 and "Traceback" not in err
        assert not (tmp_path / "out").exists()


def test_bound_summary_counts_the_independent_logs_apart(load_script):
    script = load_script("bench_ope_loggers")
    raw = pd.DataFrame(
        {
            "rep": [0, 1, 2, 3],
            "policy": ["a"] * 4,
            "bound": ["t"] * 4,
            "lower": [1.0, 3.0, 1.0, np.nan],  # a nan bound is left out
            "truth": [2.0] * 4,
            "independent": [True, True, False, False],
        }
    )
    r = script.bound_summary(raw, ["policy", "bound"]).iloc[0]
    assert (r["logs"], r["coverage"]) == (3, pytest.approx(2 / 3))
    assert (r["independent_logs"], r["independent_coverage"]) == (2, 0.5)
    assert "first 2 independent" in script.bound_logs_line(script.bound_summary(raw, ["policy"]))
    plain = script.bound_summary(raw.drop(columns="independent"), ["policy", "bound"])
    assert "independent_logs" not in plain
    assert script.bound_logs_line(plain) == "3 logs resampled with replacement from the pool."


def test_ope_model_probe_flattens_a_log_with_its_crash_steps(load_script, make_trajectory):
    from drive_il.ope.loggers import LoggerLog
    from drive_il.spaces import N_ACTIONS

    script = load_script("ope_model_probe")
    crashed = make_trajectory(np.array([[0.0], [2.0], [4.0]]), terminated=True)
    survived = make_trajectory(np.array([[2.0], [2.0]]), truncated=True)
    uniform = [np.full((t, 1, N_ACTIONS), 1 / N_ACTIONS) for t in (2, 1)]
    log = LoggerLog([crashed, survived], ("random",), np.ones(1), np.zeros(2, int), uniform)
    s = script.steps(log)
    assert s.crash.tolist() == [False, True, False]  # only a crashed episode's last step
    assert s.first.tolist() == [True, False, True]
    assert s.mean.tolist() == [pytest.approx(4 / 3)]
    np.testing.assert_allclose(s.z[:, 0] * s.sd + s.mean, [0.0, 2.0, 2.0])
    np.testing.assert_allclose(s.z_next[:, 0] * s.sd + s.mean, [2.0, 4.0, 2.0])
    x = script.with_action(s.z, s.acts)
    assert x.shape == (3, 1 + N_ACTIONS) and (x[:, 1:].sum(axis=1) == 1).all()
