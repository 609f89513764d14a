"""Bayesian REX on a T-REX network's last-layer embedding: the embedding counts against the torch
module's penultimate activations, the composite reward w . e(phi) + c, the embedding posterior's
state and policy feature expectations, the refusals of models that give no embedding, and a
training run on a ladder (no simulator rollouts)."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from drive_il.algos.base import Demos
from drive_il.algos.reward import brex, posterior
from drive_il.algos.reward.model import (
    LearnedReward,
    embedding,
    embedding_reward,
    mean_reward,
    reward_from_state,
    reward_state,
)
from drive_il.errors import DriveILError
from drive_il.spaces import FEATURE_INDEX, N_FEATURES
from drive_il.types import Trajectory


def _torch_net(hidden: tuple[int, ...], seed: int = 0):
    import torch

    from drive_il.algos.reward.nets import reward_net

    torch.manual_seed(seed)
    net = reward_net(hidden, 0.0)
    with torch.no_grad():
        net.phi_mean.copy_(torch.linspace(-0.5, 0.5, N_FEATURES))
        net.phi_std.copy_(torch.linspace(0.5, 2.0, N_FEATURES))
    return net


def _penultimate(net, phi: np.ndarray) -> np.ndarray:
    """The torch module's activations entering its last linear layer."""
    import torch

    with torch.no_grad():
        z = (
            torch.as_tensor(phi, dtype=torch.float64) - net.phi_mean.double()
        ) / net.phi_std.double()
        return net.net[:-1].double()(z).numpy()


def _traj(features: np.ndarray, seed: int = 0) -> Trajectory:
    t = len(features)
    return Trajectory(
        obs=np.zeros((t + 1, 1), dtype=np.float32), acts=np.ones(t, dtype=np.int64),
        rews=np.zeros(t), features=features, behavior_probs=np.full((t, 5), 0.2),
        terminated=False, truncated=True, seed=seed,
    )  # fmt: skip


def _save_trex(path, members: list[LearnedReward], kind: str = "trex") -> str:
    from drive_il.checkpoints import save_checkpoint

    model = {
        "reward": reward_state(mean_reward(members, 0.25)),
        "members": [reward_state(m) for m in members],
    }
    save_checkpoint(path, kind, {"config": {}, "model": model})
    return str(path)


def test_embedding_counts_are_the_networks_penultimate_activations_summed():
    from drive_il.algos.reward.nets import learned_reward

    net = _torch_net((6, 4))
    rng = np.random.default_rng(0)
    trajs = [_traj(rng.normal(size=(t, N_FEATURES))) for t in (5, 3)]
    cols, sc = brex.subset_scales(("collision", "speed"), ())
    ranked = brex.scored(trajs, [1.0, 0.0], ["a", "b"], cols, sc, 1.0)
    assert ranked.counts.shape == (2, 2)  # hand counts first
    again = ranked.recounted(functools.partial(embedding, learned_reward(net)), 0.9)
    for tr, got in zip(trajs, again.counts, strict=True):
        act = _penultimate(net, tr.features)  # (T, 4)
        assert act.shape == (len(tr.features), 4) and (act >= 0).all()
        np.testing.assert_allclose(got, (0.9 ** np.arange(len(act))) @ act, rtol=1e-6, atol=1e-9)
    assert list(again.scores) == [1.0, 0.0] and again.labels == ("a", "b")
    with pytest.raises(DriveILError, match="no per-step features"):
        brex.Ranked(ranked.counts, ranked.scores, ranked.labels).recounted(np.abs, 1.0)


def test_composite_reward_is_w_dot_embedding_plus_bias_and_round_trips():
    import torch

    from drive_il.algos.reward.nets import learned_reward

    tnet = _torch_net((5, 3), seed=1)
    net = learned_reward(tnet)
    phi = np.random.default_rng(1).normal(size=(7, N_FEATURES))
    w = np.array([0.6, -0.8, 0.0])
    r = embedding_reward(net, w, bias=0.3)
    np.testing.assert_allclose(r(phi), embedding(net, phi) @ w + 0.3, atol=1e-12)
    with torch.no_grad():  # the torch module with its last layer replaced by (w, 0.3)
        tnet.net[-1].weight.copy_(torch.as_tensor(w[None, :]))
        tnet.net[-1].bias.fill_(0.3)
        want = tnet.double()(torch.as_tensor(phi)).numpy()
    np.testing.assert_allclose(r(phi), want, rtol=1e-6, atol=1e-9)
    back = reward_from_state(reward_state(r))
    np.testing.assert_allclose(back(phi), r(phi), atol=1e-12)
    with pytest.raises(DriveILError, match="width 3"):
        embedding_reward(net, np.ones(4))
    linear = learned_reward(_torch_net(()))
    with pytest.raises(DriveILError, match="no hidden layers"):
        embedding_reward(linear, np.ones(N_FEATURES))


def _embedding_posterior(net: LearnedReward) -> posterior.RewardPosterior:
    d = net.layers[-1][0].shape[0]
    rng = np.random.default_rng(2)
    s = rng.normal(size=(50, d))
    return posterior.RewardPosterior(
        features=posterior.embedding_names(d),
        scales=np.ones(d),
        samples=s / np.linalg.norm(s, axis=1, keepdims=True),
        log_post=-np.arange(50, dtype=float),
        mu_demo=rng.normal(size=d),
        value_gamma=0.95,
        mu_random=rng.normal(size=d),
        embedding=net,
    )


def test_embedding_posterior_state_and_policy_feature_expectations():
    from drive_il.algos.reward.nets import learned_reward

    tnet = _torch_net((4, 3), seed=3)
    post = _embedding_posterior(learned_reward(tnet))
    assert post.features == ("emb0", "emb1", "emb2")
    again = posterior.posterior_from_state(post.state())
    np.testing.assert_array_equal(again.samples, post.samples)
    phi = np.random.default_rng(3).normal(size=(6, N_FEATURES))
    np.testing.assert_allclose(again.feature_map(phi), _penultimate(tnet, phi), atol=1e-9)
    eps = [np.random.default_rng(s).normal(size=(t, N_FEATURES)) for s, t in ((4, 6), (5, 2))]
    mu = again.policy_mu(eps)  # mean discounted embedding counts
    want = np.mean([(0.95 ** np.arange(len(f))) @ _penultimate(tnet, f) for f in eps], axis=0)
    np.testing.assert_allclose(mu, want, rtol=1e-6, atol=1e-9)
    out = again.evaluate(mu, alpha=0.05, delta=0.5)
    assert out["value_mean"] == pytest.approx(float((post.samples @ mu).mean()))
    with pytest.raises(DriveILError, match="embedding"):
        again.weights("mean")  # no weights on the hand-crafted features
    with pytest.raises(DriveILError, match="inconsistent"):
        dataclasses.replace(post, features=("a", "b", "c"))
    hand = posterior.RewardPosterior(
        features=("collision", "speed"), scales=np.array([10.0, 1.0]),
        samples=np.array([[0.6, 0.8]]), log_post=np.zeros(1), mu_demo=np.zeros(2),
        value_gamma=1.0,
    )  # fmt: skip
    cols = [FEATURE_INDEX["collision"], FEATURE_INDEX["speed"]]
    want_hand = np.mean([f[:, cols].sum(0) for f in eps], axis=0) * [10.0, 1.0]
    np.testing.assert_allclose(hand.policy_mu(eps), want_hand)


def _members(hidden: tuple[int, ...], n: int = 3) -> list[LearnedReward]:
    from drive_il.algos.reward.nets import learned_reward

    return [learned_reward(_torch_net(hidden, seed=s)) for s in range(n)]


def test_load_trex_network_picks_a_member_or_the_ensemble(tmp_path):
    members = _members((5,))
    path = _save_trex(tmp_path / "trex.pt", members)
    phi = np.random.default_rng(4).normal(size=(3, N_FEATURES))
    net, what = brex.load_trex_network(path, 1)
    np.testing.assert_allclose(embedding(net, phi), embedding(members[1], phi))
    assert "member 1 of 3" in what
    ens, what = brex.load_trex_network(path, -1)
    assert embedding(ens, phi).shape == (3, 15) and "all 3 members" in what
    np.testing.assert_allclose(embedding(ens, phi)[:, 5:10], embedding(members[1], phi))
    assert (
        "drex model" in brex.load_trex_network(_save_trex(tmp_path / "d.pt", members, "drex"), 0)[1]
    )


@pytest.mark.parametrize(
    ("make", "member", "needle"),
    [
        (lambda p: _save_trex(p, _members(())), 0, "without hidden layers"),
        (lambda p: _save_trex(p, _members((4,)), kind="bc"), 0, "is a bc model, not a T-REX"),
        (lambda p: _save_trex(p, _members((4,), n=2)), 2, "trex_member 2 is out of range"),
        (lambda p: (p.write_text("not a model\n"), str(p))[1], 0, "not a drive-il model"),
        (lambda p: str(p), 0, "not found"),
    ],
)
def test_load_trex_network_refuses_what_gives_no_embedding(tmp_path, make, member, needle):
    path = make(tmp_path / "m.pt")
    with pytest.raises(DriveILError) as e:
        brex.load_trex_network(path, member)
    assert needle in str(e.value) and "\n" not in str(e.value)
    cfg = dataclasses.replace(
        brex.BREXConfig.fast(), feature_source="trex", trex_model=path, trex_member=member
    )
    with pytest.raises(DriveILError, match=needle):
        cfg.validate()  # before any work


def test_train_on_a_ladder_samples_over_the_embedding(tmp_path):
    members = _members((6,))
    path = _save_trex(tmp_path / "trex.pt", members)
    rng = np.random.default_rng(5)
    groups = [[_traj(rng.normal(loc=g, size=(8, N_FEATURES)), seed=g)] for g in range(3)]
    cols, sc = brex.subset_scales(brex.DEFAULT_FEATURES, brex.DEFAULT_SCALES)
    ranked = brex.ladder(groups, cols, sc, 1.0)
    demos = Demos(tuple(groups[-1]), expert="fast", preset="tiny")
    cfg = dataclasses.replace(
        brex.BREXConfig.fast(), feature_source="trex", trex_model=path, random_episodes=0
    )
    res = brex.train(cfg, demos, seed=0, ranked=ranked)
    assert res.stats["embedding_dim"] == 6 and res.stats["pairs"] == 3
    post = posterior.posterior_from_state(res.model["posterior"])
    e = [embedding(members[0], g[0].features).sum(0) for g in groups]
    np.testing.assert_allclose(post.mu_demo, e[-1], rtol=1e-9)
    # the likelihood ran on the embedding counts: its best sample orders them as it must
    lp = brex.bradley_terry_log_likelihood(np.array(e), ranked.pairs(), cfg.beta)
    assert lp(post.map_sample()[None])[0] == pytest.approx(post.log_post.max(), rel=1e-9)
    # the planner's reward: the mean direction over the frozen embedding, levelled at the
    # demonstrations' smallest step value
    w = post.mean_direction()
    reward = reward_from_state(res.model["reward"])
    phi = demos.trajectories[0].features
    np.testing.assert_allclose(
        reward(phi), embedding(members[0], phi) @ w + res.stats["reward_bias"]
    )
    assert reward(phi).min() == pytest.approx(0.0, abs=1e-12)
    assert res.policy.reward(phi) == pytest.approx(reward(phi))
    loaded = brex.load_policy(res.model, "brex")
    np.testing.assert_allclose(loaded.reward(phi), reward(phi))
    none = brex.train(dataclasses.replace(cfg, trex_level="none"), demos, seed=0, ranked=ranked)
    np.testing.assert_allclose(none.policy.reward(phi), embedding(members[0], phi) @ w)
