"""MaxEnt IRL: soft value iteration, the two gradients, guards, one code path for both rewards."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from drive_il.algos.base import Demos
from drive_il.algos.reward import maxent as M
from drive_il.algos.reward import soft_vi as V
from drive_il.algos.reward.maxent_grid import GridDemos, build_grid_demos
from drive_il.algos.reward.model import LearnedReward
from drive_il.algos.reward.nets import RewardNet
from drive_il.errors import DriveILError
from drive_il.planners.ttc_vi import grid_transitions
from drive_il.planners.vi import value_iteration
from drive_il.spaces import N_ACTIONS, N_FEATURES, REWARD_FEATURES

SHAPE = (3, 3, 10)


def synthetic_grid_demos(n: int, seed: int = 0, reward: np.ndarray | None = None) -> GridDemos:
    """Random grid MDPs of the real transition model. Actions are sampled from the soft-optimal
    policy of ``reward`` (a linear weight vector) when given, else uniformly."""
    g = torch.Generator().manual_seed(seed)
    s = int(np.prod(SHAPE))
    phi = torch.rand((n, *SHAPE, N_ACTIONS, N_FEATURES), generator=g)
    nxt = torch.from_numpy(grid_transitions(SHAPE).reshape(s, N_ACTIONS).astype(np.int64))
    nxt = nxt.expand(n, s, N_ACTIONS).clone()
    t_idx = torch.arange(SHAPE[2]).repeat(SHAPE[0] * SHAPE[1])
    done = (t_idx == SHAPE[2] - 1).expand(n, s) | (torch.rand((n, s), generator=g) < 0.05)
    h = torch.randint(0, SHAPE[0], (n,), generator=g)
    lane = torch.randint(0, SHAPE[1], (n,), generator=g)
    root = (h * SHAPE[1] + lane) * SHAPE[2]
    if reward is None:
        acts = torch.randint(0, N_ACTIONS, (n,), generator=g)
    else:
        r = phi.reshape(n, s, N_ACTIONS, N_FEATURES).double() @ torch.from_numpy(reward)
        q, v = V.soft_value_iteration(r, nxt, done, 0.9, 1.0, SHAPE[2])
        ar = torch.arange(n)
        p = V.soft_policy(q[ar, root], v[ar, root], 1.0).exp()
        acts = torch.multinomial(p.float(), 1, generator=g)[:, 0]
    return GridDemos(
        phi=phi,
        next_state=nxt,
        done=done,
        root=root,
        acts=acts,
        episode=torch.zeros(n, dtype=torch.int64),
        step=torch.arange(n),
        preset="fast",
        seeds=(0,),
    )


# -- soft value iteration ------------------------------------------------------------------------
def test_soft_vi_hand_computed_chain():
    # s0 -a0-> s1 (r=1) | s0 -a1-> s2 (r=0); s1 -a0-> s2 (r=0) | -a1-> s2 (r=2); s2 absorbing.
    r = torch.tensor([[[1.0, 0.0], [0.0, 2.0], [0.0, 0.0]]], dtype=torch.float64)
    nxt = torch.tensor([[[1, 2], [2, 2], [2, 2]]])
    done = torch.tensor([[False, False, True]])
    gamma, tau = 0.5, 0.5
    q, v = V.soft_value_iteration(r, nxt, done, gamma, tau, n_sweeps=3)
    v1 = tau * math.log(math.exp(0 / tau) + math.exp(2 / tau))  # successor s2 absorbing
    q00 = 1.0 + gamma * v1
    v0 = tau * math.log(math.exp(q00 / tau) + math.exp(0.0 / tau))
    v2 = tau * math.log(2.0)  # both actions enter the absorbing s2 with reward 0
    np.testing.assert_allclose(v[0].numpy(), [v0, v1, v2], rtol=1e-12)
    np.testing.assert_allclose(q[0, 0].numpy(), [q00, 0.0], rtol=1e-12)
    log_pi = V.soft_policy(q, v, tau)
    np.testing.assert_allclose(log_pi.exp().sum(-1).numpy(), 1.0, rtol=1e-12)
    # The planner's numpy soft backup agrees.
    qn, vn = value_iteration(r[0].numpy(), nxt[0].numpy(), done[0].numpy(), gamma, 3, soft=tau)
    np.testing.assert_allclose(vn, v[0].numpy(), rtol=1e-12)
    np.testing.assert_allclose(qn, q[0].numpy(), rtol=1e-12)


def test_soft_vi_batched_matches_planner_on_grids():
    data = synthetic_grid_demos(4, seed=1)
    r = data.flat_phi().double().sum(-1) * 0.1
    q, v = V.soft_value_iteration(r, data.next_state, data.done, 0.9, 0.3, SHAPE[2])
    for b in range(4):
        qn, vn = value_iteration(
            r[b].numpy(), data.next_state[b].numpy(), data.done[b].numpy(), 0.9, SHAPE[2], 0.3
        )
        np.testing.assert_allclose(q[b].numpy(), qn, rtol=1e-10)
        np.testing.assert_allclose(v[b].numpy(), vn, rtol=1e-10)


def test_absorbing_value_keeps_the_entropy_bonus():
    # One state, two actions into an absorbing successor with reward 0: the absorbing state's
    # soft value is tau log 2 / (1 - gamma), and a zero reward then makes terminating worth
    # exactly what continuing in the absorbing state is.
    gamma, tau = 0.9, 0.5
    v_abs = V.absorbing_soft_value(gamma, tau, n_actions=2)
    assert v_abs == pytest.approx(tau * math.log(2) / 0.1)
    r = torch.zeros((1, 2, 2), dtype=torch.float64)
    nxt = torch.tensor([[[1, 1], [1, 1]]])
    done = torch.tensor([[False, True]])
    q, v = V.soft_value_iteration(r, nxt, done, gamma, tau, 5, absorbing_value=v_abs)
    np.testing.assert_allclose(q[0, 0].numpy(), [gamma * v_abs] * 2)
    np.testing.assert_allclose(v[0, 0].item(), v_abs, rtol=1e-12)
    with pytest.raises(DriveILError):
        V.absorbing_soft_value(1.0, tau)


def test_expected_feature_counts_of_a_deterministic_policy():
    # Chain s0 -> s1 -> s2 (done); one action; phi(s, a) = one-hot of s.
    phi = torch.eye(3, dtype=torch.float64)[None, :, None, :]  # (1, S, A=1, k=3)
    nxt = torch.tensor([[[1], [2], [2]]])
    done = torch.tensor([[False, False, True]])
    log_pi = torch.zeros((1, 3, 1), dtype=torch.float64)
    start = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64)
    mu = V.expected_feature_counts(log_pi, phi, nxt, done, start, 0.5, 5)
    # s0 (weight 1), then s1 (weight 0.5); entering the absorbing s2 ends the path.
    np.testing.assert_allclose(mu[0].numpy(), [1.0, 0.5, 0.0])


# -- gradients: autograd through soft VI == classic MaxEnt feature-count gradient ----------------
def _linear_net(k: int, rng: np.random.Generator) -> RewardNet:
    cfg = M.MaxEntConfig(model="linear", reward_bound=0.0)
    net = M.reward_model(cfg, k).double()
    with torch.no_grad():
        net.net[0].weight.copy_(torch.from_numpy(rng.normal(size=(1, k))))
        net.net[0].bias.fill_(0.3)
        net.phi_mean.copy_(torch.from_numpy(rng.uniform(0, 0.5, k)))
        net.phi_std.copy_(torch.from_numpy(rng.uniform(0.5, 2.0, k)))
    return net


def _standardized_with_bias(net: RewardNet, phi: torch.Tensor) -> torch.Tensor:
    """The features the linear layer sees, plus a constant 1 for its bias."""
    z = (phi - net.phi_mean) / net.phi_std
    return torch.cat([z, torch.ones_like(z[..., :1])], dim=-1)


def test_full_path_gradient_equals_feature_count_gradient():
    """Ziebart's identity: for a linear reward, gamma = 1 and a demonstrated path that runs until
    the MDP ends, d/dw sum_t log pi(a_t | s_t) = (mu_demo - E_pi[mu]) / tau exactly."""
    rng = np.random.default_rng(0)
    k, tau = 4, 0.7
    # Layered deterministic MDP: s0 -> {s1, s2} -> {s3, s4} (absorbing successors).
    nxt = torch.tensor([[1, 2], [3, 4], [4, 3], [3, 3], [4, 4]])
    done = torch.tensor([False, False, False, True, True])
    phi = torch.from_numpy(rng.uniform(0, 1, (5, 2, k)))
    net = _linear_net(k, rng)
    path = [1, 0]  # s0 -a1-> s2 -a0-> s4 (absorbing)

    r = net(phi)[None]
    # Any constant absorbing value leaves the gradient unchanged.
    q, v = V.soft_value_iteration(r, nxt[None], done[None], 1.0, tau, 3, absorbing_value=2.5)
    log_pi = V.soft_policy(q, v, tau)[0]
    loglik = log_pi[0, path[0]] + log_pi[2, path[1]]
    loglik.backward()
    autograd = torch.cat([net.net[0].weight.grad[0], net.net[0].bias.grad])

    classic = V.maxent_path_gradient(
        _standardized_with_bias(net, phi), nxt, done, 0, path, log_pi.detach(), 1.0, tau, 3
    )
    np.testing.assert_allclose(autograd.numpy(), classic.numpy(), rtol=1e-10, atol=1e-12)
    # The identity is not vacuous: the gradient is far from zero.
    assert float(classic.abs().max()) > 1e-2


def test_root_action_gradient_equals_autograd_on_grids():
    """The training objective's gradient, in classic form (first step demonstrated, then the soft
    policy's counts, minus the counts from the root), equals autograd for any gamma."""
    rng = np.random.default_rng(1)
    data = synthetic_grid_demos(6, seed=2)
    net = _linear_net(N_FEATURES, rng)
    gamma, tau = 0.9, 0.5
    phi = data.flat_phi().double()
    r = net(phi)
    v_abs = V.absorbing_soft_value(gamma, tau)
    q, v = V.soft_value_iteration(r, data.next_state, data.done, gamma, tau, SHAPE[2], v_abs)
    log_pi = V.soft_policy(q, v, tau)
    ar = torch.arange(len(data))
    per_state = log_pi[ar, data.root, data.acts]
    grads = []
    for b in range(len(data)):
        net.zero_grad()
        per_state[b].backward(retain_graph=True)
        grads.append(torch.cat([net.net[0].weight.grad[0], net.net[0].bias.grad]).clone())
    autograd = torch.stack(grads)
    classic = V.root_action_gradient(
        _standardized_with_bias(net, phi),
        data.next_state,
        data.done,
        data.root,
        data.acts,
        log_pi.detach(),
        gamma,
        tau,
        SHAPE[2],
    )
    np.testing.assert_allclose(autograd.numpy(), classic.numpy(), rtol=1e-8, atol=1e-10)


# -- training: guards, one code path, determinism ------------------------------------------------
def test_nan_features_raise_clear_error():
    data = synthetic_grid_demos(8)
    data.phi[3, 0, 0, 0, 0, 0] = float("nan")
    with pytest.raises(DriveILError, match="non-finite"):
        M.fit(M.MaxEntConfig.fast(), data, seed=0)


def test_non_finite_reward_model_raises(monkeypatch):
    class Exploding(RewardNet):
        def forward(self, phi):
            return super().forward(phi) * float("inf")

    def factory(cfg, n_features=N_FEATURES):
        return Exploding(n_features, (4,), 0.0)

    monkeypatch.setattr(M, "reward_model", factory)
    cfg = dataclasses.replace(M.MaxEntConfig.fast(), reward_bound=0.0)
    with pytest.raises(DriveILError, match="non-finite"):
        M.fit(cfg, synthetic_grid_demos(8), seed=0)


def test_linear_and_deep_share_the_code_path():
    data = synthetic_grid_demos(24)
    results = {}
    for model in (*M.MODELS, "skip"):
        cfg = dataclasses.replace(
            M.MaxEntConfig.fast(),
            model="deep" if model == "skip" else model,
            linear_skip=model == "skip",
            epochs=2,
        )
        net = M.reward_model(cfg)
        assert type(net) is RewardNet and (net.skip is not None) == (model == "skip")
        n_linear = sum(isinstance(m, torch.nn.Linear) for m in net.net)
        assert n_linear == (1 if model == "linear" else len(cfg.hidden_sizes) + 1)
        res = M.fit(cfg, data, seed=0)
        assert type(res.reward) is LearnedReward and type(res.net) is RewardNet
        assert len(res.history["log_lik"]) == 2 and len(res.history["grad_norm"]) == 2
        # The numpy reward equals the torch module, for any leading shape.
        phi = data.phi[:2].double().numpy()
        with torch.no_grad():
            expected = res.net.double()(torch.from_numpy(phi)).numpy()
        np.testing.assert_allclose(res.reward(phi), expected, rtol=1e-10)
        assert res.reward(phi[0, 0, 0, 0, 0]).shape == ()
        results[model] = res
    lin = results["linear"].reward
    w = lin.linear_weights()
    phi = data.phi[0].double().numpy()
    wv = np.array([w[n] for n in REWARD_FEATURES])
    bound = results["linear"].net.bound
    np.testing.assert_allclose(lin(phi), bound * np.tanh((phi @ wv + w["bias"]) / bound))
    with pytest.raises(DriveILError):
        results["deep"].reward.linear_weights()
    assert not results["skip"].reward.is_linear


def test_residual_penalty_holds_the_skip_models_mlp_part_down():
    data = synthetic_grid_demos(48, seed=2)
    base = dataclasses.replace(
        M.MaxEntConfig.fast(), model="deep", linear_skip=True, epochs=6, lr=1e-2
    )
    phi = data.flat_phi(slice(0, 8))
    size = {}
    for penalty in (0.0, 100.0):
        res = M.fit(dataclasses.replace(base, residual_l2=penalty), data, seed=0)
        with torch.no_grad():
            size[penalty] = float((res.net.residual(phi) ** 2).mean())
    assert size[100.0] < 0.1 * size[0.0]


def test_training_raises_likelihood_and_is_deterministic():
    w = np.zeros(N_FEATURES)
    w[2], w[6], w[10] = 2.0, 1.0, -2.0
    data = synthetic_grid_demos(96, seed=3, reward=w)
    cfg = M.MaxEntConfig(model="linear", epochs=30, batch_size=32, lr=2e-2)
    a = M.fit(cfg, data, seed=7)
    b = M.fit(cfg, data, seed=7)
    assert a.history["log_lik"] == b.history["log_lik"]
    ll = a.history["log_lik"]
    assert ll[-1] > ll[0] + 0.1
    assert all(math.isfinite(x) for x in a.history["grad_norm"])
    lw = a.reward.linear_weights()
    # The reward that generated the actions: speed and right lane up, lane changes down.
    assert lw["speed"] > 0 and lw["lane_change"] < 0


def test_config_roundtrip_and_validation():
    from drive_il.algos.base import config_dict, config_from_dict

    cfg = M.MaxEntConfig(hidden_sizes=(8, 4), temperature=0.5)
    again = config_from_dict(M.MaxEntConfig, config_dict(cfg))
    assert again == cfg
    assert cfg.policy_planner() == cfg.planner  # hard grid backup, like the expert
    assert dataclasses.replace(cfg, soft_planning=True).policy_planner().soft_vi == 0.5
    for bad in (
        {"model": "tree"},
        {"lr": 0.0},
        {"temperature": 0.0},
        {"epochs": 0},
        {"hidden_sizes": ()},
        {"lr": float("nan")},
        {"gamma": 1.0},  # absorbing_entropy needs gamma < 1
        {"residual_l2": 0.1},  # needs linear_skip
        {"residual_l2": -1.0, "linear_skip": True},
        {
            "lookahead_likelihood": True,
            "planner": dataclasses.replace(cfg.planner, lookahead_steps=0),
        },
    ):
        with pytest.raises(DriveILError):
            dataclasses.replace(cfg, **bad).validate()


def test_model_options_become_config_fields():
    """The deep reward's options (once ``add_model_arguments``) are the config's own fields on
    the command line; ``--linear`` is ``--model linear`` or the ``maxent-linear`` learner."""
    from drive_il.algos.registry import get
    from drive_il.cli import build_parser
    from drive_il.cli.options import config_from_args

    parser = build_parser()
    base = ["train", "maxent", "--expert", "fast", "--episodes", "1", "--out", "m.pt"]
    args = parser.parse_args(base)
    assert config_from_args(get("maxent").default_config(), args) == M.MaxEntConfig()
    args = parser.parse_args(
        [*base, "--hidden-sizes", "16", "8", "--lookahead-likelihood", "--model", "linear",
         "--weight-decay", "0.01", "--linear-skip", "--residual-l2", "0.5",
         "--soft-temperature", "0.5", "--planner-lookahead-steps", "2"]
    )  # fmt: skip
    got = config_from_args(get("maxent").default_config(), args)
    assert got.hidden_sizes == (16, 8) and got.lookahead_likelihood and got.model == "linear"
    assert (got.weight_decay, got.linear_skip, got.residual_l2) == (0.01, True, 0.5)
    assert got.temperature == 0.5 and got.planner.lookahead_steps == 2
    args = parser.parse_args(["train", "maxent-linear", "--expert", "fast", "--out", "m.pt"])
    assert config_from_args(get("maxent-linear").default_config(), args).model == "linear"


def test_checkpoint_roundtrip(tmp_path, make_trajectory):
    from drive_il.algos.registry import policy_from_checkpoint
    from drive_il.checkpoints import load_checkpoint
    from drive_il.planners import TTCPlanner
    from drive_il.policies import load_policy

    data = synthetic_grid_demos(16)
    cfg = dataclasses.replace(M.MaxEntConfig.fast(), epochs=1, linear_skip=True)
    demos = Demos((make_trajectory(np.zeros((5, 3))),), preset="fast")
    res = M.train(cfg, demos, seed=0, grid=data)
    fitted = M.fit(cfg, data, seed=0)  # train is fit plus the policy around it
    path = res.save(tmp_path / "m.pt")
    ckpt = load_checkpoint(path)  # weights_only=True
    assert ckpt["kind"] == "maxent"
    pol = policy_from_checkpoint(ckpt, "irl")
    assert isinstance(pol, TTCPlanner) and pol.name == "irl"
    assert pol.cfg == cfg.policy_planner()
    phi = data.phi[0].double().numpy()
    np.testing.assert_allclose(pol.reward(phi), fitted.reward(phi), rtol=1e-12)
    np.testing.assert_allclose(res.policy.reward(phi), fitted.reward(phi), rtol=0)
    assert isinstance(load_policy(str(path)), TTCPlanner)
    reward = dict(ckpt["model"]["reward"])
    reward["mean"] = [float("nan")] * len(reward["mean"])
    with pytest.raises(DriveILError, match="not finite"):
        policy_from_checkpoint({**ckpt, "model": {**ckpt["model"], "reward": reward}}, "irl")
    with pytest.raises(DriveILError, match="other demonstrations"):
        M.train(cfg, Demos((make_trajectory(np.zeros((5, 3)), seed=9),)), seed=0, grid=data)


def test_demos_without_seed_or_actions_raise():
    feats = np.zeros((2, N_FEATURES))
    no_seed = SimpleNamespace(seed=None, acts=np.array([1, 1]), features=feats)
    with pytest.raises(DriveILError, match="seed"):
        build_grid_demos([no_seed], "tiny")
    no_acts = SimpleNamespace(seed=3, acts=None, features=feats)
    with pytest.raises(DriveILError, match="action"):
        build_grid_demos([no_acts], "tiny")
    with pytest.raises(DriveILError, match="empty"):
        build_grid_demos([], "tiny")


def test_grid_demos_shape_checks(make_trajectory):
    data = synthetic_grid_demos(4)
    with pytest.raises(DriveILError, match="done"):
        dataclasses.replace(data, done=data.done[:, :5])
    demos = Demos((make_trajectory(np.zeros((5, 3))),), preset="tiny")
    with pytest.raises(DriveILError, match="preset"):  # built on "fast", demos recorded on "tiny"
        M.train(M.MaxEntConfig.fast(), demos, seed=0, grid=data)
