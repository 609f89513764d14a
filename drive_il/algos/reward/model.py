"""Reward models over the per-step features ``phi(s, a)`` (:data:`drive_il.spaces.REWARD_FEATURES`),
shared by every reward learner, and the one way to save and load their parameters.

* The **linear reward** ``r(phi) = w . phi`` (:class:`~drive_il.planners.config.LinearReward`).
  Learners that weigh a subset ``S`` of the features, each optionally multiplied by a fixed
  scale ``s``, learn ``w_S`` with ``r(phi) = w_S . (s * phi_S)``; :func:`full_weights` turns that
  into the planner's vector over every feature.
* The **bounded MLP reward** ``r(phi) = B tanh(f((phi - m) / sd) / B)``, ``f`` an MLP, a linear
  map, or an MLP plus a linear map (``f(z) = g(z) + w . z + b``); :class:`LearnedReward` runs it
  in numpy (the planner calls it on single feature vectors), the torch module that trains it is
  :class:`drive_il.algos.reward.nets.RewardNet`.

:func:`reward_state` / :func:`reward_from_state` write and read either as plain data (names,
numbers and lists: a model file loads with ``torch.load(weights_only=True)``), tagged with the
feature names, so a model trained on another feature set is refused.

Light: numpy only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from drive_il.errors import DriveILError
from drive_il.planners.config import LinearReward
from drive_il.spaces import FEATURE_INDEX, N_FEATURES, REWARD_FEATURES


# -- the linear reward over a feature subset -----------------------------------------------------
def feature_columns(features: Sequence[str]) -> np.ndarray:
    """Column indices of ``features`` in REWARD_FEATURES, after validating the names. The
    subset must include ``collision``: the planner avoids crashes only through its reward."""
    features = list(features)
    unknown = [n for n in features if n not in FEATURE_INDEX]
    if unknown:
        raise DriveILError(
            f"unknown reward feature(s) {unknown}; known: {', '.join(REWARD_FEATURES)}"
        )
    if len(set(features)) != len(features):
        raise DriveILError(f"duplicate reward features in {features}")
    if "collision" not in features:
        raise DriveILError(
            "the reward features must include 'collision': the planner avoids crashes only "
            "through its reward"
        )
    return np.array([FEATURE_INDEX[n] for n in features], dtype=int)


def full_weights(
    w: np.ndarray, columns: np.ndarray, scales: np.ndarray, bound: float = 1.0
) -> np.ndarray:
    """The planner's weight vector over REWARD_FEATURES for subset weights ``w``: rescaled to
    ``||w|| = bound`` (zero stays zero), times the feature scales, zeros off the subset."""
    w = np.asarray(w, dtype=float)
    n = float(np.linalg.norm(w))
    w = w * (bound / n) if n > 0 else w
    out = np.zeros(N_FEATURES)
    out[columns] = w * scales
    return out


# -- the bounded MLP reward ----------------------------------------------------------------------
class LearnedReward:
    """``r(phi) = B tanh(f((phi - mean) / std) / B)`` in numpy, as a
    :data:`~drive_il.planners.ttc_vi.RewardFn`: features ``(..., k)`` -> rewards ``(...)``
    (float64). ``layers`` are the ``(W (in, out), b (out,))`` of ``f``'s linear maps (ReLU
    between them), ``skip`` an optional linear map beside them; ``bound`` 0 means unbounded."""

    def __init__(
        self,
        mean: np.ndarray,
        std: np.ndarray,
        bound: float,
        layers: Sequence[tuple[np.ndarray, np.ndarray]],
        skip: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        self.mean = np.asarray(mean, dtype=np.float64)
        self.std = np.asarray(std, dtype=np.float64)
        self.bound = float(bound)
        self.layers = [(np.asarray(w, np.float64), np.asarray(b, np.float64)) for w, b in layers]
        self.skip = None
        if skip is not None:
            self.skip = (np.asarray(skip[0], np.float64), np.asarray(skip[1], np.float64))
        self._check()

    def _check(self) -> None:
        k = self.mean.shape
        ok = len(k) == 1 and self.std.shape == k and bool(self.layers)
        width = k[0] if len(k) == 1 else -1
        widths = [width]
        for w, b in self.layers:
            ok = ok and w.ndim == 2 and w.shape[0] == width and b.shape == (w.shape[-1],)
            width = w.shape[-1]
            widths.append(width)
        ok = ok and width == 1
        if self.skip is not None:
            ok = ok and self.skip[0].shape == (k[0], 1) and self.skip[1].shape == (1,)
        if not ok:
            raise DriveILError(f"inconsistent reward model layers (widths {widths})")

    @property
    def is_linear(self) -> bool:
        return len(self.layers) == 1 and self.skip is None

    def linear_weights(self) -> dict[str, float]:
        """For a linear reward: the weight of each raw feature (standardization folded in),
        plus ``bias``."""
        if not self.is_linear:
            raise DriveILError("linear_weights: the reward is not linear")
        w, b = self.layers[0]
        wf = w[:, 0] / self.std
        out = {n: float(x) for n, x in zip(REWARD_FEATURES, wf)}
        out["bias"] = float(b[0] - (self.mean / self.std) @ w[:, 0])
        return out

    def __call__(self, phi: np.ndarray) -> np.ndarray:
        z = (np.asarray(phi, dtype=np.float64) - self.mean) / self.std
        x = z
        for j, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if j < len(self.layers) - 1:
                x = np.maximum(x, 0.0)
        if self.skip is not None:
            x = x + z @ self.skip[0] + self.skip[1]
        r = x[..., 0]
        if self.bound > 0:
            r = self.bound * np.tanh(r / self.bound)
        return r

    def restricted(self, columns: np.ndarray) -> LearnedReward:
        """The same model with the input weights of every feature outside ``columns`` set to 0,
        so that it ignores those features wherever it is evaluated (the planner's grid
        included). Fitted on steps whose excluded features are constant (standardized to 0),
        it is the same function on them."""
        off = np.setdiff1d(np.arange(self.mean.size), np.asarray(columns, dtype=int))
        (w0, b0), *rest = self.layers
        w0 = w0.copy()
        w0[off] = 0.0
        skip = None
        if self.skip is not None:
            skip = (self.skip[0].copy(), self.skip[1])
            skip[0][off] = 0.0
        return LearnedReward(self.mean, self.std, self.bound, [(w0, b0), *rest], skip)


def without_columns(features: Sequence[np.ndarray], columns: np.ndarray) -> list[np.ndarray]:
    """Copies of per-step feature arrays (..., k) with every column outside ``columns`` set to
    0 (a constant: :func:`~drive_il.algos.reward.bradley_terry.standardization` maps it to 0)."""
    out = []
    for f in features:
        g = np.zeros_like(np.asarray(f, dtype=np.float64))
        g[..., columns] = np.asarray(f, dtype=np.float64)[..., columns]
        out.append(g)
    return out


RewardModel = LinearReward | LearnedReward
"""What :func:`reward_state` saves."""


# -- saving and loading --------------------------------------------------------------------------
def _pair(p: tuple[np.ndarray, np.ndarray]) -> list[Any]:
    return [p[0].tolist(), p[1].tolist()]


def reward_state(reward: RewardModel) -> dict[str, Any]:
    """A reward model's parameters as plain data (see :func:`reward_from_state`)."""
    names = list(REWARD_FEATURES)
    if isinstance(reward, LinearReward):
        return {"kind": "linear", "features": names, "weights": [float(x) for x in reward.w]}
    if isinstance(reward, LearnedReward):
        return {
            "kind": "mlp",
            "features": names,
            "mean": reward.mean.tolist(),
            "std": reward.std.tolist(),
            "bound": reward.bound,
            "layers": [_pair(p) for p in reward.layers],
            "skip": None if reward.skip is None else _pair(reward.skip),
        }
    raise TypeError(f"not a reward model: {type(reward).__name__}")


def reward_from_state(state: dict[str, Any]) -> RewardModel:
    """The reward model :func:`reward_state` wrote; a one-line error for another feature set or
    inconsistent shapes (missing keys raise KeyError: the loader calls that a corrupt model)."""
    if list(state["features"]) != list(REWARD_FEATURES):
        raise DriveILError(
            "the reward model was trained on other reward features "
            f"({len(state['features'])} vs {N_FEATURES})"
        )
    kind = state["kind"]
    if kind == "linear":
        w = tuple(float(x) for x in state["weights"])
        if len(w) != N_FEATURES:
            raise DriveILError(f"linear reward has {len(w)} weights, expected {N_FEATURES}")
        return LinearReward(w)
    if kind == "mlp":
        skip = state["skip"]
        return LearnedReward(
            np.asarray(state["mean"], dtype=np.float64),
            np.asarray(state["std"], dtype=np.float64),
            float(state["bound"]),
            [(np.asarray(w), np.asarray(b)) for w, b in state["layers"]],
            None if skip is None else (np.asarray(skip[0]), np.asarray(skip[1])),
        )
    raise DriveILError(f"unknown reward model kind {kind!r}")


def subset_scales(
    features: Sequence[str], feature_scales: Sequence[tuple[str, float]]
) -> tuple[np.ndarray, np.ndarray]:
    """(columns, scales) of a feature subset with ``(name, scale)`` multipliers (others 1), after
    one-line checks: known features including ``collision``, each scale positive and finite, for
    a feature of the subset, named once."""
    columns = feature_columns(features)
    given = dict(feature_scales)
    if len(given) != len(feature_scales):
        raise DriveILError(f"feature_scales name a feature twice: {list(feature_scales)}")
    stray = sorted(set(given) - set(features))
    if stray:
        raise DriveILError(f"feature_scales for features not in use: {stray}")
    bad = {n: s for n, s in given.items() if not (np.isfinite(s) and s > 0)}
    if bad:
        raise DriveILError(f"feature scales must be positive and finite, got {bad}")
    return columns, np.array([float(given.get(n, 1.0)) for n in features])


# -- ensembles -----------------------------------------------------------------------------------
def mean_reward(members: Sequence[LearnedReward], offset: float = 0.0) -> LearnedReward:
    """``offset + mean_m r_m(phi)`` of unbounded rewards with the same standardization and
    depth, as one :class:`LearnedReward`: the members' hidden layers side by side (block-diagonal
    weights), their output layers averaged, so the ensemble's last hidden layer is the members'
    embeddings concatenated."""
    members = list(members)
    if not members:
        raise DriveILError("mean_reward: no members")
    first = members[0]
    for r in members:
        if r.bound > 0 or len(r.layers) != len(first.layers):
            raise DriveILError("mean_reward: members must be unbounded and of one depth")
        if not (np.array_equal(r.mean, first.mean) and np.array_equal(r.std, first.std)):
            raise DriveILError("mean_reward: members must share their feature standardization")
    n = len(members)
    layers: list[tuple[np.ndarray, np.ndarray]] = []
    for j in range(len(first.layers)):
        ws = [r.layers[j][0] for r in members]
        bs = [r.layers[j][1] for r in members]
        last = j == len(first.layers) - 1
        if j == 0:
            w = np.concatenate(ws, axis=1)
        else:
            rows = sum(x.shape[0] for x in ws)
            w = np.zeros((rows, 1 if last else sum(x.shape[1] for x in ws)))
            r0 = c0 = 0
            for x in ws:
                if last:
                    w[r0 : r0 + x.shape[0]] = x
                else:
                    w[r0 : r0 + x.shape[0], c0 : c0 + x.shape[1]] = x
                r0, c0 = r0 + x.shape[0], c0 + x.shape[1]
        if last:
            if j == 0:  # linear members: one column
                w = np.concatenate(ws, axis=1).sum(1, keepdims=True)
            layers.append((w / n, np.array([np.mean([x[0] for x in bs]) + offset])))
        else:
            layers.append((w, np.concatenate(bs)))
    skips = [r.skip for r in members if r.skip is not None]
    skip = None
    if skips:
        if len(skips) != n:
            raise DriveILError("mean_reward: either every member has a linear skip or none")
        skip = (np.mean([s[0] for s in skips], axis=0), np.mean([s[1] for s in skips], axis=0))
    return LearnedReward(first.mean, first.std, 0.0, layers, skip)


def demo_min_offset(reward: Any, steps: Sequence[np.ndarray]) -> float:
    """``c = -min_t r(phi_t)`` over the demonstrated per-step features ``steps`` (arrays (T_i,
    N_FEATURES); empty ones skipped): the constant that puts the reward's smallest demonstrated
    value at 0, the ``level="demo-min"`` of T-REX, preference learning, GAIL / AIRL and Bayesian
    REX's embedding reward. ``reward`` maps an array of steps to their rewards."""
    return -float(min(np.asarray(reward(np.asarray(f))).min() for f in steps if len(f)))


def embedding(reward: LearnedReward, phi: np.ndarray) -> np.ndarray:
    """The input of the reward's last linear layer, ``(..., d)``: the last hidden layer's ReLU
    activations, or the standardized features ``(phi - mean) / std`` for a linear reward, so
    ``reward(phi) = embedding(phi) @ W + b`` for an unbounded reward without skip (the last-layer
    linear weights Bayesian REX samples over, Brown et al. 2020)."""
    x = (np.asarray(phi, dtype=np.float64) - reward.mean) / reward.std
    for w, b in reward.layers[:-1]:
        x = np.maximum(x @ w + b, 0.0)
    return x


def embedding_width(net: LearnedReward) -> int:
    """The width of a network's last hidden layer (its embedding, :func:`embedding`)."""
    return int(net.layers[-1][0].shape[0])


def check_embedding_network(net: LearnedReward) -> None:
    """A one-line error unless ``net`` has hidden layers (a linear reward's embedding is the
    standardized features themselves), no bound and no linear skip (so that ``net(phi) =
    embedding(net, phi) @ W + b`` and the last layer is all there is to replace)."""
    if len(net.layers) < 2:
        raise DriveILError(
            "the reward network has no hidden layers (a linear reward): its embedding is the "
            "standardized features themselves"
        )
    if net.bound > 0 or net.skip is not None:
        raise DriveILError(
            "the reward network is bounded or has a linear skip: it has no plain last layer"
        )


def embedding_reward(net: LearnedReward, w: np.ndarray, bias: float = 0.0) -> LearnedReward:
    """``r(phi) = w . embedding(net, phi) + bias`` as one :class:`LearnedReward`: ``net``'s
    standardization and hidden layers, frozen, then the linear layer ``(w, bias)`` in place of
    its own last layer (Bayesian REX's reward over a T-REX embedding, Brown et al. 2020)."""
    check_embedding_network(net)
    w = np.asarray(w, dtype=np.float64).reshape(-1)
    d = embedding_width(net)
    if w.shape != (d,):
        raise DriveILError(f"embedding reward: {w.size} weights for an embedding of width {d}")
    layers = [*net.layers[:-1], (w[:, None].copy(), np.array([float(bias)]))]
    return LearnedReward(net.mean, net.std, 0.0, layers)
