"""A tiny tabular MDP with exact values, for testing and benchmarking off-policy estimators.

States 0 .. S-1 plus an absorbing terminal state S (reward 0, never left); episodes start from
``initial``, last at most ``horizon`` steps and end early when they enter the terminal state.
Policies are stationary (S, A) arrays of action probabilities. The exact finite-horizon values
come from backward dynamic programming:

    Q_t(s, a) = R(s, a) + gamma sum_{s'} P(s' | s, a) V_{t+1}(s'),   V_H = 0,  V_t(terminal) = 0
    V_t(s)    = sum_a pi(a | s) Q_t(s, a),                           value = sum_s mu(s) V_0(s)

:func:`sample_episodes` returns exactly the ragged inputs of
:func:`drive_il.ope.estimators.estimate` (and of ``estimate_from_distributions``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclasses.dataclass(frozen=True, eq=False)
class TabularMDP:
    """Finite MDP with an absorbing terminal state (index ``n_states``) and a horizon."""

    transitions: FloatArray
    """(S, A, S + 1) P(s' | s, a); the last column is the probability of terminating."""
    rewards: FloatArray
    """(S, A) deterministic reward R(s, a)."""
    initial: FloatArray
    """(S,) initial-state distribution mu."""
    horizon: int
    """Maximum episode length H."""

    def __post_init__(self) -> None:
        s, a = self.rewards.shape
        if self.transitions.shape != (s, a, s + 1):
            raise ValueError(
                f"transitions shape {self.transitions.shape}, expected {(s, a, s + 1)}"
            )
        if self.initial.shape != (s,):
            raise ValueError(f"initial shape {self.initial.shape}, expected ({s},)")
        if not np.allclose(self.transitions.sum(axis=2), 1.0) or not np.isclose(
            self.initial.sum(), 1.0
        ):
            raise ValueError("transitions and initial must be probability distributions")
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")

    @property
    def n_states(self) -> int:
        """Number of non-terminal states S (the terminal state has index S)."""
        return self.rewards.shape[0]

    @property
    def n_actions(self) -> int:
        return self.rewards.shape[1]


def random_mdp(
    *,
    seed: int,
    n_states: int = 3,
    n_actions: int = 2,
    horizon: int = 5,
    max_terminate: float = 0.4,
) -> TabularMDP:
    """Random MDP: Dirichlet transitions, rewards U(0, 1), termination prob U(0, max_terminate)."""
    rng = np.random.default_rng(seed)
    terminate = rng.uniform(0.0, max_terminate, size=(n_states, n_actions, 1))
    moves = rng.dirichlet(np.ones(n_states), size=(n_states, n_actions)) * (1.0 - terminate)
    return TabularMDP(
        transitions=np.concatenate([moves, terminate], axis=2),
        rewards=rng.uniform(0.0, 1.0, size=(n_states, n_actions)),
        initial=rng.dirichlet(np.ones(n_states)),
        horizon=horizon,
    )


def random_policy(*, seed: int, n_states: int, n_actions: int, min_prob: float = 0.1) -> FloatArray:
    """Random stationary policy (S, A) with every probability >= min_prob."""
    if min_prob * n_actions > 1.0:
        raise ValueError(f"min_prob {min_prob} too large for {n_actions} actions")
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.ones(n_actions), size=n_states)
    return min_prob + (1.0 - n_actions * min_prob) * p


def _check_policy(mdp: TabularMDP, policy: FloatArray) -> None:
    if policy.shape != (mdp.n_states, mdp.n_actions):
        raise ValueError(f"policy shape {policy.shape}, expected {(mdp.n_states, mdp.n_actions)}")
    if (policy < 0).any() or not np.allclose(policy.sum(axis=1), 1.0):
        raise ValueError("policy rows must be probability distributions")


def exact_q(mdp: TabularMDP, policy: FloatArray, gamma: float = 1.0) -> FloatArray:
    """Time-indexed Q_t(s, a) of a stationary stochastic policy, (H, S, A), by backward DP."""
    _check_policy(mdp, policy)
    q = np.zeros((mdp.horizon, mdp.n_states, mdp.n_actions))
    v_next = np.zeros(mdp.n_states + 1)  # V_H = 0; the terminal entry stays 0
    for t in reversed(range(mdp.horizon)):
        q[t] = mdp.rewards + gamma * mdp.transitions @ v_next
        v_next = np.append(np.sum(policy * q[t], axis=1), 0.0)
    return q


def exact_value(mdp: TabularMDP, policy: FloatArray, gamma: float = 1.0) -> float:
    """Expected discounted H-step return sum_s mu(s) V_0(s) of the policy."""
    return float(mdp.initial @ np.sum(policy * exact_q(mdp, policy, gamma)[0], axis=1))


@dataclasses.dataclass(frozen=True, eq=False)
class EpisodeBatch:
    """Ragged logged episodes; per episode i with T_i steps."""

    states: list[IntArray]
    """(T+1,) s_0 .. s_T; s_T is the terminal index S if the episode terminated."""
    actions: list[IntArray]
    """(T,) logged actions a_t ~ behavior(. | s_t)."""
    rewards: list[FloatArray]
    """(T,) r_t = R(s_t, a_t)."""
    behavior_probs: list[FloatArray]
    """(T,) pi_b(a_t | s_t)."""
    target_probs: list[FloatArray]
    """(T,) pi_e(a_t | s_t)."""
    behavior_dists: list[FloatArray]
    """(T, A) pi_b(. | s_t)."""
    target_dists: list[FloatArray]
    """(T, A) pi_e(. | s_t)."""
    dones: list[npt.NDArray[np.bool_]]
    """(T,) True only at the last step of an episode that entered the terminal state."""

    def __len__(self) -> int:
        return len(self.rewards)

    def estimate_inputs(self) -> dict[str, list[FloatArray]]:
        """``estimate(**batch.estimate_inputs(), estimator=...)``."""
        return {
            "rewards": self.rewards,
            "behavior_probs": self.behavior_probs,
            "target_probs": self.target_probs,
        }

    def returns(self, gamma: float = 1.0) -> FloatArray:
        """Discounted return of every episode, (n,)."""
        return np.array([r @ gamma ** np.arange(len(r)) for r in self.rewards])


def _sample_rows(rng: np.random.Generator, probs: FloatArray) -> IntArray:
    """One categorical draw per row of probs (m, k), by inverse CDF."""
    cdf = np.cumsum(probs, axis=1)
    draws = np.sum(cdf < rng.random((probs.shape[0], 1)), axis=1)
    return np.minimum(draws, probs.shape[1] - 1)


def sample_episodes(
    mdp: TabularMDP,
    behavior: FloatArray,
    target: FloatArray,
    n_episodes: int,
    *,
    seed: int,
) -> EpisodeBatch:
    """Run n_episodes under ``behavior`` and record what off-policy estimators need for target."""
    _check_policy(mdp, behavior)
    _check_policy(mdp, target)
    rng = np.random.default_rng(seed)
    states, actions, lengths = _simulate(
        mdp, behavior[None], np.zeros(n_episodes, dtype=np.int64), rng
    )
    return EpisodeBatch(**_batch_fields(mdp, behavior[None], target, states, actions, lengths))


def _simulate(
    mdp: TabularMDP, policies: FloatArray, episode_policy: IntArray, rng: np.random.Generator
) -> tuple[IntArray, IntArray, IntArray]:
    """(states (n, H+1), actions (n, H), lengths (n,)) of n episodes, episode i acting with
    ``policies[episode_policy[i]]``; the draws are the same whichever policy each episode has."""
    n, horizon, terminal = len(episode_policy), mdp.horizon, mdp.n_states
    states = np.full((n, horizon + 1), terminal, dtype=np.int64)
    actions = np.zeros((n, horizon), dtype=np.int64)
    lengths = np.zeros(n, dtype=np.int64)
    states[:, 0] = _sample_rows(rng, np.broadcast_to(mdp.initial, (n, mdp.n_states)))
    alive = np.ones(n, dtype=bool)
    for t in range(horizon):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        s = states[idx, t]
        a = _sample_rows(rng, policies[episode_policy[idx], s])
        actions[idx, t] = a
        states[idx, t + 1] = _sample_rows(rng, mdp.transitions[s, a])
        lengths[idx] += 1
        alive[idx] = states[idx, t + 1] != terminal
    return states, actions, lengths


def _batch_fields(
    mdp: TabularMDP,
    policies: FloatArray,
    target: FloatArray,
    states: IntArray,
    actions: IntArray,
    lengths: IntArray,
    episode_policy: IntArray | None = None,
) -> dict[str, list[np.ndarray]]:
    """The per-episode lists of :class:`EpisodeBatch` (behavior: the episode's own policy)."""
    batch: dict[str, list[np.ndarray]] = {f.name: [] for f in dataclasses.fields(EpisodeBatch)}
    for i in range(len(lengths)):
        length = int(lengths[i])
        behavior = policies[0 if episode_policy is None else episode_policy[i]]
        s, a = states[i, : length + 1], actions[i, :length]
        done = np.zeros(length, dtype=bool)
        done[-1] = s[-1] == mdp.n_states
        batch["states"].append(s)
        batch["actions"].append(a)
        batch["rewards"].append(mdp.rewards[s[:-1], a])
        batch["behavior_probs"].append(behavior[s[:-1], a])
        batch["target_probs"].append(target[s[:-1], a])
        batch["behavior_dists"].append(behavior[s[:-1]])
        batch["target_dists"].append(target[s[:-1]])
        batch["dones"].append(done)
    return batch


@dataclasses.dataclass(frozen=True, eq=False)
class LoggerBatch(EpisodeBatch):
    """Episodes of several loggers: each episode's logger drawn with probability ``shares``;
    ``behavior_*`` are those of the logger that drove the episode."""

    logger: IntArray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """(n,) index of the logger that drove each episode."""
    logger_probs: list[FloatArray] = dataclasses.field(default_factory=list)
    """Per episode (T, L): every logger's probability pi_l(a_t | s_t) of the logged action."""
    shares: FloatArray = dataclasses.field(default_factory=lambda: np.ones(1))
    """(L,) the probability of each logger driving an episode."""

    def logger_inputs(self) -> dict[str, object]:
        """``estimate_loggers(**batch.logger_inputs(), estimator=...)``."""
        return {
            "rewards": self.rewards,
            "logger_probs": self.logger_probs,
            "target_probs": self.target_probs,
            "shares": self.shares,
            "logger": self.logger,
        }


LOGGER_STREAM = 2024
"""Entropy tag of the generator that draws each episode's logger (apart from the episodes')."""


def sample_loggers(
    mdp: TabularMDP,
    loggers: list[FloatArray],
    shares: npt.ArrayLike,
    target: FloatArray,
    n_episodes: int,
    *,
    seed: int,
) -> LoggerBatch:
    """Run n_episodes, each under a logger drawn independently with probability ``shares``.

    The loggers are drawn by their own generator, so with one logger the episodes are exactly
    those of :func:`sample_episodes` with the same seed."""
    stack = np.stack([np.asarray(p, dtype=np.float64) for p in loggers])
    for p in stack:
        _check_policy(mdp, p)
    _check_policy(mdp, target)
    s = np.asarray(shares, dtype=np.float64)
    if s.shape != (len(stack),) or (s <= 0).any() or not np.isclose(s.sum(), 1.0):
        raise ValueError(f"shares {s.tolist()} must be positive, one per logger, summing to 1")
    pick = np.random.default_rng([LOGGER_STREAM, seed]).random(n_episodes)
    episode_logger = np.minimum(np.searchsorted(np.cumsum(s), pick, side="right"), len(s) - 1)
    episode_logger = episode_logger.astype(np.int64)
    states, actions, lengths = _simulate(mdp, stack, episode_logger, np.random.default_rng(seed))
    fields = _batch_fields(mdp, stack, target, states, actions, lengths, episode_logger)
    logger_probs = [stack[:, st[:-1], a].T for st, a in zip(fields["states"], fields["actions"])]
    return LoggerBatch(**fields, logger=episode_logger, logger_probs=logger_probs, shares=s)


def oracle_q_values(
    mdp: TabularMDP,
    target: FloatArray,
    batch: EpisodeBatch,
    gamma: float = 1.0,
    q_policy: FloatArray | None = None,
) -> tuple[list[FloatArray], list[FloatArray]]:
    """Exact (q_values, v_values) = (Q_t(s_t, a_t), V_t(s_t)) of the target along each episode;
    with ``q_policy``, that policy's exact Q instead (a wrong model for doubly robust
    estimators), V still averaged under the target: V_t(s) = sum_a target(a | s) Q_t(s, a)."""
    q = exact_q(mdp, target if q_policy is None else q_policy, gamma)
    q_values, v_values = [], []
    for s, a in zip(batch.states, batch.actions):
        t = np.arange(len(a))
        q_values.append(q[t, s[:-1], a])
        v_values.append(np.sum(target[s[:-1]] * q[t, s[:-1]], axis=1))
    return q_values, v_values
