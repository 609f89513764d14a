"""Off-policy evaluation on logged driving data (tiny preset): logging, target probabilities by
re-simulation, estimates, and the bad-input contract of ``drive-il log`` / ``drive-il ope``."""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drive_il.cli.ope import add_log_parser, add_ope_parser
from drive_il.data import load_dataset, save_dataset
from drive_il.data.rollout import ReplayError
from drive_il.envs import make_env
from drive_il.errors import DriveILError
from drive_il.experts import load_expert
from drive_il.ope import OPEInputError
from drive_il.ope.loggers import (
    LoggerLog,
    assign_loggers,
    load_logger_log,
    log_loggers,
    save_logger_log,
)
from drive_il.ope.logs import check_behavior, log_behavior
from drive_il.ope.offline import (
    COLUMNS,
    ess_warning,
    evaluate_logged,
    evaluate_offline,
    logged_bounds,
)
from drive_il.ope.targets import action_classes, target_probs, target_probs_many
from drive_il.planners.ttc_vi import q_to_probs
from drive_il.policies import EpsilonGreedyPolicy, load_policy
from drive_il.seeds import LOG_SEED_BASE, LOG_SEED_END
from drive_il.spaces import N_ACTIONS
from drive_il.types import ProbsPolicy, RandomPolicy

T_B = 0.05
N_EPISODES = 4


@pytest.fixture(scope="module")
def logged():
    return log_behavior("fast", temperature=T_B, preset="tiny", episodes=N_EPISODES)


@pytest.fixture(scope="module")
def logged_dir(tmp_path_factory, logged):
    path = tmp_path_factory.mktemp("ope") / "log"
    save_dataset(path, logged, {"behavior": f"expert:fast@{T_B}", "preset": "tiny"})
    return path


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="drive-il")
    sub = parser.add_subparsers(dest="command", required=True)
    add_log_parser(sub)
    add_ope_parser(sub)
    return parser.parse_args(list(argv))


# ---------------------------------------------------------------------------------- logging
def test_logging_records_valid_distributions(logged):
    assert [tr.seed for tr in logged] == list(range(LOG_SEED_BASE, LOG_SEED_BASE + N_EPISODES))
    for tr in logged:
        p = tr.behavior_probs
        assert p.shape == (len(tr), N_ACTIONS)
        np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-9)
        assert (p[np.arange(len(tr)), tr.acts] > 0).all()
        assert (p > 0).all()  # a softmax: every action keeps some probability
    check_behavior(logged)


def test_epsilon_greedy_logging():
    eps = 0.2
    trs = log_behavior("fast", epsilon=eps, preset="tiny", episodes=1, seed=LOG_SEED_BASE + 50)
    p = trs[0].behavior_probs
    np.testing.assert_allclose(np.sort(p, axis=1)[:, :-1], eps / N_ACTIONS)
    np.testing.assert_allclose(p.max(axis=1), 1 - eps + eps / N_ACTIONS)


def test_softmax_with_uniform_floor_covers_every_action():
    trs = log_behavior(
        "fast", temperature=0.3, epsilon=0.2, preset="tiny", episodes=1, seed=LOG_SEED_BASE + 51
    )
    p = trs[0].behavior_probs
    assert (p >= 0.2 / N_ACTIONS - 1e-12).all()
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    mix = load_policy("expert:fast@0.3+eps=0.2")
    assert isinstance(mix, EpsilonGreedyPolicy) and (mix.temperature, mix.epsilon) == (0.3, 0.2)
    assert mix.name == "expert:fast@0.3+eps=0.2"
    q = np.array([1.0, 2.0, 2.0, -3.0, 0.5])
    soft = np.exp((q - q.max()) / 0.3)
    np.testing.assert_allclose(mix.probs_from_q(q), 0.8 * soft / soft.sum() + 0.2 / N_ACTIONS)


@pytest.mark.parametrize(
    "kw,needle",
    [
        ({}, "give a temperature"),
        ({"temperature": -1.0, "epsilon": 0.1}, "temperature"),
        ({"epsilon": 1.5}, "epsilon"),
        ({"temperature": 0.05, "seed": 0}, "logged behavior seeds"),
        ({"temperature": 0.05, "seed": LOG_SEED_END - 1, "episodes": 2}, "logged behavior seeds"),
    ],
)
def test_logging_rejects_bad_arguments(kw, needle):
    kw = {"preset": "tiny", "episodes": 1, **kw}
    with pytest.raises(DriveILError, match=needle):
        log_behavior("fast", **kw)


def test_check_behavior_rejects_zero_probability_of_logged_action(logged):
    tr = logged[0]
    p = tr.behavior_probs.copy()
    a = int(tr.acts[2])
    p[2] = 1.0 / (N_ACTIONS - 1)
    p[2, a] = 0.0
    bad = dataclasses.replace(tr, behavior_probs=p)
    with pytest.raises(DriveILError, match="step 2: the logged action has behavior probability 0"):
        check_behavior([bad])


# ---------------------------------------------------------------------------------- targets
def test_behavior_as_target_reproduces_logged_probs_and_on_policy_average(logged):
    dists = target_probs(load_expert("fast", temperature=T_B), logged, preset="tiny")
    for d, tr in zip(dists, logged):
        np.testing.assert_allclose(d, tr.behavior_probs, rtol=0, atol=1e-12)
    df = evaluate_offline(logged, dists, n_bootstrap=50)
    assert list(df.columns) == list(COLUMNS)
    on_policy = np.mean([tr.ret for tr in logged])
    by = df.set_index("estimator")
    for est in ("is", "pdis", "wis", "wpdis"):
        assert by.loc[est, "value"] == pytest.approx(on_policy, rel=1e-9)
    # all weights 1: weighted DR normalizes by n, so it is ordinary DR
    assert by.loc["wdr", "value"] == pytest.approx(by.loc["dr", "value"], rel=1e-9)
    np.testing.assert_allclose(df["ess"], N_EPISODES)
    np.testing.assert_allclose(df["ess_over_n"], 1.0)
    assert (df["ci_lo"] <= df["value"]).all() and (df["value"] <= df["ci_hi"]).all()
    assert (df["uncovered_mass"] == 0).all()
    # the shared state-action FQE is another Q for DR and WDR (the weights are unchanged:
    # all 1 here, so again WDR = DR)
    sa = evaluate_offline(
        logged, dists, estimators=("dr", "wdr"), fqe_features="action", n_bootstrap=0
    ).set_index("estimator")
    assert sa.loc["wdr", "value"] == pytest.approx(sa.loc["dr", "value"], rel=1e-9)
    assert np.isfinite(sa["value"]).all() and sa.loc["dr", "value"] != by.loc["dr", "value"]


def test_planners_differing_in_temperature_share_q(logged):
    pols = [load_expert("fast", temperature=t) for t in (0.2, 0.0, T_B)]
    eps_greedy = load_policy("expert:fast+eps=0.3")
    assert isinstance(eps_greedy, EpsilonGreedyPolicy) and eps_greedy.epsilon == 0.3
    raw = target_probs_many(
        [*pols, eps_greedy, RandomPolicy()], logged, preset="tiny", merge_equivalent_actions=False
    )
    steps = sum(len(tr) for tr in logged)
    # one Q computation per step, by the group's first planner
    assert pols[0].timings.decisions == steps
    assert pols[1].timings.decisions == pols[2].timings.decisions == 0
    assert eps_greedy.base.timings.decisions == 0
    for d, tr in zip(raw[2], logged):
        np.testing.assert_allclose(d, tr.behavior_probs, atol=1e-12)
    for d_greedy, d_eps in zip(raw[1], raw[3]):
        assert set(np.unique(d_greedy)) <= {0.0, 1.0}
        np.testing.assert_allclose(d_eps, 0.7 * d_greedy + 0.3 / N_ACTIONS)
    for d in raw[4]:
        np.testing.assert_allclose(d, 1.0 / N_ACTIONS)
    # a softmax over the same Q: temperature 0.2 is log-linear in temperature 0.05's
    for hot, cold in zip(raw[0], raw[2]):
        np.testing.assert_allclose(hot, np.array([q_to_probs(np.log(c) / 4, 1.0) for c in cold]))


def test_greedy_wrapper_of_a_planner_is_re_simulated(logged):
    """``greedy:expert:NAME@T`` needs the simulator like the planner itself: its probabilities
    come from the re-simulated states and equal the greedy planner's."""
    wrapped = load_policy("greedy:expert:fast@0.5")
    raw = target_probs_many(
        [wrapped, load_expert("fast")], logged, preset="tiny", merge_equivalent_actions=False
    )
    for d_wrapped, d_greedy in zip(raw[0], raw[1], strict=True):
        np.testing.assert_array_equal(d_wrapped, d_greedy)


def test_merging_equivalent_actions_keeps_class_mass(logged):
    greedy = load_expert("fast")
    raw = target_probs(greedy, logged, preset="tiny", merge_equivalent_actions=False)
    merged = target_probs(greedy, logged, preset="tiny")
    env = make_env("tiny")
    n_merged = 0
    for tr, r, m in zip(logged, raw, merged):
        env.reset(seed=tr.seed)
        for t, a in enumerate(tr.acts):
            cls = action_classes(env)
            assert (cls[cls] == cls).all() and (cls <= np.arange(N_ACTIONS)).all()
            for c in np.unique(cls):
                np.testing.assert_allclose(m[t, cls == c].sum(), r[t, cls == c].sum())
            n_merged += int(not np.array_equal(r[t], m[t]))
            env.step(int(a))
    env.close()
    assert n_merged > 0  # top speed: FASTER is IDLE, and the softmax behavior splits them
    df = evaluate_offline(logged, merged, estimators=("wpdis",), n_bootstrap=0)
    assert df["ess"].iloc[0] > evaluate_offline(logged, raw, estimators=("wpdis",))["ess"].iloc[0]


def test_resimulation_mismatch_raises(logged):
    greedy = load_expert("fast")
    with pytest.raises(ReplayError, match=r"logged episode 0 \(seed \d+\): diverged at step 1"):
        target_probs(greedy, logged[:1], preset="fast")
    obs = logged[1].obs.copy()
    obs[3, 0] += 0.25
    tampered = dataclasses.replace(logged[1], obs=obs)
    with pytest.raises(ReplayError, match=r"episode 1 .* step 3"):
        target_probs(greedy, [logged[0], tampered], preset="tiny")
    # the logged episode's place in the log, also from worker processes
    with pytest.raises(ReplayError, match=rf"logged episode 1 \(seed {tampered.seed}\)"):
        target_probs(greedy, [logged[0], tampered], preset="tiny", workers=2)


def test_observation_policies_are_evaluated_without_simulation(logged):
    class ObsPolicy(ProbsPolicy):
        name = "obs-policy"

        def __init__(self, obs_type: str) -> None:
            self.obs_type = obs_type

        def action_probs(self, obs, env):
            assert env is None and obs.shape == logged[0].obs.shape[1:]
            return np.eye(N_ACTIONS)[int(obs[0] > 0.5)]

    with pytest.raises(DriveILError, match="'kinematics' observations"):
        target_probs(ObsPolicy("kinematics"), logged, preset="tiny")
    dists = target_probs(ObsPolicy("features"), logged, preset="full")
    for d, tr in zip(dists, logged):
        np.testing.assert_array_equal(d.argmax(axis=1), tr.obs[:-1, 0] > 0.5)
    dists = target_probs(RandomPolicy(), logged, preset="full")  # no simulation, no preset check
    assert all(np.allclose(d, 0.2) for d in dists)


# ---------------------------------------------------------------------------------- estimates
@pytest.mark.parametrize(
    "spec", ["expert:fast@x+eps=0.2", "random+eps=0.1", "expert:fast+eps=x", "expert:fast+eps=2"]
)
def test_load_policy_rejects_bad_epsilon_specs(spec):
    with pytest.raises(DriveILError, match="eps"):
        load_policy(spec)


def test_coverage_failure_and_report(logged):
    onehot = []
    for tr in logged:
        p = np.zeros_like(tr.behavior_probs)
        p[np.arange(len(tr)), tr.acts] = 1.0
        onehot.append(dataclasses.replace(tr, behavior_probs=p))
    uniform = [np.full((len(tr), N_ACTIONS), 0.2) for tr in onehot]
    with pytest.raises(OPEInputError, match="coverage"):
        evaluate_offline(onehot, uniform)
    df = evaluate_offline(onehot, uniform, estimators=("wis",), on_uncovered="report")
    assert df["uncovered_mass"].iloc[0] == pytest.approx(0.8)
    with pytest.raises(DriveILError, match="unknown estimator"):
        evaluate_offline(logged, uniform, estimators=("is", "snis"))


def test_ess_warning():
    def row(ess: float, mean_w: float) -> pd.DataFrame:
        return pd.DataFrame(
            [{"ess": ess, "ess_over_n": ess / 100, "n": 100, "mean_weight": mean_w}]
        )

    assert ess_warning("p", row(50.0, 0.8)) is None
    assert "ESS/n = 0.05 < 0.1" in ess_warning("p", row(5.0, 1.0))
    assert "mean importance weight 0.001" in ess_warning("p", row(50.0, 0.001))
    assert "mean importance weight 0.19" in ess_warning("p", row(58.0, 0.19))  # ESS looks fine


# ---------------------------------------------------------------------------------- CLI
def test_cli_log_then_ope(tmp_path, capsys):
    out = tmp_path / "log"
    args = parse(
        "log", "--epsilon", "0.1", "--episodes", "2", "--preset", "tiny", "--out", str(out),
        "--quiet", "--seed", str(LOG_SEED_BASE + 7),
    )  # fmt: skip
    res = args.func(args)
    assert res["episodes"] == 2 and res["behavior"] == "expert:fast+eps=0.1"
    trajs, meta = load_dataset(out)
    assert meta["epsilon"] == 0.1 and meta["temperature"] is None and meta["preset"] == "tiny"
    assert meta["seeds"] == [LOG_SEED_BASE + 7, LOG_SEED_BASE + 8]
    assert meta["seed_range"] == [LOG_SEED_BASE, LOG_SEED_END]
    with pytest.raises(DriveILError, match="exists"):
        args.func(args)
    args = parse("ope", "--logged", str(out), "--policy", "expert:fast", "--json", "--quiet")
    res = args.func(args)
    assert [r["estimator"] for r in res["results"]] == ["is", "pdis", "wis", "wpdis", "dr", "wdr"]
    assert res["preset"] == "tiny" and res["episodes"] == 2
    assert json.loads(json.dumps(res))["results"][0]["n"] == 2  # plain JSON types
    assert capsys.readouterr().out == ""  # --json: the caller prints the one JSON object
    args = parse(
        "ope", "--logged", str(out), "--policy", "expert:fast", "--estimators", "dr",
        "--fqe-features", "action", "--json", "--quiet",
    )  # fmt: skip
    (row,) = args.func(args)["results"]
    assert row["estimator"] == "dr" and np.isfinite(row["value"])


@pytest.mark.parametrize(
    "argv,needle",
    [
        (("--policy", "expert:nobody"), "unknown expert"),
        (("--policy", "expert:fast", "--preset", "fast"), "diverged at step"),
    ],
)
def test_cli_ope_bad_input(logged_dir, argv, needle):
    args = parse("ope", "--logged", str(logged_dir), "--quiet", *argv)
    with pytest.raises(DriveILError, match=needle):
        args.func(args)


@pytest.mark.parametrize(
    "argv,needle",
    [
        (("--policy", "random", "--estimators", "is,foo"), "unknown estimator 'foo'"),
        (("--policy", "random", "--gamma", "1.5"), "--gamma"),
        (("--policy", "random", "--preset", "huge"), "unknown preset"),
    ],
)
def test_cli_ope_bad_options_are_refused_while_parsing(logged_dir, argv, needle, capsys):
    with pytest.raises(SystemExit) as info:
        parse("ope", "--logged", str(logged_dir), "--quiet", *argv)
    assert info.value.code == 2 and needle in capsys.readouterr().err


def test_cli_ope_missing_file(tmp_path):
    args = parse("ope", "--logged", str(tmp_path / "nothing"), "--policy", "random")
    with pytest.raises(DriveILError, match="not found"):
        args.func(args)


def test_cli_ope_zero_behavior_probability_and_coverage(tmp_path, logged):
    tr = logged[0]
    p = tr.behavior_probs.copy()
    p[0] = 0.25
    p[0, int(tr.acts[0])] = 0.0
    path = tmp_path / "bad"
    save_dataset(path, [dataclasses.replace(tr, behavior_probs=p)], {"preset": "tiny"})
    args = parse("ope", "--logged", str(path), "--policy", "random", "--quiet")
    with pytest.raises(DriveILError, match="behavior probability 0"):
        args.func(args)
    p = np.zeros_like(tr.behavior_probs)
    p[np.arange(len(tr)), tr.acts] = 1.0  # a greedy behavior: nothing else is covered
    path = tmp_path / "greedy"
    save_dataset(path, [dataclasses.replace(tr, behavior_probs=p)], {"preset": "tiny"})
    args = parse("ope", "--logged", str(path), "--policy", "random", "--quiet")
    with pytest.raises(DriveILError, match="coverage") as info:
        args.func(args)
    assert type(info.value) is DriveILError  # OPEInputError converted, message kept


# ---------------------------------------------------------------------------------- console
# Bad input through ``drive_il.cli.main``, the console script's entry point (in process: a new
# interpreter per probe costs seconds of imports), then a few through the console script itself.
def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "drive_il", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )


def run_main(*args: str) -> subprocess.CompletedProcess:
    """``drive-il ARGS`` in process, as the console script runs it; (code, stdout, stderr)."""
    import contextlib
    import io

    from drive_il.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as e:  # argparse's errors exit from parse_args
            code = e.code
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(f): (f.stat().st_size, f.stat().st_mtime_ns) for f in root.rglob("*")}


def _one_line_error(p: subprocess.CompletedProcess, needle: str) -> None:
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("drive-il: error: "), p.stderr
    assert needle in lines[0], p.stderr
    assert p.stdout == ""


LOG = ("log", "--preset", "tiny", "--episodes", "1", "--quiet")


@pytest.mark.parametrize(
    "argv,needle",
    [
        (("--temperature", "0.1", "--out", "/proc/x"), "cannot write /proc/x"),
        (("--temperature", "0.1", "--out", "existing"), "existing exists; pass --overwrite"),
        (("--temperature", "0.1", "--out", "new/log"), "does not exist"),
        (("--temperature", "0.1", "--out", "log.hdf5"), "a dataset is a folder"),
        (("--episodes", "0", "--temperature", "0.1", "--out", "log"), "--episodes"),
        (("--workers", "0", "--temperature", "0.1", "--out", "log"), "--workers"),
        (("--temperature", "nan", "--out", "log"), "--temperature: must be a finite number"),
        (("--temperature", "-1", "--out", "log"), "--temperature: must be >= 0"),
        (("--epsilon", "1.5", "--out", "log"), "--epsilon: must be in [0, 1]"),
        (("--epsilon", "inf", "--out", "log"), "--epsilon: must be a finite number"),
        (("--out", "log"), "give a temperature"),
        (("--expert", "nobody", "--temperature", "0.1", "--out", "log"), "unknown expert"),
        (("--seed", "0", "--temperature", "0.1", "--out", "log"), "logged behavior seeds"),
        (("--preset", "huge", "--temperature", "0.1", "--out", "log"), "unknown preset"),
    ],
)
def test_log_bad_input_one_line_exit_2_nothing_written(tmp_path, monkeypatch, argv, needle):
    (tmp_path / "existing").mkdir()
    (tmp_path / "existing" / "keep.txt").write_text("mine")
    before = _snapshot(tmp_path)
    monkeypatch.chdir(tmp_path)
    _one_line_error(run_main(*LOG, *argv), needle)
    assert _snapshot(tmp_path) == before


@pytest.fixture(scope="module")
def greedy_logged_dir(tmp_path_factory, logged):
    """One logged episode whose behavior is greedy: a random target is not covered."""
    tr = logged[0]
    p = np.zeros_like(tr.behavior_probs)
    p[np.arange(len(tr)), tr.acts] = 1.0
    path = tmp_path_factory.mktemp("ope-greedy") / "log"
    save_dataset(path, [dataclasses.replace(tr, behavior_probs=p)], {"preset": "tiny"})
    return path


@pytest.mark.parametrize(
    "argv,needle",
    [
        (("--n-bootstrap", "0"), "--n-bootstrap: must be >= 1"),
        (("--gamma", "1.5"), "--gamma: must be in [0, 1]"),
        (("--gamma", "nan"), "--gamma: must be a finite number"),
        (("--estimators", "is,foo"), "unknown estimator 'foo'; choose from is, pdis"),
        (("--estimators", ","), "no estimator given"),
        (("--workers", "-2"), "--workers"),
        (("--bootstrap-seed", "-1"), "--bootstrap-seed: must be >= 0"),
        (("--preset", "huge"), "unknown preset 'huge'"),
        (("--fqe-features", "greedy"), "--fqe-features"),
        (("--policy", "expert:nobody"), "unknown expert"),
        (("--policy", "expert:fast@nan"), "temperature"),
        (("--policy", "no/such/model.pt"), "unknown policy"),
        (("--logged", "missing"), "logged dataset not found: missing"),
        (("--policy", "expert:fast", "--preset", "fast"), "logged episode 0"),
    ],
)
def test_ope_bad_input_one_line_exit_2_nothing_written(
    tmp_path, monkeypatch, logged_dir, argv, needle
):
    before = _snapshot(tmp_path), _snapshot(logged_dir)
    monkeypatch.chdir(tmp_path)
    p = run_main("ope", "--logged", str(logged_dir), "--policy", "random", "--quiet", *argv)
    _one_line_error(p, needle)
    assert (_snapshot(tmp_path), _snapshot(logged_dir)) == before


def test_ope_uncovered_target_names_the_flag_and_the_flag_works(tmp_path, greedy_logged_dir):
    base = ("ope", "--logged", str(greedy_logged_dir), "--policy", "random", "--quiet")
    p = run_main(*base, "--estimators", "wis")
    _one_line_error(p, "policy random: coverage: episode 0, step 0")
    assert "pass --allow-uncovered to estimate anyway" in p.stderr
    assert "on_uncovered" not in p.stderr
    p = run_main(*base, "--estimators", "wis", "--allow-uncovered", "--json")
    assert p.returncode == 0, p.stderr
    (row,) = json.loads(p.stdout)["results"]
    assert row["uncovered_mass"] == pytest.approx(0.8)


def test_bad_input_through_the_console_script(tmp_path, logged_dir):
    """The same contract from a fresh interpreter, once per command."""
    p = run_cli(*LOG, "--temperature", "0.1", "--out", "/proc/x", cwd=tmp_path)
    _one_line_error(p, "cannot write /proc/x")
    p = run_cli(
        "ope", "--logged", str(logged_dir), "--policy", "random", "--n-bootstrap", "0",
        cwd=tmp_path,
    )  # fmt: skip
    _one_line_error(p, "--n-bootstrap: must be >= 1")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------- several loggers
# Logs of several loggers: what ``log_loggers`` records, the round trip through a dataset,
# ``drive-il log --logger`` / ``drive-il ope --weighting --delta``, and their bad inputs (missing
# probabilities, an action no logger could take, shares, delta): one line, exit code 2.
SPECS = ("expert:fast@0.3", "expert:fast+eps=0.3", "random")
SHARES = (0.5, 0.3, 0.2)
N = 6


@pytest.fixture(scope="module")
def mix() -> LoggerLog:
    return log_loggers(SPECS, SHARES, preset="tiny", episodes=N, record=("expert:fast",))


@pytest.fixture(scope="module")
def mix_dir(tmp_path_factory, mix):
    path = tmp_path_factory.mktemp("mix") / "log"
    save_logger_log(path, mix, {"preset": "tiny"}, overwrite=False)
    return path


def test_every_logger_distribution_is_recorded_at_every_step(mix):
    seeds = [tr.seed for tr in mix.trajectories]
    assert seeds == list(range(LOG_SEED_BASE, LOG_SEED_BASE + N))
    np.testing.assert_array_equal(mix.logger, assign_loggers(seeds, SHARES))
    for i, tr in enumerate(mix.trajectories):
        p = mix.logger_probs[i]
        assert p.shape == (len(tr), len(SPECS), N_ACTIONS)
        np.testing.assert_allclose(p.sum(axis=2), 1.0, atol=1e-9)
        np.testing.assert_allclose(p[:, mix.logger[i]], tr.behavior_probs)  # the driver's
        np.testing.assert_allclose(p[:, 2], 1.0 / N_ACTIONS)  # random is uniform
        # epsilon-greedy and softmax share the planner's Q: the greedy action is the same
        greedy = p[:, 1].argmax(axis=1)  # ties (equivalent actions) broken either way
        t = np.arange(len(tr))
        np.testing.assert_allclose(p[t, 0, greedy], p[:, 0].max(axis=1))
        assert mix.action_classes[i].shape == (len(tr), N_ACTIONS)
    mix.check()


def test_recorded_policies_match_re_simulation(mix):
    from drive_il.ope.loggers import target_dists_on_log

    greedy = load_policy("expert:fast")
    (kept,) = target_dists_on_log(mix, ["expert:fast"], [greedy], preset="tiny")
    fresh = target_probs_many([greedy], mix.trajectories, preset="tiny",
                              merge_equivalent_actions=False)[0]  # fmt: skip
    assert mix.recorded == ("expert:fast",)
    for a, b in zip(kept, fresh):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_one_logger_gives_the_single_behavior_log():
    (tr,) = log_loggers(["expert:fast@0.3"], [1.0], preset="tiny", episodes=1).trajectories
    (ref,) = log_behavior("fast", temperature=0.3, preset="tiny", episodes=1)
    np.testing.assert_array_equal(tr.acts, ref.acts)
    np.testing.assert_allclose(tr.behavior_probs, ref.behavior_probs)
    np.testing.assert_allclose(tr.rews, ref.rews)


def test_round_trip_through_a_dataset(mix, mix_dir):
    back, meta = load_logger_log(mix_dir)
    assert back.specs == SPECS and meta["loggers"][0]["policy"] == SPECS[0]
    np.testing.assert_array_equal(back.shares, SHARES)
    np.testing.assert_array_equal(back.logger, mix.logger)
    for a, b in zip(mix.logger_probs, back.logger_probs):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(mix.action_classes, back.action_classes):
        np.testing.assert_array_equal(a, b)
    assert back.recorded == ("expert:fast",)
    for a, b in zip(mix.recorded_probs, back.recorded_probs):
        np.testing.assert_array_equal(a, b)
    trajs, _ = load_dataset(mix_dir)  # an ordinary dataset for readers that know no loggers
    assert len(trajs) == N


def test_a_logger_as_target_is_its_recorded_distribution(mix):
    k = 0
    dists = [p[:, k] for p in mix.logger_probs]
    own = evaluate_logged(mix, dists, weighting="own", estimators=("is", "wis"), n_bootstrap=0)
    bal = evaluate_logged(mix, dists, weighting="balance", estimators=("is",), n_bootstrap=0)
    assert np.isfinite(own["value"]).all() and np.isfinite(bal["value"]).all()
    bounds = logged_bounds(mix, dists, 0.05, target_spec=SPECS[k], n_bootstrap=200)
    assert [b.name for b in bounds] == ["thomas", "bernstein", "t", "bootstrap"]
    by = {b.name: b for b in bounds}
    # balance weights of logger k are at most 1 / s_k: bernstein's a-priori range H / s_k
    assert by["bernstein"].threshold == pytest.approx(max(map(len, mix.trajectories)) / 0.5)
    pdis = evaluate_logged(mix, dists, estimators=("pdis",), n_bootstrap=0)["value"][0]
    assert by["t"].lower < pdis and by["bernstein"].lower < pdis


# ---------------------------------------------------------------------------------- CLI
def test_cli_log_loggers_then_ope_with_bounds(tmp_path):
    out = tmp_path / "mix"
    p = run_main(
        "log", "--preset", "tiny", "--episodes", "4", "--quiet", "--json", "--out", str(out),
        "--logger", "expert:fast@0.3=0.6", "--logger", "random=0.4",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["episodes"] == 4 and [r["policy"] for r in res["loggers"]] == [
        "expert:fast@0.3",
        "random",
    ]
    p = run_main(
        "ope", "--logged", str(out), "--policy", "random", "--policy", "expert:fast",
        "--estimators", "wpdis,wdr", "--delta", "0.1", "--weighting", "own", "--json", "--quiet",
        "--model-k", "2",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["weighting"] == "own" and res["delta"] == 0.1
    assert [(r["policy"], r["estimator"]) for r in res["results"]] == [
        ("random", "wpdis"),
        ("random", "wdr"),
        ("random", "model"),
        ("expert:fast", "wpdis"),
        ("expert:fast", "wdr"),
        ("expert:fast", "model"),
    ]
    assert np.isfinite(res["results"][2]["value"]) and res["results"][2]["ess"] is None
    assert [b["name"] for b in res["bounds"]] == ["thomas", "bernstein", "t", "bootstrap"] * 2


def _tampered(tmp_path, mix, name, change):
    probs = [p.copy() for p in mix.logger_probs]
    change(probs)
    path = tmp_path / name
    save_logger_log(path, dataclasses.replace(mix, logger_probs=probs), {"preset": "tiny"},
                    overwrite=False)  # fmt: skip
    return path


def _missing(probs):
    probs[1][2, 1] = np.nan


def _nobody(probs):
    # no logger gives the logged action of episode 0, step 1 any probability (nor its class)
    probs[0][1] = 0.0
    probs[0][1, :, 4] = 1.0


@pytest.mark.parametrize(
    "name,change,needle",
    [
        ("missing", _missing, "logged episode 1 (seed 5000001), step 2: logger 1"),
        ("nobody", _nobody, "logged episode 0 (seed 5000000), step 1"),
    ],
)
def test_cli_ope_refuses_bad_logger_probabilities(tmp_path, mix, name, change, needle, monkeypatch):
    if name == "nobody":
        acts = mix.trajectories[0].acts
        classes = mix.action_classes[0][1]
        if classes[4] == classes[acts[1]]:
            pytest.skip("the logged action is equivalent to SLOWER at that step")
    path = _tampered(tmp_path, mix, name, change)
    monkeypatch.chdir(tmp_path)
    p = run_main("ope", "--logged", str(path), "--policy", "random", "--quiet")
    _one_line_error(p, needle)
    if name == "missing":
        assert "missing" in p.stderr
    else:
        assert "could take" in p.stderr or "probability 0 under logger" in p.stderr


LOG_MIX = ("log", "--preset", "tiny", "--episodes", "1", "--quiet", "--out", "log")


@pytest.mark.parametrize(
    "argv,needle",
    [
        (("--logger", "random=0.5", "--logger", "expert:fast=0.4"), "must sum to 1"),
        (("--logger", "random=-0.5", "--logger", "expert:fast=1.5"), "must be in (0, 1]"),
        (("--logger", "random=0", "--logger", "expert:fast=1"), "must be in (0, 1]"),
        (("--logger", "random=nan"), "must be in (0, 1]"),
        (("--logger", "random"), "give POLICY=SHARE"),
        (("--logger", "random=0.5", "--logger", "random=0.5"), "given twice"),
        (("--logger", "expert:nobody=1"), "unknown expert"),
        (("--logger", "random=1", "--epsilon", "0.1"), "not both"),
        (("--logger", "random=1", "--seed", "0"), "logged behavior seeds"),
        (("--record", "expert:fast", "--temperature", "0.1"), "--record needs --logger"),
        (("--logger", "random=1", "--record", "expert:nobody"), "unknown expert"),
    ],
)
def test_log_loggers_bad_input_one_line_exit_2(tmp_path, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    _one_line_error(run_main(*LOG_MIX, *argv), needle)
    assert not (tmp_path / "log").exists()


@pytest.mark.parametrize("k", ["0", "-1", "1.5"])
def test_ope_model_k_must_be_a_positive_integer(mix_dir, k):
    p = run_main("ope", "--logged", str(mix_dir), "--policy", "random", "--model-k", k)
    assert p.returncode == 2 and "--model-k" in p.stderr


@pytest.mark.parametrize("delta", ["0", "1", "-0.1", "1.5", "nan", "x"])
def test_ope_delta_outside_the_open_unit_interval(mix_dir, delta):
    p = run_main("ope", "--logged", str(mix_dir), "--policy", "random", "--delta", delta)
    assert p.returncode == 2 and "--delta" in p.stderr


def test_ope_weighting_own_needs_several_loggers(tmp_path, monkeypatch):
    (tr,) = log_behavior("fast", temperature=0.3, preset="tiny", episodes=1)
    save_dataset(tmp_path / "one", [tr], {"preset": "tiny", "behavior": "expert:fast@0.3"})
    monkeypatch.chdir(tmp_path)
    p = run_main("ope", "--logged", "one", "--policy", "random", "--weighting", "own")
    _one_line_error(p, "several loggers")


def test_log_loggers_rejects_programmatic_bad_shares():
    with pytest.raises(DriveILError, match="sum to 1"):
        log_loggers(SPECS, (0.5, 0.3, 0.3), preset="tiny", episodes=1)
    with pytest.raises(DriveILError, match="share is -0.1"):
        log_loggers(SPECS[:2], (1.1, -0.1), preset="tiny", episodes=1)
