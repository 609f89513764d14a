import numpy as np
import pytest

from drive_il.data import load_dataset, save_dataset, to_imitation
from drive_il.data.rollout import collect
from drive_il.eval import evaluate, normalized_score, summarize
from drive_il.seeds import EVAL_SEED_BASE, eval_seeds
from drive_il.spaces import N_ACTIONS, OBS_DIM
from drive_il.types import RandomPolicy


def _arrays(ep):
    t = ep.trajectory
    return [t.obs, t.acts, t.rews, t.features, t.behavior_probs]


def test_same_seeds_identical_whatever_the_worker_count(expert):
    seeds = range(200, 204)
    one = collect(expert, "tiny", seeds, workers=1)
    two = collect(expert, "tiny", seeds, workers=2)
    assert [e.trajectory.seed for e in two] == list(seeds)
    for a, b in zip(one, two):
        for x, y in zip(_arrays(a), _arrays(b)):
            assert x.tobytes() == y.tobytes()
        assert a.stats == b.stats


def test_random_policy_rollout_shapes_and_probs():
    eps = collect(RandomPolicy(), "tiny", [7, 8])
    for ep in eps:
        t = ep.trajectory
        assert t.obs.shape == (len(t) + 1, OBS_DIM)
        np.testing.assert_allclose(t.behavior_probs, 1 / N_ACTIONS)
        assert t.terminated == t.crashed or t.truncated


def test_expert_episode_consistency(tiny_expert_episodes):
    for ep in tiny_expert_episodes:
        t = ep.trajectory
        # Greedy expert: one-hot behavior on the taken action.
        np.testing.assert_array_equal(t.behavior_probs[np.arange(len(t)), t.acts], 1.0)
        assert ep.stats["return"] == pytest.approx(t.rews.sum())
        assert ep.stats["crashed"] == t.crashed


def test_resimulation_from_seed_and_actions(tiny_expert_episodes):
    from drive_il.envs import make_env

    t = tiny_expert_episodes[0].trajectory
    env = make_env("tiny")
    obs, _ = env.reset(seed=t.seed)
    np.testing.assert_array_equal(obs, t.obs[0])
    for i, a in enumerate(t.acts):
        obs, r, *_ = env.step(int(a))
        np.testing.assert_array_equal(obs, t.obs[i + 1])
        assert r == t.rews[i]


def test_dataset_round_trip_of_collected_episodes(tmp_path, tiny_expert_episodes):
    trajs = [e.trajectory for e in tiny_expert_episodes]
    path = save_dataset(tmp_path / "ds", trajs, {"expert": "fast", "preset": "tiny"})
    back, meta = load_dataset(path)
    assert meta["expert"] == "fast" and meta["preset"] == "tiny"
    assert "package_versions" in meta
    for a, b in zip(trajs, back):
        assert a.obs.tobytes() == b.obs.tobytes() and a.seed == b.seed
    imit = to_imitation(back)
    assert len(imit) == len(trajs) and imit[0].obs.shape == trajs[0].obs.shape


def test_evaluate_and_summary(expert):
    df = evaluate(RandomPolicy(), "tiny", 3, EVAL_SEED_BASE)
    assert list(df["seed"]) == [EVAL_SEED_BASE + i for i in range(3)]
    s = summarize(df, random_return=df["return"].mean(), expert_return=8.0)
    row = s.iloc[0]
    assert row["return_lo"] <= row["return"] <= row["return_hi"]
    assert row["normalized"] == pytest.approx(0.0, abs=1e-9)


def test_evaluation_seeds_never_in_training_range():
    with pytest.raises(ValueError, match="seed 5 is a training seed"):
        eval_seeds(10, seed=5)


def test_normalized_score_endpoints():
    assert normalized_score(7.0, 7.0, 27.0) == 0.0
    assert normalized_score(27.0, 7.0, 27.0) == 1.0
    with pytest.raises(ValueError):
        normalized_score(1.0, 3.0, 3.0)
