"""Preference learning's pieces: fragments, the synthetic labeler, active query selection, the
Bradley-Terry fit on answers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drive_il.algos.reward import preferences as pf
from drive_il.algos.reward.model import LearnedReward
from drive_il.errors import DriveILError
from drive_il.spaces import N_FEATURES


def _traj(make_trajectory, rews, crashed=False):
    n = len(rews)
    feats = np.arange(n * N_FEATURES, dtype=float).reshape(n, N_FEATURES)
    return make_trajectory(np.zeros((n + 1, 3)), rews=np.asarray(rews, dtype=float),
                           features=feats, terminated=crashed, truncated=not crashed)  # fmt: skip


def test_fragments_are_windows_aligned_to_the_episode_end(make_trajectory):
    tr = _traj(make_trajectory, [1, 2, 3, 4, 5, 6, 7], crashed=True)
    short = _traj(make_trajectory, [9, 9])
    f = pf.cut_fragments([tr, short], 3, round_=4)
    assert len(f) == 2 and f.features.shape == (2, 3, N_FEATURES)  # the short episode gives none
    assert list(f.returns) == [5 + 6 + 7, 2 + 3 + 4]  # the last window holds the crash step
    np.testing.assert_array_equal(f.features[0], tr.features[4:7])
    assert set(f.round) == {4}


def test_absorbing_fragments_run_past_a_crash_and_count_nothing_there(make_trajectory):
    tr = _traj(make_trajectory, [1, 2, 3, 4, 5, 6, 7], crashed=True)
    short = _traj(make_trajectory, [9, 9], crashed=True)  # crashed before one fragment's length
    timeout = _traj(make_trajectory, [1, 1, 1, 1])  # ends at the time limit: never padded
    f = pf.cut_fragments([tr, short, timeout], 3, round_=0, absorbing=True)
    assert list(f.returns) == [1 + 2 + 3, 4 + 5 + 6, 7, 9 + 9, 1 + 1 + 1]
    assert f.mask.sum(1).tolist() == [3, 3, 1, 2, 3]
    np.testing.assert_array_equal(f.features[2, 0], tr.features[6])
    assert not f.features[2, 1:].any()  # the padding past the crash
    flat = f.real_steps
    assert len(flat) == 12 and not (flat == 0).all(1).any()
    w = np.zeros(N_FEATURES)
    w[0] = 1.0
    r = _linear(w, 5.0)  # 5 a real step; padded steps add nothing
    expected = [tr.features[6, 0] + 5, short.features[:, 0].sum() + 10]
    np.testing.assert_allclose(f.model_returns(r)[2:4], expected)


def test_fit_with_absorbing_crashes_learns_that_driving_on_beats_the_end():
    """Equal-length comparisons leave the reward's level free; comparisons of a fragment that
    drives on against one that crashes early fix it: a real step must be worth more than 0."""
    rng = np.random.default_rng(2)
    k, n, length = N_FEATURES, 80, 4
    feats = rng.normal(size=(n, length, k))
    mask = np.ones((n, length), dtype=bool)
    mask[n // 2 :, 1:] = False  # half crash after their first step
    feats[~mask] = 0.0
    rets = mask.sum(1) * 1.0  # the environment pays 1 a step, nothing after a crash
    frags = pf.Fragments(feats, rets, np.zeros(n), mask)
    cfg = pf.PreferencesConfig(trex=dataclasses.replace(pf.PreferencesConfig().trex, epochs=80))
    pairs = np.stack([rng.integers(0, n, 600), rng.integers(0, n, 600)], 1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    answers = pf.label(rets[pairs[:, 0]], rets[pairs[:, 1]], cfg, rng)
    _, reward, offset = pf.fit(cfg, frags, pairs, answers, seed=0)
    assert offset == 0.0  # the level is the fit's own
    assert reward(frags.real_steps).mean() > 0.5
    pred = frags.model_returns(reward)
    assert pred[: n // 2].min() > pred[n // 2 :].max()


def test_labeler_rationality_and_noise():
    rng = np.random.default_rng(0)
    a, b = np.full(4000, 1.0), np.zeros(4000)
    cfg = pf.PreferencesConfig()
    sharp = pf.label(a, b, dataclasses.replace(cfg, rationality=50.0), rng)
    assert sharp.mean() == 1.0
    soft = pf.label(a, b, cfg, rng)  # sigmoid(1) = 0.731
    assert soft.mean() == pytest.approx(1 / (1 + np.exp(-1)), abs=0.03)
    noisy = pf.label(a, b, dataclasses.replace(cfg, rationality=50.0, label_noise=0.25), rng)
    assert noisy.mean() == pytest.approx(0.75, abs=0.03)


def _linear(w, b=0.0) -> LearnedReward:
    w = np.asarray(w, dtype=float).reshape(-1, 1)
    return LearnedReward(np.zeros(len(w)), np.ones(len(w)), 0.0, [(w, np.array([b]))])


def test_active_selection_asks_where_the_members_disagree():
    k = N_FEATURES
    feats = np.zeros((4, 1, k))
    feats[:, 0, 0] = [0.0, 0.0, 5.0, -5.0]  # fragments 2 and 3 differ in feature 0 only
    frags = pf.Fragments(feats, np.zeros(4), np.zeros(4), np.ones((4, 1), dtype=bool))
    e0 = np.eye(k)[0]
    members = [_linear(e0), _linear(-e0)]  # opposite views of feature 0
    cfg = dataclasses.replace(pf.PreferencesConfig(), candidates=200)
    pairs = pf.choose(cfg, members, frags, 5, np.random.default_rng(0))
    assert all(set(p) == {2, 3} for p in pairs)  # the only pair they disagree on so strongly
    rnd = pf.choose(dataclasses.replace(cfg, selection="random"), members, frags, 50,
                    np.random.default_rng(0))  # fmt: skip
    assert len({tuple(sorted(p)) for p in rnd}) > 2 and all(p[0] != p[1] for p in rnd)


def test_fit_on_answers_ranks_fragments_by_their_true_return():
    rng = np.random.default_rng(1)
    k = N_FEATURES
    feats = rng.normal(size=(60, 4, k))
    true_w = np.zeros(k)
    true_w[0], true_w[1] = 1.0, -2.0
    rets = (feats @ true_w).sum(1)
    frags = pf.Fragments(feats, rets, np.zeros(60), np.ones((60, 4), dtype=bool))
    cfg = pf.PreferencesConfig(trex=dataclasses.replace(pf.PreferencesConfig().trex, epochs=60),
                               after_crash="none")  # equal lengths: T-REX's level  # fmt: skip
    pairs = np.stack([rng.integers(0, 60, 400), rng.integers(0, 60, 400)], 1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    answers = pf.label(rets[pairs[:, 0]], rets[pairs[:, 1]], cfg, rng)
    members, reward, offset = pf.fit(cfg, frags, pairs, answers, seed=0)
    assert len(members) == cfg.trex.ensemble
    pred = reward(feats).sum(-1)
    assert np.corrcoef(pred, rets)[0, 1] > 0.95
    assert reward(feats.reshape(-1, k)).min() == pytest.approx(0.0, abs=1e-9)  # levelled


@pytest.mark.parametrize(
    "field, value, msg",
    [
        ("rationality", 0.0, "rationality"),
        ("label_noise", 0.6, "label_noise"),
        ("queries", 1, "queries"),
        ("fragment_length", 0, "fragment_length"),
        ("rollout_temperature", 0.0, "rollout_temperature"),
        ("seed_base", 5_000_000, "seed_base"),
    ],
)
def test_bad_configs(field, value, msg):
    with pytest.raises(DriveILError, match=msg):
        dataclasses.replace(pf.PreferencesConfig(), **{field: value}).validate()
