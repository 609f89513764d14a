"""Every registered learner through the contract, on the tiny preset: train (its ``fast()``
config), save, load through the one loader, evaluate, and appear in a bench report. The README's
example learner (drive_il/algos/example.py) goes the same way after its one registry line."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drive_il.algos import registry
from drive_il.algos.base import SUMMARY_KEYS, Demos


def _fast_config(entry: registry.Learner):
    return dataclasses.replace(entry.config_class().fast(), **dict(entry.defaults))


@pytest.fixture(scope="module")
def demos(tiny_expert_episodes) -> Demos:
    trajs = tuple(e.trajectory for e in tiny_expert_episodes[:2])
    return Demos(trajs, expert="fast", preset="tiny", obs_type="features")


@pytest.fixture(scope="module")
def example_entry():
    entry = registry.Learner(
        "majority",
        "drive_il.algos.example",
        "MajorityConfig",
        "cloning",
        "the expert's most frequent action per speed and lane cell (the README's example)",
    )
    registry.register(entry)
    yield entry
    del registry.LEARNERS["majority"]


def _learners() -> list[str]:
    return [*registry.LEARNERS, "majority"]


@pytest.mark.parametrize("name", _learners())
def test_train_save_load_evaluate(name, demos, example_entry, tmp_path):
    from drive_il.eval import evaluate

    entry = registry.get(name)
    if not entry.available():
        pytest.skip(f"{name} needs the optional package {entry.requires}")
    cfg = _fast_config(entry)
    cfg.validate()
    res = entry.load().train(cfg, demos, seed=0)
    summary = res.summary()
    assert list(summary)[: len(SUMMARY_KEYS)] == list(SUMMARY_KEYS)
    assert summary["algo"] == name and summary["train_time_s"] >= 0
    path = res.save(tmp_path / f"{name}.pt", extra={"seed": 0})
    back = registry.load_model(path)
    assert back.name == name
    df = evaluate(back, "tiny", 1, obs_type=getattr(back, "obs_type", "features"))
    assert len(df) == 1 and np.isfinite(df["return"]).all()
    # The loaded policy decides like the trained one (same distributions on the demo states).
    env_free = getattr(res.policy, "batch_probs", None) is not None
    if env_free:
        obs = demos.trajectories[0].obs[:-1]
        np.testing.assert_allclose(back.batch_probs(obs), res.policy.batch_probs(obs))


def test_a_registered_learner_appears_in_a_bench_report(example_entry, tmp_path):
    """The bench runs a newly registered learner with nothing but its registry line."""
    import json

    from drive_il.bench.report import write_report
    from drive_il.bench.runner import run_sweep
    from drive_il.bench.store import make_spec

    common = {"preset": "tiny", "eval_preset": "tiny"}
    specs = [
        make_spec("demos", phase=0, seed=0, budget=2, eval_episodes=0, **common),
        make_spec(
            "expert",
            seed=0,
            budget=0,
            eval_episodes=2,
            **common,
            options={"expert": "fast", "label": "fast"},
        ),
        make_spec("random", seed=0, budget=0, eval_episodes=2, **common),
        make_spec("majority", seed=0, budget=2, eval_episodes=2, **common),
    ]
    rows = run_sweep(specs, tmp_path / "bench", quiet=True)
    assert [r["status"] for r in rows] == ["ok"] * 4, [r.get("error") for r in rows]
    summary = write_report(rows, tmp_path / "bench", sweep="example", wall=0.0, videos=False)
    assert "majority" in {r["algorithm"] for r in summary["main_table"]}
    assert "majority" in (tmp_path / "bench" / "summary.md").read_text()
    row = json.loads((tmp_path / "bench" / "runs" / f"{specs[-1].run_id}.json").read_text())
    assert row["expert_labels"] > 0 and registry.load_model(row["model"]).name == specs[-1].run_id
