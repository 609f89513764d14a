"""Behavioral cloning (drive_il.algos.cloning: bc, arrays, mlp) and the pure pieces of DAgger
(cloning.labels, cloning.dagger's config) on synthetic arrays; the configs' command-line options."""

from __future__ import annotations

import argparse
import dataclasses
import pickle

import numpy as np
import pytest
import torch

from drive_il.algos.base import Demos, Result
from drive_il.algos.cloning import arrays, bc, dagger, labels, mlp
from drive_il.errors import DriveILError
from drive_il.spaces import N_ACTIONS, N_FEATURES
from drive_il.types import Trajectory

torch.set_num_threads(1)

CFG = bc.BCConfig(hidden_sizes=(32,), batch_size=32, max_epochs=60, patience=60, lr=3e-3)


def separable(n: int = 300, d: int = 6, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Labels = argmax of a fixed linear map: linearly separable, all five actions present."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, d)).astype(np.float32) * 3.0 + 1.0  # not standardized
    w = rng.normal(size=(d, N_ACTIONS))
    return x, (x @ w).argmax(1)


def traj(
    obs: np.ndarray, acts: np.ndarray, seed: int = 0, obs_type: str = "features"
) -> Trajectory:
    t = len(acts)
    return Trajectory(
        obs=np.asarray(obs, dtype=np.float32),
        acts=np.asarray(acts, dtype=np.int64),
        rews=np.zeros(t),
        features=np.zeros((t, N_FEATURES)),
        behavior_probs=np.full((t, N_ACTIONS), 1.0 / N_ACTIONS),
        terminated=False,
        truncated=True,
        seed=seed,
        obs_type=obs_type,
    )


def feature_demos(n_eps: int = 4, t: int = 6, shape: tuple[int, ...] = (125,)) -> list[Trajectory]:
    rng = np.random.default_rng(1)
    return [
        traj(rng.uniform(-1, 1, size=(t + 1, *shape)), rng.integers(0, N_ACTIONS, t), seed=i)
        for i in range(n_eps)
    ]


def demos_of(trajs: list[Trajectory]) -> Demos:
    return Demos(tuple(trajs), obs_type=trajs[0].obs_type if trajs else "features")


def save_model(policy: mlp.BCPolicy, path, kind: str = "bc", extra: dict | None = None):  # noqa: ANN001
    """Save a policy as learner ``kind`` would (its model is the policy's payload)."""
    res = Result(kind, policy, policy.config, policy.payload(), train_time_s=0.0)
    return res.save(path, extra=extra)


@pytest.fixture(scope="module")
def fitted() -> mlp.Fit:
    x, y = separable()
    return bc.train_on_arrays(CFG, x, y, seed=0, obs_type="synthetic")


def test_fits_a_separable_labeling(fitted: mlp.Fit) -> None:
    h = fitted.history
    assert h["train_loss"][-1] < 0.5 * h["train_loss"][0]
    assert bc.fit_stats(fitted)["train_accuracy"] == h["final_train_acc"] > 0.95
    assert h["val_acc"][h["best_epoch"] - 1] > 0.85
    assert h["n_train"] + h["n_val"] == 300 and h["n_val"] == 60  # 20 % held out
    assert len(h["train_loss"]) == len(h["val_loss"]) == h["epochs"]
    assert h["wall_time_s"] > 0


def test_normalization_stored_in_the_model(fitted: mlp.Fit) -> None:
    state = fitted.policy.model.state_dict()
    assert {"obs_mean", "obs_std"} <= set(state)
    np.testing.assert_allclose(state["obs_mean"].numpy(), 1.0, atol=0.6)
    np.testing.assert_allclose(state["obs_std"].numpy(), 3.0, atol=0.6)


def test_probabilities(fitted: mlp.Fit) -> None:
    x, _ = separable(n=20, seed=5)
    pol = fitted.policy
    batch = pol.batch_probs(x)
    assert batch.shape == (20, N_ACTIONS) and batch.dtype == np.float64
    for i in range(20):
        p = pol.action_probs(x[i], None)
        assert p.shape == (N_ACTIONS,) and p.dtype == np.float64 and (p >= 0).all()
        assert abs(p.sum() - 1.0) < 1e-12
        # float32 logits: batched and single-row matmuls agree to float32 precision only.
        np.testing.assert_allclose(p, batch[i], rtol=1e-5, atol=1e-8)
    # a stochastic policy: act samples from the distribution
    rng = np.random.default_rng(0)
    acts = {pol.act(x[0], None, rng) for _ in range(200)}
    assert acts <= set(range(N_ACTIONS))


def test_same_seed_same_model_and_global_rng_untouched() -> None:
    x, y = separable(n=120)
    torch.manual_seed(123)
    before = torch.get_rng_state()
    cfg = dataclasses.replace(CFG, max_epochs=5)
    a = bc.train_on_arrays(cfg, x, y, seed=7, obs_type="synthetic").policy
    b = bc.train_on_arrays(cfg, x, y, seed=7, obs_type="synthetic").policy
    c = bc.train_on_arrays(cfg, x, y, seed=8, obs_type="synthetic").policy
    assert torch.equal(torch.get_rng_state(), before)
    np.testing.assert_array_equal(a.batch_probs(x), b.batch_probs(x))
    assert not np.array_equal(a.batch_probs(x), c.batch_probs(x))


def test_early_stopping_restores_the_best_epoch() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 8)).astype(np.float32)
    y = rng.integers(0, N_ACTIONS, 200)  # pure noise: validation loss rises soon
    groups = np.repeat(np.arange(20), 10)
    cfg = bc.BCConfig(hidden_sizes=(64, 64), lr=1e-2, max_epochs=200, patience=3)
    res = bc.train_on_arrays(cfg, x, y, seed=0, obs_type="synthetic", groups=groups)
    h = res.history
    assert h["stopped_early"] and h["epochs"] < 200
    assert h["epochs"] == h["best_epoch"] + cfg.patience
    # the returned weights are the best epoch's: recompute its validation loss
    _, val = arrays.split_groups(groups, cfg.val_fraction, np.random.default_rng(0))
    assert h["n_val"] == val.sum() == 40  # whole episodes (groups of 10)
    logits = res.policy.logits(x[val])
    loss = torch.nn.functional.cross_entropy(torch.from_numpy(logits), torch.from_numpy(y[val]))
    assert float(loss) == pytest.approx(h["val_loss"][h["best_epoch"] - 1], rel=1e-5)


def test_split_groups_holds_out_whole_groups() -> None:
    g = np.repeat([3, 1, 4, 1, 5, 9, 2, 6], 4)
    tr, va = arrays.split_groups(g, 0.25, np.random.default_rng(0))
    assert (tr ^ va).all()
    assert not set(g[tr]) & set(g[va])
    assert len(set(g[va])) == round(0.25 * len(set(g)))
    # one group: nothing held out; two groups: one each way
    tr, va = arrays.split_groups(np.zeros(5, int), 0.2, np.random.default_rng(0))
    assert tr.all() and not va.any()
    tr, va = arrays.split_groups(np.array([0, 0, 1]), 0.01, np.random.default_rng(0))
    assert tr.any() and va.any()


def test_no_validation_split_runs_all_epochs() -> None:
    x, y = separable(n=64)
    cfg = dataclasses.replace(CFG, val_fraction=0.0, max_epochs=4)
    h = bc.train_on_arrays(cfg, x, y, seed=0, obs_type="synthetic").history
    assert h["epochs"] == h["best_epoch"] == 4 and h["n_val"] == 0 and h["val_loss"] == []


def test_train_on_trajectories_flattens_any_obs_type() -> None:
    demos = [
        traj(np.random.default_rng(i).uniform(0, 1, (6, 3, 3, 10)), np.arange(5) % 5, i, "ttc")
        for i in range(3)
    ]
    res = bc.train(bc.BCConfig.fast(), demos_of(demos), seed=0)
    pol = res.policy
    assert pol.obs_type == "ttc" and pol.obs_shape == (3, 3, 10) and pol.input_dim == 90
    assert pol.action_probs(demos[0].obs[0], None).shape == (N_ACTIONS,)
    assert res.stats["n_train"] + res.stats["n_val"] == 15
    with pytest.raises(DriveILError, match="expects ttc observations"):
        pol.action_probs(np.zeros(125), None)


def test_save_load_round_trip(fitted: mlp.Fit, tmp_path) -> None:
    from drive_il.algos.registry import policy_from_checkpoint
    from drive_il.checkpoints import load_checkpoint
    from drive_il.policies import load_policy

    pol = fitted.policy
    extra = {"note": "x", "score": np.float32(0.5), "seeds": np.arange(3), "nested": (1, 2.0)}
    for kind in ("bc", "dagger"):
        path = save_model(pol, tmp_path / f"{kind}.pt", kind=kind, extra=extra)
        raw = torch.load(path, weights_only=True)  # plain containers and tensors only
        assert raw["kind"] == kind and raw["extra"]["seeds"] == [0, 1, 2]
        ckpt = load_checkpoint(path)
        back = policy_from_checkpoint(ckpt, "back")
        x, _ = separable(n=30, seed=9)
        np.testing.assert_array_equal(back.batch_probs(x), pol.batch_probs(x))
        np.testing.assert_array_equal(back.action_probs(x[0], None), pol.action_probs(x[0], None))
        assert back.config == pol.config and back.obs_type == "synthetic"
        via_cli = load_policy(str(path))
        assert via_cli.name == kind
        np.testing.assert_array_equal(via_cli.batch_probs(x), pol.batch_probs(x))


def test_greedy_policy_takes_the_most_likely_action(fitted: mlp.Fit, tmp_path) -> None:
    """``greedy``: the same network, one-hot on the softmax's argmax, in memory and on disk."""
    from drive_il.policies import load_policy

    stochastic = fitted.policy
    cfg = dataclasses.replace(stochastic.config, greedy=True)
    greedy = mlp.BCPolicy(stochastic.model, obs_type="synthetic", obs_shape=(6,), config=cfg)
    x, _ = separable(n=50, seed=4)
    soft, hard = stochastic.batch_probs(x), greedy.batch_probs(x)
    assert (soft.max(1) < 1).all()  # the softmax itself is not one-hot here
    np.testing.assert_array_equal(hard, np.eye(N_ACTIONS)[soft.argmax(1)])
    np.testing.assert_array_equal(greedy.action_probs(x[0]), hard[0])
    rng = np.random.default_rng(0)
    assert {greedy.act(x[0], None, rng) for _ in range(20)} == {int(soft[0].argmax())}
    back = load_policy(str(save_model(greedy, tmp_path / "greedy.pt", kind="dagger")))
    np.testing.assert_array_equal(back.batch_probs(x), hard)
    # greedy:PATH makes any saved stochastic model act the same way.
    saved = save_model(stochastic, tmp_path / "stochastic.pt", kind="dagger")
    wrapped = load_policy("greedy:" + str(saved))
    assert wrapped.name.startswith("greedy:") and wrapped.obs_type == "synthetic"
    np.testing.assert_array_equal(wrapped.batch_probs(x), hard)
    np.testing.assert_array_equal(wrapped.action_probs(x[3], None), hard[3])
    with pytest.raises(DriveILError, match="unknown policy 'nope'"):
        load_policy("greedy:nope")
    ties = np.array([[0.4, 0.4, 0.1, 0.05, 0.05], [0.1, 0.2, 0.3, 0.3, 0.1]])
    np.testing.assert_array_equal(greedy._decide(ties), [[0, 1, 0, 0, 0], [0, 0, 1, 0, 0]])


def test_corrupt_checkpoint() -> None:
    from drive_il.algos.registry import policy_from_checkpoint

    with pytest.raises(DriveILError, match="no model payload"):
        policy_from_checkpoint({"kind": "bc"}, "m")
    for kind in ("bc", "dagger"):
        with pytest.raises(DriveILError, match="architecture"):
            bc.load_policy({"arch": {"family": "other"}, "config": {}}, "m")
        ckpt = {"kind": kind, "model": {"arch": {"family": mlp.ARCH_FAMILY, "input_dim": 3}}}
        with pytest.raises(DriveILError, match=f"corrupt {kind} model"):
            policy_from_checkpoint(ckpt, "m")


def test_pickle_round_trip(fitted: mlp.Fit) -> None:
    back = pickle.loads(pickle.dumps(fitted.policy))
    x, _ = separable(n=10, seed=3)
    np.testing.assert_array_equal(back.batch_probs(x), fitted.policy.batch_probs(x))


def test_final_train_figures_are_the_returned_policys() -> None:
    """The per-epoch train figures are running means over minibatches; the summary's are the
    returned policy's own, on the whole training split (here all of it: no validation)."""
    x, y = separable()
    cfg = dataclasses.replace(CFG, val_fraction=0.0, max_epochs=3)
    res = bc.train_on_arrays(cfg, x, y, seed=0, obs_type="synthetic")
    probs = res.policy.batch_probs(x)
    acc = float(np.mean(probs.argmax(1) == y))
    loss = float(-np.mean(np.log(probs[np.arange(len(y)), y])))
    assert bc.fit_stats(res)["train_accuracy"] == pytest.approx(acc, abs=1e-6)
    assert bc.fit_stats(res)["train_loss"] == pytest.approx(loss, rel=1e-4)
    assert res.history["best_epoch"] == res.history["epochs"] == 3


def test_running_train_figures_are_those_the_minibatches_trained_on() -> None:
    """With one minibatch per epoch, epoch 2's running figures are those of the weights after
    epoch 1 on the whole training split: a one-epoch training's final figures."""
    x, y = separable()
    cfg = dataclasses.replace(CFG, val_fraction=0.0, batch_size=len(y), max_epochs=2)
    two = bc.train_on_arrays(cfg, x, y, seed=0, obs_type="synthetic").history
    one = bc.train_on_arrays(
        dataclasses.replace(cfg, max_epochs=1), x, y, seed=0, obs_type="synthetic"
    ).history
    assert two["train_loss"][1] == pytest.approx(one["final_train_loss"], rel=1e-6)
    assert two["train_acc"][1] == pytest.approx(one["final_train_acc"], abs=1e-6)
    assert two["train_loss"][0] == one["train_loss"][0]


def test_fused_adam_is_torchs_adam_bit_for_bit() -> None:
    def model() -> torch.nn.Module:
        torch.manual_seed(0)
        return torch.nn.Sequential(torch.nn.Linear(6, 16), torch.nn.ReLU(), torch.nn.Linear(16, 5))

    x, y = (torch.from_numpy(a) for a in separable(n=64))
    ours, ref = model(), model()
    opt = mlp.FusedAdam(list(ours.parameters()), lr=3e-3, weight_decay=1e-2)
    ref_opt = torch.optim.Adam(ref.parameters(), lr=3e-3, weight_decay=1e-2, fused=True)
    for _ in range(5):
        for m, o in ((ours, opt), (ref, ref_opt)):
            o.zero_grad()
            torch.nn.functional.cross_entropy(m(x), y).backward()
            o.step()
    for a, b in zip(ours.parameters(), ref.parameters(), strict=True):
        assert torch.equal(a, b)
    assert not torch.equal(ours[0].weight, model()[0].weight)  # it did move
    ours[0].weight.grad = None
    with pytest.raises(RuntimeError, match="no gradient"):
        opt.step()


def test_warm_start_continues_from_init(fitted: mlp.Fit) -> None:
    x, y = separable()
    cfg = dataclasses.replace(CFG, max_epochs=1)
    res = bc.train_on_arrays(cfg, x, y, seed=1, obs_type="synthetic", init=fitted.policy)
    assert res.history["train_acc"][0] > 0.9  # starts where the fitted model was
    torch.testing.assert_close(
        res.policy.model.obs_mean, fitted.policy.model.obs_mean
    )  # keeps its standardization
    with pytest.raises(DriveILError, match="warm-start"):
        bc.train_on_arrays(cfg, x[:, :4], y, seed=1, obs_type="synthetic", init=fitted.policy)


@pytest.mark.parametrize(
    "demos, match",
    [
        ([], "empty dataset"),
        (
            [traj(np.zeros((1, 125)), np.zeros(0, int))],
            "empty dataset",
        ),
        (
            feature_demos(2) + [traj(np.zeros((3, 5, 5)), np.zeros(2, int), obs_type="kinematics")],
            "mix observation types",
        ),
        (feature_demos(2) + feature_demos(1, shape=(124,)), "mix observation shapes"),
        (feature_demos(2, shape=(90,)), r"must have shape \(125,\)"),
        (
            [traj(np.full((3, 125), np.nan), np.zeros(2, int))],
            "non-finite observations in 2 of 2",
        ),
        ([traj(np.zeros((3, 125)), np.zeros(2, int), obs_type="pixels")], "unknown observation"),
    ],
)
def test_bad_demonstrations(demos: list[Trajectory], match: str) -> None:
    def call() -> object:
        return bc.train(bc.BCConfig.fast(), demos_of(demos), seed=0)

    if match == "empty dataset":  # the learner refuses these before building arrays
        with pytest.raises(DriveILError, match="bc needs at least 1 non-empty demonstration"):
            call()

        def call() -> object:
            return arrays.demos_to_arrays(demos)

    with pytest.raises(DriveILError, match=match) as e:
        call()
    assert "\n" not in str(e.value)


def test_requested_obs_type_must_match() -> None:
    with pytest.raises(DriveILError, match="'features' observations but 'ttc' was requested"):
        arrays.demos_to_arrays(feature_demos(2), obs_type="ttc")
    with pytest.raises(DriveILError, match="carry 'features' observations, not 'ttc'"):
        bc.train(bc.BCConfig.fast(), Demos(tuple(feature_demos(2)), obs_type="ttc"), seed=0)


def test_bad_arrays_and_config() -> None:
    x, y = separable(n=10)
    with pytest.raises(DriveILError, match="empty"):
        bc.train_on_arrays(CFG, x[:0], y[:0], seed=0, obs_type="synthetic")
    with pytest.raises(DriveILError, match="actions"):
        bc.train_on_arrays(CFG, x, y + 5, seed=0, obs_type="synthetic")
    with pytest.raises(DriveILError, match="shape"):
        bc.train_on_arrays(CFG, x, y, seed=0, obs_type="features")
    with pytest.raises(DriveILError, match="val_fraction"):
        bc.train_on_arrays(dataclasses.replace(CFG, val_fraction=1.0), x, y, seed=0)
    soft = np.eye(N_ACTIONS)[y]
    soft[3] = 0.3  # sums to 1.5
    with pytest.raises(DriveILError, match="sample 3 is not a probability vector"):
        bc.train_on_arrays(CFG, x, soft, seed=0, obs_type="synthetic")
    with pytest.raises(DriveILError, match="labels of shape"):
        bc.train_on_arrays(CFG, x, np.eye(N_ACTIONS)[y][:, :3], seed=0, obs_type="synthetic")


def test_one_hot_soft_labels_train_like_integer_labels(fitted: mlp.Fit) -> None:
    """Cross-entropy against a one-hot distribution is the integer-label loss: same seed, same
    model (up to float rounding)."""
    x, y = separable()
    soft = bc.train_on_arrays(CFG, x, np.eye(N_ACTIONS)[y], seed=0, obs_type="synthetic")
    assert soft.history["epochs"] == fitted.history["epochs"]
    assert soft.history["train_acc"] == pytest.approx(fitted.history["train_acc"], abs=1e-2)
    np.testing.assert_allclose(soft.policy.batch_probs(x), fitted.policy.batch_probs(x), atol=1e-3)


def test_soft_labels_teach_the_distribution() -> None:
    """Fitted to a fixed distribution everywhere, the policy's probabilities approach it (hard
    labels could only teach its argmax)."""
    x, _ = separable(n=400)
    target = np.array([0.05, 0.5, 0.05, 0.3, 0.1])
    cfg = dataclasses.replace(CFG, max_epochs=40, val_fraction=0.0)
    res = bc.train_on_arrays(cfg, x, np.tile(target, (len(x), 1)), seed=0, obs_type="synthetic")
    np.testing.assert_allclose(res.policy.batch_probs(x).mean(0), target, atol=0.03)


def test_label_costs_are_the_q_gaps_of_boltzmann_labels() -> None:
    q = np.array([[1.0, 0.0, -5.0, 0.5, 1.0], [2.0, 2.0, 2.0, -3.0, 0.0]])
    y = np.exp(q / 0.5) / np.exp(q / 0.5).sum(1, keepdims=True)
    expected = (q.max(1, keepdims=True) - q) / 0.5
    np.testing.assert_allclose(arrays.label_costs(y), expected, atol=1e-9)
    with pytest.raises(DriveILError, match="action-distribution labels"):
        arrays.label_costs(np.array([1, 2]))


def test_regret_weight_moves_probability_off_the_costly_action() -> None:
    """Labels that give the costly action the same small probability in every state: the
    cost-sensitive term leaves less of the policy's mass on it than cross-entropy alone."""
    x, _ = separable(n=400)
    q = np.array([0.0, 0.2, -6.0, 0.1, -0.5])
    y = np.tile(np.exp(q) / np.exp(q).sum(), (len(x), 1))
    cfg = dataclasses.replace(CFG, max_epochs=10, val_fraction=0.0)
    plain = bc.train_on_arrays(cfg, x, y, seed=0, obs_type="synthetic")
    costly = bc.train_on_arrays(
        dataclasses.replace(cfg, regret_weight=3.0), x, y, seed=0, obs_type="synthetic"
    )
    p0, p1 = plain.policy.batch_probs(x), costly.policy.batch_probs(x)
    cost = q.max() - q
    assert (p1 @ cost).mean() < 0.8 * (p0 @ cost).mean()
    with pytest.raises(DriveILError, match="action-distribution labels"):
        bc.train_on_arrays(
            dataclasses.replace(cfg, regret_weight=1.0), x, y.argmax(1), seed=0, obs_type="x"
        )
    with pytest.raises(DriveILError, match="regret_weight must be >= 0"):
        dataclasses.replace(cfg, regret_weight=-1.0).validate()
    with pytest.raises(DriveILError, match="regret_weight needs soft labels"):
        dataclasses.replace(
            dagger.DAggerConfig.fast(),
            label_temperature=0.0,
            bc=dataclasses.replace(bc.BCConfig.fast(), regret_weight=1.0),
        ).validate()


# -- dagger pieces -------------------------------------------------------------------------------
def test_beta_schedules() -> None:
    lin = labels.linear_beta(4)
    assert [lin(i) for i in range(6)] == [1.0, 0.75, 0.5, 0.25, 0.0, 0.0]
    exp = labels.exponential_beta(0.5)
    assert [exp(i) for i in range(4)] == [1.0, 0.5, 0.25, 0.125]
    assert dagger.DAggerConfig(beta="exponential", beta_decay=0.3).schedule()(2) == pytest.approx(
        0.09
    )
    with pytest.raises(DriveILError, match="unknown beta"):
        dagger.DAggerConfig(beta="cosine").schedule()
    with pytest.raises(DriveILError, match="rampdown"):
        labels.linear_beta(0)


class FixedPolicy:
    def __init__(self, p: list[float], name: str = "fixed") -> None:
        self.p = np.asarray(p, dtype=float)
        self.name = name
        self.calls = 0

    def action_probs(self, obs, env):  # noqa: ANN001
        self.calls += 1
        return self.p.copy()

    def act(self, obs, env, rng):  # noqa: ANN001
        return int(self.p.argmax())


class FakeEnv:
    def __init__(self) -> None:
        self.unwrapped = self
        self.road = object()
        self.steps = 0
        self.time = 0.0


def test_mixture_is_the_exact_behavior_distribution() -> None:
    expert = FixedPolicy([0, 1, 0, 0, 0])
    learner = FixedPolicy([0.2, 0.2, 0.2, 0.2, 0.2])
    obs = np.zeros(3)
    for beta, want in [
        (1.0, expert.p),
        (0.0, learner.p),
        (0.25, 0.25 * expert.p + 0.75 * learner.p),
    ]:
        p = labels.BetaMixture(expert, learner, beta).action_probs(obs, None)
        np.testing.assert_allclose(p, want)
        assert abs(p.sum() - 1) < 1e-12
    # no learner yet: the expert alone
    np.testing.assert_allclose(
        labels.BetaMixture(expert, None, 0.3).action_probs(obs, None), expert.p
    )
    with pytest.raises(DriveILError):
        labels.BetaMixture(expert, learner, 1.5)


def test_expert_cache_queries_once_per_state() -> None:
    expert = FixedPolicy([0, 0, 0, 1, 0])
    cache = labels.ExpertCache(expert)
    mix = labels.BetaMixture(cache, FixedPolicy([0.2] * 5), 0.5)
    env = FakeEnv()
    obs = np.zeros(3)
    cache.action_probs(obs, env)  # the labeler
    mix.action_probs(obs, env)  # the mixture: served from the cache
    assert expert.calls == 1 and cache.queries == 1
    env.steps, env.time = 1, 1.0  # next state, even with the same obs object
    mix.action_probs(obs, env)
    assert expert.calls == 2
    mix.action_probs(np.zeros(3), env)  # another observation object
    assert expert.calls == 3
    env.road = object()  # a reset (new road), same step count
    env.steps, env.time = 1, 1.0
    mix.action_probs(obs, env)
    assert expert.calls == 4
    # pickled (into rollout workers) without its cache
    clone = pickle.loads(pickle.dumps(cache))
    assert clone._probs is None and clone._obs is None


def test_training_seeds_skip_and_stay_in_range() -> None:
    """Training seed s's episodes come from its own block [s * 10000, (s + 1) * 10000): never
    another seed's, never the validation or evaluation seeds."""
    from drive_il.seeds import DEMO_SEED_STRIDE, EVAL_SEED_BASE, MAX_TRAINING_SEED, TRAINING

    assert labels.training_seeds(0, 4, {1, 2}) == [0, 3, 4, 5]
    assert labels.training_seeds(3, 2, {1, 30000}) == [30001, 30002]
    last = labels.training_seeds(MAX_TRAINING_SEED, DEMO_SEED_STRIDE)
    assert last[-1] == TRAINING.stop - 1 < EVAL_SEED_BASE  # the whole last block, no further
    with pytest.raises(DriveILError, match="do not fit in the 10000 episode seeds"):
        labels.training_seeds(1, DEMO_SEED_STRIDE - 1, {10000, 10001})
    with pytest.raises(DriveILError, match="out of range"):
        labels.training_seeds(MAX_TRAINING_SEED + 1, 3)
    with pytest.raises(DriveILError):
        labels.training_seeds(-1, 3, set())


def test_disagreement_counts_equivalent_actions_as_agreeing() -> None:
    learner = FixedPolicy([0, 0, 1, 0, 0])  # always LANE_RIGHT
    one_hot = np.eye(N_ACTIONS)[[2, 2, 1, 0]]
    assert labels.disagreement(learner, np.zeros((4, 3)), one_hot) == 0.5
    # Boltzmann labels of planner Q-values: LANE_RIGHT equivalent to IDLE (rightmost lane),
    # a near-tie that is not exact, and LANE_RIGHT second.
    q = np.array([[0.0, 1.0, 1.0, 0.5, 0.2], [0.0, 1.0, 1.0 - 1e-9, 0.0, 0.0], [0, 1, 0.5, 0, 0]])
    probs = np.exp(q) / np.exp(q).sum(1, keepdims=True)
    np.testing.assert_array_equal(labels.disagrees(np.array([2, 2, 2]), probs), [0, 1, 1])
    np.testing.assert_array_equal(labels.disagrees(np.array([1, 1, 1]), probs), [0, 0, 0])
    assert labels.disagreement(learner, np.zeros((3, 3)), probs) == pytest.approx(2 / 3)
    # regret: 0 (equivalent), 1e-9 (near-tie), 0.5 (second best); labels at T = 1
    assert labels.expert_regret(learner, np.zeros((3, 3)), probs, 1.0) == pytest.approx(
        (0 + 1e-9 + 0.5) / 3, abs=1e-7
    )
    cooler = np.exp(q / 0.1) / np.exp(q / 0.1).sum(1, keepdims=True)
    assert labels.expert_regret(learner, np.zeros((3, 3)), cooler, 0.1) == pytest.approx(
        (0 + 1e-9 + 0.5) / 3, abs=1e-7
    )


# -- the configs as command-line options ---------------------------------------------------------
LEARNERS = ("bc", "dagger", "imitation-bc", "imitation-dagger", "imitation-gail")


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return {name: p.complete() for name, p in sub.choices.items()}  # their arguments added


def test_cli_fields_match_the_dataclasses() -> None:
    """Every field of the cloning and peer configs (nested ones too) has a docstring, its --help
    text, and an option of ``drive-il train NAME`` showing the default it keeps when unset."""
    from drive_il.algos.registry import get
    from drive_il.cli import build_parser
    from drive_il.cli.options import _show, config_from_args, field_docs

    parser = build_parser()
    commands = _subcommands(_subcommands(parser)["train"])

    def walk(
        cfg: object, actions: dict[str, argparse.Action], prefix: str, fixed: tuple = ()
    ) -> None:
        assert dataclasses.is_dataclass(cfg)
        docs = field_docs(type(cfg))
        for f in dataclasses.fields(cfg):
            assert docs.get(f.name), f"{type(cfg).__name__}.{f.name} has no docstring"
            if f.name in fixed:  # what makes the learner what it is: no option
                assert prefix + f.name not in actions, f.name
                continue
            value = getattr(cfg, f.name)
            if dataclasses.is_dataclass(value):
                walk(value, actions, f"{prefix}{f.name}.")
                continue
            action = actions[prefix + f.name]
            assert action.default is None  # unset: the config's own default
            assert f"(default: {_show(value)})" in (action.help or ""), f.name

    for name in LEARNERS:
        entry = get(name)
        default = entry.default_config()
        walk(default, {a.dest: a for a in commands[name]._actions}, "cfg.", entry.fixed)
        args = parser.parse_args(["train", name, "--expert", "fast", "--out", "m.pt"])
        assert config_from_args(default, args) == default
    # DAgger's retraining keeps its own BC defaults (all labels, 30 epochs, greedy)
    nested = dagger.DAggerConfig().bc
    assert (nested.val_fraction, nested.max_epochs, nested.greedy) == (0.0, 30, True)


def test_selective_labeler_queries_lane_changes_and_a_share_within_its_budget() -> None:
    expert = FixedPolicy([0.1, 0.6, 0.1, 0.1, 0.1], name="expert")
    changer = FixedPolicy([0.0, 0.0, 1.0, 0.0, 0.0])  # always LANE_RIGHT
    obs = [np.full(3, float(i), dtype=np.float32) for i in range(10)]
    lab = labels.SelectiveLabeler(expert, changer, share=0.0, budget=3, salt=0)
    answers = [lab.action_probs(o, None) for o in obs]
    assert [a is not None for a in answers] == [True] * 3 + [False] * 7  # the budget runs out
    np.testing.assert_array_equal(answers[0], expert.p)
    assert expert.calls == 3 and lab.remaining == 0
    idle = FixedPolicy([0.0, 1.0, 0.0, 0.0, 0.0])
    never = labels.SelectiveLabeler(expert, idle, share=0.0, budget=100, salt=0)
    always = labels.SelectiveLabeler(expert, idle, share=1.0, budget=100, salt=0)
    assert all(never.action_probs(o, None) is None for o in obs)
    assert all(always.action_probs(o, None) is not None for o in obs)
    draws = [labels.uniform_draw(o, 7) for o in obs]
    assert draws == [labels.uniform_draw(o, 7) for o in obs]  # a function of obs and salt
    assert all(0.0 <= d < 1.0 for d in draws) and len(set(draws)) == len(draws)
    assert draws != [labels.uniform_draw(o, 8) for o in obs]
    half = labels.SelectiveLabeler(expert, idle, share=0.5, budget=100, salt=7)
    picked = [half.action_probs(o, None) is not None for o in obs]
    assert picked == [d < 0.5 for d in draws]


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"queries": "some"}, "unknown queries 'some'"),
        ({"query_share": 1.5}, "query_share must lie in"),
        ({"max_episodes_per_round": 1}, "max_episodes_per_round must be >= episodes_per_round"),
    ],
)
def test_dagger_query_settings_are_checked(change: dict, match: str) -> None:
    with pytest.raises(DriveILError, match=match):
        dataclasses.replace(dagger.DAggerConfig.fast(), **change).validate()
