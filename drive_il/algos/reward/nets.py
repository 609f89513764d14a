"""The torch module of the bounded MLP reward (:class:`~drive_il.algos.reward.model.LearnedReward`
is its numpy twin for inference). Heavy: import it inside functions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from drive_il.algos.reward.model import LearnedReward
from drive_il.spaces import N_FEATURES


class RewardNet(nn.Module):
    """``r(phi) = B tanh(f((phi - mean) / std) / B)`` with ``f`` an MLP or a linear map, or (with
    ``linear_skip``) an MLP plus a linear map: ``f(z) = g(z) + w . z + b``."""

    phi_mean: torch.Tensor
    phi_std: torch.Tensor

    def __init__(
        self,
        n_features: int,
        hidden_sizes: Sequence[int],
        bound: float = 0.0,
        linear_skip: bool = False,
    ) -> None:
        super().__init__()
        self.register_buffer("phi_mean", torch.zeros(n_features))
        self.register_buffer("phi_std", torch.ones(n_features))
        self.bound = float(bound)
        layers: list[nn.Module] = []
        d = n_features
        for h in hidden_sizes:
            layers += [nn.Linear(d, int(h)), nn.ReLU()]
            d = int(h)
        layers.append(nn.Linear(d, 1))
        self.net = nn.Sequential(*layers)
        self.skip = nn.Linear(n_features, 1) if linear_skip else None

    def _z(self, phi: torch.Tensor) -> torch.Tensor:
        return (phi - self.phi_mean) / self.phi_std

    def residual(self, phi: torch.Tensor) -> torch.Tensor:
        """The MLP part ``g`` alone (all of ``f`` without ``linear_skip``)."""
        return self.net(self._z(phi)).squeeze(-1)

    def raw(self, phi: torch.Tensor) -> torch.Tensor:
        if self.skip is None:
            return self.residual(phi)
        z = self._z(phi)
        return (self.net(z) + self.skip(z)).squeeze(-1)

    def forward(self, phi: torch.Tensor) -> torch.Tensor:
        r = self.raw(phi)
        if self.bound > 0:
            r = self.bound * torch.tanh(r / self.bound)
        return r


def reward_net(
    hidden_sizes: Sequence[int],
    bound: float,
    linear_skip: bool = False,
    n_features: int = N_FEATURES,
) -> RewardNet:
    """The deep and the linear reward are one module type (the linear one has no hidden layer),
    so training, saving and inference share one code path."""
    return RewardNet(n_features, tuple(hidden_sizes), bound, linear_skip)


def learned_reward(net: RewardNet) -> LearnedReward:
    """The numpy reward of a trained module (float64 copies of its parameters)."""

    def arrays(m: nn.Linear) -> tuple[np.ndarray, np.ndarray]:
        return (
            m.weight.detach().double().numpy().T.copy(),
            m.bias.detach().double().numpy().copy(),
        )

    sd = {k: v.detach().double().numpy().copy() for k, v in net.state_dict().items()}
    return LearnedReward(
        sd["phi_mean"],
        sd["phi_std"],
        float(net.bound),
        [arrays(m) for m in net.net if isinstance(m, nn.Linear)],
        None if net.skip is None else arrays(net.skip),
    )
