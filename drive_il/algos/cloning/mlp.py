"""The MLP policy network of behavioral cloning and DAgger, its optimizer and its fit loop
(torch; imported when a learner trains or a model loads)."""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import torch
from torch import nn
from torch.optim.adam import adam as functional_adam

from drive_il.algos.base import config_dict
from drive_il.algos.cloning.arrays import (
    OBS_SHAPES,
    check_arrays,
    check_obs_shape,
    flat_inputs,
    label_costs,
    softmax,
    split_groups,
)
from drive_il.checkpoints import plain
from drive_il.errors import DriveILError
from drive_il.planners.config import q_to_probs
from drive_il.spaces import N_ACTIONS
from drive_il.types import ProbsPolicy

if TYPE_CHECKING:
    from drive_il.algos.cloning.config import BCConfig

ARCH_FAMILY = "drive_il-mlp"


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
    def logits(self, obs: np.ndarray) -> np.ndarray:
        """Logits of a batch of observations (N, ...) -> (N, N_ACTIONS)."""
        x = flat_inputs(self, obs, batched=True)
        with torch.inference_mode():
            return self.model(torch.from_numpy(x)).numpy()

    def batch_probs(self, obs: np.ndarray) -> np.ndarray:
        """Action distributions of a batch of observations: (N, N_ACTIONS) float64 (one-hot for
        a greedy policy)."""
        return self._decide(softmax(self.logits(obs)))

    def action_probs(self, obs: np.ndarray, env: Any = None) -> np.ndarray:
        x = flat_inputs(self, obs, batched=False)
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

    def payload(self) -> dict[str, Any]:
        """What :func:`policy_from_model` rebuilds the policy from (tensors and plain data)."""
        return {
            "obs_type": self.obs_type,
            "arch": self.arch(),
            "config": config_dict(self.config),
            "state_dict": {k: v.detach().clone() for k, v in self.model.state_dict().items()},
            "history": plain(self.history),
        }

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


@dataclasses.dataclass
class Fit:
    """A fitted policy and its learning curves."""

    policy: BCPolicy
    history: dict[str, Any]
    """Per epoch ``train_loss, train_acc`` (running means over the epoch's minibatches) and
    ``val_loss, val_acc`` (of the weights at the epoch's end; absent without a validation
    split), plus ``epochs, best_epoch, n_train, n_val, wall_time_s, stopped_early`` and
    ``final_train_loss, final_train_acc``: the returned policy's on the whole training split."""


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


def fit(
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
) -> Fit:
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
    x_np, y_np = check_arrays(obs, acts)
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
    return Fit(policy, hist)


def policy_from_model(model: dict[str, Any], name: str, cfg: BCConfig) -> BCPolicy:
    """Rebuild a :class:`BCPolicy` from :meth:`BCPolicy.payload` (``cfg``: its decoded config)."""
    arch = model["arch"]
    if arch.get("family") != ARCH_FAMILY:
        raise DriveILError(f"not an MLP policy (architecture {arch.get('family')!r})")
    net = MLP(int(arch["input_dim"]), arch["hidden_sizes"], int(arch["n_actions"]))
    net.load_state_dict(model["state_dict"])
    return BCPolicy(
        net,
        obs_type=str(model["obs_type"]),
        obs_shape=tuple(arch["obs_shape"]),
        config=cfg,
        name=name,
        history=model.get("history") or {},
    )
