"""Hand-crafted driving features.

Two maps share one vocabulary:

* ``phi(s, a)`` -- :func:`reward_features`, the reward basis. It is evaluated on the state reached
  after taking action ``a`` (as highway-env evaluates its own reward):
  ``R(s, a) = w . phi(s, a)``.
  The same names are given on the TTC grid by :func:`grid_features`, so a planner can value any
  weight vector ``w`` (expert styles, apprenticeship learning, IRL reward networks).
* :func:`observation_features` -- the policy input: the state part of ``phi`` plus what the expert
  decides on (neighbours' gaps and relative speeds, a lane-relative TTC grid).

Reward features (``REWARD_FEATURES``), all in [0, 1]:

==================  ===========================================================================
collision           1 if the ego vehicle has crashed
on_road             1 if the ego vehicle is on the road
speed               forward speed mapped linearly from ``reward_speed_range`` [20, 30] m/s to [0, 1]
speed_low/mid/high  one-hot of the target-speed index (20, 25, 30 m/s)
right_lane          target lane index / (lanes - 1): 0 leftmost, 1 rightmost (highway-env's term)
lane_leftmost       1 in the leftmost lane
lane_middle         1 in any lane that is neither leftmost nor rightmost
lane_rightmost      1 in the rightmost lane
lane_change         1 if the action moved the target lane
ttc_risk            time-to-collision risk with the leader of the current lane,
                    ``clip(1 - TTC / TTC_HORIZON, 0, 1)`` (0: not closing in, 1: overlapping)
ttc_risk_left/right the same risk for the adjacent lanes (0 where there is no lane)
==================  ===========================================================================
"""

from __future__ import annotations

from typing import Any

import numpy as np
from highway_env import utils
from highway_env.envs.common.finite_mdp import compute_ttc_grid
from highway_env.envs.common.observation import TimeToCollisionObservation
from highway_env.road.lane import StraightLane

from drive_il.spaces import (  # noqa: F401  (re-exported: the vocabulary lives there)
    ACTIONS,
    FEATURE_INDEX,
    GAP_SCALE,
    GRID_DT,
    GRID_HORIZON,
    IDLE,
    LANE_CHANGE_ACTIONS,
    LANE_OFFSET,
    N_ACTIONS,
    N_FEATURES,
    N_GRID_TIMES,
    N_SPEEDS,
    OBS_DIM,
    OBS_GRID_START,
    OBS_LANE_FIELDS,
    OBS_STATE_DIM,
    OBS_STATE_PHI,
    REWARD_FEATURES,
    SPEED_OFFSET,
    SPEED_SCALE,
    TTC_HORIZON,
)


def ttc_risk(ttc: np.ndarray | float) -> np.ndarray:
    """Risk of a time to collision: ``clip(1 - TTC / TTC_HORIZON, 0, 1)``; negative TTC (already
    overlapping) is risk 1, infinite TTC (not closing in) risk 0."""
    ttc = np.asarray(ttc, dtype=float)
    risk = np.clip(1.0 - ttc / TTC_HORIZON, 0.0, 1.0)
    return np.where(ttc < 0, 1.0, risk)


def _lanes(env: Any) -> list:
    return env.road.network.all_side_lanes(env.vehicle.lane_index)


def _leader_gap_speed(env: Any, vehicle: Any, lane_id: int) -> tuple[float, float, float, float]:
    """(front gap, front speed, rear gap, rear speed) of ``vehicle`` projected on lane ``lane_id``;
    gaps are bumper to bumper, ``inf`` where there is no vehicle."""
    lane_index = (vehicle.lane_index[0], vehicle.lane_index[1], lane_id)
    front, rear = env.road.neighbour_vehicles(vehicle, lane_index)
    lane = env.road.network.get_lane(lane_index)
    s = lane.local_coordinates(vehicle.position)[0]
    out = []
    for other in (front, rear):
        if other is None:
            out += [np.inf, vehicle.speed]
        else:
            gap = abs(lane.local_coordinates(other.position)[0] - s) - vehicle.LENGTH
            out += [gap, other.speed * float(np.cos(other.heading))]
    return out[0], out[1], out[2], out[3]


def _straight_lanes(env: Any) -> tuple[tuple[float, float, float, float, float], ...] | None:
    """``(sx, y_l, w_l / 2 + 1, -VL, len + VL)`` of each lane of the ego's road when they are all
    straight lanes along +x (on them ``local_coordinates(p) = (x - sx, y - y_l)`` exactly) and the
    road holds no objects; else None. Cached on the network per road."""
    net = env.road.network
    road = tuple(env.vehicle.lane_index[:2])
    cache = net.__dict__.setdefault("_drive_il_straight", {})
    if road not in cache:
        lanes = net.graph[road[0]][road[1]]
        ok = all(
            type(lane) is StraightLane
            and float(lane.direction[0]) == 1.0
            and float(lane.direction[1]) == 0.0
            and float(lane.direction_lateral[0]) == 0.0
            and float(lane.direction_lateral[1]) == 1.0
            for lane in lanes
        )
        cache[road] = (
            tuple(
                (
                    float(lane.start[0]),
                    float(lane.start[1]),
                    lane.width_at(0) / 2 + 1.0,
                    -lane.VEHICLE_LENGTH,
                    lane.length + lane.VEHICLE_LENGTH,
                )
                for lane in lanes
            )
            if ok
            else None
        )
    return None if env.road.objects else cache[road]


def _state_key(env: Any) -> tuple:
    """What the leader gaps depend on: the road, the ego and its lane, every vehicle's identity,
    position, speed and heading (vehicles moved in place without a step change the key too)."""
    v = env.vehicle
    return (
        id(env.road),
        id(v),
        tuple(v.lane_index),
        tuple(
            (id(o), float(o.position[0]), float(o.position[1]), float(o.speed), float(o.heading))
            for o in env.road.vehicles
        ),
    )


def leader_gaps(env: Any) -> np.ndarray:
    """:func:`_leader_gap_speed` of the ego on every lane of its road, array (lanes, 4): front gap,
    front speed, rear gap, rear speed; computed once per simulator state (cached on ``env``).

    On straight lanes along +x all lanes come from one pass over the vehicles, with the selection
    of ``Road.neighbour_vehicles`` (on lane l: ``|y - y_l| <= w_l / 2 + 1``, ``-VL <= s < len +
    VL``; the front is the nearest at ``s_v >= s``, the last of ties, the rear the nearest at
    ``s_v < s``, the first of ties) and the same arithmetic; elsewhere lane by lane."""
    key = _state_key(env)
    cached = env.__dict__.get("_drive_il_gaps")
    if cached is not None and cached[0] == key:
        return cached[1]
    v = env.vehicle
    geometry = _straight_lanes(env)
    if geometry is None:
        gaps = np.array([_leader_gap_speed(env, v, lane) for lane in range(len(_lanes(env)))])
    else:
        gaps = _straight_leader_gaps(env, geometry)
    gaps.setflags(write=False)
    env.__dict__["_drive_il_gaps"] = (key, gaps)
    return gaps


def _straight_leader_gaps(
    env: Any, geometry: tuple[tuple[float, float, float, float, float], ...]
) -> np.ndarray:
    v = env.vehicle
    px = float(v.position[0])
    others = [
        (float(o.position[0]), float(o.position[1]), o) for o in env.road.vehicles if o is not v
    ]
    out = np.empty((len(geometry), 4))
    for lane, (sx, sy, half_width, lo, hi) in enumerate(geometry):
        s = px - sx
        s_front = s_rear = front = rear = None
        for qx, qy, o in others:
            s_o = qx - sx
            if not (abs(qy - sy) <= half_width and lo <= s_o < hi):
                continue
            if s <= s_o and (s_front is None or s_o <= s_front):
                s_front, front = s_o, o
            if s_o < s and (s_rear is None or s_o > s_rear):
                s_rear, rear = s_o, o
        row: list[float] = []
        for other, s_n in ((front, s_front), (rear, s_rear)):
            if other is None or s_n is None:
                row += [np.inf, v.speed]
            else:
                row += [abs(s_n - s) - v.LENGTH, other.speed * float(np.cos(other.heading))]
        out[lane] = row
    return out


def lane_ttc(env: Any, ego_speeds: np.ndarray | None = None) -> np.ndarray:
    """Time to collision [s] with the leader of every lane, for each ego speed: array
    (speeds, lanes); ``inf`` when not closing in, -1 when already overlapping.

    With ``ego_speeds=None`` the current forward speed is used (shape (1, lanes))."""
    vehicle = env.vehicle
    speeds = (
        np.array([vehicle.speed * np.cos(vehicle.heading)])
        if ego_speeds is None
        else np.asarray(ego_speeds, dtype=float)
    )
    gaps = leader_gaps(env)
    n_lanes = len(gaps)
    ttcs = np.zeros((speeds.size, n_lanes))
    for lane_id in range(n_lanes):
        gap, v_front = gaps[lane_id, 0], gaps[lane_id, 1]
        closing = speeds - v_front
        with np.errstate(divide="ignore", invalid="ignore"):
            ttc = np.where(closing > 1e-6, gap / np.maximum(closing, 1e-6), np.inf)
        ttcs[:, lane_id] = np.where(gap <= 0, -1.0, ttc)
    return ttcs


def reward_features(env: Any, action: int, prev_target_lane: int) -> np.ndarray:
    """phi(s, a) of the current simulator state (reached by ``action``), shape (N_FEATURES,)."""
    v = env.vehicle
    n_lanes = len(_lanes(env))
    lane = int(v.target_lane_index[2])
    forward = v.speed * np.cos(v.heading)
    phi = np.zeros(N_FEATURES)
    phi[0] = float(v.crashed)
    phi[1] = float(v.on_road)
    phi[2] = float(np.clip(utils.lmap(forward, env.config["reward_speed_range"], [0, 1]), 0, 1))
    phi[3 + int(np.clip(v.speed_index, 0, 2))] = 1.0
    phi[6] = lane / max(n_lanes - 1, 1)
    phi[7:10] = _lane_onehot(lane, n_lanes)
    phi[10] = float(action in LANE_CHANGE_ACTIONS and lane != prev_target_lane)
    risks = ttc_risk(lane_ttc(env)[0])
    phi[11:14] = _relative(risks, lane)
    return phi


def _lane_onehot(lane: int, n_lanes: int) -> np.ndarray:
    if lane == 0:
        return np.array([1.0, 0.0, 0.0])
    if lane == n_lanes - 1:
        return np.array([0.0, 0.0, 1.0])
    return np.array([0.0, 1.0, 0.0])


def _relative(per_lane: np.ndarray, lane: int, missing: float = 0.0) -> np.ndarray:
    """Values of lanes (lane, lane - 1, lane + 1), ``missing`` where a lane does not exist."""
    n = per_lane.shape[-1]
    out = []
    for d in (0, -1, 1):
        j = lane + d
        out.append(per_lane[..., j] if 0 <= j < n else np.full(per_lane.shape[:-1], missing))
    return np.stack(out, axis=-1)


def ttc_grid(env: Any) -> np.ndarray:
    """highway-env's TTC grid (speeds x lanes x time) of the current state, cached per sim step."""
    key = (id(env.road), env.steps, env.time)
    cached = getattr(env, "_drive_il_ttc", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    grid = compute_ttc_grid(env, time_quantization=GRID_DT, horizon=GRID_HORIZON)
    env._drive_il_ttc = (key, grid)
    return grid


class SharedTTCObservation(TimeToCollisionObservation):
    """highway-env's TimeToCollision observation (``TimeToCollisionObservation.observe`` of
    1.9.1, the same values) whose grid is :func:`ttc_grid`'s, computed once per simulation step
    for the observation, the features and the planner, when it is the same grid (observed by the
    ego, ``1 / policy_frequency == GRID_DT`` and ``horizon == GRID_HORIZON``)."""

    def observe(self) -> np.ndarray:
        env, ego = self.env, self.observer_vehicle
        if (
            not env.road
            or ego is not env.vehicle
            or 1 / env.config["policy_frequency"] != GRID_DT
            or self.horizon != GRID_HORIZON
        ):
            return super().observe()
        grid = ttc_grid(env)
        padding = np.ones(np.shape(grid))
        padded_grid = np.concatenate([padding, grid, padding], axis=1)
        obs_lanes = 3
        l0 = grid.shape[1] + ego.lane_index[2] - obs_lanes // 2
        lf = grid.shape[1] + ego.lane_index[2] + obs_lanes // 2
        clamped_grid = padded_grid[:, l0 : lf + 1, :]
        repeats = np.ones(clamped_grid.shape[0])
        repeats[np.array([0, -1])] += clamped_grid.shape[0]
        padded_grid = np.repeat(clamped_grid, repeats.astype(int), axis=0)
        obs_speeds = 3
        v0 = grid.shape[0] + ego.speed_index - obs_speeds // 2
        vf = grid.shape[0] + ego.speed_index + obs_speeds // 2
        clamped_grid = padded_grid[v0 : vf + 1, :, :]
        return clamped_grid.astype(np.float32)


def share_ttc_grid(env: Any) -> None:
    """Make a highway-env env's native TimeToCollision observation a
    :class:`SharedTTCObservation` (its state kept; highway-env re-creates it at every reset)."""
    if type(env.observation_type) is TimeToCollisionObservation:
        env.observation_type.__class__ = SharedTTCObservation


_GRID_TEMPLATES: dict[tuple[Any, ...], tuple[np.ndarray, tuple[np.ndarray, ...]]] = {}


def _grid_template(
    shape: tuple[int, int, int], next_state: np.ndarray, speed_frac: np.ndarray
) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The columns of :func:`grid_features` that do not depend on the traffic (on_road, speed,
    speed bins, lane position, lane change; collision and TTC risks left 0), and the successor
    cells ``(h2, l2, t2)``, per (grid shape, transitions, speed fractions)."""
    key = (shape, next_state.tobytes(), speed_frac.tobytes())
    hit = _GRID_TEMPLATES.get(key)
    if hit is not None:
        return hit
    n_v, n_l, n_t = shape
    h2, l2, t2 = np.unravel_index(next_state, shape)
    l0 = np.arange(n_l)[None, :, None, None]
    phi = np.zeros((n_v, n_l, n_t, N_ACTIONS, N_FEATURES))
    phi[..., 1] = 1.0
    phi[..., 2] = speed_frac[h2]
    for b in range(3):
        phi[..., 3 + b] = h2 == min(b, n_v - 1) if n_v >= 3 else 0.0
    phi[..., 6] = l2 / max(n_l - 1, 1)
    phi[..., 7] = l2 == 0
    phi[..., 9] = l2 == n_l - 1
    phi[..., 8] = (l2 != 0) & (l2 != n_l - 1)
    phi[..., 10] = l2 != l0
    phi.setflags(write=False)
    if len(_GRID_TEMPLATES) >= 32:
        _GRID_TEMPLATES.clear()
    _GRID_TEMPLATES[key] = (phi, (h2, l2, t2))
    return phi, (h2, l2, t2)


def grid_features(env: Any, grid: np.ndarray, next_state: np.ndarray) -> np.ndarray:
    """phi on the TTC-grid MDP: array (speeds, lanes, times, actions, N_FEATURES).

    Entry ``[h, l, t, a]`` describes arriving in ``next_state[h, l, t, a]`` (a raveled grid index)
    by action ``a`` from grid state (h, l, t). ``collision`` is the grid's collision likelihood;
    ``ttc_risk`` uses the leader's TTC at the cell's speed, shortened by the cell's time. The
    columns that do not depend on the traffic come from a cached template.
    """
    n_v, n_l, n_t = grid.shape
    speeds = env.vehicle.target_speeds
    speed_frac = np.clip(utils.lmap(speeds, env.config["reward_speed_range"], [0, 1]), 0, 1)
    template, (h2, l2, t2) = _grid_template(grid.shape, next_state, speed_frac)
    # TTC at each (speed, lane) at time 0, shortened by the cell's elapsed time.
    ttc0 = lane_ttc(env, speeds)
    ttc_t = ttc0[:, :, None] - GRID_DT * np.arange(n_t)[None, None, :]
    risk = ttc_risk(np.where(ttc0[:, :, None] < 0, -1.0, ttc_t))  # (speeds, lanes, times)
    phi = template.copy()
    phi[..., 0] = grid[h2, l2, t2]
    risk_rel = np.zeros((n_v, n_l, n_t, 3))
    for lane in range(n_l):
        risk_rel[:, lane, :, :] = _relative(risk.transpose(0, 2, 1), lane)
    phi[..., 11:14] = risk_rel[h2, l2, t2]
    return phi


def observation_features(env: Any) -> np.ndarray:
    """Policy input, shape (OBS_DIM,), values in [-1, 1]:

    * [0:11]   the state part of phi: speed, speed bins (3), right_lane, lane one-hot (3),
               ttc_risk (current, left, right);
    * [11:32]  for the current, left and right lane: lane exists, leader present, leader gap /
               GAP_SCALE, leader relative speed / SPEED_SCALE, follower present, follower gap,
               follower relative speed (gaps 1 and speeds 0 where absent);
    * [32:122] the TTC grid relative to the current lane (speeds x (current, left, right) x time),
               1 where a lane does not exist;
    * [122:125] lateral offset from the target lane's centre / lane width, heading, and whether a
               lane change is under way.
    """
    v = env.vehicle
    n_lanes = len(_lanes(env))
    lane = int(v.target_lane_index[2])
    phi = reward_features(env, action=1, prev_target_lane=lane)
    out = np.zeros(OBS_DIM, dtype=np.float32)
    out[0:OBS_STATE_DIM] = phi[list(OBS_STATE_PHI)]
    i = OBS_STATE_DIM
    gaps = leader_gaps(env)
    for d in (0, -1, 1):
        j = lane + d
        if 0 <= j < n_lanes:
            fg, fv, rg, rv = gaps[j]
            out[i : i + 7] = [
                1.0,
                float(np.isfinite(fg)),
                min(max(fg, 0.0) / GAP_SCALE, 1.0) if np.isfinite(fg) else 1.0,
                np.clip((fv - v.speed) / SPEED_SCALE, -1, 1),
                float(np.isfinite(rg)),
                min(max(rg, 0.0) / GAP_SCALE, 1.0) if np.isfinite(rg) else 1.0,
                np.clip((rv - v.speed) / SPEED_SCALE, -1, 1),
            ]
        i += OBS_LANE_FIELDS
    grid = ttc_grid(env)
    rel = _relative(grid.transpose(0, 2, 1), lane, missing=1.0)  # (speeds, time, 3)
    rel = rel.transpose(0, 2, 1)  # (speeds, 3, time)
    out[i : i + rel.size] = rel.reshape(-1)[: N_SPEEDS * 3 * N_GRID_TIMES]
    i += N_SPEEDS * 3 * N_GRID_TIMES
    target_lane = env.road.network.get_lane(v.target_lane_index)
    _, lat = target_lane.local_coordinates(v.position)
    out[i] = np.clip(lat / target_lane.width_at(0), -1, 1)
    out[i + 1] = np.clip(v.heading * 5.0, -1, 1)
    out[i + 2] = float(v.lane_index[2] != v.target_lane_index[2])
    return out


def action_features(obs: np.ndarray) -> np.ndarray:
    """Per-action features read off :func:`observation_features` rows: (m, OBS_DIM) ->
    (m, N_ACTIONS, 26). For action a, leading into lane l' = lane + LANE_OFFSET[a] at speed index
    h' = clip(h + SPEED_OFFSET[a]):

    * [0:2]   l' exists, and its TTC risk (0 where it does not exist);
    * [2:8]   l''s leader present, gap, relative speed, follower present, gap, relative speed;
    * [8:20]  the TTC grid of (h', l') over time, its maximum, and its maximum over 3 s;
    * [20]    h' / (N_SPEEDS - 1);
    * [21:26] the action, one-hot.

    A model over these shares what it learns between actions: risk in the lane an action leads
    into means the same for LANE_LEFT as for IDLE. No simulator is needed.
    """
    x = np.asarray(obs, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != OBS_DIM:
        raise ValueError(f"action_features: expected (m, {OBS_DIM}) observations, got {x.shape}")
    m = len(x)
    speed = np.argmax(x[:, 1:4], axis=1)
    grid = x[:, OBS_GRID_START : OBS_GRID_START + N_SPEEDS * 3 * N_GRID_TIMES].reshape(
        m, N_SPEEDS, 3, N_GRID_TIMES
    )
    out = np.zeros((m, N_ACTIONS, 26))
    for a in range(N_ACTIONS):
        col = (0, -1, 1).index(LANE_OFFSET[a])  # lane order of the observation
        lane = x[
            :, OBS_STATE_DIM + OBS_LANE_FIELDS * col : OBS_STATE_DIM + OBS_LANE_FIELDS * (col + 1)
        ]
        h = np.clip(speed + SPEED_OFFSET[a], 0, N_SPEEDS - 1)
        g = grid[np.arange(m), h, col]
        out[:, a, 0] = lane[:, 0]
        out[:, a, 1] = x[:, 8 + col] * lane[:, 0]
        out[:, a, 2:8] = lane[:, 1:]
        out[:, a, 8:18] = g
        out[:, a, 18] = g.max(axis=1)
        out[:, a, 19] = g[:, :3].max(axis=1)
        out[:, a, 20] = h / (N_SPEEDS - 1)
        out[:, a, 21 + a] = 1.0
    return out
