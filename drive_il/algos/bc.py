"""Behavioral cloning: an MLP policy fitted to expert (observation, action) pairs; stochastic (it
samples its softmax) unless ``BCConfig.greedy`` makes it take its most likely action.

The policy decides from the observation alone (no simulator access), whatever observation type
the demonstrations carry: ``features`` (125,), ``ttc`` (3, 3, 10) or ``kinematics`` (5, 5);
non-vector observations are flattened in C order (``obs.reshape(len(obs), -1)``, the same as
``torch.nn.Flatten`` and gymnasium's ``FlattenObservation``). Inputs are standardized with the
training split's mean and standard deviation, stored in the model. Training minimizes the
cross-entropy with Adam on minibatches, holds out whole episodes for validation and stops early
on the validation loss, restoring the best epoch's weights.

:func:`train` and :func:`train_on_arrays` are pure: no file I/O and no global seeding (parameter
initialization runs under ``torch.random.fork_rng``; minibatches come from an own
``torch.Generator``). :meth:`BCPolicy.save` writes a checkpoint that loads with
``torch.load(weights_only=True)``; :func:`policy_from_checkpoint` rebuilds any model kind that
:data:`drive_il.policies.MODEL_LOADERS` points here (``bc``, ``dagger``, ``imitation-bc``,
``imitation-dagger``).
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from torch import nn
from torch.optim.adam import adam as functional_adam

from drive_il.envs import OBS_TYPES
from drive_il.errors import DriveILError
from drive_il.planners.ttc_vi import q_to_probs
from drive_il.policies import plain
from drive_il.spaces import N_ACTIONS, OBS_DIM
from drive_il.types import ProbsPolicy, Trajectory

OBS_SHAPES: dict[str, tuple[int, ...]] = {
    "features": (OBS_DIM,),
    "ttc": (3, 3, 10),
    "kinematics": (5, 5),
}
"""Observation shape of each observation type (the same for every preset; checked in tests)."""

ARCH_FAMILY = "drive_il-mlp"


@dataclasses.dataclass(frozen=True)
class BCConfig:
    """Behavioral cloning hyperparameters."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of the hidden layers (ReLU)."""
    lr: float = 1e-3
    """Adam learning rate."""
    weight_decay: float = 1e-5
    """Adam weight decay (L2 penalty)."""
    batch_size: int = 64
    """Minibatch size."""
    max_epochs: int = 200
    """Upper bound on passes over the training split."""
    val_fraction: float = 0.2
    """Fraction of episodes held out for validation and early stopping (0: none)."""
    patience: int = 25
    """Stop after this many epochs without a better monitored validation score."""
    min_delta: float = 1e-4
    """Smallest improvement of the monitored score that counts."""
    monitor: str = "val_acc"
    """Early-stopping score: ``val_acc`` (validation accuracy, ties broken by lower loss) or
    ``val_loss``. Validation loss starts rising (over-confidence) long before the policy stops
    improving: on 50 fast-preset demonstrations it peaks at epoch ~4 with 78% train accuracy,
    and that policy crashes in ~2/3 of episodes against ~1/3 when trained on."""

    regret_weight: float = 0.0
    """lambda of a cost-sensitive term added to the cross-entropy, for action-distribution
    labels only: ``lambda * sum_a pi(a|s) c(s, a)`` with ``c(s, a) = log y_max(s) - log y(s, a)``,
    the label's regret of ``a`` in units of its temperature (``(max Q - Q(s, a)) / T`` for
    Boltzmann labels ``softmax(Q / T)``). It is AggreVaTe's expected cost-to-go loss (Ross &
    Bagnell 2014) beside the distillation loss: cross-entropy pulls ``pi(a|s)`` by
    ``pi(a|s) - y(a)`` whatever ``a`` costs, this term by ``pi(a|s) (c(s, a) - E_pi c)``, so
    the few states where one action crashes weigh as much as they cost. Measured with DAgger's
    defaults (cautious expert, 5 rounds x 4 episodes, training seeds 0-2, validation seeds
    200000-200099), return / crash rate: lambda = 0 21.77 / 8.7 %, lambda = 1 21.65 / 7.7 %,
    lambda = 3 21.67 / 7.7 %: within the seeds' spread (3-14 % at lambda = 0), so the default
    stays 0. Offline, on held-out DAgger states, it cuts the argmax's mean regret by 15-17 %."""
    greedy: bool = False
    """Decision rule of the trained policy. False: a stochastic policy that samples from its
    softmax. True: a deterministic one that takes its most likely action (``action_probs`` is
    one-hot; ties to IDLE, as the planner breaks them). With soft labels (DAgger's
    ``label_temperature``) the softmax imitates the expert's Boltzmann distribution, and
    sampling it re-enacts that distribution's risky actions; its argmax is the action the
    ranking learned from the labels puts first."""

    @classmethod
    def fast(cls) -> BCConfig:
        """Tiny preset for tests."""
        return cls(hidden_sizes=(32, 32), batch_size=16, max_epochs=8, patience=3)

    def validate(self) -> None:
        if not self.hidden_sizes or any(int(h) < 1 for h in self.hidden_sizes):
            raise DriveILError(f"hidden_sizes must be positive widths, got {self.hidden_sizes}")
        if self.lr <= 0 or self.weight_decay < 0:
            raise DriveILError("lr must be > 0 and weight_decay >= 0")
        if self.batch_size < 1 or self.max_epochs < 1 or self.patience < 1:
            raise DriveILError("batch_size, max_epochs and patience must be >= 1")
        if not 0.0 <= self.val_fraction < 1.0:
            raise DriveILError(f"val_fraction must lie in [0, 1), got {self.val_fraction}")
        if not self.regret_weight >= 0:
            raise DriveILError(f"regret_weight must be >= 0, got {self.regret_weight}")
        if self.monitor not in ("val_acc", "val_loss"):
            raise DriveILError(f"monitor must be val_acc or val_loss, got {self.monitor!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, not tuples) that survives ``torch.load(weights_only=True)``."""
        d = dataclasses.asdict(self)
        d["hidden_sizes"] = [int(h) for h in self.hidden_sizes]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BCConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        if "hidden_sizes" in kw:
            kw["hidden_sizes"] = tuple(int(h) for h in kw["hidden_sizes"])
        return cls(**kw)


# -- model ---------------------------------------------------------------------------------------
class MLP(nn.Module):
    """Standardize, then ``Linear-ReLU`` layers, then logits over the meta-actions."""

    obs_mean: torch.Tensor
    obs_std: torch.Tensor

    def __init__(self, input_dim: int, hidden_sizes: Sequence[int], n_actions: int = N_ACTIONS):
        super().__init__()
        self.register_buffer("obs_mean", torch.zeros(input_dim))
        self.register_buffer("obs_std", torch.ones(input_dim))
        layers: list[nn.Module] = []
        d = input_dim
        for h in hidden_sizes:
            layers += [nn.Linear(d, int(h)), nn.ReLU()]
            d = int(h)
        layers.append(nn.Linear(d, n_actions))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net((x - self.obs_mean) / self.obs_std)


def softmax(logits: np.ndarray) -> np.ndarray:
    """Row-wise softmax in float64 (max-shifted): action distributions from logits or Q / T."""
    z = logits.astype(np.float64)
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


class BCPolicy(ProbsPolicy):
    """A trained MLP as a :class:`~drive_il.types.Policy`: ``action_probs`` is the softmax of its
    logits (float64, sums to 1) and ``act`` samples from it: a stochastic policy, whose
    probabilities off-policy evaluation reads. With ``config.greedy`` it is the one-hot of the
    softmax's most likely action instead (a deterministic policy). ``env`` is ignored."""

    def __init__(
        self,
        model: MLP,
        *,
        obs_type: str,
        obs_shape: tuple[int, ...],
        config: BCConfig,
        name: str = "bc",
        history: dict[str, Any] | None = None,
    ) -> None:
        self.model = model.eval()
        self.obs_type = obs_type
        self.obs_shape = tuple(int(s) for s in obs_shape)
        self.input_dim = int(np.prod(self.obs_shape))
        self.config = config
        self.name = name
        self.history = history or {}

    # -- inference ---------------------------------------------------------------------------
    def _check(self, obs: np.ndarray, batched: bool) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        n = x.shape[0] if batched and x.ndim > 0 else 1
        if x.size != n * self.input_dim:
            raise DriveILError(
                f"policy {self.name} expects {self.obs_type} observations of shape "
                f"{self.obs_shape}, got shape {x.shape}"
            )
        return x.reshape(n, self.input_dim)

    def logits(self, obs: np.ndarray) -> np.ndarray:
        """Logits of a batch of observations (N, ...) -> (N, N_ACTIONS)."""
        x = self._check(obs, batched=True)
        with torch.inference_mode():
            return self.model(torch.from_numpy(x)).numpy()

    def batch_probs(self, obs: np.ndarray) -> np.ndarray:
        """Action distributions of a batch of observations: (N, N_ACTIONS) float64 (one-hot for
        a greedy policy)."""
        return self._decide(softmax(self.logits(obs)))

    def action_probs(self, obs: np.ndarray, env: Any = None) -> np.ndarray:
        x = self._check(obs, batched=False)
        with torch.inference_mode():
            z = self.model(torch.from_numpy(x)).numpy()[0]
        return self._decide(softmax(z))

    def _decide(self, probs: np.ndarray) -> np.ndarray:
        return q_to_probs(probs, 0.0) if self.config.greedy else probs

    # -- persistence -------------------------------------------------------------------------
    def arch(self) -> dict[str, Any]:
        return {
            "family": ARCH_FAMILY,
            "input_dim": self.input_dim,
            "obs_shape": list(self.obs_shape),
            "hidden_sizes": [int(h) for h in self.config.hidden_sizes],
            "n_actions": N_ACTIONS,
        }

    def payload(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Checkpoint content (tensors, dicts, lists, str, int, float, bool, None only)."""
        return {
            "name": self.name,
            "obs_type": self.obs_type,
            "arch": self.arch(),
            "config": self.config.to_dict(),
            "state_dict": {k: v.detach().clone() for k, v in self.model.state_dict().items()},
            "history": plain(self.history),
            "extra": plain(extra or {}),
        }

    def save(self, path: str | Path, kind: str = "bc", extra: dict[str, Any] | None = None) -> Path:
        """Write a checkpoint (see :func:`drive_il.policies.save_checkpoint`)."""
        from drive_il.policies import save_checkpoint

        return save_checkpoint(path, kind, self.payload(extra))

    def __getstate__(self) -> dict[str, Any]:
        # Pickled (e.g. into rollout worker processes) as numpy arrays, not torch tensors:
        # torch's multiprocessing reductions would hand every job a shared-memory segment.
        d = dict(self.__dict__)
        d["model"] = {k: v.numpy().copy() for k, v in self.model.state_dict().items()}
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        state = d.pop("model")
        self.__dict__.update(d)
        model = MLP(self.input_dim, self.config.hidden_sizes)
        model.load_state_dict({k: torch.from_numpy(v) for k, v in state.items()})
        self.model = model.eval()


def policy_from_checkpoint(ckpt: dict[str, Any], name: str | None = None) -> ProbsPolicy:
    """Rebuild a policy from a checkpoint dict (kinds ``bc``, ``dagger``, ``imitation-bc``,
    ``imitation-dagger``)."""
    try:
        family = ckpt["arch"]["family"]
    except (KeyError, TypeError):
        raise DriveILError("checkpoint has no model architecture ('arch')") from None
    if family != ARCH_FAMILY:
        from drive_il.algos import peers

        return peers.policy_from_checkpoint(ckpt, name)
    try:
        arch = ckpt["arch"]
        cfg = BCConfig.from_dict(ckpt["config"])
        model = MLP(int(arch["input_dim"]), arch["hidden_sizes"], int(arch["n_actions"]))
        model.load_state_dict(ckpt["state_dict"])
        return BCPolicy(
            model,
            obs_type=str(ckpt["obs_type"]),
            obs_shape=tuple(arch["obs_shape"]),
            config=cfg,
            name=name or str(ckpt.get("name", "bc")),
            history=ckpt.get("history") or {},
        )
    except (KeyError, TypeError, RuntimeError, ValueError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise DriveILError(f"corrupt {ckpt.get('kind', 'bc')} checkpoint: {first}") from None


# -- input checks --------------------------------------------------------------------------------
def demos_to_arrays(
    demos: Sequence[Trajectory], *, obs_type: str | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """``(obs (N, ...), acts (N,), episode index (N,), obs_type)`` of non-empty demonstrations,
    after checking they share one observation type and shape (matching ``obs_type`` if given)."""
    demos = list(demos)
    if not demos or sum(len(tr) for tr in demos) == 0:
        raise DriveILError("empty dataset: no demonstration steps to learn from")
    types = sorted({tr.obs_type for tr in demos})
    if len(types) > 1:
        raise DriveILError(f"demonstrations mix observation types {types}")
    kind = types[0]
    if obs_type is not None and kind != obs_type:
        raise DriveILError(
            f"demonstrations carry {kind!r} observations but {obs_type!r} was requested"
        )
    shapes = sorted({tuple(tr.obs.shape[1:]) for tr in demos})
    if len(shapes) > 1:
        raise DriveILError(f"demonstrations mix observation shapes {shapes}")
    check_obs_shape(kind, shapes[0])
    kept = [tr for tr in demos if len(tr)]
    obs = np.concatenate([tr.obs[:-1] for tr in kept]).astype(np.float32, copy=False)
    acts = np.concatenate([tr.acts for tr in kept]).astype(np.int64, copy=False)
    groups = np.concatenate([np.full(len(tr), i) for i, tr in enumerate(kept)])
    return obs, acts, groups, kind


def check_obs_shape(obs_type: str, shape: tuple[int, ...]) -> None:
    """One-line error unless ``shape`` is the observation shape of ``obs_type``."""
    if obs_type not in OBS_SHAPES:
        raise DriveILError(f"unknown observation type {obs_type!r}; choose from {OBS_TYPES}")
    if tuple(shape) != OBS_SHAPES[obs_type]:
        raise DriveILError(
            f"{obs_type!r} observations must have shape {OBS_SHAPES[obs_type]}, got {tuple(shape)}"
        )


def _check_arrays(obs: np.ndarray, acts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flattened float32 observations and the labels: int64 actions ``(N,)``, or float32 action
    distributions ``(N, N_ACTIONS)`` (soft targets, each row on the simplex)."""
    obs = np.asarray(obs)
    acts = np.asarray(acts)
    if obs.ndim < 1 or obs.shape[0] == 0:
        raise DriveILError("empty dataset: no samples to learn from")
    if acts.shape not in ((obs.shape[0],), (obs.shape[0], N_ACTIONS)):
        raise DriveILError(
            f"{obs.shape[0]} observations but labels of shape {acts.shape}: expected "
            f"({obs.shape[0]},) actions or ({obs.shape[0]}, {N_ACTIONS}) action distributions"
        )
    if acts.ndim == 2:
        bad = ~np.isfinite(acts).all(1) | (acts < 0).any(1) | (np.abs(acts.sum(1) - 1) > 1e-5)
        if bad.any():
            raise DriveILError(
                f"label distribution of sample {int(np.flatnonzero(bad)[0])} is not a "
                "probability vector"
            )
        labels = acts.astype(np.float32)
    elif not np.issubdtype(acts.dtype, np.integer) or (acts < 0).any() or (acts >= N_ACTIONS).any():
        raise DriveILError(f"actions must be integers in [0, {N_ACTIONS})")
    else:
        labels = acts.astype(np.int64)
    x = obs.reshape(obs.shape[0], -1).astype(np.float32)
    if not np.isfinite(x).all():
        bad_x = int((~np.isfinite(x)).any(axis=1).sum())
        raise DriveILError(f"non-finite observations in {bad_x} of {len(x)} samples")
    return x, labels


# -- training ------------------------------------------------------------------------------------
@dataclasses.dataclass
class TrainResult:
    """A trained policy and its learning curves."""

    policy: BCPolicy
    history: dict[str, Any]
    """Per epoch ``train_loss, train_acc`` (running means over the epoch's minibatches) and
    ``val_loss, val_acc`` (of the weights at the epoch's end; absent without a validation
    split), plus ``epochs, best_epoch, n_train, n_val, wall_time_s, stopped_early`` and
    ``final_train_loss, final_train_acc``: the returned policy's on the whole training split."""

    def summary(self) -> dict[str, Any]:
        h = self.history
        b = h["best_epoch"] - 1
        return {
            "epochs": h["epochs"],
            "best_epoch": h["best_epoch"],
            "train_accuracy": h["final_train_acc"],
            "val_accuracy": h["val_acc"][b] if h["val_acc"] else None,
            "train_loss": h["final_train_loss"],
            "val_loss": h["val_loss"][b] if h["val_loss"] else None,
            "n_train": h["n_train"],
            "n_val": h["n_val"],
            "wall_time_s": h["wall_time_s"],
        }


class FusedAdam:
    """Adam (Kingma & Ba 2015) with L2 weight decay on a fixed list of parameters, stepped by
    torch's own fused kernel through its functional form ``torch.optim.adam.adam(fused=True)``:

        g <- grad + wd * theta;  m <- b1 m + (1 - b1) g;  v <- b2 v + (1 - b2) g^2
        theta <- theta - lr * (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)

    The same update as ``torch.optim.Adam(params, lr, weight_decay=wd, fused=True)``, bit for
    bit (a unit test checks it), without the optimizer object's per-step hooks, profiler
    records and state lookups. For BC's small MLP those cost more than the kernel itself: on 50
    demonstrations about a tenth of the training time. The fused kernel updates each parameter
    in one pass instead of a dozen small operations (about a fifth less time than the default
    ``foreach`` Adam)."""

    def __init__(self, params: list[torch.Tensor], *, lr: float, weight_decay: float) -> None:
        self.params = params
        self.lr, self.weight_decay = lr, weight_decay
        self.exp_avgs = [torch.zeros_like(p) for p in params]
        self.exp_avg_sqs = [torch.zeros_like(p) for p in params]
        self.steps = [torch.zeros((), dtype=torch.float32) for _ in params]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        grads = [p.grad for p in self.params]
        if any(g is None for g in grads):
            raise RuntimeError("FusedAdam.step: a parameter has no gradient")
        functional_adam(
            self.params,
            cast(list[torch.Tensor], grads),
            self.exp_avgs,
            self.exp_avg_sqs,
            [],
            self.steps,
            fused=True,
            amsgrad=False,
            beta1=0.9,
            beta2=0.999,
            lr=self.lr,
            weight_decay=self.weight_decay,
            eps=1e-8,
            maximize=False,
        )


def split_groups(
    groups: np.ndarray, val_fraction: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean (train, val) masks holding out ``round(val_fraction * G)`` whole groups (at least
    one when ``val_fraction > 0`` and there are two or more groups; always one for training)."""
    ids = np.unique(groups)
    n_val = int(round(val_fraction * len(ids)))
    if val_fraction > 0 and len(ids) >= 2:
        n_val = min(max(n_val, 1), len(ids) - 1)
    else:
        n_val = 0
    val_ids = rng.permutation(ids)[:n_val]
    val = np.isin(groups, val_ids)
    return ~val, val


def _hard(y: torch.Tensor) -> torch.Tensor:
    """Integer labels; the most likely action of soft (distribution) labels."""
    return y.argmax(1) if y.ndim == 2 else y


def _evaluate(model: MLP, x: torch.Tensor, y: torch.Tensor) -> tuple[float, float]:
    model.eval()
    with torch.inference_mode():
        logits = model(x)
        loss = float(nn.functional.cross_entropy(logits, y))
        acc = float((logits.argmax(1) == _hard(y)).float().mean())
    return loss, acc


def label_costs(y: np.ndarray) -> np.ndarray:
    """``c(s, a) = log y_max(s) - log y(s, a)`` of action-distribution labels ``(N, N_ACTIONS)``:
    ``(max Q - Q(s, a)) / T`` for Boltzmann labels (see ``BCConfig.regret_weight``)."""
    y = np.asarray(y, dtype=np.float64)
    if y.ndim != 2:
        raise DriveILError(
            "regret_weight needs action-distribution labels (soft labels, as DAgger's "
            "label_temperature > 0 gives), not actions"
        )
    logy = np.log(np.maximum(y, 1e-300))
    return logy.max(1, keepdims=True) - logy


def train_on_arrays(
    cfg: BCConfig,
    obs: np.ndarray,
    acts: np.ndarray,
    *,
    seed: int,
    obs_type: str = "features",
    groups: np.ndarray | None = None,
    init: BCPolicy | None = None,
    name: str = "bc",
    progress: bool = False,
) -> TrainResult:
    """Fit a :class:`BCPolicy` to ``obs (N, ...)`` and labels ``acts``: integer actions ``(N,)``
    or action distributions ``(N, N_ACTIONS)``. Either way the loss is the cross-entropy
    ``-sum_a y(a) log pi(a|s)``; with distributions it is policy distillation (Rusu et al. 2016):
    the learner also learns how bad the actions the expert did not take are. Accuracies count
    agreement with the label's most likely action.

    ``groups`` (N,) names each sample's episode so validation holds out whole episodes (without
    it single samples are held out). ``init`` warm-starts from a policy with the same input size
    and hidden sizes, keeping its input standardization.
    """
    cfg.validate()
    x_np, y_np = _check_arrays(obs, acts)
    obs_shape = tuple(np.asarray(obs).shape[1:])
    if obs_type in OBS_SHAPES:
        check_obs_shape(obs_type, obs_shape)
    if init is not None:
        if init.input_dim != x_np.shape[1] or tuple(init.config.hidden_sizes) != tuple(
            cfg.hidden_sizes
        ):
            raise DriveILError(
                f"cannot warm-start: initial policy takes {init.obs_shape} inputs with hidden "
                f"sizes {tuple(init.config.hidden_sizes)}, data has {obs_shape} and the config "
                f"{tuple(cfg.hidden_sizes)}"
            )
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    g = np.arange(len(x_np)) if groups is None else np.asarray(groups)
    if g.shape != (len(x_np),):
        raise DriveILError(f"groups has shape {g.shape}, expected ({len(x_np)},)")
    train_mask, val_mask = split_groups(g, cfg.val_fraction, rng)
    x_tr, y_tr = torch.from_numpy(x_np[train_mask]), torch.from_numpy(y_np[train_mask])
    x_va, y_va = torch.from_numpy(x_np[val_mask]), torch.from_numpy(y_np[val_mask])
    has_val = len(y_va) > 0

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = MLP(x_np.shape[1], cfg.hidden_sizes)
    if init is not None:
        model.load_state_dict(init.model.state_dict())
    else:
        mean = x_tr.mean(0)
        std = x_tr.std(0, unbiased=False)
        model.obs_mean.copy_(mean)
        model.obs_std.copy_(torch.where(std > 1e-6, std, torch.ones_like(std)))
    opt = FusedAdam(list(model.net.parameters()), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(seed)

    hist: dict[str, Any] = {"train_loss": [], "train_acc": [], "val_loss": [], "val_acc": []}
    best_loss, best_epoch, best_state, bad_epochs = np.inf, 0, None, 0
    stopped_early = False
    epochs: Any = range(cfg.max_epochs)
    if progress:
        from tqdm import tqdm

        epochs = tqdm(epochs, desc=f"train {name}", unit="epoch", leave=False)
    n, bs = len(y_tr), cfg.batch_size
    y_tr_hard = _hard(y_tr)
    cost_tr = (
        torch.from_numpy(label_costs(y_np[train_mask]).astype(np.float32))
        if cfg.regret_weight > 0
        else None
    )
    # The loop trains the layers behind the standardization on inputs standardized once: the
    # same values the model computes per minibatch, so the same weights, for fewer operations.
    net = model.net
    z_tr = (x_tr - model.obs_mean) / model.obs_std
    for epoch in epochs:
        model.train()
        perm = torch.randperm(n, generator=gen)
        z_ep, y_ep = z_tr[perm], y_tr[perm]
        c_ep = None if cost_tr is None else cost_tr[perm]
        seen = torch.empty(n, N_ACTIONS)  # the logits each minibatch was trained on
        for i in range(0, n, bs):
            logits = net(z_ep[i : i + bs])
            loss = nn.functional.cross_entropy(logits, y_ep[i : i + bs])
            if c_ep is not None:
                expected = (logits.softmax(1) * c_ep[i : i + bs]).sum(1).mean()
                loss = loss + cfg.regret_weight * expected
            opt.zero_grad()
            loss.backward()
            opt.step()
            seen[i : i + bs] = logits.detach()
        # Running means over the epoch's minibatches (the weights move while they accumulate),
        # from the logits they were trained on: a second pass over the training split cost
        # about a tenth of BC's training time.
        tl = float(nn.functional.cross_entropy(seen, y_ep, reduction="sum")) / n
        ta = int((seen.argmax(1) == y_tr_hard[perm]).sum()) / n
        hist["train_loss"].append(tl)
        hist["train_acc"].append(ta)
        if has_val:
            vl, va = _evaluate(model, x_va, y_va)
            hist["val_loss"].append(vl)
            hist["val_acc"].append(va)
            # Lower is better: the loss, or minus the accuracy with the loss as tie-break.
            monitored = vl if cfg.monitor == "val_loss" else -va + 1e-6 * vl
            if monitored < best_loss - cfg.min_delta or best_state is None:
                best_loss, best_epoch, bad_epochs = monitored, epoch + 1, 0
                best_state = copy.deepcopy(model.state_dict())
            else:
                bad_epochs += 1
        if progress and hasattr(epochs, "set_postfix"):
            post = {"loss": f"{tl:.3f}", "acc": f"{ta:.3f}"}
            if has_val:
                post |= {"val_loss": f"{hist['val_loss'][-1]:.3f}", "val_acc": f"{va:.3f}"}
            epochs.set_postfix(post)
        if has_val and bad_epochs >= cfg.patience:
            stopped_early = True
            break
    if best_state is not None:
        model.load_state_dict(best_state)
    else:  # no validation split: keep the last epoch
        best_epoch = len(hist["train_loss"])
    final_loss, final_acc = _evaluate(model, x_tr, y_tr)
    hist.update(
        epochs=len(hist["train_loss"]),
        best_epoch=best_epoch,
        n_train=int(n),
        n_val=int(len(y_va)),
        n_groups=int(len(np.unique(g))),
        stopped_early=stopped_early,
        final_train_loss=final_loss,
        final_train_acc=final_acc,
        wall_time_s=time.perf_counter() - t0,
    )
    policy = BCPolicy(
        model, obs_type=obs_type, obs_shape=obs_shape, config=cfg, name=name, history=hist
    )
    return TrainResult(policy, hist)


def train(
    cfg: BCConfig,
    demos: Sequence[Trajectory],
    *,
    seed: int,
    obs_type: str | None = None,
    name: str = "bc",
    progress: bool = False,
) -> TrainResult:
    """Behavioral cloning on demonstrations (validation split by episode, seeded).

    ``obs_type``, if given, must match the demonstrations' observation type.
    """
    obs, acts, groups, kind = demos_to_arrays(demos, obs_type=obs_type)
    return train_on_arrays(
        cfg, obs, acts, seed=seed, obs_type=kind, groups=groups, name=name, progress=progress
    )


__all__ = [
    "BCConfig",
    "BCPolicy",
    "FusedAdam",
    "MLP",
    "OBS_SHAPES",
    "TrainResult",
    "check_obs_shape",
    "demos_to_arrays",
    "label_costs",
    "policy_from_checkpoint",
    "softmax",
    "split_groups",
    "train",
    "train_on_arrays",
]
