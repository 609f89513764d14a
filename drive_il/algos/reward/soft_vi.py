"""Soft value iteration on deterministic MDPs, batched, differentiable (torch), and the MaxEnt
quantities built on it: the soft-optimal policy, expected feature counts from forward
state-visitation frequencies, Ziebart's feature-count gradients, and the likelihood of
demonstrated actions. Pure functions (Ziebart et al. 2008; Wulfmeier et al. 2015 for a deep
reward); heavy: import inside functions.

Soft value iteration::

    Q(s, a) = r(s, a) + gamma ((1 - done(s')) V(s') + done(s') V_abs),
    V(s) = tau logsumexp_a Q(s, a) / tau,      pi(a | s) = exp((Q(s, a) - V(s)) / tau)

``V_abs`` is a constant: 0 as in the planner, or the soft value of an absorbing zero-reward state
``tau log|A| / (1 - gamma)`` (:func:`absorbing_soft_value`). On the TTC grid the time index grows
every step, so ``T`` sweeps are exact.

The classic MaxEnt gradient for a linear reward is demonstration feature counts minus the soft
policy's expected counts: :func:`maxent_path_gradient` for a full demonstrated path (Ziebart's
form; equal to the autograd gradient of the path's log-likelihood when ``gamma = 1`` and the path
runs until the MDP ends) and :func:`root_action_gradient` for the one-step root objective
MaxEnt IRL trains with (exact for any ``gamma``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch
from torch import nn

from drive_il.errors import DriveILError
from drive_il.spaces import N_ACTIONS

if TYPE_CHECKING:
    from drive_il.algos.reward.maxent_grid import LookaheadDemos


# -- soft value iteration and feature counts -----------------------------------------------------
def _gather_next(v: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
    """``v[b, next_state[b, s, a]]``: (B, S) values at (B, S, A) successors."""
    b, s, a = next_state.shape
    return v.gather(1, next_state.reshape(b, s * a)).reshape(b, s, a)


def soft_value_iteration(
    rewards: torch.Tensor,
    next_state: torch.Tensor,
    done: torch.Tensor,
    gamma: float,
    temperature: float,
    n_sweeps: int,
    absorbing_value: float = 0.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Batched soft value iteration of deterministic MDPs.

    ``rewards`` (B, S, A) is ``R(s, a)``, ``next_state`` (B, S, A) the successor index,
    ``done`` (B, S) marks absorbing successors. Returns ``Q (B, S, A)`` and ``V (B, S)`` with
    ``Q = R + gamma ((1 - done[s']) V[s'] + done[s'] V_abs)`` and ``V = tau logsumexp(Q / tau)``;
    differentiable. ``V_abs`` (``absorbing_value``) is a constant: 0 as in the planner, or
    :func:`absorbing_soft_value` (see
    :attr:`~drive_il.algos.reward.maxent.MaxEntConfig.absorbing_entropy`).
    """
    d = _gather_next(done.to(rewards.dtype), next_state)
    cont = gamma * (1.0 - d)
    base = rewards + (gamma * absorbing_value) * d if absorbing_value else rewards
    v = rewards.new_zeros(rewards.shape[:2])
    q = base
    for _ in range(n_sweeps):
        q = base + cont * _gather_next(v, next_state)
        v = temperature * torch.logsumexp(q / temperature, dim=-1)
    return q, v


def absorbing_soft_value(gamma: float, temperature: float, n_actions: int = N_ACTIONS) -> float:
    """Soft value of an absorbing zero-reward state: ``tau log |A| / (1 - gamma)`` (the entropy
    bonus it keeps collecting)."""
    if gamma >= 1.0:
        raise DriveILError("an absorbing soft value needs gamma < 1")
    return float(temperature * math.log(n_actions) / (1.0 - gamma))


def soft_policy(q: torch.Tensor, v: torch.Tensor, temperature: float) -> torch.Tensor:
    """``log pi(a | s) = (Q(s, a) - V(s)) / tau``: (B, S, A)."""
    return (q - v[..., None]) / temperature


def expected_feature_counts(
    log_pi: torch.Tensor,
    phi: torch.Tensor,
    next_state: torch.Tensor,
    done: torch.Tensor,
    start: torch.Tensor,
    gamma: float,
    n_steps: int,
) -> torch.Tensor:
    """Discounted expected feature counts ``E_pi[sum_t gamma^t phi(s_t, a_t) | s_0 ~ start]`` from
    forward state-visitation frequencies: ``D_0 = start``,
    ``D_{t+1}(s') = gamma sum_{s,a: s'=next(s,a)} D_t(s) pi(a|s) (1 - done(s'))``.

    ``log_pi`` (B, S, A), ``phi`` (B, S, A, k), ``start`` (B, S) a distribution; returns (B, k).
    """
    pi = log_pi.exp()
    b, s, a = pi.shape
    cont = 1.0 - _gather_next(done.to(pi.dtype), next_state)
    d = start.to(pi.dtype)
    mu = phi.new_zeros((b, phi.shape[-1]))
    for _ in range(n_steps):
        flow = d[..., None] * pi  # (B, S, A)
        mu = mu + torch.einsum("bsa,bsak->bk", flow, phi)
        w = (gamma * flow * cont).reshape(b, s * a)
        d = d.new_zeros((b, s)).scatter_add(1, next_state.reshape(b, s * a), w)
    return mu


def demo_feature_counts(
    phi: torch.Tensor, next_state: torch.Tensor, root: int, actions: Sequence[int], gamma: float
) -> torch.Tensor:
    """``sum_t gamma^t phi(s_t, a_t)`` along a demonstrated path from ``root`` in one MDP:
    ``phi`` (S, A, k), ``next_state`` (S, A)."""
    s = int(root)
    mu = phi.new_zeros(phi.shape[-1])
    disc = 1.0
    for a in actions:
        mu = mu + disc * phi[s, int(a)]
        disc *= gamma
        s = int(next_state[s, int(a)])
    return mu


def _one_hot(idx: torch.Tensor, n: int, dtype: torch.dtype) -> torch.Tensor:
    return torch.zeros((idx.shape[0], n), dtype=dtype).scatter_(1, idx[:, None], 1.0)


def maxent_path_gradient(
    phi: torch.Tensor,
    next_state: torch.Tensor,
    done: torch.Tensor,
    root: int,
    actions: Sequence[int],
    log_pi: torch.Tensor,
    gamma: float,
    temperature: float,
    n_steps: int,
) -> torch.Tensor:
    """Ziebart's gradient for a linear reward ``w . phi`` and one demonstrated path in one MDP:
    ``(mu_demo - mu_pi) / tau`` (demonstration feature counts minus the soft policy's expected
    counts from the path's start). Equals ``d/dw sum_t log pi(a_t | s_t)`` exactly when
    ``gamma = 1`` and the path runs until the MDP ends (its last successor is absorbing).

    ``phi`` (S, A, k), ``next_state`` (S, A), ``done`` (S,), ``log_pi`` (S, A); returns (k,).
    """
    mu_d = demo_feature_counts(phi, next_state, root, actions, gamma)
    start = _one_hot(torch.tensor([int(root)]), phi.shape[0], phi.dtype)
    mu_e = expected_feature_counts(
        log_pi[None], phi[None], next_state[None], done[None], start, gamma, n_steps
    )[0]
    return (mu_d - mu_e) / temperature


def root_action_gradient(
    phi: torch.Tensor,
    next_state: torch.Tensor,
    done: torch.Tensor,
    root: torch.Tensor,
    acts: torch.Tensor,
    log_pi: torch.Tensor,
    gamma: float,
    temperature: float,
    n_steps: int,
) -> torch.Tensor:
    """The classic form of the training objective's gradient for a linear reward ``w . phi``:
    per state, ``d/dw log pi(a | root) = (mu_demo - mu_pi(root)) / tau`` where the demonstration's
    counts are ``phi(root, a) + gamma (1 - done(s_1)) mu_pi(s_1)`` (the demonstrated first step,
    then the soft policy) and ``mu_pi`` are expected counts from forward visitation frequencies.
    Exact for any ``gamma``. Batched: ``phi`` (B, S, A, k), ``next_state`` (B, S, A), ``done``
    (B, S), ``root``/``acts`` (B,), ``log_pi`` (B, S, A); returns the per-state gradients (B, k).
    """
    b, s, _ = log_pi.shape
    ar = torch.arange(b)
    s1 = next_state[ar, root, acts]
    start = torch.cat([_one_hot(root, s, phi.dtype), _one_hot(s1, s, phi.dtype)])
    mu = expected_feature_counts(
        torch.cat([log_pi, log_pi]),
        torch.cat([phi, phi]),
        torch.cat([next_state, next_state]),
        torch.cat([done, done]),
        start,
        gamma,
        n_steps,
    )
    mu_root, mu_s1 = mu[:b], mu[b:]
    cont = gamma * (1.0 - done[ar, s1].to(phi.dtype))
    mu_demo = phi[ar, root, acts] + cont[:, None] * mu_s1
    return (mu_demo - mu_root) / temperature


# -- the likelihood of demonstrated actions ------------------------------------------------------
def _class_likelihood(
    log_pi: torch.Tensor, q: torch.Tensor, classes: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``log sum_{a in class} pi(a)`` (B,) and whether ``argmax q`` is in the class (B,), from
    the policy's log-probabilities ``log_pi`` and action values ``q`` (B, A) and the demonstrated
    class ``classes`` (B, A) bool."""
    ll = torch.logsumexp(log_pi.masked_fill(~classes, -math.inf), dim=-1)
    hit = classes.gather(1, q.argmax(-1, keepdim=True))[:, 0]
    return ll, hit


def root_log_likelihood(
    net: nn.Module,
    phi: torch.Tensor,
    next_state: torch.Tensor,
    done: torch.Tensor,
    root: torch.Tensor,
    classes: torch.Tensor,
    gamma: float,
    temperature: float,
    n_sweeps: int,
    absorbing_value: float = 0.0,
    lookahead: tuple[LookaheadDemos, torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-state log-likelihood (B,) of the demonstrated action class under the soft policy,
    whether the greedy action falls in the class (B,), and the grid rewards (B, S, A).

    The action values are the soft grid Q at the root, or with ``lookahead`` = (rollouts of the
    batch, demonstrated actions (B,)) the planner's lookahead values
    (:func:`lookahead_q_values`) over the soft grid values."""
    r = net(phi)
    q, v = soft_value_iteration(r, next_state, done, gamma, temperature, n_sweeps, absorbing_value)
    if lookahead is not None:
        look, acts = lookahead
        q_look = lookahead_q_values(net, look, v, gamma, absorbing_value)
        classes = look.rep == look.rep.gather(1, acts[:, None])
        log_pi = torch.log_softmax(q_look / temperature, dim=-1)
        ll, hit = _class_likelihood(log_pi, q_look, classes)
        return ll, hit, r
    ar = torch.arange(phi.shape[0])
    log_pi = soft_policy(q[ar, root], v[ar, root], temperature)  # (B, A)
    ll, hit = _class_likelihood(log_pi, q[ar, root], classes)
    return ll, hit, r


def lookahead_q_values(
    net: nn.Module,
    look: LookaheadDemos,
    v_grid: torch.Tensor,
    gamma: float,
    absorbing_value: float = 0.0,
) -> torch.Tensor:
    """The planner's lookahead values, differentiable in the reward (B, A):

    ``Q_look(a) = sum_{k < n_a} gamma^k r(phi_k(a)) + gamma^{n_a} C(a)``, with ``n_a`` the steps
    simulated and ``C(a) = V_grid(end_a)`` (the soft grid value, (B, S)) if the rollout did not
    crash, else the absorbing value (0 for the planner). This is
    :meth:`~drive_il.planners.ttc_vi.TTCPlanner.lookahead_q` with a soft grid value.
    """
    k = look.phi.shape[2]
    r = net(look.phi)  # (B, A, K)
    ks = torch.arange(k, dtype=r.dtype)
    alive = ks < look.steps[..., None]
    ret = (r * alive * gamma**ks).sum(-1)
    cont = torch.where(
        look.crashed, torch.full_like(ret, absorbing_value), v_grid.gather(1, look.end)
    )
    return ret + gamma ** look.steps.to(r.dtype) * cont
