import dataclasses
import json

import pandas as pd
import pytest

from drive_il.bench import runs as algos
from drive_il.bench.runner import run_sweep
from drive_il.bench.store import MEASUREMENT_KEYS, RowStore, make_spec
from drive_il.bench.sweeps import build_sweep
from drive_il.errors import DriveILError

CALLS: list[str] = []


def _fake(spec, ctx):
    CALLS.append(spec.run_id)
    if spec.opts.get("fail"):
        raise RuntimeError("boom")
    return {"policy": "fake", "value": spec.seed * 10 + spec.budget}


@pytest.fixture
def fake_algo(monkeypatch):
    monkeypatch.setitem(algos.RUNS, "fake", _fake)
    CALLS.clear()
    return "fake"


def _specs(n=3, fail_seed=None):
    return [
        make_spec(
            "fake",
            seed=s,
            budget=1,
            preset="tiny",
            eval_preset="tiny",
            eval_episodes=0,
            options={"fail": s == fail_seed},
        )
        for s in range(n)
    ]


def test_rows_written_and_reused_on_rerun(tmp_path, fake_algo):
    specs = _specs()
    rows = run_sweep(specs, tmp_path, quiet=True)
    assert [r["value"] for r in rows] == [1, 11, 21]
    assert len(CALLS) == 3
    CALLS.clear()
    again = run_sweep(specs, tmp_path, quiet=True)
    assert CALLS == []  # nothing recomputed
    assert [r["value"] for r in again] == [1, 11, 21]


def test_failed_run_recorded_and_does_not_stop_the_sweep(tmp_path, fake_algo):
    rows = run_sweep(_specs(fail_seed=1), tmp_path, quiet=True)
    status = [r["status"] for r in rows]
    assert status == ["ok", "failed", "ok"]
    assert "boom" in rows[1]["error"]
    # A failed run is retried on the next invocation; finished ones are not.
    CALLS.clear()
    run_sweep(_specs(fail_seed=1), tmp_path, quiet=True)
    assert len(CALLS) == 1


def test_killed_sweep_resumes_with_identical_rows(tmp_path, fake_algo):
    specs = _specs(4)
    run_sweep(specs[:2], tmp_path, quiet=True)  # "killed" after two runs
    resumed = run_sweep(specs, tmp_path / ".." / tmp_path.name, quiet=True)
    fresh = run_sweep(specs, tmp_path.parent / "fresh", quiet=True)
    strip = lambda rs: [  # noqa: E731
        {k: v for k, v in r.items() if k not in MEASUREMENT_KEYS} for r in rs
    ]
    assert strip(resumed) == strip(fresh)


def test_results_of_another_version_are_refused(tmp_path, fake_algo):
    (tmp_path / "bench.json").write_text(json.dumps({"format": 1, "drive_il": "0.0.1"}))
    with pytest.raises(DriveILError, match="use a new --out folder"):
        run_sweep(_specs(1), tmp_path, quiet=True)
    assert RowStore(tmp_path).all_rows() == []


def test_results_of_another_commit_are_refused(tmp_path, fake_algo, monkeypatch):
    from drive_il.bench import runner
    from drive_il.data import io as data_io

    monkeypatch.setattr(data_io, "git_commit", lambda: "aaa111")
    run_sweep(_specs(1), tmp_path, quiet=True)
    assert json.loads((tmp_path / "bench.json").read_text())["git_commit"] == "aaa111"
    monkeypatch.setattr(data_io, "git_commit", lambda: "bbb222")
    with pytest.raises(DriveILError, match="holds results of commit aaa111; this is bbb222"):
        run_sweep(_specs(2), tmp_path, quiet=True)
    assert len(runner.RowStore(tmp_path).all_rows()) == 1  # nothing written over
    monkeypatch.setattr(data_io, "git_commit", lambda: "unknown")  # no git: not compared
    assert len(run_sweep(_specs(2), tmp_path, quiet=True)) == 2


def test_unknown_backend_and_preset(tmp_path, fake_algo):
    with pytest.raises(DriveILError, match="unknown backend"):
        run_sweep(_specs(1), tmp_path, backend="slurm", quiet=True)
    with pytest.raises(DriveILError, match="unknown bench preset"):
        build_sweep("huge")


def test_run_ids_are_stable_and_distinct():
    a, b = _specs(2)
    assert a.run_id != b.run_id
    assert a.run_id == _specs(1)[0].run_id


def test_smoke_sweep_uses_disjoint_seed_ranges():
    from drive_il.seeds import EVAL_SEED_BASE, demo_seeds

    specs = build_sweep("smoke")
    assert {s.phase for s in specs} == {0, 1, 2}
    for s in specs:
        if s.algo == "demos":
            assert max(demo_seeds(s.seed, s.budget)) < EVAL_SEED_BASE


def test_ray_address_checked_before_connecting():
    import socket

    from drive_il.bench.runner import check_ray_address

    with socket.socket() as srv:  # a listening loopback port is reachable ...
        srv.bind(("127.0.0.1", 0))
        srv.listen()
        port = srv.getsockname()[1]
        check_ray_address(f"127.0.0.1:{port}")
        check_ray_address(f"ray://127.0.0.1:{port}")
    with pytest.raises(DriveILError, match="not reachable"):  # ... a closed one is not
        check_ray_address(f"127.0.0.1:{port}", timeout=1.0)
    check_ray_address(None)
    check_ray_address("auto")


def test_sweep_overrides():
    """Command-line overrides replace the preset's fields; the rest of the sweep stays."""
    base = build_sweep("quick")
    specs = build_sweep(
        "quick",
        {
            "learners": ["bc", "dagger"],
            "budgets": [1, 2],
            "seeds": [4],
            "styles": [],
            "eval_episodes": 7,
        },
    )
    learners = [s for s in specs if s.algo not in ("demos", "expert", "random", "ope")]
    assert sorted({s.algo for s in learners}) == ["bc", "dagger"]
    assert sorted({(s.budget, s.seed) for s in learners}) == [(1, 4), (2, 4)]
    assert {s.eval_episodes for s in learners} == {7}
    # no extra styles, but the default expert stays: the normalized score needs it
    assert [s.opts["expert"] for s in specs if s.algo == "expert"] == ["fast"]
    assert [(s.seed, s.budget) for s in specs if s.algo == "demos"] == [(4, 2)]
    assert [s.algo for s in specs if s.algo == "random"] == ["random"]
    assert any(s.algo == "ope" for s in specs) and any(s.algo == "ope" for s in base)
    assert build_sweep("quick", {"budgets": None}) == base  # None: keep the preset's


def test_demonstrator_override_reaches_every_run():
    """--expert names who demonstrates, labels, logs and normalizes: every learner, demos and OPE
    run carries it and its reference evaluation runs even when --styles leaves it out."""
    specs = build_sweep("quick", {"expert": "cautious", "styles": ["right_lane"]})
    users = [s for s in specs if s.algo not in ("expert", "random")]
    assert users and {s.opts["expert"] for s in users} == {"cautious"}
    assert [s.opts["expert"] for s in specs if s.algo == "expert"] == ["cautious", "right_lane"]
    assert {s.opts["expert"] for s in build_sweep("quick") if s.algo == "demos"} == {"fast"}


def test_report_normalizes_by_the_demonstrator():
    from drive_il.bench.report import reference_expert, references

    def row(algo, expert=None):
        opts = [] if expert is None else [("expert", expert)]
        return {"spec": {"algo": algo, "options": opts}}

    assert reference_expert([row("demos", "cautious"), row("bc", "cautious")]) == "cautious"
    assert reference_expert([row("random")]) == "fast"
    with pytest.raises(DriveILError, match="cannot mix demonstrators"):
        reference_expert([row("demos", "cautious"), row("demos", "fast")])
    ep = pd.DataFrame(
        {
            "eval_preset": ["fast"] * 3,
            "algo": ["random", "expert", "expert"],
            "label": ["random", "expert:fast", "expert:cautious"],
            "return": [8.0, 26.0, 23.0],
        }
    )
    assert references(ep, "cautious") == {"fast": (8.0, 23.0)}
    assert references(ep, "fast") == {"fast": (8.0, 26.0)}


@pytest.mark.parametrize(
    "overrides, match",
    [
        ({"expert": "nope"}, "unknown expert 'nope'"),
        ({"learners": ["bc", "nope"]}, "unknown learner"),
        ({"learners": ["random"]}, "unknown learner"),
        ({"styles": ["nope"]}, "unknown expert style"),
        ({"budgets": [0]}, r"budgets must lie in 1 \.\. 10000"),
        ({"budgets": [10001]}, r"budgets must lie in 1 \.\. 10000"),
        ({"seeds": [-1]}, r"training seeds must lie in 0 \.\. 19"),
        ({"seeds": [20]}, r"training seeds must lie in 0 \.\. 19"),
        ({"eval_episodes": 0}, r"eval episodes must lie in 1 \.\. 100000"),
        ({"eval_episodes": 100001}, r"eval episodes must lie in 1 \.\. 100000"),
        ({"learners": []}, "at least one"),
        ({"preset": "full"}, "cannot override"),
    ],
)
def test_bad_sweep_overrides(overrides, match):
    with pytest.raises(DriveILError, match=match):
        build_sweep("quick", overrides)


def test_every_preset_learner_is_registered():
    """No preset asks for a learner this version lacks (GAIL included, in ``full``)."""
    from drive_il.bench.sweeps import SWEEPS, skipped_learners

    assert {n: list(skipped_learners(sw)) for n, sw in SWEEPS.items()} == {n: [] for n in SWEEPS}
    assert any(s.algo == "imitation-gail" for s in build_sweep("full"))


def test_dagger_records_table_and_curve_for_ours_and_the_peer():
    """Both DAgger learners report their per-round table under one name with the same keys, and
    the expert labels they used; a curve needs per-round evaluations (the peer's bench runs have
    none). A learner without a table name of its own gets ``ALGO_records`` with every key."""
    from types import SimpleNamespace

    from drive_il.algos.base import Result
    from drive_il.algos.cloning import dagger
    from drive_il.algos.peers import dagger as peer_dagger
    from drive_il.bench.runs import records_table

    peer = [
        {"round": r, "beta": 1.0 - r / 2, "labels_cumulative": 30 * (r + 1), "steps": 30}
        for r in range(3)
    ]
    ours = [dict(r, eval_return=10.0 + r["round"], eval_crash_rate=0.1) for r in peer]
    for mod in (dagger, peer_dagger):
        table = records_table(mod, "x", peer)
        assert [set(row) for row in table["dagger_rounds"]] == [
            {"round", "beta", "labels_cumulative"}
        ] * 3
        res = Result("x", None, None, {}, train_time_s=4.5, expert_labels=90, records=peer)  # type: ignore[arg-type]
        assert res.summary()["expert_labels"] == 90 and res.summary()["train_time_s"] == 4.5
        assert mod.bench_curves(res) == []
        (curve,) = mod.bench_curves(dataclasses.replace(res, records=ours))
        assert curve["x"] == [30, 60, 90] and curve["y"] == [10.0, 11.0, 12.0]
        assert curve["plot"] == "dagger_rounds"
    assert records_table(SimpleNamespace(), "bc", peer) == {"bc_records": peer}


@pytest.mark.parametrize(
    "budget, shape",
    [
        (1, (1, 1, 1)),
        (2, (2, 1, 1)),
        (4, (4, 1, 3)),
        (5, (5, 1, 4)),
        (20, (5, 4, 4)),
        (50, (5, 10, 4)),
    ],
)
def test_dagger_configs_for_a_budget(budget, shape):
    """A budget of b expert-labeled episodes: up to 5 rounds of b // rounds episodes, beta
    reaching 0 in the last round; the sweep's ``round_eval`` sets the per-round evaluations."""
    from drive_il.algos.registry import get
    from drive_il.bench.runs import learner_config

    for name in ("dagger", "imitation-dagger"):
        spec = make_spec(
            name,
            seed=0,
            budget=budget,
            preset="tiny",
            eval_preset="tiny",
            eval_episodes=1,
            options={"expert": "fast", "round_eval": 2, "compounding": 2},
        )
        cfg = learner_config(get(name), spec)
        assert (cfg.rounds, cfg.episodes_per_round, cfg.beta_rampdown) == shape
        assert cfg.eval_episodes == 2


def test_script_reports_share_the_summary_and_manifest_writer(tmp_path):
    import numpy as np

    from drive_il.bench.report import write_summary
    from drive_il.data.io import git_commit

    write_summary(tmp_path, "# title", {"argv": ["x", "--n", "3"], "value": np.float64(0.5)})
    assert (tmp_path / "summary.md").read_text() == "# title\n"
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["argv"] == ["x", "--n", "3"]  # the script's own command wins over sys.argv
    assert m["value"] == 0.5 and m["git_commit"] == git_commit()
    assert {"created", "package_versions"} <= set(m)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json", "summary.md"]
