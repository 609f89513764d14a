"""Fitting reward models to preferences with the Bradley-Terry loss (torch; import lazily).

For a snippet pair (worse ``tau_i``, better ``tau_j``) the model's preference is
``P(tau_j > tau_i) = exp(R(tau_j)) / (exp(R(tau_i)) + exp(R(tau_j)))`` with
``R(tau) = sum_{t in tau} r_theta(phi_t)`` (Bradley & Terry 1952; T-REX, Brown et al. 2019,
eq. 1; Christiano et al. 2017 with a rationality ``beta`` multiplying the returns), and the loss
is the cross-entropy of the observed preference. Each ensemble member has its own
initialization and its own draw of pairs; the ensemble's reward is the members' mean
(:func:`~drive_il.algos.reward.model.mean_reward`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import torch

from drive_il.algos.reward.model import LearnedReward
from drive_il.algos.reward.nets import RewardNet, learned_reward, reward_net
from drive_il.algos.reward.ranking import SnippetPairs
from drive_il.errors import DriveILError


@dataclasses.dataclass(frozen=True)
class FitSettings:
    hidden_sizes: tuple[int, ...]
    lr: float
    weight_decay: float
    epochs: int
    batch_size: int
    reward_l2: float
    beta: float = 1.0
    """Rationality: returns are multiplied by ``beta`` inside the softmax."""


def standardization(features: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation of every step's features (a constant feature gets 1)."""
    flat = np.concatenate([np.asarray(f, dtype=np.float64) for f in features if len(f)])
    std = flat.std(0)
    return flat.mean(0), np.where(std > 1e-6, std, 1.0)


def _returns(net: RewardNet, phi: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return (net(phi) * mask).sum(-1)


def fit_member(
    pairs: SnippetPairs,
    mean: np.ndarray,
    std: np.ndarray,
    s: FitSettings,
    *,
    seed: int,
    labels: np.ndarray | None = None,
) -> tuple[LearnedReward, float]:
    """One reward net fitted to ``pairs`` (the better snippet is ``better``; ``labels`` (P,) in
    [0, 1], if given, is the probability that ``better`` is preferred, e.g. a noisy labeler's
    answer). Returns its numpy reward and the final training accuracy."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = reward_net(s.hidden_sizes, 0.0, n_features=pairs.worse.shape[-1])
    net.phi_mean.copy_(torch.as_tensor(mean))
    net.phi_std.copy_(torch.as_tensor(std))
    w = torch.as_tensor(pairs.worse, dtype=torch.float32)
    b = torch.as_tensor(pairs.better, dtype=torch.float32)
    mw, mb = (torch.as_tensor(m, dtype=torch.float32) for m in pairs.masks())
    y = torch.ones(len(pairs)) if labels is None else torch.as_tensor(labels, dtype=torch.float32)
    opt = torch.optim.Adam(net.parameters(), lr=s.lr, weight_decay=s.weight_decay)
    gen = torch.Generator().manual_seed(seed)
    n = len(pairs)
    for epoch in range(s.epochs):
        perm = torch.randperm(n, generator=gen)
        for i in range(0, n, s.batch_size):
            idx = perm[i : i + s.batch_size]
            rw = net(w[idx]) * mw[idx]
            rb = net(b[idx]) * mb[idx]
            logit = s.beta * (rb.sum(-1) - rw.sum(-1))
            loss = torch.nn.functional.binary_cross_entropy_with_logits(logit, y[idx])
            if s.reward_l2 > 0:
                steps = mw[idx].sum() + mb[idx].sum()
                loss = loss + s.reward_l2 * (rw**2 + rb**2).sum() / steps
            if not bool(torch.isfinite(loss)):
                raise DriveILError(
                    f"Bradley-Terry fit: non-finite loss in epoch {epoch + 1}; lower lr"
                )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    net.eval()
    with torch.no_grad():
        acc = float(((_returns(net, b, mb) - _returns(net, w, mw)) > 0).float().mean())
    return learned_reward(net), acc


def pair_accuracy(reward: LearnedReward, pairs: SnippetPairs) -> float:
    """Share of pairs whose better snippet the reward scores strictly higher."""
    mw, mb = pairs.masks()
    rw = (reward(pairs.worse) * mw).sum(-1)
    rb = (reward(pairs.better) * mb).sum(-1)
    return float(np.mean(rb > rw))
