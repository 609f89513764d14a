"""diagnose_crashes on the tiny preset: a random driver's crashes, replayed and judged."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from drive_il.data.rollout import collect, replay
from drive_il.envs import make_env
from drive_il.errors import DriveILError
from drive_il.policies import load_policy


def test_random_drivers_crashes_are_replayed_and_judged(load_script, tmp_path):
    diag = load_script("diagnose_crashes")
    out = tmp_path / "crashes"
    argv = ["--policy", "random", "--expert", "cautious", "--preset", "tiny", "--episodes", "4"]
    argv += ["--seed", "200000", "--lookback", "2", "--takeover", "3", "--out", str(out)]
    assert diag.main(argv) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["episodes"] == 4 and manifest["crashes"] >= 1  # random crashes on tiny
    df = pd.read_csv(out / "crashes.csv")
    assert df["seed"].nunique() == manifest["crashes"]
    for _, g in df.groupby("seed"):  # k = 1 .. lookback, as far as the episode goes back
        assert list(g["k"]) == list(range(min(2, int(g["crash_step"].iloc[0])), 0, -1))
    assert (df["regret"] >= -1e-9).all()
    assert set(df["expert_crashes_from_here"]) <= {True, False}
    # the random policy's logged actions are the ones judged
    eps = collect(load_policy("random"), "tiny", [int(s) for s in df["seed"].unique()])
    last = df[df["k"] == 1].set_index("seed")["action"]
    from drive_il.spaces import ACTIONS

    assert [ACTIONS[int(e.trajectory.acts[-1])] for e in eps] == list(last)
    assert (out / "summary.md").read_text().count("crashes in 4 episodes") == 1


def test_replay_refuses_a_trajectory_it_cannot_reproduce():
    tr = collect(load_policy("random"), "tiny", [200001]).pop().trajectory
    env = make_env("tiny")
    assert [t for t, _ in replay(env, tr)] == list(range(len(tr.acts)))
    bad = dataclasses.replace(
        tr, obs=np.where(np.arange(len(tr.obs))[:, None] == 1, tr.obs + 0.5, tr.obs)
    )
    with pytest.raises(DriveILError, match="diverged at step 1"):
        list(replay(env, bad))
    env.close()
