"""The vectorized lookahead (drive_il.planners.fast_sim) reproduces the reference bit for bit.

scripts/check_fast_planner.py runs the same comparison on 10,000 states of the fast preset.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import RoadObject

from drive_il.envs import make_env
from drive_il.experts import load_expert
from drive_il.features import ttc_grid
from drive_il.planners import fast_sim
from drive_il.planners.ttc_vi import (
    TTCPlanner,
    candidate_groups,
    fast_rollouts,
    lookahead_rollouts,
    reference_rollouts,
)

FIELDS = ("phi", "steps", "crashed", "end", "rep")


def assert_same(u, cfg) -> tuple:
    shape, groups = ttc_grid(u).shape, candidate_groups(u)
    ref = reference_rollouts(u, cfg, shape, groups)
    new = fast_rollouts(u, cfg, shape, groups)
    assert new is not None, "the scene should be covered by the vectorized model"
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(new, f), getattr(ref, f), err_msg=f)
    return ref, new


def test_numpy_array_loops_match_its_scalar_calls():
    assert fast_sim.numpy_is_exact()


@pytest.mark.parametrize("seed,behaviour", [(11, "expert"), (12, "random"), (13, "weave")])
def test_same_rollouts_q_values_and_actions_on_tiny_states(seed, behaviour):
    env = make_env("tiny")
    env.reset(seed=seed)
    expert = load_expert("fast")
    reference = TTCPlanner(expert.reward, expert.cfg, rollouts=reference_rollouts)
    rng = np.random.default_rng(seed)
    done, n = False, 0
    while not done and n < 8:
        u = env.unwrapped
        assert_same(u, expert.cfg)
        q_new, q_ref = expert.q_values(env), reference.q_values(env)
        np.testing.assert_array_equal(q_new, q_ref)
        a = expert.act(None, env, rng)
        assert a == reference.act(None, env, rng)
        if behaviour == "random":
            a = int(rng.integers(5))
        elif behaviour == "weave":
            a = int(rng.choice([0, 2, 3]))
        _, _, term, trunc, _ = env.step(a)
        done, n = term or trunc, n + 1


def _tailgating_env(gap: float, ego_speed: float = 30.0, lead_speed: float = 20.0):
    """The ego in the middle lane ``gap`` metres behind a slower IDM vehicle."""
    env = make_env("tiny")
    env.reset(seed=7)
    u = env.unwrapped
    ego = u.vehicle
    lane = u.road.network.get_lane(("0", "1", 1))
    x = float(ego.position[0])
    ego.position = lane.position(x, 0.0)
    ego.heading = lane.heading_at(x)
    ego.speed = ego_speed
    ego.lane_index = ego.target_lane_index = ("0", "1", 1)
    ego.lane = lane
    lead = IDMVehicle(u.road, lane.position(x + gap, 0.0), lane.heading_at(x + gap), lead_speed)
    lead.check_collisions = False
    others = [v for v in u.road.vehicles if v is not ego and abs(v.position[0] - x) > 60]
    u.road.vehicles = [ego, lead, *others]
    return env


@pytest.mark.parametrize("gap", [7.0, 12.0, 20.0])
def test_crashing_candidates_match(gap):
    env = _tailgating_env(gap)
    ref, _ = assert_same(env.unwrapped, load_expert("fast").cfg)
    if gap <= 7.0:
        assert ref.crashed.any()


def test_pending_impact_and_crashed_neighbours_match():
    env = _tailgating_env(12.0)
    u = env.unwrapped
    u.road.vehicles[1].crashed = True  # a crashed vehicle brakes and does not act
    u.vehicle.impact = np.array([0.0, 0.3])  # the ego was hit at the end of the last step
    ref, _ = assert_same(u, load_expert("fast").cfg)
    assert ref.crashed.all() and (ref.steps == 1).all()


def test_unsupported_scene_falls_back_to_the_reference():
    env = make_env("tiny")
    env.reset(seed=0)
    u = env.unwrapped
    lane = u.road.network.get_lane(("0", "1", 1))
    x = float(u.vehicle.position[0])
    u.road.vehicles.append(Vehicle(u.road, lane.position(x + 40.0, 0.0), 0.0, speed=0.0))
    cfg = load_expert("fast").cfg
    shape, groups = ttc_grid(u).shape, candidate_groups(u)
    assert fast_rollouts(u, cfg, shape, groups) is None  # a plain Vehicle is not modelled
    ro = lookahead_rollouts(u, cfg, shape, groups)
    ref = reference_rollouts(u, cfg, shape, groups)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(ro, f), getattr(ref, f))


class _Box:
    LENGTH, WIDTH = Vehicle.LENGTH, Vehicle.WIDTH
    diagonal = math.hypot(Vehicle.LENGTH, Vehicle.WIDTH)
    polygon = RoadObject.polygon
    is_colliding = RoadObject._is_colliding

    def __init__(self, x, y, heading, speed):
        self.position = np.array([x, y])
        self.heading, self.speed = np.float64(heading), np.float64(speed)

    @property
    def velocity(self):
        return self.speed * np.array([np.cos(self.heading), np.sin(self.heading)])


def test_separated_pairs_never_collide_in_highway_envs_test():
    rng = np.random.default_rng(0)
    seen = 0
    for _ in range(3000):
        a = (0.0, 0.0, rng.normal(0, 0.15), rng.uniform(15, 35))
        b = (rng.uniform(-12, 12), rng.uniform(-5, 5), rng.normal(0, 0.15), rng.uniform(15, 35))
        if fast_sim.separated(*a, *b, 0.2):
            seen += 1
            intersecting, will, _ = _Box(*a).is_colliding(_Box(*b), 0.2)
            assert not intersecting and not will
    assert seen > 1000


def test_closest_lanes_match_highway_env_also_at_lane_boundaries():
    import types

    env = make_env("tiny")
    env.reset(seed=0)
    net = env.unwrapped.road.network
    lanes = fast_sim.road_lanes(net)
    rng = np.random.default_rng(1)
    y = np.concatenate([rng.uniform(-3, 11, 300), 2.0 + rng.normal(0, 1e-6, 100), [2.0, 6.0]])
    x = rng.uniform(-20, 300, y.size)
    x[:20] = rng.uniform(lanes.length - 10, lanes.length + 20, 20)  # past the end: max terms
    h = rng.normal(0, 0.2, y.size)
    expected = np.array(
        [net.get_closest_lane_index(np.array([a, b]), c)[2] for a, b, c in zip(x, y, h)]
    )
    stale = (expected + 1) % lanes.n  # the lane the vehicles were in at the previous frame
    for previous in (expected, stale):
        sc = types.SimpleNamespace(x=x[None], y=y[None], heading=h[None], lane=previous[None])
        np.testing.assert_array_equal(fast_sim.closest_lanes(sc, lanes)[0], expected)
    near = types.SimpleNamespace(
        x=x[None, 30:],
        y=np.full((1, y.size - 30), 5.0),
        heading=h[None, 30:],
        lane=np.ones((1, y.size - 30), int),
    )
    np.testing.assert_array_equal(fast_sim.closest_lanes(near, lanes), 1)  # the shortcut


def _lookahead_q_367b62a(planner, ro, v_grid):
    """TTCPlanner.lookahead_q's scoring as of 367b62a, verbatim (one sum per action)."""
    q = np.zeros(5)
    for a in range(5):
        total, disc = 0.0, 1.0
        for k in range(int(ro.steps[a])):
            total += disc * float(planner.reward(ro.phi[a, k]))
            disc *= planner.cfg.gamma
        if not ro.crashed[a]:
            total += disc * v_grid[ro.end[a]]
        q[a] = total
    return q


@pytest.mark.parametrize("seed", [21, 22])
def test_lookahead_q_scores_each_representative_once_with_the_same_values(seed):
    env = make_env("tiny")
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for name in ("fast", "cautious"):
        planner = load_expert(name)
        for _ in range(4):
            u = env.unwrapped
            _, v_grid, shape = planner.grid_values(u)
            ro = lookahead_rollouts(u, planner.cfg, shape, candidate_groups(u))
            fixed = TTCPlanner(planner.reward, planner.cfg, rollouts=lambda *_, r=ro: r)
            np.testing.assert_array_equal(
                fixed.lookahead_q(u, v_grid, shape), _lookahead_q_367b62a(planner, ro, v_grid)
            )
            env.step(int(rng.integers(5)))
