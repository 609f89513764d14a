"""A model-based estimate: a nearest-neighbour model of the logged dynamics, solved under the
target (pure numpy).

The model is learned from the log alone, on the policy observation and the time step: from a
logged state s_i at time t under action a it moves to the successors of the ``k`` logged steps
j at time t whose observation is nearest to s_i and whose action is a (or equivalent to a at
s_j, :func:`drive_il.ope.targets.action_classes`), each with probability 1/k, collecting their
reward r_j and ending where they ended (a crash, or the horizon). Its states are the logged
states, where every target's distribution is known (recorded or re-simulated), so the value of
any target in the model is exact dynamic programming, backwards in time:

    Q(i, a) = (1/k) sum_{j in N_k(i, a)} [ r_j + gamma (1 - done_j) V(j + 1) ]
    V(i)    = sum_a pi_e(a | s_i) Q(i, a),          v_model = (1/n) sum_episodes V(first step)

(distances on observations standardized by their spread in the log; where no logged step at
time t took a, the neighbours come from every time step). This is the nonparametric model-based
estimator of the OPE literature (e.g. Voloshin et al. 2021, "Empirical study of off-policy policy
evaluation"): no importance weights, so no variance from them, but a bias wherever the target
goes where the log's states are few or far apart -- "the limitations of model and model-free
methods": the model's bias against importance sampling's variance.

With a learned termination model (``hazard``: h(i, a), the probability that action a at s_i ends
the episode in a crash, e.g. a classifier fitted on the log) the crash is taken out of the
neighbours and put into the model explicitly:

    Q(i, a) = h(i, a) r_crash + (1 - h(i, a)) (1/k) sum_{j in N_k(i, a), j no crash}
              [ r_j + gamma (1 - done_j) V(j + 1) ]

with r_crash the log's mean reward on a crash step.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from drive_il.ope.estimators import OPEInputError
from drive_il.spaces import N_ACTIONS

FloatArray = npt.NDArray[np.float64]


def knn_model_value(
    obs: Sequence[np.ndarray],
    acts: Sequence[np.ndarray],
    rews: Sequence[np.ndarray],
    target_dists: Sequence[np.ndarray],
    *,
    classes: Sequence[np.ndarray] | None = None,
    k: int = 5,
    gamma: float = 1.0,
    hazard: Sequence[np.ndarray] | None = None,
    crashed: Sequence[bool] | None = None,
) -> float:
    """The model-based value (module docstring) of a target from logged episodes: per episode
    ``obs`` (T, d) the observation at each step (before its action), ``acts`` (T,), ``rews``
    (T,), ``target_dists`` (T, N_ACTIONS) the target's distribution at each logged state and
    optionally ``classes`` (T, N_ACTIONS) the action classes. An episode's successor after its
    last step is the end (a crash or the horizon). ``hazard`` (T, N_ACTIONS) per episode, with
    ``crashed`` (whether each episode's last step was a crash), adds the termination model."""
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise OPEInputError(f"k must be an integer >= 1, got {k!r}")
    if not 0.0 <= gamma <= 1.0:
        raise OPEInputError(f"gamma must be in [0, 1], got {gamma!r}")
    n = len(acts)
    if not (len(obs) == len(rews) == len(target_dists) == n) or n == 0:
        raise OPEInputError("obs, acts, rews and target_dists need one entry per episode")
    x = np.concatenate([np.asarray(o, np.float64).reshape(len(a), -1) for o, a in zip(obs, acts)])
    a_all = np.concatenate([np.asarray(a, np.int64) for a in acts])
    r_all = np.concatenate([np.asarray(r, np.float64) for r in rews])
    pi = np.concatenate([np.asarray(d, np.float64) for d in target_dists])
    if pi.shape != (len(a_all), N_ACTIONS) or len(r_all) != len(a_all):
        raise OPEInputError("target_dists must be (T, N_ACTIONS) and rews (T,) per episode")
    t_all = np.concatenate([np.arange(len(a)) for a in acts])
    lengths = np.array([len(a) for a in acts])
    starts = np.cumsum(lengths) - lengths
    last = np.zeros(len(a_all), dtype=bool)
    last[starts + lengths - 1] = True
    h, crash, r_crash = _termination(hazard, crashed, starts + lengths - 1, r_all)
    succ = np.where(last, -1, np.arange(len(a_all)) + 1)
    # a_j "is" action a at s_j when a is equivalent to it there
    if classes is None:
        takes = np.eye(N_ACTIONS, dtype=bool)[a_all]
    else:
        cls = np.concatenate([np.asarray(c, np.int64) for c in classes])
        takes = cls == cls[np.arange(len(a_all)), a_all][:, None]
    spread = x.std(axis=0)
    keep = spread > 0
    z = (x[:, keep] - x[:, keep].mean(axis=0)) / spread[keep]
    value = np.zeros(len(a_all) + 1)  # value[-1] = 0: after an episode's end
    for t in range(int(t_all.max()), -1, -1):
        nodes = np.flatnonzero(t_all == t)
        q = np.zeros((len(nodes), N_ACTIONS))
        for a in range(N_ACTIONS):
            pool = np.flatnonzero(takes[:, a] & (t_all == t) & ~crash)
            if pool.size == 0:
                pool = np.flatnonzero(takes[:, a] & ~crash)
            if pool.size == 0:  # no logged step ever took a: no model of it
                q[:, a] = np.nan
                continue
            target = r_all[pool] + gamma * value[succ[pool]]
            d2 = ((z[nodes, None, :] - z[None, pool, :]) ** 2).sum(axis=2)
            kk = min(k, pool.size)
            near = np.argpartition(d2, kk - 1, axis=1)[:, :kk]
            q[:, a] = h[nodes, a] * r_crash + (1.0 - h[nodes, a]) * target[near].mean(axis=1)
        p = pi[nodes]
        if np.isnan(q[p > 0]).any():
            return float("nan")
        value[nodes] = np.sum(p * np.nan_to_num(q), axis=1)
    return float(value[starts].mean())


def _termination(
    hazard: Sequence[np.ndarray] | None,
    crashed: Sequence[bool] | None,
    ends: np.ndarray,
    r_all: FloatArray,
) -> tuple[FloatArray, npt.NDArray[np.bool_], float]:
    """The termination model's h (steps, N_ACTIONS), the crash steps the neighbours leave out,
    and r_crash; without ``hazard`` h is 0 and no step is left out (the plain model)."""
    none = np.zeros(len(r_all), dtype=bool)
    if hazard is None:
        if crashed is not None:
            raise OPEInputError("crashed is only used with a hazard")
        return np.zeros((len(r_all), N_ACTIONS)), none, 0.0
    if crashed is None or len(crashed) != len(ends) or len(hazard) != len(ends):
        raise OPEInputError(
            "a hazard needs one (T, N_ACTIONS) array and one crashed flag per episode"
        )
    h = np.concatenate([np.asarray(x, np.float64) for x in hazard])
    if h.shape != (len(r_all), N_ACTIONS) or not np.all((h >= 0.0) & (h <= 1.0)):
        raise OPEInputError("hazard must be (T, N_ACTIONS) per episode with values in [0, 1]")
    crash = none.copy()
    crash[ends[np.asarray(crashed, dtype=bool)]] = True
    if not crash.any():
        raise OPEInputError("a hazard needs at least one logged crash (its reward is r_crash)")
    return h, crash, float(r_all[crash].mean())


__all__ = ["knn_model_value"]
