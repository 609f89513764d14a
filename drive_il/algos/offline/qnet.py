"""The discrete Q-network of the offline learners, its minibatch replay and its one training
loop (torch; imported when a learner trains or a model loads).

One gradient step on a minibatch ``B`` of logged transitions minimizes

    L = (1/|B|) sum_B l(Q(s, a) - y) + extra,   y = r + gamma (1 - d) Q_bar(s', a'(s')),

with ``l`` the Huber or squared loss, ``Q_bar`` the target network (a copy of ``Q`` every
``target_update`` steps, Mnih et al. 2015) and, by :class:`~drive_il.algos.offline.common.Method`:

* ``fqi`` (naive offline DQN / fitted Q iteration, Ernst et al. 2005): ``a' = argmax Q_bar``,
  no extra term;
* ``cql`` (discrete CQL, Kumar et al. 2020, eq. 4 with the entropy regularizer):
  ``extra = alpha * (1/|B|) sum_B [log sum_a exp Q(s, a) - Q(s, a_data)]``, ``a'`` as fqi;
* ``bcq`` (discrete BCQ, Fujimoto et al. 2019): a behaviour head ``G(a|s)`` fitted by
  cross-entropy to the logged actions (``extra``), and both ``a'`` and the policy restricted to
  the actions with ``G(a|s) / max_b G(b|s) >= tau``: ``a' = argmax_{allowed} Q(s', .)``
  evaluated by ``Q_bar`` (double-DQN style, as the paper's discrete version).

The Q-network is the MLP of behavioral cloning (:class:`drive_il.algos.cloning.mlp.MLP`:
standardized inputs, ReLU layers, one output per meta-action) and is stepped by the same fused
Adam.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from typing import Any

import numpy as np
import torch
from torch import nn

from drive_il.algos.cloning.arrays import flat_inputs, softmax
from drive_il.algos.cloning.mlp import MLP, FusedAdam
from drive_il.algos.offline.common import Method, QConfig
from drive_il.algos.offline.data import Transitions
from drive_il.errors import DriveILError
from drive_il.planners.config import q_to_probs
from drive_il.spaces import N_ACTIONS
from drive_il.types import ProbsPolicy

ARCH_FAMILY = "drive_il-qnet"
MASKED = -1e9
"""Value given to the actions a BCQ policy may not take (below any Q-value)."""


# -- policy --------------------------------------------------------------------------------------
class QPolicy(ProbsPolicy):
    """Greedy on the Q-network: ``action_probs`` is the one-hot of ``argmax_a Q(s, a)`` (ties to
    IDLE, as the planner breaks them), over the allowed actions when there is a behaviour head
    (BCQ). Decides from the observation alone; ``env`` is ignored."""

    def __init__(
        self,
        q: MLP,
        *,
        obs_type: str,
        obs_shape: tuple[int, ...],
        hidden_sizes: tuple[int, ...],
        behavior: MLP | None = None,
        tau: float | None = None,
        name: str = "q",
    ) -> None:
        self.q = q.eval()
        self.behavior = behavior.eval() if behavior is not None else None
        self.tau = tau
        self.obs_type = obs_type
        self.obs_shape = tuple(int(s) for s in obs_shape)
        self.input_dim = int(np.prod(self.obs_shape))
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        self.name = name

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q(s, .) of a batch of observations (N, ...) -> (N, N_ACTIONS)."""
        x = torch.from_numpy(flat_inputs(self, obs, batched=True))
        with torch.inference_mode():
            return self.q(x).numpy().astype(np.float64)

    def allowed(self, obs: np.ndarray) -> np.ndarray:
        """(N, N_ACTIONS) bool: the actions the policy may take (all, without a behaviour
        head)."""
        x = flat_inputs(self, obs, batched=True)
        if self.behavior is None or self.tau is None:
            return np.ones((len(x), N_ACTIONS), dtype=bool)
        with torch.inference_mode():
            g = softmax(self.behavior(torch.from_numpy(x)).numpy())
        return g / g.max(axis=1, keepdims=True) >= self.tau

    def masked_q(self, obs: np.ndarray) -> np.ndarray:
        return np.where(self.allowed(obs), self.q_values(obs), MASKED)

    def values(self, obs: np.ndarray) -> np.ndarray:
        """The network's value of its own greedy policy, ``max_{allowed a} Q(s, a)`` (N,)."""
        return self.masked_q(obs).max(axis=1)

    def batch_probs(self, obs: np.ndarray) -> np.ndarray:
        return q_to_probs(self.masked_q(obs), 0.0)

    def action_probs(self, obs: np.ndarray, env: Any = None) -> np.ndarray:
        return self.batch_probs(np.asarray(obs)[None])[0]

    def payload(self) -> dict[str, Any]:
        return {
            "obs_type": self.obs_type,
            "arch": {
                "family": ARCH_FAMILY,
                "input_dim": self.input_dim,
                "obs_shape": list(self.obs_shape),
                "hidden_sizes": list(self.hidden_sizes),
                "n_actions": N_ACTIONS,
            },
            "tau": self.tau,
            **_weights(self.q, self.behavior),
        }

    def __getstate__(self) -> dict[str, Any]:
        # Pickled into rollout workers as numpy arrays, as BCPolicy is.
        d = dict(self.__dict__)
        for key in ("q", "behavior"):
            net = d[key]
            d[key] = None if net is None else {k: v.numpy().copy() for k, v in
                                               net.state_dict().items()}  # fmt: skip
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        nets = {k: d.pop(k) for k in ("q", "behavior")}
        self.__dict__.update(d)
        for key, state in nets.items():
            net = None
            if state is not None:
                net = MLP(self.input_dim, self.hidden_sizes)
                net.load_state_dict({k: torch.from_numpy(v) for k, v in state.items()})
                net.eval()
            setattr(self, key, net)


def _weights(q: MLP, behavior: MLP | None) -> dict[str, Any]:
    def state(net: MLP) -> dict[str, torch.Tensor]:
        return {k: v.detach().clone() for k, v in net.state_dict().items()}

    return {
        "state_dict": state(q),
        "behavior_state_dict": None if behavior is None else state(behavior),
    }


def policy_from_model(model: dict[str, Any], name: str, checkpoint: int | None = None) -> QPolicy:
    """The policy of a saved model: its last weights, or checkpoint number ``checkpoint``
    (0-based, in the order of ``model['checkpoints']``)."""
    arch = model["arch"]
    if arch.get("family") != ARCH_FAMILY:
        raise DriveILError(f"not a Q-network policy (architecture {arch.get('family')!r})")
    weights: dict[str, Any] = model
    if checkpoint is not None:
        cks = model["checkpoints"]
        if not 0 <= checkpoint < len(cks):
            raise DriveILError(f"checkpoint {checkpoint} out of range (0 .. {len(cks) - 1})")
        weights = cks[checkpoint]
    sizes = tuple(int(h) for h in arch["hidden_sizes"])

    def net(state: dict[str, torch.Tensor] | None) -> MLP | None:
        if state is None:
            return None
        m = MLP(int(arch["input_dim"]), sizes, int(arch["n_actions"]))
        m.load_state_dict(state)
        return m

    q = net(weights["state_dict"])
    assert q is not None
    return QPolicy(
        q,
        obs_type=str(model["obs_type"]),
        obs_shape=tuple(arch["obs_shape"]),
        hidden_sizes=sizes,
        behavior=net(weights.get("behavior_state_dict")),
        tau=model.get("tau"),
        name=name,
    )


# -- training ------------------------------------------------------------------------------------
@dataclasses.dataclass
class QFit:
    """A fitted Q-learner: its policy (last weights), the model payload with every checkpoint,
    one record per checkpoint, and the wall time."""

    policy: QPolicy
    model: dict[str, Any]
    records: list[dict[str, Any]]
    wall_time_s: float


def _new_net(input_dim: int, sizes: tuple[int, ...], seed: int, x: torch.Tensor) -> MLP:
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = MLP(input_dim, sizes)
    std = x.std(0, unbiased=False)
    net.obs_mean.copy_(x.mean(0))
    net.obs_std.copy_(torch.where(std > 1e-6, std, torch.ones_like(std)))
    return net


def fit_q(
    cfg: QConfig, tr: Transitions, method: Method, *, seed: int, progress: bool = False
) -> QFit:
    """Train a Q-network on the transitions ``tr`` (see the module docstring)."""
    cfg.validate()
    if len(tr) == 0:
        raise DriveILError(f"{method.name}: empty log (no transitions)")
    t0 = time.perf_counter()
    sizes = tuple(int(h) for h in cfg.hidden_sizes)
    x = torch.from_numpy(tr.obs.reshape(len(tr), -1))
    x_next = torch.from_numpy(tr.next_obs.reshape(len(tr), -1))
    a = torch.from_numpy(tr.acts)
    r = torch.from_numpy(tr.rews)
    not_done = 1.0 - torch.from_numpy(tr.dones)
    d = x.shape[1]
    q = _new_net(d, sizes, seed, x)
    target = copy.deepcopy(q)
    behavior = _new_net(d, sizes, seed + 1, x) if method.tau is not None else None
    nets = [q] if behavior is None else [q, behavior]
    params: list[torch.Tensor] = [p for net in nets for p in net.net.parameters()]
    opt = FusedAdam(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(seed)
    loss_fn = nn.functional.smooth_l1_loss if cfg.huber else nn.functional.mse_loss
    probe = _Probe(x, a, torch.from_numpy(tr.starts), tr.obs_type)

    records: list[dict[str, Any]] = []
    checkpoints: list[dict[str, Any]] = []
    sums = {"td_loss": 0.0, "penalty": 0.0, "bc_loss": 0.0}
    since = 0
    steps: Any = range(1, cfg.steps + 1)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc=f"train {method.name}", unit="step", leave=False, miniters=200)
    for step in steps:
        idx = torch.randint(len(tr), (cfg.batch_size,), generator=gen)
        xb, ab, xn = x[idx], a[idx], x_next[idx]
        qs = q(xb)
        q_sa = qs.gather(1, ab[:, None])[:, 0]
        with torch.no_grad():
            q_next = target(xn)
            if behavior is not None:
                assert method.tau is not None
                g = behavior(xn).softmax(1)
                ok = g / g.max(1, keepdim=True).values >= method.tau
                pick = q(xn).masked_fill(~ok, MASKED).argmax(1, keepdim=True)
                v_next = q_next.gather(1, pick)[:, 0]
            else:
                v_next = q_next.max(1).values
            y = r[idx] + cfg.gamma * not_done[idx] * v_next
        td = loss_fn(q_sa, y)
        loss = td
        if method.alpha > 0:
            penalty = (torch.logsumexp(qs, 1) - q_sa).mean()
            loss = loss + method.alpha * penalty
            sums["penalty"] += float(penalty.detach())
        if behavior is not None:
            bc = nn.functional.cross_entropy(behavior(xb), ab)
            loss = loss + bc
            sums["bc_loss"] += float(bc.detach())
        opt.zero_grad()
        loss.backward()
        opt.step()
        sums["td_loss"] += float(td.detach())
        since += 1
        if step % cfg.target_update == 0:
            target.load_state_dict(q.state_dict())
        if step % cfg.checkpoint_every == 0 or step == cfg.steps:
            rec = {"step": step, **{k: v / since for k, v in sums.items()}}
            rec.update(probe(q, behavior, method.tau))
            records.append(rec)
            checkpoints.append({"step": step, **_weights(q, behavior)})
            sums = dict.fromkeys(sums, 0.0)
            since = 0
            if not all(np.isfinite(v) for v in rec.values()):
                raise DriveILError(f"{method.name} diverged at step {step}: {rec}")
    policy = QPolicy(
        q,
        obs_type=tr.obs_type,
        obs_shape=tuple(tr.obs.shape[1:]),
        hidden_sizes=sizes,
        behavior=behavior,
        tau=method.tau,
        name=method.name,
    )
    model = {**policy.payload(), "checkpoints": checkpoints}
    return QFit(policy, model, records, time.perf_counter() - t0)


class _Probe:
    """The Q figures recorded at each checkpoint, on at most 2048 logged states: the mean
    Q of the logged actions (``q_data``), of the greedy action at the episodes' start states
    (``q_start``: the network's estimate of its own policy's value), and how far the best
    unlogged action's Q lies above the logged one (``q_unseen_gap``: extrapolation)."""

    def __init__(self, x: torch.Tensor, a: torch.Tensor, starts: torch.Tensor, kind: str):
        rows = torch.arange(len(x))[:: max(1, len(x) // 2048)]
        self.x, self.a, self.x0 = x[rows], a[rows], x[starts]
        self.kind = kind

    def __call__(self, q: MLP, behavior: MLP | None, tau: float | None) -> dict[str, float]:
        q.eval()
        with torch.inference_mode():
            qs, q0 = q(self.x), q(self.x0)
            if behavior is not None and tau is not None:
                g = behavior(self.x0).softmax(1)
                q0 = q0.masked_fill(g / g.max(1, keepdim=True).values < tau, MASKED)
            q_sa = qs.gather(1, self.a[:, None])[:, 0]
            others = qs.scatter(1, self.a[:, None], MASKED).max(1).values
        q.train()
        return {
            "q_data": float(q_sa.mean()),
            "q_start": float(q0.max(1).values.mean()),
            "q_unseen_gap": float((others - q_sa).mean()),
        }
