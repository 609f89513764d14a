"""Bayesian inverse RL (Ramachandran & Amir 2007) over a linear reward on the hand-crafted
features, sampled by Metropolis-Hastings on the unit sphere (:mod:`~drive_il.algos.reward.mcmc`).

Model
-----
The reward is ``r(s, a) = w . (s_F * phi_F(s, a))`` on a feature subset ``F`` (each feature
optionally multiplied by a fixed scale ``s_F``) with ``||w||_2 = 1``: the greedy planner does not
depend on the reward's scale, so the unit sphere holds every distinct policy, and the prior is
uniform on it. The likelihood of the demonstrations is Boltzmann in the planner's own action
values at every demonstrated state ``s_i`` with action ``a_i``::

    log P(D | w) = sum_i log sum_{a ~ a_i} exp(beta Q_w(s_i, a)) / sum_a exp(beta Q_w(s_i, a))

(``a ~ a_i``: actions with the demonstrated action's outcome, e.g. LANE_LEFT in the leftmost
lane and IDLE; the class's summed probability, as MaxEnt IRL does). ``Q_w`` is what the planner
decides on (:mod:`drive_il.planners.ttc_vi`), computed for every demonstrated state at once from
its TTC-grid MDP (:mod:`~drive_il.algos.reward.maxent_grid`, rebuilt once per dataset):

* ``q_source="grid"``: hard value iteration on the grid, ``Q(s, a) = R(s, a) + gamma (1 -
  done(s')) V(s')``, ``V = max_a Q``, read at the root (the planner without lookahead);
* ``q_source="lookahead"`` (the experts' planner): ``Q_look(a) = sum_{k < n_a} gamma^k
  r(phi_k(a)) + gamma^{n_a} (1 - crashed_a) V_grid(end_a)`` with the candidate's simulated steps
  (stored once: they do not depend on the reward). The first term is linear in ``w`` and is
  precomputed as one feature vector per (state, action); only the grid values change with ``w``.

One likelihood evaluation is a batched value iteration over all demonstrated states and all
chains (numpy, float32). Every grid successor lies one time cell later (the last cell is
absorbing), so the ``T`` sweeps of value iteration equal one backward pass over the time layers
``t = T - 1 .. 0``; :func:`q_values` makes that pass (the cost of one sweep). The posterior
mean direction ``normalize(mean_j w_j)`` or the MAP sample drives the planner
(:attr:`BIRLConfig.policy`).

Posterior uses (values, lower bounds, EVD VaR) live in :mod:`~drive_il.algos.reward.posterior`,
shared with Bayesian REX.

Light to import: torch and the simulator load when the grid MDPs are built or a policy runs.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from drive_il.algos.base import Demos, Result, require
from drive_il.algos.reward.model import subset_scales
from drive_il.algos.reward.posterior import (
    SamplerConfig,
    bench_curves,
    bench_tables,
    chains_posterior,
    describe,
    posterior_policy,
    posterior_result,
    random_feature_expectations,
    run_sampler,
    validate_posterior_fields,
)
from drive_il.errors import DriveILError
from drive_il.planners.config import PlannerConfig, planner_field

__all__ = ["bench_curves", "bench_tables", "describe", "load_policy", "train"]

if TYPE_CHECKING:
    from drive_il.algos.reward.maxent_grid import GridDemos
    from drive_il.planners.ttc_vi import TTCPlanner

Q_SOURCES = ("lookahead", "grid")
STYLE_FEATURES: tuple[str, ...] = (
    "collision",
    "speed",
    "speed_low",
    "speed_mid",
    "lane_middle",
    "lane_rightmost",
    "lane_change",
    "ttc_risk",
)
"""The union of the reward terms of experts/*.toml (fast, cautious, right_lane, middle_lane,
nasty) less ``right_lane``: with three lanes (the ``fast`` preset) ``right_lane = 0.5
lane_middle + lane_rightmost`` exactly, a direction the demonstrations cannot identify."""


@dataclasses.dataclass(frozen=True)
class BIRLConfig:
    """Bayesian IRL hyperparameters."""

    beta: float = 10.0
    """Boltzmann rationality: P(a | s) proportional to exp(beta Q_w(s, a)), ||w|| = 1."""
    q_source: Literal["lookahead", "grid"] = "lookahead"
    """Action values of the likelihood: the planner's ``lookahead`` values (what it decides on)
    or the TTC-grid root values alone (``grid``: the planner without lookahead)."""
    features: tuple[str, ...] = STYLE_FEATURES
    """Reward features (names from REWARD_FEATURES); must include ``collision``. The default is
    the union of the five experts' reward terms (so posteriors and expert weights compare in
    one space), with fewer redundant directions (the speed and lane one-hots each sum to 1)
    than the apprenticeship set."""
    feature_scales: tuple[tuple[str, float], ...] = (("collision", 10.0),)
    """(name, scale) pairs: phi_name is multiplied by scale (others 1). With collision x 10 the
    experts' weights on the sphere give collision about the weight of their other terms (each
    expert weighs collision -1 or -5 against terms of 0.05-0.5), so the uniform prior and the
    random-walk proposal are not confined to a sliver around w_collision = -1."""
    policy: Literal["mean", "map"] = "mean"
    """What the model drives with: the posterior ``mean`` direction or the ``map`` sample."""
    sampler: SamplerConfig = dataclasses.field(
        default_factory=lambda: SamplerConfig(
            samples=6000,
            burn_in=1500,
            step=0.05,
            target_accept=0.25,
            init_candidates=64,
            proposal="adaptive",
        ),
        metadata={"flag_prefix": "mcmc-"},
    )
    """The Metropolis-Hastings sampler."""
    planner: PlannerConfig = planner_field()
    """The planner of the likelihood and of the policy (the experts' settings)."""
    value_gamma: float = 1.0
    """Discount of the feature expectations that value policies under the posterior (1: the
    undiscounted episode sums, like the environment's return)."""
    random_episodes: int = 5
    """Random-policy rollouts (rollout seeds) whose feature expectations normalize the EVD
    (0: normalize by the demonstrations' value alone)."""

    @classmethod
    def fast(cls) -> BIRLConfig:
        """Tiny setting for tests."""
        return cls(
            sampler=SamplerConfig(chains=2, samples=120, burn_in=60),
            planner=PlannerConfig.tiny(),
            random_episodes=1,
        )

    def validate(self) -> None:
        validate_posterior_fields(self)
        require(self.q_source in Q_SOURCES, f"unknown q_source {self.q_source!r}; {Q_SOURCES}")
        if self.q_source == "lookahead":
            require(self.planner.lookahead_steps >= 1, "q_source lookahead needs lookahead_steps")


# -- the likelihood ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class BoltzmannData:
    """What the likelihood needs of N demonstrated states on a grid of ``VL`` (speed, lane)
    cells x ``T`` time cells (numpy, float32): the grid features on the subset ``phi`` (N, VL,
    T, A, k), the successor cell ``next_vl`` (VL, T, A) one time cell later (the same table
    for every state), the continuation ``cont = gamma (1 - done(s'))`` (N, VL, T, A), the root cell
    ``root_vl`` (N,) at time 0; with lookahead, the linear part ``look_phi`` (N, A, k) and the
    discount ``look_disc`` (N, A) of the grid value at the cell ``look_vl``, ``look_t`` (N, A);
    ``classes`` (N, A) the demonstrated action's class."""

    phi: np.ndarray
    next_vl: np.ndarray
    cont: np.ndarray
    root_vl: np.ndarray
    classes: np.ndarray
    soft: float = 0.0
    look_phi: np.ndarray | None = None
    look_disc: np.ndarray | None = None
    look_vl: np.ndarray | None = None
    look_t: np.ndarray | None = None

    @property
    def n_states(self) -> int:
        return int(self.root_vl.shape[0])

    def concat(self, other: BoltzmannData) -> BoltzmannData:
        """These states followed by ``other``'s (one grid layout, one likelihood kind)."""
        look = self.look_phi is not None
        if (
            self.soft != other.soft
            or look != (other.look_phi is not None)
            or not np.array_equal(self.next_vl, other.next_vl)
        ):
            raise DriveILError("cannot join likelihood data of different grids or Q sources")
        rows: dict[str, Any] = {
            f.name: np.concatenate([getattr(self, f.name), getattr(other, f.name)])
            for f in dataclasses.fields(self)
            if f.name not in ("next_vl", "soft") and getattr(self, f.name) is not None
        }
        return dataclasses.replace(self, **rows)


def layered_grid(grid: GridDemos) -> tuple[np.ndarray, np.ndarray]:
    """The successor (speed, lane) cell ``(VL, T, A)`` of every cell, checked to be the same
    for every state and one time cell later (the last absorbing), and ``done`` (N, VL, T)."""
    v, lanes, t = grid.grid_shape
    nxt = grid.next_state.numpy()
    t_of = np.arange(v * lanes * t) % t
    if (
        not (nxt == nxt[:1]).all()
        or not (t_of[nxt[0]] == np.minimum(t_of + 1, t - 1)[:, None]).all()
    ):
        raise DriveILError("the grid MDPs are not layered in time (one time cell per step)")
    done = grid.done.numpy().reshape(-1, v * lanes, t)
    if not done[..., -1].all():
        raise DriveILError("the grid MDPs' last time cell is not absorbing")
    return nxt[0].reshape(v * lanes, t, -1) // t, done


def boltzmann_data(
    grid: GridDemos, columns: np.ndarray, scales: np.ndarray, planner: PlannerConfig, q_source: str
) -> BoltzmannData:
    """Numpy arrays of the grid MDPs ``grid`` for the likelihood (see :class:`BoltzmannData`)."""
    v, lanes, t = grid.grid_shape
    n = len(grid)
    next_vl, done = layered_grid(grid)
    phi = (grid.phi.numpy()[..., columns] * scales).astype(np.float32)  # (N, V, L, T, A, k)
    phi = phi.reshape(n, v * lanes, t, *phi.shape[-2:])
    nxt_t = np.minimum(np.arange(t) + 1, t - 1)  # (T,)
    d_next = done[:, next_vl, nxt_t[None, :, None]]  # (N, VL, T, A)
    common: dict[str, Any] = {
        "phi": phi,
        "next_vl": next_vl,
        "cont": (planner.gamma * (1.0 - d_next)).astype(np.float32),
        "root_vl": grid.root.numpy() // t,
        "soft": float(planner.soft_vi),
    }
    if q_source == "grid":
        return BoltzmannData(classes=grid.action_classes().numpy(), **common)
    look = grid.lookahead
    if look is None or look.steps_per_rollout != planner.lookahead_steps:
        raise DriveILError("the lookahead likelihood needs grid MDPs built with the lookahead")
    steps = look.steps.numpy()
    kk = np.arange(look.steps_per_rollout)
    alive = (kk[None, None] < steps[..., None]) * planner.gamma**kk  # (N, A, K)
    lphi = np.einsum("nak,nakf->naf", alive, look.phi.numpy().astype(np.float64)[..., columns])
    rep = look.rep.numpy()
    classes = rep == np.take_along_axis(rep, grid.acts.numpy()[:, None], 1)
    disc = planner.gamma ** steps.astype(float) * (1.0 - look.crashed.numpy())
    end = look.end.numpy()
    return BoltzmannData(
        classes=classes,
        look_phi=(lphi * scales).astype(np.float32),
        look_disc=disc.astype(np.float32),
        look_vl=end // t,
        look_t=end % t,
        **common,
    )


def q_values(data: BoltzmannData, w: np.ndarray) -> np.ndarray:
    """The planner's action values at every demonstrated state for C weight vectors ``w``
    (C, k): (C, N, A). Value iteration on every grid as one backward pass over its time
    layers (hard, or soft with temperature ``data.soft``), all states and chains at once."""
    w = np.atleast_2d(w).astype(np.float32)
    n, vl, t, a, _ = data.phi.shape
    r = data.phi @ w.T  # (N, VL, T, A, C)
    v_all = np.zeros((n, vl, t, w.shape[0]), dtype=np.float32)
    v_next = np.zeros((n, vl, w.shape[0]), dtype=np.float32)
    q = r[:, :, 0]
    for i in range(t - 1, -1, -1):
        q = (
            r[:, :, i] + data.cont[:, :, i, :, None] * v_next[:, data.next_vl[:, i]]
        )  # (N, VL, A, C)
        if data.soft > 0:
            m = q.max(2)
            v_next = m + data.soft * np.log(np.exp((q - m[:, :, None]) / data.soft).sum(2))
        else:
            v_next = q.max(2)
        v_all[:, :, i] = v_next
    if data.look_phi is None:
        return np.moveaxis(q[np.arange(n), data.root_vl], -1, 0).astype(np.float64)
    assert data.look_disc is not None and data.look_vl is not None and data.look_t is not None
    rows = np.arange(n)[:, None]
    v_end = v_all[rows, data.look_vl, data.look_t]  # (N, A, C)
    out = data.look_phi @ w.T + data.look_disc[..., None] * v_end
    return np.moveaxis(out, -1, 0).astype(np.float64)


def log_softmax(x: np.ndarray) -> np.ndarray:
    m = x.max(-1, keepdims=True)
    return x - m - np.log(np.exp(x - m).sum(-1, keepdims=True))


def class_log_likelihood(
    q: np.ndarray, classes: np.ndarray, beta: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per chain: the summed log-likelihood of the demonstrated classes (C,) and the share of
    states whose greedy action lies in the class (C,), from values ``q`` (C, N, A)."""
    lp = log_softmax(beta * q)
    masked = np.where(classes, lp, -np.inf)
    m = masked.max(-1, keepdims=True)
    ll = (m[..., 0] + np.log(np.exp(masked - m).sum(-1))).sum(-1)
    hit = np.take_along_axis(classes[None], q.argmax(-1)[..., None], -1)[..., 0].mean(-1)
    return ll, hit


def boltzmann_log_likelihood(data: BoltzmannData, beta: float):  # noqa: ANN201
    """``log_density(W (C, k)) -> (C,)`` of the Boltzmann likelihood (uniform prior)."""

    def log_density(w: np.ndarray) -> np.ndarray:
        return class_log_likelihood(q_values(data, w), data.classes, beta)[0]

    return log_density


# -- training ------------------------------------------------------------------------------------
def train(
    cfg: BIRLConfig,
    demos: Demos,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
    grid: GridDemos | None = None,
    extra: BoltzmannData | None = None,
) -> Result:
    """Bayesian IRL on ``demos`` (re-simulated on ``demos.preset`` to build their grid MDPs, or
    ``grid``, built beforehand from them with the lookahead of ``cfg.planner``); ``extra``:
    further demonstrated (state, action) pairs in the likelihood (e.g. expert answers to
    queries, :mod:`~drive_il.algos.reward.active_birl`)."""
    from drive_il.algos.reward.maxent_grid import build_grid_demos

    t0 = time.perf_counter()
    cfg.validate()
    columns, scales = subset_scales(cfg.features, cfg.feature_scales)
    demos.require(1, "birl")
    env_steps = 0
    if grid is None:
        look = cfg.planner if cfg.q_source == "lookahead" else None
        grid = build_grid_demos(demos.trajectories, demos.preset, lookahead=look, progress=progress)
        env_steps += len(grid)
    elif grid.seeds != tuple(int(tr.seed) for tr in demos.trajectories):
        raise DriveILError("the grid MDPs were built from other demonstrations")
    data = boltzmann_data(grid, columns, scales, cfg.planner, cfg.q_source)
    if extra is not None:
        data = data.concat(extra)
    build_time = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    chains = run_sampler(
        boltzmann_log_likelihood(data, cfg.beta), len(columns), cfg.sampler, rng, progress, "birl"
    )
    mu_r, steps = random_feature_expectations(
        demos.preset, cfg.random_episodes, columns, scales, cfg.value_gamma, seed
    )
    post = chains_posterior(cfg, chains, demos, columns, scales, mu_r)
    acc = {
        which: float(class_log_likelihood(q_values(data, w), data.classes, cfg.beta)[1][0])
        for which, w in (("mean", post.mean_direction()), ("map", post.map_sample()))
    }
    stats = {
        "n_states": data.n_states,
        "q_source": cfg.q_source,
        "build_time_s": build_time,
        "accuracy_mean": acc["mean"],
        "accuracy_map": acc["map"],
    }
    return posterior_result(
        "birl", cfg, post, chains, demos, t0=t0, env_steps=env_steps + steps, stats=stats
    )


def load_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner with the saved posterior's mean or MAP reward."""
    return posterior_policy(model, name)
