"""BC, DAgger and the imitation-library peers end to end on the ``tiny`` preset: through their
modules, through the registry (train, save, load, act) and through the command line."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from drive_il.algos import registry
from drive_il.algos.base import Demos
from drive_il.algos.cloning import arrays, bc, dagger, labels, mlp
from drive_il.algos.peers import bc as peer_bc
from drive_il.algos.peers import dagger as peer_dagger
from drive_il.algos.peers import gail as peer_gail
from drive_il.algos.peers.common import round_policy
from drive_il.checkpoints import load_checkpoint
from drive_il.data.rollout import collect
from drive_il.envs import obs_shape
from drive_il.errors import DriveILError
from drive_il.eval import evaluate
from drive_il.experts import load_expert
from drive_il.policies import Greedy, load_policy
from drive_il.seeds import EVAL_SEED_BASE

torch.set_num_threads(1)

PRESET = "tiny"
TIME_KEYS = ("collect_time_s", "train_time_s", "eval_time_s", "wall_time_s")


class CountingPolicy:
    """Counts ``action_probs`` calls of the wrapped expert."""

    def __init__(self, policy) -> None:  # noqa: ANN001
        self.policy = policy
        self.name = policy.name
        self.calls = 0

    def action_probs(self, obs, env):  # noqa: ANN001
        self.calls += 1
        return self.policy.action_probs(obs, env)

    def act(self, obs, env, rng):  # noqa: ANN001
        return self.policy.act(obs, env, rng)


@pytest.fixture(scope="module")
def expert():
    return load_expert("fast")


@pytest.fixture(scope="module")
def demos(expert) -> dict[str, list]:
    """Expert demonstrations per observation type (seeds 0-3 features, 0-1 otherwise)."""
    out = {}
    for obs_type, n in (("features", 4), ("ttc", 2), ("kinematics", 2)):
        out[obs_type] = [e.trajectory for e in collect(expert, PRESET, range(n), obs_type=obs_type)]
    return out


def on_tiny(trajs=(), obs_type: str = "features", expert: str | None = "fast") -> Demos:  # noqa: ANN001
    """Demonstrations (possibly none) recorded on the tiny preset, where the learners roll out."""
    return Demos(tuple(trajs), expert=expert, preset=PRESET, obs_type=obs_type)


def _strip_times(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIME_KEYS} for r in records]


def test_obs_shapes_match_the_envs() -> None:
    for obs_type, shape in arrays.OBS_SHAPES.items():
        assert obs_shape(PRESET, obs_type) == shape
        assert obs_shape("fast", obs_type) == shape


def test_bc_from_expert_demos(demos, tmp_path) -> None:
    trajs = demos["features"]
    res = bc.train(bc.BCConfig.fast(), on_tiny(trajs), seed=0)
    h = res.policy.history
    steps = sum(len(t) for t in trajs)
    assert h["n_train"] + h["n_val"] == steps
    assert h["n_val"] in {len(t) for t in trajs}  # one whole episode of four held out
    assert len(h["train_loss"]) == h["epochs"] <= bc.BCConfig.fast().max_epochs
    assert h["train_loss"][-1] < h["train_loss"][0]
    pol = res.policy
    probs = pol.batch_probs(np.concatenate([t.obs for t in trajs]))
    np.testing.assert_allclose(probs.sum(1), 1.0, atol=1e-12)
    # deterministic with the same seed
    again = bc.train(bc.BCConfig.fast(), on_tiny(trajs), seed=0).policy
    np.testing.assert_array_equal(again.batch_probs(trajs[0].obs), pol.batch_probs(trajs[0].obs))
    # saved, reloaded through the POLICY resolver, evaluated
    path = res.save(tmp_path / "bc.pt", extra={"preset": PRESET})
    back = load_policy(str(path))
    np.testing.assert_array_equal(back.batch_probs(trajs[1].obs), pol.batch_probs(trajs[1].obs))
    df = evaluate(back, PRESET, 2, obs_type=back.obs_type)
    assert len(df) == 2 and (df["seed"] >= EVAL_SEED_BASE).all()


def test_bc_on_kinematics(demos) -> None:
    pol = bc.train(bc.BCConfig.fast(), on_tiny(demos["kinematics"], "kinematics"), seed=0).policy
    assert pol.obs_type == "kinematics" and pol.obs_shape == (5, 5)
    assert pol.action_probs(demos["kinematics"][0].obs[0], None).shape == (5,)
    with pytest.raises(DriveILError, match="expects kinematics"):
        pol.action_probs(demos["features"][0].obs[0], None)


def test_dagger_two_rounds(expert) -> None:
    counting = CountingPolicy(expert)
    # A counting wrapper is no planner, so no Q-values to soften: hard labels.
    cfg = dataclasses.replace(dagger.DAggerConfig.fast(), label_temperature=0.0)
    res = dagger.train_with_expert(cfg, on_tiny(), counting, seed=0)
    recs = res.records
    assert [r["round"] for r in recs] == [0, 1]
    assert [r["beta"] for r in recs] == [1.0, 0.5]
    assert recs[0]["disagreement"] is None  # no learner drove round 0
    assert 0.0 <= recs[1]["disagreement"] <= 1.0
    assert recs[1]["regret"] is None  # the counting wrapper has no Q-values to read a cost from
    steps = [r["steps"] for r in recs]
    assert all(s > 0 for s in steps)
    assert [r["labels_cumulative"] for r in recs] == list(np.cumsum(steps))
    assert recs[-1]["dataset_size"] == sum(steps)
    assert counting.calls == sum(steps)  # one expert query per visited state
    assert res.expert_labels == res.summary()["expert_labels"] == recs[-1]["labels_cumulative"]
    assert res.env_steps == sum(r["states_visited"] for r in recs) and res.demos == 0
    seeds = [(r["first_seed"], r["last_seed"]) for r in recs]
    assert seeds == [(0, 1), (2, 3)]
    for r in recs:
        assert r["eval_episodes"] == 2 and r["eval_return"] is not None
        assert 0.0 <= r["eval_crash_rate"] <= 1.0
        assert r["wall_time_s"] >= r["collect_time_s"] + r["train_time_s"]
    assert res.policy.obs_type == "features"
    # same seed, same records (up to wall times)
    again = dagger.train_with_expert(cfg, on_tiny(), CountingPolicy(expert), seed=0)
    assert _strip_times(again.records) == _strip_times(recs)
    # The planner itself labels through its softmax (tie_labeler): the same hard labels, so the
    # same rollouts and learners; only the error measures differ (ties, and the regret).
    planner = dagger.train_with_expert(cfg, on_tiny(), expert, seed=0)
    measures = ("disagreement", "regret")
    strip = [{k: v for k, v in r.items() if k not in measures} for r in _strip_times(recs)]
    assert [
        {k: v for k, v in r.items() if k not in measures} for r in _strip_times(planner.records)
    ] == strip
    assert planner.records[1]["disagreement"] <= recs[1]["disagreement"]
    assert planner.records[1]["regret"] >= 0.0


def test_dagger_selective_queries_spend_the_label_budget_on_more_episodes(expert) -> None:
    """queries="lane_changes": after the expert's round 0 the learner drives alone, the expert is
    queried only where the labeler asks (every query is a label), each round spends exactly its
    budget unless the episode cap comes first, and the same seed gives the same records."""
    counting = CountingPolicy(expert)  # no planner: hard labels, and it counts the queries
    cfg = dataclasses.replace(
        dagger.DAggerConfig.fast(),
        queries="lane_changes",
        query_share=0.3,
        label_temperature=0.0,
        rounds=3,
        eval_episodes=0,
    )
    res = dagger.train_with_expert(cfg, on_tiny(), counting, seed=0)
    recs = res.records
    budget = cfg.episodes_per_round * dagger.episode_steps(PRESET)
    assert [r["beta"] for r in recs] == [1.0, 0.0, 0.0]
    assert recs[0]["steps"] == recs[0]["states_visited"]  # the expert's round: every state
    for r in recs[1:]:
        assert r["steps"] <= min(budget, r["states_visited"])
        assert r["steps"] == budget or r["episodes"] == cfg.max_episodes_per_round
    assert counting.calls == recs[-1]["labels_cumulative"] == sum(r["steps"] for r in recs)
    seeds = [(r["first_seed"], r["last_seed"]) for r in recs]
    assert all(b[0] == a[1] + 1 for a, b in zip(seeds, seeds[1:]))  # fresh seeds each round
    again = dagger.train_with_expert(cfg, on_tiny(), CountingPolicy(expert), seed=0)
    assert _strip_times(again.records) == _strip_times(recs)
    default = dataclasses.replace(cfg, queries="all")
    mixed = dagger.train_with_expert(default, on_tiny(), CountingPolicy(expert), seed=0)
    assert mixed.records[1]["beta"] == 0.5


def test_dagger_soft_labels(expert) -> None:
    """With a label temperature the learner fits softmax(Q / T), while the rollouts' expert part
    stays greedy: the pure-expert round 0 drives exactly as with hard labels."""
    cfg = dataclasses.replace(dagger.DAggerConfig.fast(), eval_episodes=0, label_temperature=0.0)
    hard = dagger.train_with_expert(cfg, on_tiny(), expert, seed=0)
    soft_cfg = dataclasses.replace(cfg, label_temperature=0.05)
    soft = dagger.train_with_expert(soft_cfg, on_tiny(), expert, seed=0)
    keys = ("steps", "behavior_return", "behavior_crash_rate", "first_seed", "last_seed")
    assert [soft.records[0][k] for k in keys] == [hard.records[0][k] for k in keys]
    assert soft.records[1]["disagreement"] is not None
    assert hard.records[1]["regret"] >= 0.0 and soft.records[1]["regret"] >= 0.0
    assert hard.records[0]["regret"] is None  # no learner drove round 0
    assert soft.config.label_temperature == 0.05
    with pytest.raises(DriveILError, match="soft labels need a planner expert"):
        dagger.train_with_expert(soft_cfg, on_tiny(), CountingPolicy(expert), seed=0)
    with pytest.raises(DriveILError, match="label_temperature"):
        dagger.train(dataclasses.replace(cfg, label_temperature=-1.0), on_tiny(), seed=0)


def test_dagger_default_distills_soft_labels_into_a_greedy_learner(expert, demos) -> None:
    """By default the learner fits softmax(Q / 1) and acts with its most likely action, in the
    rollouts and as the returned policy."""
    default = dagger.DAggerConfig()
    assert default.label_temperature == 1.0 and default.bc.greedy
    cfg = dataclasses.replace(dagger.DAggerConfig.fast(), eval_episodes=0)
    res = dagger.train(cfg, on_tiny(), seed=0)
    obs = np.concatenate([tr.obs for tr in demos["features"]])
    probs = res.policy.batch_probs(obs)
    stochastic = mlp.BCPolicy(
        res.policy.model,
        obs_type="features",
        obs_shape=res.policy.obs_shape,
        config=dataclasses.replace(res.policy.config, greedy=False),
    ).batch_probs(obs)
    assert (stochastic.max(1) < 1).all()  # soft labels: no one-hot softmax
    np.testing.assert_array_equal(probs, np.eye(5)[stochastic.argmax(1)])


def test_greedy_of_soft_is_the_greedy_planner(expert) -> None:
    """The driver DAgger builds from the soft labeler picks the greedy planner's action."""
    from drive_il.envs import make_env

    soft = labels.ExpertCache(labels.soft_expert(expert, 0.05))
    driver = Greedy(soft)
    env = make_env(PRESET)
    obs, _ = env.reset(seed=3)
    for _ in range(4):
        p_soft = soft.action_probs(obs, env)
        p_drive = driver.action_probs(obs, env)
        assert soft.queries == _ + 1  # the driver's query was a cache hit
        np.testing.assert_array_equal(p_drive, expert.action_probs(obs, env))
        assert p_soft.sum() == pytest.approx(1.0)
        assert p_soft[p_drive.argmax()] == p_soft.max()  # the greedy action is a most likely one
        obs, *_ = env.step(int(p_drive.argmax()))
    env.close()


def test_tie_labeler_gives_equivalent_actions_equal_probability(expert) -> None:
    """The disagreement's labeler: its argmax is the greedy planner's action, and an action the
    planner treats as IDLE (LANE_LEFT in the leftmost lane, ...) has exactly IDLE's probability,
    so a learner taking it is not counted as disagreeing."""
    from drive_il.envs import make_env
    from drive_il.planners.ttc_vi import candidate_groups

    labeler = labels.tie_labeler(expert)
    counting = CountingPolicy(expert)
    assert labels.tie_labeler(counting) is counting  # no planner: its own labeler
    env = make_env(PRESET)
    obs, _ = env.reset(seed=3)
    equivalents = 0
    for _ in range(6):
        p = labeler.action_probs(obs, env)
        greedy = expert.action_probs(obs, env)
        assert not labels.disagrees(np.array([greedy.argmax()]), p[None])[0]
        for a in candidate_groups(env.unwrapped)[1]:  # the actions that are IDLE here
            assert p[a] == p[1]
            if p[1] == p.max():
                assert not labels.disagrees(np.array([a]), p[None])[0]
            equivalents += a != 1
        obs, *_ = env.step(int(greedy.argmax()))
    env.close()
    assert equivalents > 0  # the states visited did hold equivalent actions


def test_dagger_with_initial_demos(expert, demos, tmp_path) -> None:
    init = demos["features"][:2]  # seeds 0, 1
    n0 = sum(len(t) for t in init)
    cfg = dagger.DAggerConfig(
        rounds=1,
        episodes_per_round=2,
        beta="exponential",
        queries="all",  # the beta mixture drives: with demos, even round 0 has a learner
        bc=bc.BCConfig.fast(),
        warm_start=True,
        eval_episodes=0,
    )
    res = dagger.train(cfg, on_tiny(init), seed=0)
    (rec,) = res.records
    assert (rec["first_seed"], rec["last_seed"]) == (2, 3)  # the demos' seeds are skipped
    assert rec["beta"] == 1.0 and rec["disagreement"] is not None  # a learner exists already
    assert rec["labels_cumulative"] == rec["dataset_size"] == n0 + rec["steps"]
    assert rec["eval_return"] is None
    assert res.demos == 2 and res.demo_steps == n0 and res.expert_labels == n0 + rec["steps"]
    path = res.save(tmp_path / "dagger.pt")
    ckpt = load_checkpoint(path)
    assert ckpt["kind"] == "dagger" and ckpt["records"][0]["steps"] == rec["steps"]
    back = load_policy(str(path))
    obs = init[0].obs
    np.testing.assert_array_equal(back.batch_probs(obs), res.policy.batch_probs(obs))
    with pytest.raises(DriveILError, match="carry 'features' observations, not 'ttc'"):
        dagger.train(dagger.DAggerConfig(), on_tiny(init, "ttc"), seed=0)
    with pytest.raises(DriveILError, match="dagger queries an expert"):
        dagger.train(cfg, on_tiny(init, expert=None), seed=0)


def test_imitation_bc_peer(demos, tmp_path) -> None:
    trajs = demos["ttc"]
    cfg = peer_bc.ImitationBCConfig.fast()
    res = peer_bc.train(cfg, on_tiny(trajs, "ttc"), seed=0)
    pol = res.policy
    assert pol.obs_type == "ttc" and pol.obs_shape == (3, 3, 10) and pol.input_dim == 90
    h = pol.history
    assert h["epochs"] == cfg.n_epochs == len(h["train_acc"])
    assert h["n_train"] == sum(len(t) for t in trajs)  # all demonstrations
    obs = np.concatenate([t.obs for t in trajs])
    probs = pol.batch_probs(obs)
    np.testing.assert_allclose(probs.sum(1), 1.0, atol=1e-12)
    np.testing.assert_allclose(pol.action_probs(obs[3], None), probs[3], rtol=1e-6)
    # probabilities are the SB3 policy's own distribution
    with torch.no_grad():
        sb3 = pol.sb3_policy.get_distribution(torch.from_numpy(obs.reshape(len(obs), -1)))
    np.testing.assert_allclose(probs, sb3.distribution.probs.numpy(), rtol=1e-5, atol=1e-7)
    again = peer_bc.train(cfg, on_tiny(trajs, "ttc"), seed=0).policy
    np.testing.assert_array_equal(again.batch_probs(obs), probs)
    path = res.save(tmp_path / "ibc.pt")
    back = load_policy(str(path))
    assert load_checkpoint(path)["kind"] == "imitation-bc"
    np.testing.assert_array_equal(back.batch_probs(obs), probs)
    with pytest.raises(DriveILError, match="mix observation types"):
        peer_bc.train(cfg, on_tiny(trajs + demos["features"][:1], "ttc"), seed=0)


def test_imitation_dagger_peer(expert, tmp_path) -> None:
    counting = CountingPolicy(expert)
    cfg = peer_dagger.ImitationDAggerConfig.fast()
    res = peer_dagger.train_with_expert(cfg, on_tiny(obs_type="ttc"), counting, seed=0)  # flat
    assert res.policy.obs_shape == (3, 3, 10)
    recs = res.records
    assert [r["beta"] for r in recs] == [1.0, 0.5]
    assert recs[0]["disagreement"] is None and 0.0 <= recs[1]["disagreement"] <= 1.0
    steps = [r["steps"] for r in recs]
    assert [r["labels_cumulative"] for r in recs] == list(np.cumsum(steps))
    assert counting.calls == sum(steps)
    assert res.expert_labels == recs[-1]["labels_cumulative"] == res.env_steps
    assert [(r["first_seed"], r["last_seed"]) for r in recs] == [(0, 1), (2, 3)]
    # round 0 executes the expert only: the same episodes as our DAgger's round 0 (the
    # planner decides from the simulator, whatever the observation type)
    ours = dagger.train(dagger.DAggerConfig.fast(), on_tiny(), seed=0).records[0]
    assert recs[0]["steps"] == ours["steps"]
    assert recs[0]["behavior_return"] == pytest.approx(ours["behavior_return"], rel=1e-6)
    path = res.save(tmp_path / "idagger.pt")
    ckpt = load_checkpoint(path)
    assert ckpt["kind"] == "imitation-dagger" and len(ckpt["records"]) == 2
    back = load_policy(str(path))
    x = np.zeros((2, 3, 3, 10), np.float32)
    np.testing.assert_array_equal(back.batch_probs(x), res.policy.batch_probs(x))


def test_imitation_gail_peer(demos, tmp_path) -> None:
    """imitation's GAIL trains on our demonstrations, is deterministic, and its checkpoint loads
    as a drive-il policy with the same probabilities."""
    cfg = peer_gail.ImitationGAILConfig.fast()
    res = peer_gail.train(cfg, on_tiny(demos["features"]), seed=0)
    assert res.stats["total_timesteps"] == res.env_steps >= cfg.total_timesteps
    obs = demos["features"][0].obs[:4]
    p = res.policy.batch_probs(obs)
    assert p.shape == (4, 5) and np.allclose(p.sum(1), 1.0)
    path = res.save(tmp_path / "gail.pt")
    assert load_checkpoint(path)["kind"] == "imitation-gail"
    np.testing.assert_allclose(load_policy(str(path)).batch_probs(obs), p)
    # the same run keeping every round's actor (2 rounds of 2 x 32 steps): training unchanged
    kept = dataclasses.replace(cfg, ppo_snapshot_every=1)
    again = peer_gail.train(kept, on_tiny(demos["features"]), seed=0)
    np.testing.assert_allclose(again.policy.batch_probs(obs), p)
    assert [s["env_steps"] for s in again.model["round_policies"]] == [64, 128]
    last = round_policy(again.model, -1, "last")
    np.testing.assert_allclose(last.batch_probs(obs), p)
    with pytest.raises(DriveILError, match="demo_batch_size"):
        big = dataclasses.replace(cfg, demo_batch_size=10_000)
        peer_gail.train(big, on_tiny(demos["features"]), seed=0)
    with pytest.raises(DriveILError, match="features"):
        peer_gail.train(cfg, on_tiny(demos["ttc"], "ttc"), seed=0)


def test_cli_train_bc(demos, tmp_path) -> None:
    from drive_il.cli import build_parser
    from drive_il.data import save_dataset

    data = save_dataset(tmp_path / "demos", demos["features"], {"expert": "fast"})
    parser = build_parser()
    out = tmp_path / "m.pt"
    argv = ["train", "bc", "--demos", str(data), "--out", str(out), "--epochs", "3"]
    args = parser.parse_args([*argv, "--hidden-sizes", "16", "--quiet", "--json"])
    result = args.func(args)
    json.dumps(result)  # a JSON-able summary
    assert result["epochs"] <= 3 and result["demo_steps"] == sum(len(t) for t in demos["features"])
    pol = load_policy(str(out))
    assert pol.config.hidden_sizes == (16,) and pol.config.max_epochs == 3
    assert load_checkpoint(out)["extra"]["source"]["expert"] == "fast"
    args = parser.parse_args([*argv, "--quiet"])
    with pytest.raises(DriveILError, match="exists"):
        args.func(args)
    args = parser.parse_args([*argv, "--overwrite", "--obs-type", "ttc", "--quiet"])
    with pytest.raises(DriveILError, match="not 'ttc'"):
        args.func(args)
    args = parser.parse_args(
        ["train", "dagger", "--expert", "nobody", "--out", str(tmp_path / "d.pt"), "--quiet"]
    )
    with pytest.raises(DriveILError, match="unknown expert"):
        args.func(args)


@pytest.mark.slow
def test_dagger_same_records_with_two_workers(expert) -> None:
    cfg = dagger.DAggerConfig.fast()
    one = dagger.train_with_expert(cfg, on_tiny(), expert, seed=3, workers=1)
    two = dagger.train_with_expert(cfg, on_tiny(), expert, seed=3, workers=2)
    assert _strip_times(one.records) == _strip_times(two.records)


# -- through the registry and the command line ----------------------------------------------------
CONTRACT_LEARNERS = [
    name
    for name, e in registry.LEARNERS.items()
    # planner-based: test_reward_learners; logged (d3rlpy): test_learners, test_d3rlpy_peer
    if e.family in ("cloning", "peers") and not e.planner_based and not e.logged
]


@pytest.mark.parametrize("name", CONTRACT_LEARNERS)
def test_every_cloning_and_peer_learner_trains_saves_loads_and_acts(name, demos, tmp_path) -> None:
    """Each learner of the two families, as the command line and the bench run it: the registry
    entry's module trains on tiny-preset demonstrations (DAgger's also query the expert), the
    result saves, ``load_model`` rebuilds the same policy, and it drives an episode."""
    entry = registry.get(name)
    cfg = dataclasses.replace(entry.config_class().fast(), **dict(entry.defaults))
    res = entry.load().train(cfg, on_tiny(demos["features"]), seed=0)
    assert res.algo == name and res.demos == 4 and res.summary()["algo"] == name
    assert res.expert_labels >= res.demo_steps == sum(len(t) for t in demos["features"])
    path = res.save(tmp_path / f"{name}.pt")
    assert load_checkpoint(path)["kind"] == name
    back = registry.load_model(path)
    obs = np.concatenate([t.obs for t in demos["features"]])
    np.testing.assert_allclose(back.batch_probs(obs), res.policy.batch_probs(obs), atol=1e-12)
    assert back.name == name  # the file's stem
    df = evaluate(back, PRESET, 1, obs_type="features")
    assert len(df) == 1 and df["length"].iloc[0] > 0


def test_cli_train_dagger_from_an_expert_and_from_a_dataset(demos, tmp_path) -> None:
    """``train dagger --expert NAME [--episodes N | --demos DIR]``: the expert labels; collected or
    loaded demonstrations are the initial dataset, and their seeds are skipped."""
    from drive_il.cli import build_parser
    from drive_il.data import save_dataset

    parser = build_parser()
    small = ["--rounds", "2", "--episodes-per-round", "1", "--queries", "all"]
    small += ["--eval-episodes", "0", "--epochs", "2", "--hidden-sizes", "16", "--quiet"]
    out = tmp_path / "d.pt"
    args = parser.parse_args(
        ["train", "dagger", "--expert", "fast", "--preset", PRESET, "--episodes", "2"]
        + ["--seed", "1", "--out", str(out), *small]
    )
    result = args.func(args)
    assert result["demos"] == 2 and result["rounds"] == 2
    ckpt = load_checkpoint(out)
    assert ckpt["extra"]["source"]["seeds"] == [10000, 10001]
    assert [r["first_seed"] for r in ckpt["records"]] == [10002, 10003]  # demos' seeds skipped
    assert ckpt["config"]["rounds"] == 2 and ckpt["config"]["bc"]["hidden_sizes"] == [16]
    assert isinstance(load_policy(str(out)), mlp.BCPolicy)
    data = save_dataset(tmp_path / "demos", demos["features"][:2], {"expert": "fast"})
    out2 = tmp_path / "d2.pt"
    argv = ["train", "dagger", "--demos", str(data), "--expert", "fast", "--out", str(out2)]
    args = parser.parse_args([*argv, *small])
    result = args.func(args)
    assert result["demos"] == 2 and result["expert_labels"] > result["demo_steps"]
    assert [r["first_seed"] for r in load_checkpoint(out2)["records"]] == [2, 3]


def test_dagger_queries_the_expert_that_recorded_its_dataset(demos, tmp_path) -> None:
    """``train dagger --demos DIR`` without ``--expert``: the dataset's recording expert labels;
    a dataset that names none is refused before any work, naming the missing option."""
    from drive_il.algos import registry
    from drive_il.cli import build_parser
    from drive_il.cli.train import source_from_args
    from drive_il.data import save_dataset

    entry, parser = registry.get("dagger"), build_parser()
    named = save_dataset(tmp_path / "named", demos["features"][:2], {"expert": "cautious"})
    out = ["--out", str(tmp_path / "m.pt")]
    args = parser.parse_args(["train", "dagger", "--demos", str(named), *out])
    assert source_from_args(args, entry).load().expert == "cautious"
    bare = save_dataset(tmp_path / "bare", demos["features"][:2], {})
    args = parser.parse_args(["train", "dagger", "--demos", str(bare), *out])
    with pytest.raises(DriveILError, match="the dataset names none: give --expert NAME"):
        source_from_args(args, entry)


def _run_cli(argv: list[str]) -> int:
    """``drive-il ARGV`` in this process: its exit code (parse errors exit through SystemExit)."""
    from drive_il.cli import main

    try:
        return main(argv)
    except SystemExit as e:
        return int(e.code or 0)


BAD_TRAIN_INPUT = [
    (["dagger", "--expert", "fast", "--rounds", "0"], "rounds must be >= 1"),
    (["dagger", "--expert", "fast", "--beta-rampdown", "-1"], "beta_rampdown must be >= 1"),
    (["dagger", "--expert", "fast", "--queries", "some"], "invalid choice: 'some'"),
    (["dagger", "--expert", "fast", "--query-share", "2"], "query_share must lie in"),
    (["dagger", "--expert", "fast", "--label-temperature", "-1"], "label_temperature"),
    (["dagger", "--expert", "fast", "--rounds", "200"], "exceed the 10000 episode seeds"),
    (["dagger", "--expert", "nobody"], "unknown expert"),
    (["dagger", "--preset", PRESET], "give --demos DIR or --expert"),
    (["imitation-bc", "--expert", "fast", "--episodes", "2", "--lr", "nan"], "--lr"),
    (["imitation-bc", "--expert", "fast", "--episodes", "2", "--n-epochs", "0"], "n_epochs"),
    (["imitation-dagger", "--expert", "fast", "--beta-decay", "0"], "beta_decay"),
    (["imitation-gail", "--expert", "fast", "--episodes", "2", "--n-envs", "0"], "n_envs"),
    (["imitation-gail", "--expert", "fast", "--episodes", "2", "--activation", "x"], "'x'"),
]


@pytest.mark.parametrize("argv, needle", BAD_TRAIN_INPUT)
def test_bad_learner_input_is_one_line_exit_2_and_writes_nothing(
    argv, needle, tmp_path, capsys
) -> None:
    out = tmp_path / "m.pt"
    code = _run_cli(["train", *argv, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("drive-il: error:") and needle in lines[0], err
    assert list(tmp_path.iterdir()) == []


def test_bad_learner_input_through_the_console_script(tmp_path) -> None:
    """The same contract from a fresh process (one case: each start costs seconds)."""
    out = tmp_path / "m.pt"
    argv, needle = BAD_TRAIN_INPUT[0]
    p = subprocess.run(
        [sys.executable, "-m", "drive_il", "train", *argv, "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert p.stderr.strip().splitlines() == [f"drive-il: error: {needle}, got 0"]
    assert list(tmp_path.iterdir()) == []
