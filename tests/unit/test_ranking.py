"""Rankings, snippet pairs with the progress prior, the ladder schema and the ensemble reward."""

from __future__ import annotations

import numpy as np
import pytest

from drive_il.algos.reward.model import (
    LearnedReward,
    embedding,
    mean_reward,
    reward_from_state,
    reward_state,
)
from drive_il.algos.reward.ranking import (
    check_snippet_length,
    flip_pairs,
    pairs_from_levels,
    pairs_from_returns,
    parse_ranking,
    sample_snippets,
)
from drive_il.errors import DriveILError
from drive_il.experts import available_experts
from drive_il.ladder import available_ladders, is_ladder, load_ladder


def test_pairs_from_returns_skip_ties():
    pairs = pairs_from_returns([3.0, 1.0, 3.0, 2.0])
    assert {tuple(p) for p in pairs} == {(1, 0), (1, 2), (1, 3), (3, 0), (3, 2)}
    assert {tuple(p) for p in pairs_from_levels([1.0, 0.5])} == {(0, 1)}


def test_parse_ranking_closure_and_errors():
    got = {tuple(p) for p in parse_ranking("0<2<1, 3<2", 4)}
    assert got == {(0, 2), (0, 1), (2, 1), (3, 2), (3, 1)}
    for text, msg in [
        ("0<7", "unknown trajectories"),
        ("0<1<0", "cycle"),
        ("1<1", "ties"),
        ("0=1", "no ties"),
        ("a<b", "integers"),
        ("", "empty"),
    ]:
        with pytest.raises(DriveILError, match=msg):
            parse_ranking(text, 3)


def test_flip_pairs_share_and_bounds():
    pairs = pairs_from_returns(np.arange(10.0))
    flipped = flip_pairs(pairs, 0.2, np.random.default_rng(0))
    swapped = (flipped[:, 0] > flipped[:, 1]).sum()
    assert swapped == round(0.2 * len(pairs))
    with pytest.raises(DriveILError, match=r"\[0, 0.5\]"):
        flip_pairs(pairs, 0.6, np.random.default_rng(0))


def test_snippets_respect_the_progress_prior_and_lengths():
    rng = np.random.default_rng(1)
    feats = [np.full((t, 2), float(i)) for i, t in enumerate((5, 12, 30))]
    pairs = pairs_from_returns([0.0, 1.0, 2.0])
    sp = sample_snippets(feats, pairs, 400, 8, rng)
    lens = np.array([5, 12, 30])
    for (i, j), (si, sj), m in zip(sp.traj, sp.starts, sp.mask):
        n = int(m.sum())
        assert n == min(8, lens[i], lens[j])
        assert sj >= si and si + n <= lens[i] and sj + n <= lens[j]
    # the snippets hold their trajectories' rows
    p = 0
    assert (sp.worse[p, : sp.mask[p].sum(), 0] == sp.traj[p, 0]).all()
    with pytest.raises(DriveILError, match="longer than every trajectory"):
        check_snippet_length(31, [5, 12, 30])


def test_snippet_labels_answer_from_the_snippets_own_returns():
    """labels="returns": the labeler sees each snippet's summed reward, not the ranking."""
    from drive_il.algos.reward.trex import snippet_labels

    feats = [np.zeros((10, 2)), np.zeros((10, 2))]
    rewards = [np.r_[np.zeros(5), np.full(5, 9.0)], np.ones(10)]  # 0 is ranked worse overall...
    sp = sample_snippets(feats, np.array([[0, 1]]), 2000, 4, np.random.default_rng(0),
                         progress_prior=False)  # fmt: skip
    y = snippet_labels(sp, rewards, np.random.default_rng(1))
    late = sp.starts[:, 0] >= 5  # ...but its late snippets are worth 36 against 4
    assert y[late].mean() < 0.01 and y[sp.starts[:, 0] + 4 <= 5].mean() > 0.97


def test_mean_reward_is_the_members_mean_and_round_trips():
    rng = np.random.default_rng(0)
    mean, std = rng.normal(size=14), rng.uniform(0.5, 2, size=14)
    members = [
        LearnedReward(
            mean,
            std,
            0.0,
            [
                (rng.normal(size=(14, 4)), rng.normal(size=4)),
                (rng.normal(size=(4, 1)), rng.normal(size=1)),
            ],
        )
        for _ in range(3)
    ]
    ens = mean_reward(members, 0.5)
    x = rng.normal(size=(7, 14))
    np.testing.assert_allclose(ens(x), np.mean([m(x) for m in members], 0) + 0.5, atol=1e-12)
    back = reward_from_state(reward_state(ens))
    np.testing.assert_allclose(back(x), ens(x))
    w, b = ens.layers[-1]
    np.testing.assert_allclose(embedding(ens, x) @ w[:, 0] + b[0], ens(x), atol=1e-12)
    assert embedding(ens, x).shape == (7, 12)  # the three members' hidden layers side by side
    with pytest.raises(DriveILError, match="unbounded"):
        mean_reward([LearnedReward(mean, std, 1.0, members[0].layers)])


def test_ladder_files_parse_and_are_not_experts():
    assert "ladder-fast" in available_ladders()
    assert not any(is_ladder(n) for n in available_experts())
    spec = load_ladder("ladder-fast")
    assert len(spec.rungs) >= 2 and spec.rung_of(len(spec.rungs)) == 0


A = '[[rung]]\nname="a"\nexpert="fast"\n'
B = '[[rung]]\nname="b"\nexpert="fast"\n'


@pytest.mark.parametrize(
    "body, msg",
    [
        (A, "at least two"),
        (A + A, "duplicate"),
        (A.replace("fast", "nope") + B, "unknown expert"),
        (A + "epsilon=2\n" + B, "epsilon"),
        (A + "speed=2\n" + B, "unknown key"),
        (A + "[rung.reward]\nfly=1\n" + B, "unknown reward feature"),
        (A + "temperature=-1\n" + B, "temperature"),
        ("rung = [", "cannot read"),
    ],
)
def test_bad_ladders(tmp_path, body, msg):
    f = tmp_path / "ladder-bad.toml"
    f.write_text(body)
    with pytest.raises(DriveILError, match=msg):
        load_ladder(str(f))


def test_unknown_ladder_and_ladder_as_expert():
    from drive_il.experts import load_spec

    with pytest.raises(DriveILError, match="unknown ladder"):
        load_ladder("ladder-nope")
    with pytest.raises(DriveILError, match="not an expert"):
        load_spec("ladder-fast")


def test_rung_policy_spec_builds_the_rung_and_checks_its_names():
    from drive_il.policies import check_policy_spec, load_policy

    spec = load_ladder("ladder-fast")
    rung = spec.rungs[3]
    policy = load_policy(f"rung:ladder-fast/{rung.name}")
    assert policy.name == f"{spec.name}/{rung.name}"
    noisy = next(r for r in spec.rungs if 0 < r.epsilon < 1)
    assert load_policy(f"rung:ladder-fast/{noisy.name}").epsilon == noisy.epsilon
    for bad, msg in [
        ("rung:ladder-fast", "names no rung"),
        ("rung:ladder-fast/", "names no rung"),
        ("rung:ladder-fast/nope", "has no rung 'nope'"),
        ("rung:ladder-nope/random", "unknown ladder"),
    ]:
        with pytest.raises(DriveILError, match=msg):
            check_policy_spec(bad)


def test_restricted_reward_ignores_the_features_outside_its_columns():
    rng = np.random.default_rng(3)
    mean, std = rng.normal(size=14), rng.uniform(0.5, 2, size=14)
    layers = [
        (rng.normal(size=(14, 4)), rng.normal(size=4)),
        (rng.normal(size=(4, 1)), rng.normal(size=1)),
    ]
    full = LearnedReward(mean, std, 0.0, layers, (rng.normal(size=(14, 1)), rng.normal(size=1)))
    cols = np.array([0, 2, 5])
    part = full.restricted(cols)
    x = rng.normal(size=(6, 14))
    y = x.copy()
    y[:, [c for c in range(14) if c not in cols]] = rng.normal(size=(6, 11)) * 10
    np.testing.assert_allclose(part(y), part(x))  # blind to the other columns
    at_mean = x.copy()
    at_mean[:, [c for c in range(14) if c not in cols]] = mean[
        [c for c in range(14) if c not in cols]
    ]
    np.testing.assert_allclose(part(at_mean), full(at_mean))  # and unchanged where they are 0


def test_trex_on_a_feature_subset_weights_only_those_features():
    """Trajectories ranked by their summed speed, with a distractor (speed_high) equal to the
    speed: on every feature the fit may use either; on (collision, speed) only the speed."""
    from drive_il.algos.reward.trex import TREXConfig, fit_ranking
    from drive_il.spaces import FEATURE_INDEX, REWARD_FEATURES

    rng = np.random.default_rng(0)
    feats = []
    for level in np.linspace(0.1, 0.9, 8):
        f = rng.uniform(0, 1, size=(20, len(REWARD_FEATURES))) * 0.1
        f[:, FEATURE_INDEX["speed"]] = level + rng.normal(0, 0.01, 20)
        f[:, FEATURE_INDEX["speed_high"]] = f[:, FEATURE_INDEX["speed"]]
        feats.append(f)
    pairs = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)])  # (worse, better)
    cfg = TREXConfig(features=("collision", "speed"), ensemble=2, pairs=500, heldout_pairs=50,
                     snippet_length=10, lr=0.03)  # fmt: skip
    fit = fit_ranking(cfg, feats, pairs, seed=0)
    w = fit.reward.linear_weights()
    assert w["speed"] > 0
    assert all(w[n] == 0.0 for n in REWARD_FEATURES if n not in ("collision", "speed"))
    assert fit.heldout_accuracy > 0.9


def test_trex_feature_subset_is_checked():
    from drive_il.algos.reward.preferences import PreferencesConfig
    from drive_il.algos.reward.trex import TREXConfig
    from drive_il.cli.options import field_value

    with pytest.raises(DriveILError, match="must include 'collision'"):
        TREXConfig(features=("speed",)).validate()
    with pytest.raises(DriveILError, match="unknown reward feature"):
        TREXConfig(features=("collision", "nope")).validate()
    subset = TREXConfig(features=("collision", "speed"))
    with pytest.raises(DriveILError, match="fits the reward on every feature"):
        PreferencesConfig(trex=subset).validate()
    assert field_value(TREXConfig(), "features", "collision, speed") == ("collision", "speed")
