"""Value iteration on deterministic finite MDPs (numpy only), one MDP or a batch of them: the
planner's TTC-grid step (:mod:`drive_il.planners.ttc_vi`) and the planner's values at many cached
states at once (:mod:`drive_il.algos.reward.sampling`).

    Q(s, a) = R(s, a) + gamma (1 - done(s')) V(s'),   s' = next_state(s, a)
    V(s) = max_a Q(s, a), or soft * logsumexp_a(Q(s, a) / soft) for soft > 0
"""

from __future__ import annotations

import numpy as np


def value_iteration(
    rewards: np.ndarray,
    next_state: np.ndarray,
    done: np.ndarray,
    gamma: float,
    n_sweeps: int,
    soft: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Q (..., S, A) and V (..., S) after ``n_sweeps`` sweeps from V = 0.

    ``rewards`` (..., S, A) is R(s, a), ``next_state`` (..., S, A) the successor's index within
    its own MDP, ``done`` (..., S) marks absorbing successors; leading axes index MDPs solved
    side by side.
    """
    shape = rewards.shape
    n_states = shape[-2]
    # successor indices into the flattened V of all MDPs (MDP m's states start at m * S)
    first = np.arange(int(np.prod(shape[:-2], dtype=int))).reshape(*shape[:-2], 1, 1) * n_states
    succ = next_state + first

    def successor(x: np.ndarray) -> np.ndarray:
        return x.reshape(-1)[succ]

    cont = gamma * (1.0 - successor(done.astype(float)))
    v = np.zeros(shape[:-1])
    q = rewards
    for _ in range(n_sweeps):
        q = rewards + cont * successor(v)
        m = q.max(axis=-1)
        if soft > 0:
            v = m + soft * np.log(np.exp((q - m[..., None]) / soft).sum(axis=-1))
        else:
            v = m
    return q, v
