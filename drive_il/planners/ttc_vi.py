"""TTC-grid value iteration plus a short lookahead on simulator copies.

One planner, parameterized by a reward over :data:`drive_il.features.REWARD_FEATURES`:

1. **Value iteration on the TTC grid** (Leurent's highway-env finite MDP): states (speed index,
   lane, time) with highway-env's deterministic ``transition_model`` (FASTER/SLOWER act at time 0,
   lane changes move one lane, time advances one cell). The reward of arriving in a cell is
   ``R(s, a) = r(phi_grid(s, a))``, where the grid's ``collision`` feature is the cell's collision
   likelihood. The backup is hard,
   ``Q(s,a) = R(s,a) + gamma (1 - done(s')) V(s')``, ``V(s) = max_a Q(s,a)``,
   or soft (Ziebart 2008), ``V(s) = tau log sum_a exp(Q(s,a) / tau)``. The time index grows every
   step, so ``T`` sweeps are exact.
2. **Lookahead**: each distinct candidate action is simulated for ``lookahead_steps`` policy steps
   (the candidate, then IDLE) on a copy of the road that holds only vehicles within
   ``lookahead_radius``. The candidate's value is the planner's *own* reward on the simulated
   states plus the grid value of where it ends,
   ``Q_look(a) = sum_k gamma^k r(phi(s_{k+1}, a_k)) + gamma^K (1 - crashed) V_grid(h_K, l_K, K)``;
   a crash ends the sum (the episode terminates). There is no crash veto: whatever the reward
   says about the ``collision`` feature is all the planner knows about collisions.

   The simulation runs on :mod:`drive_il.planners.fast_sim` (numpy arrays over candidates x
   vehicles, all candidates at once, highway-env's floating-point operations in its order) where
   that model covers the scene, on highway-env's own objects (:func:`reference_rollouts`, one
   light copy per candidate) elsewhere; both give the same :class:`Rollouts` bit for bit.

Action probabilities are one-hot on ``argmax Q_look`` (``temperature == 0``) or
``softmax(Q_look / temperature)``.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import time
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import numpy as np
from highway_env.envs.common.finite_mdp import transition_model
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road

from drive_il.features import (
    ACTIONS,
    N_ACTIONS,
    REWARD_FEATURES,
    grid_features,
    reward_features,
    ttc_grid,
)
from drive_il.planners import fast_sim
from drive_il.planners.config import (  # noqa: F401  (re-exported)
    LinearReward,
    PlannerConfig,
    q_to_probs,
)
from drive_il.planners.vi import value_iteration
from drive_il.spaces import IDLE

RewardFn = Callable[[np.ndarray], np.ndarray]
"""Maps features (..., N_FEATURES) to rewards (...)."""


@functools.lru_cache(maxsize=16)
def grid_transitions(shape: tuple[int, int, int]) -> np.ndarray:
    """Next raveled grid state for every (speed, lane, time, action): array shape + (N_ACTIONS,)."""
    grid = np.zeros(shape)
    nxt = np.fromfunction(
        functools.partial(transition_model, grid=grid), shape + (N_ACTIONS,), dtype=int
    )
    nxt.setflags(write=False)
    return nxt


@functools.lru_cache(maxsize=16)
def last_time_cells(shape: tuple[int, int, int]) -> np.ndarray:
    """Raveled grid cells ``(h, l, T - 1)``: the last time cell, absorbing."""
    last = np.broadcast_to(np.arange(shape[2]), shape).reshape(-1) == shape[2] - 1
    last.setflags(write=False)
    return last


def use_straight_road(env: Any) -> None:
    """Give a live environment's road :class:`StraightRoad`'s neighbour search (its class swapped
    in place; call after every reset, which builds a new road) when the road is highway-env's plain
    :class:`Road` on one road of straight lanes along +x (:func:`~drive_il.planners.fast_sim.
    road_lanes`). There the lane direction is (1, 0), so ``(x - sx) * 1 + (y - sy) * 0`` equals
    highway-env's ``np.dot`` projection exactly and every step is bit for bit the same; the
    neighbour search, called by every vehicle in every simulation frame, is the largest single
    cost of an environment step."""
    road: Any = getattr(env, "road", None)
    if type(road) is Road and fast_sim.road_lanes(road.network) is not None:
        road.__class__ = StraightRoad


def _network_memo(network: Any) -> dict[int, Any]:
    memo: dict[int, Any] = {id(network): network}
    for _from, tos in network.graph.items():
        for _to, lanes in tos.items():
            for lane in lanes:
                memo[id(lane)] = lane
    return memo


class StraightRoad(Road):
    """A :class:`Road` whose ``neighbour_vehicles`` uses float arithmetic on straight lanes.

    Same result as highway-env's (which projects with numpy per vehicle pair), several times
    faster on the handful of vehicles of a lookahead copy. Falls back to the parent on other lanes.
    """

    def neighbour_vehicles(self, vehicle: Any, lane_index: Any = None) -> tuple[Any, Any]:
        lane_index = lane_index or vehicle.lane_index
        if not lane_index:
            return None, None
        lane = self.network.get_lane(lane_index)
        if not isinstance(lane, StraightLane) or self.objects:
            return super().neighbour_vehicles(vehicle, lane_index)
        sx, sy = float(lane.start[0]), float(lane.start[1])
        dx, dy = float(lane.direction[0]), float(lane.direction[1])
        lx, ly = float(lane.direction_lateral[0]), float(lane.direction_lateral[1])
        half_width = lane.width_at(0) / 2 + 1.0
        lo, hi = -lane.VEHICLE_LENGTH, lane.length + lane.VEHICLE_LENGTH
        px, py = vehicle.position
        s = (px - sx) * dx + (py - sy) * dy
        s_front = s_rear = None
        v_front = v_rear = None
        for v in self.vehicles:
            if v is vehicle:
                continue
            qx, qy = v.position
            s_v = (qx - sx) * dx + (qy - sy) * dy
            lat_v = (qx - sx) * lx + (qy - sy) * ly
            if not (abs(lat_v) <= half_width and lo <= s_v < hi):
                continue
            if s <= s_v and (s_front is None or s_v <= s_front):
                s_front, v_front = s_v, v
            if s_v < s and (s_rear is None or s_v > s_rear):
                s_rear, v_rear = s_v, v
        return v_front, v_rear


def nearby_vehicles(road: Any, ego: Any, radius: float) -> list:
    """The ego, every vehicle within ``radius`` metres of it (longitudinally), and in each lane the
    first vehicle ahead of that window, so that every simulated vehicle near the ego keeps its
    leader (an IDM vehicle without its leader would accelerate freely)."""
    x = ego.position[0]
    near: list[Any] = []
    beyond: dict[int, tuple[float, Any]] = {}
    for v in road.vehicles:
        dx = v.position[0] - x
        if v is ego or abs(dx) < radius:
            near.append(v)
        elif dx >= radius:
            lane = v.lane_index[2]
            if lane not in beyond or dx < beyond[lane][0]:
                beyond[lane] = (dx, v)
    return near + [v for _, v in beyond.values()]


def light_copy(env: Any, radius: float) -> SimpleNamespace:
    """A copy of the road holding only :func:`nearby_vehicles`.

    The road network is shared (read-only); the env itself and its random generator are untouched.
    Returns a namespace with ``road``, ``vehicle`` and ``config`` (what the features read).
    """
    road, ego = env.road, env.vehicle
    new_road = StraightRoad(network=road.network, vehicles=[], np_random=np.random.RandomState(0))
    memo = _network_memo(road.network)
    memo[id(road)] = new_road
    new_road.vehicles = copy.deepcopy(nearby_vehicles(road, ego, radius), memo)
    new_road.objects = []
    return SimpleNamespace(road=new_road, vehicle=memo[id(ego)], config=env.config)


def simulate_policy_step(sim: SimpleNamespace, action: int, frames: int, dt: float) -> None:
    """One policy step on a light copy, as ``AbstractEnv._simulate`` does it."""
    sim.vehicle.act(ACTIONS[action])
    for _ in range(frames):
        sim.road.act()
        sim.road.step(dt)
        if sim.vehicle.crashed:
            return


def candidate_groups(env: Any) -> dict[int, list[int]]:
    """Distinct candidate actions: {representative: [equivalent actions]} (e.g. LANE_LEFT in
    the leftmost lane is IDLE)."""
    v = env.vehicle
    lane = v.target_lane_index[2]
    n_lanes = len(env.road.network.all_side_lanes(v.lane_index))
    n_speeds = v.target_speeds.size
    noop = {
        0: lane == 0,
        2: lane == n_lanes - 1,
        3: v.speed_index >= n_speeds - 1,
        4: v.speed_index <= 0,
    }
    groups: dict[int, list[int]] = {IDLE: [IDLE]}
    for a, is_noop in noop.items():
        groups.setdefault(IDLE if is_noop else a, []).append(a)
    return groups


@dataclasses.dataclass(frozen=True)
class Rollouts:
    """The lookahead of every action from one state: what :meth:`TTCPlanner.lookahead_q` scores
    with its reward, independent of that reward (the candidate, then IDLE).

    ``phi`` (A, K, k) features of the simulated steps (zeros after a crash), ``steps`` (A,) steps
    simulated (K, or up to and including the crash), ``crashed`` (A,), ``end`` (A,) the raveled
    grid cell ``(speed, lane, min(K, T - 1))`` where an uncrashed rollout ends, ``rep`` (A,) the
    candidate each action is equivalent to (equivalent actions share one rollout).
    """

    phi: np.ndarray
    steps: np.ndarray
    crashed: np.ndarray
    end: np.ndarray
    rep: np.ndarray


RolloutFn = Callable[[Any, PlannerConfig, tuple[int, int, int], dict[int, list[int]]], Rollouts]
"""``(env, cfg, grid shape, candidate groups) -> Rollouts``: a lookahead simulator."""


def _policy_timing(env: Any) -> tuple[int, float]:
    frames = int(env.config["simulation_frequency"] // env.config["policy_frequency"])
    return frames, 1.0 / env.config["simulation_frequency"]


def _end_cell(h: int, lane: int, n_k: int, shape: tuple[int, int, int]) -> int:
    """Raveled grid cell ``(clip(h), clip(lane), min(K, T - 1))`` where a rollout ends."""
    n_v, n_l, n_t = shape
    h = int(np.clip(h, 0, n_v - 1))
    lane = int(np.clip(lane, 0, n_l - 1))
    return int(np.ravel_multi_index((h, lane, min(n_k, n_t - 1)), shape))


def reference_rollouts(
    env: Any, cfg: PlannerConfig, shape: tuple[int, int, int], groups: dict[int, list[int]]
) -> Rollouts:
    """Simulate each distinct candidate of ``groups`` ({representative: [equivalent actions]})
    for ``cfg.lookahead_steps`` policy steps on a :func:`light_copy` of ``env`` (the env and its
    random generator are untouched): highway-env's own vehicle objects, one copy per candidate.
    The definition that :func:`lookahead_rollouts` reproduces."""
    frames, dt = _policy_timing(env)
    n_k = cfg.lookahead_steps
    phi = np.zeros((N_ACTIONS, n_k, len(REWARD_FEATURES)))
    steps = np.zeros(N_ACTIONS, dtype=np.int64)
    crashed = np.zeros(N_ACTIONS, dtype=bool)
    end = np.zeros(N_ACTIONS, dtype=np.int64)
    rep = np.arange(N_ACTIONS)
    for a, same in groups.items():
        sim = light_copy(env, cfg.lookahead_radius)
        for k in range(n_k):
            act = a if k == 0 else IDLE
            prev_lane = int(sim.vehicle.target_lane_index[2])
            simulate_policy_step(sim, act, frames, dt)
            phi[a, k] = reward_features(sim, act, prev_lane)
            steps[a] = k + 1
            if sim.vehicle.crashed:
                crashed[a] = True
                break
        end[a] = _end_cell(sim.vehicle.speed_index, sim.vehicle.target_lane_index[2], n_k, shape)
        for b in same:
            phi[b], steps[b], crashed[b], end[b], rep[b] = phi[a], steps[a], crashed[a], end[a], a
    return Rollouts(phi, steps, crashed, end, rep)


def fast_rollouts(
    env: Any, cfg: PlannerConfig, shape: tuple[int, int, int], groups: dict[int, list[int]]
) -> Rollouts | None:
    """:func:`reference_rollouts` computed by :func:`drive_il.planners.fast_sim.simulate`, all
    candidates at once on arrays over candidates x vehicles (bit for bit the same values), or
    None where that model does not cover the scene."""
    frames, dt = _policy_timing(env)
    n_k = cfg.lookahead_steps
    reps = list(groups)
    near = nearby_vehicles(env.road, env.vehicle, cfg.lookahead_radius)
    res = fast_sim.simulate(env, near, reps, n_k, frames, dt)
    if res is None:
        return None
    phi = np.zeros((N_ACTIONS, n_k, len(REWARD_FEATURES)))
    steps = np.zeros(N_ACTIONS, dtype=np.int64)
    crashed = np.zeros(N_ACTIONS, dtype=bool)
    end = np.zeros(N_ACTIONS, dtype=np.int64)
    rep = np.arange(N_ACTIONS)
    for c, a in enumerate(reps):
        cell = _end_cell(res.speed_index[c], res.target_lane[c], n_k, shape)
        for b in groups[a]:
            phi[b], steps[b], crashed[b] = res.phi[c], res.steps[c], res.crashed[c]
            end[b], rep[b] = cell, a
    return Rollouts(phi, steps, crashed, end, rep)


def lookahead_rollouts(
    env: Any, cfg: PlannerConfig, shape: tuple[int, int, int], groups: dict[int, list[int]]
) -> Rollouts:
    """The lookahead of :func:`reference_rollouts`, by :func:`fast_rollouts` where it covers the
    scene (the same values), by the reference otherwise."""
    ro = fast_rollouts(env, cfg, shape, groups)
    return ro if ro is not None else reference_rollouts(env, cfg, shape, groups)


@dataclasses.dataclass
class PlanTimings:
    vi: float = 0.0
    lookahead: float = 0.0
    decisions: int = 0


class TTCPlanner:
    """Value iteration on the TTC grid plus lookahead, for any reward; see the module doc."""

    def __init__(
        self,
        reward: RewardFn,
        cfg: PlannerConfig | None = None,
        name: str = "planner",
        *,
        rollouts: RolloutFn | None = None,
    ):
        self.reward = reward
        self.cfg = cfg if cfg is not None else PlannerConfig()
        self.name = name
        self.rollouts: RolloutFn = rollouts or lookahead_rollouts
        """The lookahead simulator (:func:`reference_rollouts` gives the same values, slower)."""
        self.timings = PlanTimings()

    # -- value iteration -----------------------------------------------------------------
    def grid_values(self, env: Any) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int]]:
        """(Q (S, A), V (S,), grid shape) of the TTC-grid MDP at the current state."""
        grid = ttc_grid(env)
        shape = grid.shape
        nxt = grid_transitions(shape)
        phi = grid_features(env, grid, nxt)
        r = np.asarray(self.reward(phi), dtype=float).reshape(-1, N_ACTIONS)
        done = (grid.reshape(-1) >= 1.0) | last_time_cells(shape)
        q, v = value_iteration(
            r, nxt.reshape(-1, N_ACTIONS), done, self.cfg.gamma, shape[2], soft=self.cfg.soft_vi
        )
        return q, v, shape

    # -- lookahead -----------------------------------------------------------------------
    def candidates(self, env: Any) -> dict[int, list[int]]:
        """Distinct candidate actions (see :func:`candidate_groups`)."""
        return candidate_groups(env)

    def lookahead_q(self, env: Any, v_grid: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
        """``Q_look(a)`` of every action (see the module doc) from :func:`lookahead_rollouts`."""
        ro = self.rollouts(env, self.cfg, shape, self.candidates(env))
        q_rep: dict[int, float] = {}  # equivalent actions share their representative's rollout
        for a in dict.fromkeys(int(r) for r in ro.rep):
            total, disc = 0.0, 1.0
            for k in range(int(ro.steps[a])):
                total += disc * float(self.reward(ro.phi[a, k]))
                disc *= self.cfg.gamma
            if not ro.crashed[a]:
                total += disc * v_grid[ro.end[a]]
            q_rep[a] = total
        return np.array([q_rep[int(r)] for r in ro.rep])

    # -- policy interface -----------------------------------------------------------------
    def q_values(self, env: Any) -> np.ndarray:
        """Q(s, .) of the current state: lookahead values, or grid values without lookahead."""
        env = getattr(env, "unwrapped", env)
        t0 = time.perf_counter()
        q_grid, v_grid, shape = self.grid_values(env)
        t1 = time.perf_counter()
        if self.cfg.lookahead_steps > 0:
            q = self.lookahead_q(env, v_grid, shape)
        else:
            s0 = np.ravel_multi_index(
                (env.vehicle.speed_index, env.vehicle.target_lane_index[2], 0), shape
            )
            q = q_grid[s0]
        t2 = time.perf_counter()
        self.timings.vi += t1 - t0
        self.timings.lookahead += t2 - t1
        self.timings.decisions += 1
        return q

    def action_probs(self, obs: np.ndarray, env: Any) -> np.ndarray:
        return q_to_probs(self.q_values(env), self.cfg.temperature)

    def act(self, obs: np.ndarray, env: Any, rng: np.random.Generator) -> int:
        p = self.action_probs(obs, env)
        if self.cfg.temperature <= 0:
            return int(p.argmax())
        return int(rng.choice(N_ACTIONS, p=p))
