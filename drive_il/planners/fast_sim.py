"""The lookahead's simulation on numpy arrays over (candidate action, vehicle).

:func:`drive_il.planners.ttc_vi.reference_rollouts` deep-copies the nearby vehicles once per
candidate action and steps highway-env's Python objects frame by frame. :func:`simulate` runs the
same models on arrays of shape (C, N), C candidates and N vehicles, all candidates in lockstep:

* **IDM** (``IDMVehicle.acceleration``, deciding vehicle S, driver E, leader F):
  ``a = a_max (1 - (max(v_E, 0) / |v0_E|)^delta_S) - a_max (d*(E, F) / d_EF)^2``, with
  ``d* = d0 + v_E T + v_E (v_E - v_F) . e_E / (2 sqrt(a_max b))``, ``d_EF = s_F - s_E``;
* **MOBIL** (``IDMVehicle.mobil``): change to a side lane when the new follower's predicted
  acceleration is ``>= -b_safe`` and the own gain ``a~_self - a_self + p (...)`` is
  ``>= a_th``, evaluated once ``LANE_CHANGE_DELAY`` has passed; a lane change under way is aborted
  when a vehicle changing into the same lane is within its desired gap ahead;
* **steering** (``ControlledVehicle.steering_control``): ``psi_ref = psi_lane +
  clip(asin(clip(-K_lat y_lat / v)), +-pi/4)``, ``delta = atan(2 tan(asin(clip(L / 2 / v K_psi
  wrap(psi_ref - psi)))))``;
* **kinematics** (``Vehicle.step``): ``beta = atan(tan(delta) / 2)``, ``p += v (cos, sin)(psi +
  beta) dt``, ``psi += v sin(beta) / (L / 2) dt``, ``v += a dt``; then the closest lane,
  ``argmin_l |y - y_l| + max(s - len, 0) + max(-s, 0) + |wrap(psi - psi_l)|``, and collisions.

Exactness. Every quantity is computed by the same IEEE-754 operations in the same order as
highway-env 1.9.1 does, so the rollouts are bit for bit those of the reference: elementwise
arithmetic rounds the same in arrays as in scalars; numpy's sin, cos, tan, arctan, arcsin and
power loops return on arrays what they return on the scalars highway-env passes them (they differ
from :mod:`math`, which is why plain floats cannot replace them); ``np.dot`` of two 2-vectors (a
fused multiply-add on this build) is reproduced by ``np.vecdot``; ``np.power(x, 2)`` with the
scalar exponent 2 takes numpy's squaring path, reproduced by the scalar 2. :func:`numpy_is_exact`
checks these identities on the running numpy once; where they fail, or where a scene is outside
what is modelled here (:func:`road_lanes`, :func:`read_scene`), :func:`simulate` returns None and
the caller runs the reference. Pairs of vehicles close enough to touch within a frame go through
highway-env's own polygon test (:func:`resolve_collisions`).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from highway_env import utils
from highway_env.road.lane import StraightLane
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import RoadObject

from drive_il.features import ACTIONS, N_FEATURES, TTC_HORIZON

IDM = IDMVehicle
"""The class whose constants (IDM, MOBIL, lane-change delay) are modelled."""
MARGIN = 1e-6
"""[m] pairs farther apart than highway-env's collision pre-check radius plus this are skipped."""
_SQUARING_EXPONENTS = (2.0, 0.5, -1.0)
"""Exponents for which ``np.power`` with a scalar exponent takes a special path."""
_SIDES = np.array([-1, 1])
_TWO_SQRT_AB = 2 * np.sqrt(-IDM.COMFORT_ACC_MAX * IDM.COMFORT_ACC_MIN)
"""``2 sqrt(a_max b)`` of the IDM desired gap, as highway-env computes it."""
_clip: Callable[..., Any] = getattr(importlib.import_module("numpy._core.umath"), "clip", np.clip)
"""The ufunc behind ``np.clip``, without ``np.clip``'s Python-level dispatch."""


@functools.lru_cache(maxsize=1)
def numpy_is_exact() -> bool:
    """Whether this numpy's array loops agree bit for bit with its scalar calls (the basis of
    exactness, see the module doc): sin, cos, tan, arctan, arcsin, power with per-element
    exponents and with the scalar 2, and ``np.vecdot`` against ``np.dot`` on 2-vectors."""
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(0.0, 0.05, 64), rng.uniform(-1.0, 1.0, 64)])
    for f in (np.sin, np.cos, np.tan, np.arctan, np.arcsin):
        if not np.array_equal(f(x), [f(float(t)) for t in x]):
            return False
    base, ex = np.abs(x) * 1.5, rng.uniform(3.5, 4.5, x.size)
    if not np.array_equal(
        np.power(base, ex), [np.power(float(b), float(e)) for b, e in zip(base, ex)]
    ):
        return False
    if not np.array_equal(np.power(x * 3.0, 2), [np.power(float(t) * 3.0, 2) for t in x]):
        return False
    a, b = rng.normal(0.0, 10.0, (x.size, 2)), rng.normal(0.0, 1.0, (x.size, 2))
    return bool(np.array_equal(np.vecdot(a, b[:1]), [np.dot(r, b[0]) for r in a]))


# -- road ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Lanes:
    """One road of parallel straight lanes along +x (highway-env's ``straight_road_network``).

    On such a lane ``local_coordinates(p) = (x - sx, y - sy_l)`` exactly (direction (1, 0)).
    """

    road: tuple[Any, Any]
    """(from, to) nodes of the road."""
    sx: float
    """Common start x of every lane."""
    length: float
    vehicle_length: float
    """``AbstractLane.VEHICLE_LENGTH``: the margin of ``on_lane`` and ``is_reachable_from``."""
    sy: np.ndarray
    """(L,) start y of each lane."""
    width: np.ndarray
    heading: np.ndarray
    speed_limit: np.ndarray
    forbidden: np.ndarray
    half_width_nb: np.ndarray
    """(L, 1) ``w_l / 2 + 1``: the lateral reach of ``StraightRoad.neighbour_vehicles``."""

    @property
    def n(self) -> int:
        return int(self.sy.size)

    @functools.cached_property
    def uniform_heading(self) -> bool:
        return bool((self.heading == self.heading[0]).all())

    @functools.cached_property
    def keep_lane_radius(self) -> float:
        """``D / 2 - 1e-6``, D the least distance between two lane centres (inf for one lane)."""
        d = np.abs(self.sy[:, None] - self.sy)[~np.eye(self.n, dtype=bool)]
        return float(d.min()) / 2 - 1e-6 if d.size else float("inf")


def road_lanes(network: Any) -> Lanes | None:
    """The :class:`Lanes` of a network holding a single road of straight lanes along +x with one
    start and length, else None (cached on the network)."""
    cached = getattr(network, "_drive_il_lanes", None)
    if cached is not None:
        return None if cached is False else cached
    lanes = _read_lanes(network)
    network._drive_il_lanes = lanes if lanes is not None else False
    return lanes


def _read_lanes(network: Any) -> Lanes | None:
    roads = [(a, b, ls) for a, tos in network.graph.items() for b, ls in tos.items()]
    if len(roads) != 1 or not roads[0][2]:
        return None
    a, b, ls = roads[0]
    if any(type(lane) is not StraightLane for lane in ls):
        return None
    ok = all(
        float(lane.direction[0]) == 1.0
        and float(lane.direction[1]) == 0.0
        and float(lane.direction_lateral[0]) == 0.0
        and float(lane.direction_lateral[1]) == 1.0
        and float(lane.start[0]) == float(ls[0].start[0])
        and lane.length == ls[0].length
        and lane.VEHICLE_LENGTH == ls[0].VEHICLE_LENGTH
        and lane.speed_limit is not None
        for lane in ls
    )
    if not ok:
        return None
    return Lanes(
        road=(a, b),
        sx=float(ls[0].start[0]),
        length=float(ls[0].length),
        vehicle_length=float(ls[0].VEHICLE_LENGTH),
        sy=np.array([float(lane.start[1]) for lane in ls]),
        width=np.array([float(lane.width_at(0)) for lane in ls]),
        heading=np.array([lane.heading for lane in ls], dtype=float),
        speed_limit=np.array([float(lane.speed_limit) for lane in ls]),
        forbidden=np.array([bool(lane.forbidden) for lane in ls]),
        half_width_nb=np.array([[lane.width_at(0) / 2 + 1.0] for lane in ls]),
    )


# -- scene --------------------------------------------------------------------------------------
@dataclasses.dataclass
class Scene:
    """Vehicle states as arrays (C, N) over candidates and vehicles (one row per candidate)."""

    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    lane: np.ndarray
    """Closest lane id (``lane_index[2]``)."""
    target: np.ndarray
    """``target_lane_index[2]``."""
    target_speed: np.ndarray
    timer: np.ndarray
    crashed: np.ndarray
    impact: np.ndarray
    """(C, N, 2) pending collision displacement (``impact``), applied at the next step."""
    has_impact: np.ndarray
    delta: np.ndarray
    """(N,) IDM exponent of each vehicle."""
    idm: np.ndarray
    """(N,) whether the vehicle is an IDM vehicle (all but the ego)."""
    lane_change: np.ndarray
    """(N,) IDM vehicle with ``enable_lane_change``."""
    check: np.ndarray
    """(N,) ``check_collisions``."""
    diagonal: np.ndarray
    half_diagonals: np.ndarray
    """(N, N) ``(diag_i + diag_j) / 2`` of the collision pre-check."""
    pairs: tuple[np.ndarray, np.ndarray]
    """Pairs (i < j) in ``Road.step``'s order whose collisions are checked (either checks)."""
    pair_list: list[tuple[int, int, float]]
    """The same pairs as (i, j, (diag_i + diag_j) / 2)."""
    ego: int
    speed_index: np.ndarray
    """(C,) the ego's target-speed index."""
    row_base: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((1, 1), int))
    """(C, 1) ``c N``: flat index of row c's vehicle 0 in a (C, N) array."""
    cell_base: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((1, 1), int))
    """(C, N) ``(c N + i) L``: flat index of (c, i, lane 0) in a (C, N, L) array."""

    @property
    def mobil_ready(self) -> np.ndarray:
        """IDM vehicles that run ``change_lane_policy`` this frame (lane changes enabled, not
        crashed)."""
        return self.lane_change & ~self.crashed


def read_scene(vehicles: Sequence[Any], ego: Any, lanes: Lanes, horizon: float) -> Scene | None:
    """One row of arrays from highway-env vehicles (the ego an ``MDPVehicle``, the others plain
    ``IDMVehicle``), or None where a vehicle is outside the model: another class or geometry,
    a route, a non-collidable or non-solid vehicle, or a vehicle that could reach the road's end
    within ``horizon`` seconds (``follow_road`` would switch lanes there)."""
    if type(ego) is not MDPVehicle or ego.crashed:
        return None
    cols: dict[str, list[Any]] = {k: [] for k in Scene.__dataclass_fields__}
    end = lanes.sx + lanes.length - lanes.vehicle_length / 2
    for v in vehicles:
        is_ego = v is ego
        if not is_ego and (type(v) is not IDMVehicle or v.route):
            return None
        if v.LENGTH != Vehicle.LENGTH or v.WIDTH != Vehicle.WIDTH or not (v.collidable and v.solid):
            return None
        if tuple(v.lane_index[:2]) != lanes.road or tuple(v.target_lane_index[:2]) != lanes.road:
            return None
        if float(v.position[0]) + max(abs(float(v.speed)), Vehicle.MAX_SPEED) * horizon >= end:
            return None
        delta = float(getattr(v, "DELTA", IDM.DELTA))
        if not is_ego and delta in _SQUARING_EXPONENTS:
            return None
        cols["x"].append(float(v.position[0]))
        cols["y"].append(float(v.position[1]))
        cols["heading"].append(float(v.heading))
        cols["speed"].append(float(v.speed))
        cols["lane"].append(int(v.lane_index[2]))
        cols["target"].append(int(v.target_lane_index[2]))
        cols["target_speed"].append(float(v.target_speed))
        cols["timer"].append(0.0 if is_ego else float(v.timer))
        cols["crashed"].append(bool(v.crashed))
        imp = v.impact
        cols["has_impact"].append(imp is not None)
        cols["impact"].append((0.0, 0.0) if imp is None else (float(imp[0]), float(imp[1])))
        cols["delta"].append(delta)
        cols["idm"].append(not is_ego)
        cols["lane_change"].append(not is_ego and bool(v.enable_lane_change))
        cols["check"].append(bool(v.check_collisions))
        cols["diagonal"].append(float(v.diagonal))
    row = {k: np.array(cols[k])[None] for k in ("x", "y", "heading", "speed", "target_speed")}
    row |= {k: np.array(cols[k], dtype=np.int64)[None] for k in ("lane", "target")}
    diag = np.array(cols["diagonal"])
    half_diag = (diag[:, None] + diag) / 2
    pi, pj = collision_pairs(tuple(cols["check"]))
    return Scene(
        **row,
        timer=np.array(cols["timer"])[None],
        crashed=np.array(cols["crashed"], dtype=bool)[None],
        impact=np.array(cols["impact"], dtype=float).reshape(1, -1, 2),
        has_impact=np.array(cols["has_impact"], dtype=bool)[None],
        delta=np.array(cols["delta"]),
        idm=np.array(cols["idm"], dtype=bool),
        lane_change=np.array(cols["lane_change"], dtype=bool),
        check=np.array(cols["check"], dtype=bool),
        diagonal=diag,
        half_diagonals=half_diag,
        pairs=(pi, pj),
        pair_list=[(int(i), int(j), float(half_diag[i, j])) for i, j in zip(pi, pj)],
        ego=[i for i, v in enumerate(vehicles) if v is ego][0],
        speed_index=np.array([int(ego.speed_index)]),
    )


def replicate(sc: Scene, c_n: int, n_lanes: int) -> Scene:
    """The scene repeated over ``c_n`` candidate rows (with the flat-index helpers for
    ``n_lanes`` lanes)."""
    n = sc.x.shape[1]
    per_vehicle = (
        "delta",
        "idm",
        "lane_change",
        "check",
        "diagonal",
        "half_diagonals",
        "pairs",
        "pair_list",
    )
    out: dict[str, Any] = {}
    for f in dataclasses.fields(Scene):
        val = getattr(sc, f.name)
        if isinstance(val, np.ndarray) and f.name not in per_vehicle:
            val = np.repeat(val, c_n, axis=0)
        out[f.name] = val
    out["row_base"] = (np.arange(c_n) * n)[:, None]
    out["cell_base"] = np.arange(c_n * n).reshape(c_n, n) * n_lanes
    return Scene(**out)


def first_action(sc: Scene, c: int, action: int, ego: Any, lanes: Lanes) -> None:
    """Apply the candidate's policy action to the ego of row ``c`` (``MDPVehicle.act``):
    FASTER / SLOWER set the speed index ``clip(index(v) +- 1)`` and its target speed, lane
    changes the target lane ``clip(l +- 1)`` when it is reachable from the ego's position."""
    name = ACTIONS[action]
    e = sc.ego
    if name in ("FASTER", "SLOWER"):
        idx = int(ego.speed_to_index(ego.speed)) + (1 if name == "FASTER" else -1)
        idx = int(np.clip(idx, 0, ego.target_speeds.size - 1))
        sc.speed_index[c] = idx
        sc.target_speed[c, e] = float(ego.index_to_speed(idx))
    elif name in ("LANE_LEFT", "LANE_RIGHT"):
        new = int(sc.target[c, e]) + (1 if name == "LANE_RIGHT" else -1)
        new = int(np.clip(new, 0, lanes.n - 1))
        if ego.road.network.get_lane((*lanes.road, new)).is_reachable_from(ego.position):
            sc.target[c, e] = new


# -- elementary models ----------------------------------------------------------------------------
def clip(x: np.ndarray, lo: Any, hi: Any) -> np.ndarray:
    """``np.clip`` (the same ufunc, without its Python-level dispatch)."""
    return _clip(x, lo, hi)


def not_zero(x: np.ndarray, eps: float = 1e-2) -> np.ndarray:
    """highway-env's ``not_zero``: x where ``|x| > eps``, else ``+-eps`` by the sign of x."""
    return np.where(np.abs(x) > eps, x, np.where(x >= 0, eps, -eps))


def wrap_to_pi(x: np.ndarray) -> np.ndarray:
    """``((x + pi) mod 2 pi) - pi``."""
    return ((x + np.pi) % (2 * np.pi)) - np.pi


@functools.lru_cache(maxsize=64)
def _not_self(n: int) -> np.ndarray:
    out = ~np.eye(n, dtype=bool)[:, None, :]
    out.setflags(write=False)
    return out


def neighbours(s: np.ndarray, y: np.ndarray, lanes: Lanes) -> tuple[np.ndarray, np.ndarray]:
    """``front[c, i, l]`` and ``rear[c, i, l]``: the vehicle ahead of and behind vehicle i on
    lane l (-1: none), as ``StraightRoad.neighbour_vehicles``: among the other vehicles v on lane
    l (``|y_v - y_l| <= w_l / 2 + 1``, ``-VL <= s_v < len + VL``), front = argmin s_v over
    ``s_v >= s_i`` (the last of ties), rear = argmax s_v over ``s_v < s_i`` (the first)."""
    c_n, n = s.shape
    vl = lanes.vehicle_length
    s_ok = (-vl <= s) & (s < lanes.length + vl)
    onl = (np.abs(y[:, None, :] - lanes.sy[:, None]) <= lanes.half_width_nb) & s_ok[:, None, :]
    cand = onl[:, None, :, :] & _not_self(n)  # (C, i, l, v)
    ge = (s[:, None, :] >= s[:, :, None])[:, :, None, :]
    fm = cand & ge
    rm = cand ^ fm
    # Vehicles in reverse order, then a sentinel that wins only where no vehicle qualifies.
    key_f = np.where(fm[..., ::-1], s[:, None, None, ::-1], np.inf)
    key_f = np.concatenate([key_f, np.full((c_n, n, lanes.n, 1), 1e300)], axis=-1)
    key_r = np.where(rm, s[:, None, None, :], -np.inf)
    key_r = np.concatenate([np.full((c_n, n, lanes.n, 1), -1e300), key_r], axis=-1)
    return n - 1 - key_f.argmin(axis=-1), key_r.argmax(axis=-1) - 1


@dataclasses.dataclass(frozen=True)
class Kin:
    """What the models read of the current state, per row (C, N) unless said: ``s = x - sx``,
    ``cos psi``, ``sin psi``, velocity and direction (C, N, 2), the flat views used for
    gathering by vehicle index, and ``front``/``rear`` from :func:`neighbours`."""

    s: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    velocity: np.ndarray
    direction: np.ndarray
    front: np.ndarray
    rear: np.ndarray


def kinematics(sc: Scene, lanes: Lanes) -> Kin:
    c_n, n = sc.x.shape
    cos, sin = np.cos(sc.heading), np.sin(sc.heading)
    vel = np.empty((c_n, n, 2))
    vel[..., 0] = sc.speed * cos
    vel[..., 1] = sc.speed * sin
    dirs = np.empty((c_n, n, 2))
    dirs[..., 0] = cos
    dirs[..., 1] = sin
    s = sc.x - lanes.sx
    front, rear = neighbours(s, sc.y, lanes)
    return Kin(s, cos, sin, vel, dirs, front, rear)


def desired_gap(
    v_e: np.ndarray, vel_e: np.ndarray, dir_e: np.ndarray, vel_f: np.ndarray
) -> np.ndarray:
    """``d* = d0 + v_E T + v_E ((v_E - v_F) . e_E) / (2 sqrt(a_max b))``
    (``IDMVehicle.desired_gap``; the dot product as ``np.dot`` computes it)."""
    dv = np.vecdot(vel_e - vel_f, dir_e)
    return IDM.DISTANCE_WANTED + v_e * IDM.TIME_WANTED + v_e * dv / _TWO_SQRT_AB


def idm_free(ratio: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """``a_max (1 - ratio^delta)``, ``ratio = max(v, 0) / |not_zero(clip(v0, 0, v_limit))|``."""
    return IDM.COMFORT_ACC_MAX * (1 - np.power(ratio, delta))


def idm_interaction(gap: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``a_max (d* / not_zero(d))^2``."""
    return IDM.COMFORT_ACC_MAX * np.power(gap / not_zero(d), 2)


def speed_ratio(sc: Scene, inv_target: np.ndarray) -> np.ndarray:
    """``max(v, 0) / |not_zero(clip(v0, 0, v_limit(lane)))|`` with the denominators per lane
    (C, N, L) fixed for the rollout (targets change only at the first action)."""
    return np.maximum(sc.speed, 0) / inv_target.reshape(-1)[sc.cell_base + sc.lane]


def target_denominators(sc: Scene, lanes: Lanes) -> np.ndarray:
    """``|not_zero(clip(v0, 0, v_limit_l))|`` for every row and lane (C, N, L)."""
    return np.abs(not_zero(clip(sc.target_speed[..., None], 0, lanes.speed_limit)))


def own_accelerations(sc: Scene, k: Kin, ratio: np.ndarray) -> np.ndarray:
    """``A[c, i, l]``: IDM acceleration of vehicle i behind its leader on lane l (free road where
    none), i.e. ``IDMVehicle.acceleration(self, front_vehicle=front[c, i, l])``."""
    free = idm_free(ratio, sc.delta)[..., None]
    flat = k.front + sc.row_base[..., None]
    vel_f = k.velocity.reshape(-1, 2)[flat]
    dv = np.vecdot(k.velocity[:, :, None, :] - vel_f, k.direction[:, :, None, :])
    v = sc.speed
    gap = (IDM.DISTANCE_WANTED + v * IDM.TIME_WANTED)[..., None] + v[..., None] * dv / _TWO_SQRT_AB
    d = k.s.reshape(-1)[flat] - k.s[..., None]
    return np.where(k.front >= 0, free - idm_interaction(gap, d), free)


def pair_accelerations(
    sc: Scene,
    k: Kin,
    ratio: np.ndarray,
    rows: np.ndarray,
    delta_s: np.ndarray,
    e: np.ndarray,
    f: np.ndarray,
) -> np.ndarray:
    """IDM acceleration of driver ``e`` behind leader ``f`` (vehicle indices of candidate rows
    ``rows``, -1: none) as computed by a deciding vehicle with exponent ``delta_s``
    (``self.acceleration(ego_vehicle=e, front_vehicle=f)``); 0 where there is no driver."""
    n = sc.x.shape[1]
    fe, ff = rows * n + e, rows * n + f
    vel, dirs = k.velocity.reshape(-1, 2), k.direction.reshape(-1, 2)
    s = k.s.reshape(-1)
    free = idm_free(ratio.reshape(-1)[fe], delta_s)
    gap = desired_gap(sc.speed.reshape(-1)[fe], vel[fe], dirs[fe], vel[ff])
    acc = np.where(f >= 0, free - idm_interaction(gap, s[ff] - s[fe]), free)
    return np.where(e >= 0, acc, 0.0)


def mobil_targets(
    sc: Scene, k: Kin, lanes: Lanes, own: np.ndarray, ratio: np.ndarray, keeping: np.ndarray
) -> np.ndarray:
    """Targets after ``change_lane_policy`` for the IDM vehicles not changing lane whose timer
    exceeds ``LANE_CHANGE_DELAY`` (their timer is reset): each reachable side lane (left, then
    right, which wins) is taken when MOBIL accepts it: the new follower's acceleration behind the
    vehicle ``>= -b_safe`` and ``a(self | new leader) - a(self | old leader) + p (...) >= a_th``.
    ``keeping``: the acting IDM vehicles in their target lane."""
    target = sc.target.copy()
    due = keeping & (sc.timer > IDM.LANE_CHANGE_DELAY)
    if not due.any():
        return target
    sc.timer = np.where(due, 0.0, sc.timer)
    cs, vs = np.nonzero(due & ~(np.abs(sc.speed) < 1))
    if cs.size == 0:
        return target
    n_l = lanes.n
    lane = sc.lane[cs, vs]
    lp = lane[:, None] + _SIDES  # (J, 2): side_lanes order, left then right
    lpc = clip(lp, 0, n_l - 1)
    s, y = k.s[cs, vs][:, None], sc.y[cs, vs][:, None]
    ok = (
        (lp == lpc)
        & ~lanes.forbidden[lpc]
        & (np.abs(y - lanes.sy[lpc]) <= 2 * lanes.width[lpc])
        & (0 <= s)
        & (s < lanes.length + lanes.vehicle_length)
    )
    base = sc.cell_base[cs, vs][:, None]
    new_f, new_r = k.front.reshape(-1)[base + lpc], k.rear.reshape(-1)[base + lpc]
    own_lane = base + lane[:, None]
    old_f, old_r = k.front.reshape(-1)[own_lane], k.rear.reshape(-1)[own_lane]
    # (driver, leader) of: the new follower behind its leader, then behind this vehicle; the old
    # follower behind this vehicle, then behind its old leader.
    drivers = np.empty(lp.shape + (4,), dtype=np.int64)
    leaders = np.empty(lp.shape + (4,), dtype=np.int64)
    drivers[..., 0], drivers[..., 1], drivers[..., 2], drivers[..., 3] = new_r, new_r, old_r, old_r
    leaders[..., 0], leaders[..., 1] = new_f, vs[:, None]
    leaders[..., 2], leaders[..., 3] = vs[:, None], old_f
    acc = pair_accelerations(
        sc, k, ratio, cs[:, None, None], sc.delta[vs][:, None, None], drivers, leaders
    )
    nf_a, nf_pred, of_a, of_pred = acc[..., 0], acc[..., 1], acc[..., 2], acc[..., 3]
    self_pred, self_a = own.reshape(-1)[base + lpc], own.reshape(-1)[own_lane]
    jerk = self_pred - self_a + IDM.POLITENESS * (nf_pred - nf_a + of_pred - of_a)
    take = (
        ok
        & ~(nf_pred < -IDM.LANE_CHANGE_MAX_BRAKING_IMPOSED)
        & ~(jerk < IDM.LANE_CHANGE_MIN_ACC_GAIN)
    )
    # The right lane, checked last, wins.
    target[cs, vs] = np.where(take[:, 1], lpc[:, 1], np.where(take[:, 0], lpc[:, 0], lane))
    return target


def abort_lane_changes(sc: Scene, k: Kin, target: np.ndarray, active: np.ndarray) -> None:
    """``change_lane_policy`` of the IDM vehicles changing lane, in road order (each sees the
    targets of the vehicles before it as already decided in this frame): abort (target = own
    lane) when another vehicle, not in that lane but heading for it, is ahead by ``0 < d < d*``.
    ``active``: the acting IDM vehicles changing lane."""
    n = sc.x.shape[1]
    if not active.any():
        return
    before = np.arange(n)
    for j in np.nonzero(active.any(axis=0))[0]:
        cs = np.nonzero(active[:, j])[0]
        t = sc.target[cs, j][:, None]
        view = np.where(before < j, target[cs], sc.target[cs])
        cond = (before != j) & (sc.lane[cs] != t) & (view == t)
        d = k.s[cs] - k.s[cs, j][:, None]
        gap = desired_gap(
            sc.speed[cs, j][:, None],
            k.velocity[cs, j][:, None, :],
            k.direction[cs, j][:, None, :],
            k.velocity[cs],
        )
        stop = (cond & (0 < d) & (d < gap)).any(axis=1)
        target[cs[stop], j] = sc.lane[cs[stop], j]


def steering(sc: Scene, lanes: Lanes) -> np.ndarray:
    """``ControlledVehicle.steering_control`` towards the target lane, clipped to
    +-``MAX_STEERING_ANGLE`` (see the module doc)."""
    v = not_zero(sc.speed)
    lateral_speed = -ControlledVehicle.KP_LATERAL * (sc.y - lanes.sy[sc.target])
    heading_cmd = np.arcsin(clip(lateral_speed / v, -1, 1))
    heading_ref = lanes.heading[sc.target] + clip(heading_cmd, -np.pi / 4, np.pi / 4)
    rate = ControlledVehicle.KP_HEADING * wrap_to_pi(heading_ref - sc.heading)
    slip = np.arcsin(clip(Vehicle.LENGTH / 2 / v * rate, -1, 1))
    m = ControlledVehicle.MAX_STEERING_ANGLE
    return clip(np.arctan(2 * np.tan(slip)), -m, m)


def act(sc: Scene, k: Kin, lanes: Lanes, inv_target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Road.act``: targets (MOBIL, aborts), steering and acceleration of every vehicle: IDM
    ``clip(min(A_lane, A_target), +-ACC_MAX)`` for IDM vehicles, ``K_a (v0 - v)`` for the ego.
    Crashed IDM vehicles do not act (their command is overridden in :func:`step`)."""
    ratio = speed_ratio(sc, inv_target)
    own = own_accelerations(sc, k, ratio)
    ready = sc.lane_change & ~sc.crashed
    changing = sc.lane != sc.target
    target = mobil_targets(sc, k, lanes, own, ratio, ready & ~changing)
    abort_lane_changes(sc, k, target, ready & changing)
    sc.target = target  # only acting IDM vehicles were changed
    steer = steering(sc, lanes)
    acc = own.reshape(-1)[sc.cell_base + sc.lane]
    acc_t = own.reshape(-1)[sc.cell_base + sc.target]
    acc = clip(
        np.where((sc.lane != sc.target) & (acc_t < acc), acc_t, acc), -IDM.ACC_MAX, IDM.ACC_MAX
    )
    e = sc.ego
    acc[:, e] = ControlledVehicle.KP_A * (sc.target_speed[:, e] - sc.speed[:, e])
    return steer, acc


def step(sc: Scene, lanes: Lanes, steer: np.ndarray, acc: np.ndarray, dt: float) -> None:
    """``Vehicle.step`` of every vehicle (a crashed vehicle brakes with ``a = -v`` and does not
    steer; beyond +-MAX_SPEED the acceleration is limited to ``+-MAX_SPEED - v``), then the
    closest lane (see the module doc)."""
    if sc.crashed.any():
        steer = np.where(sc.crashed, 0.0, steer)
        acc = np.where(sc.crashed, -1.0 * sc.speed, acc)
    v = sc.speed
    if (np.abs(v) > Vehicle.MAX_SPEED).any():
        hi, lo = 1.0 * (Vehicle.MAX_SPEED - v), 1.0 * (Vehicle.MIN_SPEED - v)
        acc = np.where(v > Vehicle.MAX_SPEED, np.where(hi < acc, hi, acc), acc)
        acc = np.where(v < Vehicle.MIN_SPEED, np.where(lo > acc, lo, acc), acc)
    beta = np.arctan(1 / 2 * np.tan(steer))
    angle = sc.heading + beta
    x = sc.x + v * np.cos(angle) * dt
    y = sc.y + v * np.sin(angle) * dt
    if sc.has_impact.any():
        x = np.where(sc.has_impact, x + sc.impact[..., 0], x)
        y = np.where(sc.has_impact, y + sc.impact[..., 1], y)
        sc.crashed = sc.crashed | sc.has_impact
        sc.has_impact = np.zeros_like(sc.has_impact)
    sc.heading = sc.heading + v * np.sin(beta) / (Vehicle.LENGTH / 2) * dt
    sc.speed = v + acc * dt
    sc.timer = sc.timer + dt  # only IDM vehicles read it
    sc.x, sc.y = x, y
    sc.lane = closest_lanes(sc, lanes)


def closest_lanes(sc: Scene, lanes: Lanes) -> np.ndarray:
    """``RoadNetwork.get_closest_lane_index``: argmin over lanes (the first of ties) of
    ``|r| + max(s - len, 0) + max(0 - s, 0) + 1.0 |wrap(psi - psi_l)|``.

    With one lane heading every term but ``|r| = |y - y_l|`` is common to all lanes, so where
    ``|y - y_lane| < D / 2 - 1e-6`` (D the least distance between lane centres) for every vehicle,
    each keeps its lane: any other lane is farther by more than 2e-6, far above the rounding of
    these sums. Where moreover ``0 <= s <= len``, the two max terms are exactly 0 and
    ``|r| + 1.0 |wrap(psi - psi_0)|`` has the same floating-point values."""
    r_own = np.abs(sc.y - lanes.sy[sc.lane])
    if lanes.uniform_heading and (r_own < lanes.keep_lane_radius).all():
        return sc.lane
    s = sc.x - lanes.sx
    r = np.abs(sc.y[..., None] - lanes.sy)
    if lanes.uniform_heading and ((0 <= s) & (s <= lanes.length)).all():
        angle = np.abs(wrap_to_pi(sc.heading - lanes.heading[0]))
        return (r + (1.0 * angle)[..., None]).argmin(axis=-1)
    s = s[..., None]
    angle = np.abs(wrap_to_pi(sc.heading[..., None] - lanes.heading))
    dist = r + np.maximum(s - lanes.length, 0) + np.maximum(0 - s, 0) + 1.0 * angle
    return dist.argmin(axis=-1)


class _Body:
    """What highway-env's collision test (``RoadObject._is_colliding``) reads of a vehicle."""

    LENGTH = Vehicle.LENGTH
    WIDTH = Vehicle.WIDTH
    polygon = RoadObject.polygon
    is_colliding = RoadObject._is_colliding

    def __init__(self, x: Any, y: Any, heading: Any, speed: Any, diagonal: Any) -> None:
        self.position = np.array([x, y], dtype=np.float64)
        self.heading = heading
        self.speed = speed
        self.diagonal = diagonal

    @property
    def direction(self) -> np.ndarray:
        return np.array([np.cos(self.heading), np.sin(self.heading)])

    @property
    def velocity(self) -> np.ndarray:
        return self.speed * self.direction


@functools.lru_cache(maxsize=64)
def collision_pairs(check: tuple[bool, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i < j) in ``Road.step``'s order whose collisions are checked (either checks)."""
    n = len(check)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if check[i] or check[j]]
    arr = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


def separated(
    xi: float,
    yi: float,
    hi: float,
    vi: float,
    xj: float,
    yj: float,
    hj: float,
    vj: float,
    dt: float,
) -> bool:
    """Whether two vehicles are certainly apart for highway-env's polygon test: on one of the
    rectangles' axes n (direction or normal of i or j) the swept gap
    ``|u| - r_i - r_j - max(sign(u) (d_i - d_j) . n, 0) > MARGIN``, with ``u = (c_j - c_i) . n``,
    ``r_k = L / 2 |e_k . n| + W / 2 |e_k^perp . n|`` and ``d_k = v_k e_k dt``. The test then
    finds a separating axis too (its rounding errors are far below MARGIN): no impact, no crash.
    Plain floats: a conservative filter need not reproduce highway-env's rounding."""
    ci, si, cj, sj = math.cos(hi), math.sin(hi), math.cos(hj), math.sin(hj)
    ux, uy = xj - xi, yj - yi
    vx, vy = (vi * ci - vj * cj) * dt, (vi * si - vj * sj) * dt
    hl, hw = Vehicle.LENGTH / 2, Vehicle.WIDTH / 2
    for nx, ny in ((ci, si), (-si, ci), (cj, sj), (-sj, cj)):
        r_i = hl * abs(ci * nx + si * ny) + hw * abs(ci * ny - si * nx)
        r_j = hl * abs(cj * nx + sj * ny) + hw * abs(cj * ny - sj * nx)
        u = ux * nx + uy * ny
        vp = vx * nx + vy * ny
        if abs(u) - r_i - r_j - max(vp if u >= 0 else -vp, 0.0) > MARGIN:
            return True
    return False


def resolve_collisions(sc: Scene, dt: float, live: np.ndarray) -> None:
    """``Road.step``'s collision pass for the ``live`` candidate rows: pairs within
    highway-env's pre-check radius ``(diag_i + diag_j) / 2 + v_i dt`` (plus :data:`MARGIN`) and
    not :func:`separated` are tested, in road order, with highway-env's polygon test; ``will
    intersect`` sets the impacts ``+-t / 2``, ``intersecting`` crashes both."""
    for c, i, j in near_pairs(sc, dt, live):
        xi, yi, hi, vi = sc.x[c, i], sc.y[c, i], sc.heading[c, i], sc.speed[c, i]
        xj, yj, hj, vj = sc.x[c, j], sc.y[c, j], sc.heading[c, j], sc.speed[c, j]
        if separated(
            float(xi),
            float(yi),
            float(hi),
            float(vi),
            float(xj),
            float(yj),
            float(hj),
            float(vj),
            dt,
        ):
            continue
        a = _Body(xi, yi, hi, vi, sc.diagonal[i])
        b = _Body(xj, yj, hj, vj, sc.diagonal[j])
        intersecting, will_intersect, transition = a.is_colliding(b, dt)
        if will_intersect:
            sc.impact[c, i] = transition / 2
            sc.impact[c, j] = -transition / 2
            sc.has_impact[c, i] = sc.has_impact[c, j] = True
        if intersecting:
            sc.crashed[c, i] = sc.crashed[c, j] = True


def near_pairs(sc: Scene, dt: float, live: np.ndarray) -> list[tuple[int, int, int]]:
    """(row, i, j) of the checked pairs with ``|c_j - c_i| <= (diag_i + diag_j) / 2 + v_i dt +
    MARGIN``: a superset of those highway-env's pre-check lets through (its test re-checks), in
    road order per row. Plain floats for a few pairs, arrays for many."""
    pi, pj = sc.pairs
    if pi.size == 0:
        return []
    if pi.size * live.size > 64:
        dx, dy = sc.x[:, pj] - sc.x[:, pi], sc.y[:, pj] - sc.y[:, pi]
        thr = sc.half_diagonals[pi, pj] + sc.speed[:, pi] * dt + MARGIN
        near = (dx * dx + dy * dy <= thr * thr) & (thr > 0) & live[:, None]
        return [(int(c), int(pi[p]), int(pj[p])) for c, p in zip(*np.nonzero(near))]
    out = []
    pairs = sc.pair_list
    for c, (xs, ys, vs) in enumerate(zip(sc.x.tolist(), sc.y.tolist(), sc.speed.tolist())):
        if not live[c]:
            continue
        for i, j, hd in pairs:
            dx, dy = xs[j] - xs[i], ys[j] - ys[i]
            thr = hd + vs[i] * dt + MARGIN
            if thr > 0 and dx * dx + dy * dy <= thr * thr:
                out.append((c, i, j))
    return out


# -- features -----------------------------------------------------------------------------------
def ego_lane_features(sc: Scene, lanes: Lanes) -> np.ndarray:
    """The columns of :func:`ego_features` fixed after the first action, (C, N_FEATURES): speed
    bins of the target-speed index, ``right_lane = l / (L - 1)`` and the lane one-hot of the
    target lane (zeros elsewhere)."""
    e, c_n, n_l = sc.ego, sc.x.shape[0], lanes.n
    target = sc.target[:, e]
    phi = np.zeros((c_n, N_FEATURES))
    phi[np.arange(c_n), 3 + clip(sc.speed_index, 0, 2)] = 1.0
    phi[:, 6] = target / max(n_l - 1, 1)
    phi[:, 7] = target == 0
    phi[:, 9] = target == n_l - 1
    phi[:, 8] = (target != 0) & (target != n_l - 1)
    return phi


def ego_features(
    sc: Scene,
    k: Kin,
    lanes: Lanes,
    fixed: np.ndarray,
    lane_change: np.ndarray,
    speed_range: Sequence[float],
) -> np.ndarray:
    """:func:`drive_il.features.reward_features` of each row's ego, (C, N_FEATURES): ``fixed``
    from :func:`ego_lane_features`, ``lane_change`` (C,) the lane-change flag of this step, and
    collision, on_road, forward speed mapped by ``speed_range``, and the TTC risks
    ``clip(1 - TTC / TTC_HORIZON, 0, 1)`` with the leader of the target lane and its neighbours,
    ``TTC = gap / (v_fwd - v_leader)`` while closing in (-1 when overlapping)."""
    e, c_n = sc.ego, sc.x.shape[0]
    rows = np.arange(c_n)
    v, lane, target = sc.speed[:, e], sc.lane[:, e], sc.target[:, e]
    forward = v * k.cos[:, e]
    s = k.s[:, e]
    phi = fixed.copy()
    phi[:, 0] = sc.crashed[:, e]
    phi[:, 1] = (np.abs(sc.y[:, e] - lanes.sy[lane]) <= lanes.width[lane] / 2 + 0) & (
        (-lanes.vehicle_length <= s) & (s < lanes.length + lanes.vehicle_length)
    )
    phi[:, 2] = clip(utils.lmap(forward, speed_range, [0, 1]), 0, 1)
    phi[:, 10] = lane_change
    f = k.front[:, e, :]
    flat = f + sc.row_base
    has = f >= 0
    gap = np.where(has, np.abs(k.s.reshape(-1)[flat] - s[:, None]) - Vehicle.LENGTH, np.inf)
    v_f = sc.speed.reshape(-1)[flat] * k.cos.reshape(-1)[flat]
    closing = forward[:, None] - np.where(has, v_f, v[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(closing > 1e-6, gap / np.maximum(closing, 1e-6), np.inf)
    ttc = np.where(gap <= 0, -1.0, ttc)
    risk = np.where(ttc < 0, 1.0, clip(1.0 - ttc / TTC_HORIZON, 0.0, 1.0))
    risk = np.concatenate([np.zeros((c_n, 1)), risk, np.zeros((c_n, 1))], axis=1)
    phi[:, 11:14] = risk[rows[:, None], target[:, None] + np.array([1, 0, 2])]
    return phi


# -- the lookahead --------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SimResult:
    """Per candidate (rows in the order given): features (C, K, N_FEATURES), steps simulated,
    crash flags, and the ego's final speed index and target lane."""

    phi: np.ndarray
    steps: np.ndarray
    crashed: np.ndarray
    speed_index: np.ndarray
    target_lane: np.ndarray


def simulate(
    env: Any,
    vehicles: Sequence[Any],
    candidates: Sequence[int],
    n_steps: int,
    frames: int,
    dt: float,
) -> SimResult | None:
    """Simulate each candidate action (then IDLE) for ``n_steps`` policy steps of ``frames``
    frames on the given vehicles (highway-env's objects are read, never written), as
    ``simulate_policy_step`` does on light copies, all candidates at once; None where the scene
    is not modelled (see the module doc)."""
    if not numpy_is_exact():
        return None
    lanes = road_lanes(env.road.network)
    if lanes is None or env.road.objects:
        return None
    ego = env.vehicle
    one = read_scene(vehicles, ego, lanes, horizon=(n_steps * frames + 1) * dt)
    if one is None:
        return None
    c_n = len(candidates)
    sc = replicate(one, c_n, lanes.n)
    acts = np.asarray(candidates, dtype=np.int64)
    phi = np.zeros((c_n, n_steps, N_FEATURES))
    steps = np.zeros(c_n, dtype=np.int64)
    done = np.zeros(c_n, dtype=bool)
    speed_range = env.config["reward_speed_range"]
    for c, a in enumerate(candidates):
        first_action(sc, c, a, ego, lanes)
    inv_target = target_denominators(sc, lanes)
    fixed = ego_lane_features(sc, lanes)
    # phi's lane_change: a lane-change action that moved the target lane (IDLE after step 0).
    moved = ((acts == 0) | (acts == 2)) & (sc.target[:, sc.ego] != one.target[0, sc.ego])
    no_change = np.zeros(c_n, dtype=bool)
    k = kinematics(sc, lanes)
    for step_k in range(n_steps):
        lane_change = moved if step_k == 0 else no_change
        for _ in range(frames):
            live = ~done
            steer, acc = act(sc, k, lanes, inv_target)
            step(sc, lanes, steer, acc, dt)
            resolve_collisions(sc, dt, live)
            k = kinematics(sc, lanes)
            hit = live & sc.crashed[:, sc.ego]
            if hit.any():
                phi[hit, step_k] = ego_features(sc, k, lanes, fixed, lane_change, speed_range)[hit]
                steps[hit] = step_k + 1
                done |= hit
                if done.all():
                    break
        live = ~done
        if live.any():
            phi[live, step_k] = ego_features(sc, k, lanes, fixed, lane_change, speed_range)[live]
            steps[live] = step_k + 1
        if done.all():
            break
    return SimResult(
        phi, steps, sc.crashed[:, sc.ego].copy(), sc.speed_index.copy(), sc.target[:, sc.ego].copy()
    )
