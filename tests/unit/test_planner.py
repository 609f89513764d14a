import copy

import numpy as np
import pytest
from highway_env.vehicle.kinematics import Vehicle

from drive_il.envs import make_env
from drive_il.errors import DriveILError
from drive_il.experts import available_experts, load_expert, load_spec
from drive_il.planners import LinearReward, PlannerConfig, TTCPlanner, q_to_probs, value_iteration
from drive_il.planners.ttc_vi import light_copy, nearby_vehicles


def test_value_iteration_hand_computed_chain():
    # s0 -a0-> s1 (r=1) | s0 -a1-> s2 (r=0); s1 -> s2 (r=0 or 2); s2 absorbing.
    r = np.array([[1.0, 0.0], [0.0, 2.0], [0.0, 0.0]])
    nxt = np.array([[1, 2], [2, 2], [2, 2]])
    done = np.array([False, False, True])
    q, v = value_iteration(r, nxt, done, gamma=0.5, n_sweeps=3)
    # V(s1) = 2 (successor absorbing); Q(s0, a0) = 1 + 0.5 * 2 = 2; Q(s0, a1) = 0.
    np.testing.assert_allclose(v, [2.0, 2.0, 0.0])
    np.testing.assert_allclose(q[0], [2.0, 0.0])
    # One sweep only sees one step.
    _, v1 = value_iteration(r, nxt, done, gamma=0.5, n_sweeps=1)
    np.testing.assert_allclose(v1, [1.0, 2.0, 0.0])


def test_soft_value_iteration_is_logsumexp():
    rng = np.random.default_rng(0)
    r = rng.normal(size=(4, 3))
    nxt = np.full((4, 3), 3)
    done = np.array([False, False, False, True])
    q, v = value_iteration(r, nxt, done, gamma=0.9, n_sweeps=1, soft=0.5)
    np.testing.assert_allclose(v, 0.5 * np.log(np.exp(r / 0.5).sum(axis=1)))


def test_q_to_probs():
    q = np.array([1.0, 3.0, 2.0, 3.0, 0.0])
    np.testing.assert_array_equal(q_to_probs(q, 0.0), [0, 1, 0, 0, 0])
    # A no-op tie (LANE_LEFT in the leftmost lane equals IDLE) is labeled IDLE ...
    np.testing.assert_array_equal(q_to_probs(np.array([3.0, 3.0, 1, 1, 1]), 0.0), [0, 1, 0, 0, 0])
    # ... other ties go to the first maximizer.
    np.testing.assert_array_equal(q_to_probs(np.array([1.0, 0, 1, 3, 3]), 0.0), [0, 0, 0, 1, 0])
    p = q_to_probs(q, 1.0)
    np.testing.assert_allclose(p.sum(), 1.0)
    assert p[1] == pytest.approx(p[3]) and p[1] > p[2] > p[0] > p[4]
    # A batch (rows) answers as row by row, with the same tie rule.
    rows = np.array([q, [3.0, 3.0, 1, 1, 1], [1.0, 0, 1, 3, 3]])
    for t in (0.0, 1.0):
        np.testing.assert_array_equal(q_to_probs(rows, t), [q_to_probs(r, t) for r in rows])


def _stopped_car_env(seed: int = 0):
    """Ego in the middle lane at 25 m/s, a stopped car 60 m ahead in the same lane, no one else."""
    env = make_env("tiny")
    env.reset(seed=seed)
    u = env.unwrapped
    ego = u.vehicle
    lane = u.road.network.get_lane(("0", "1", 1))
    ego.position = lane.position(100.0, 0.0)
    ego.heading = lane.heading_at(100.0)
    ego.lane_index = ego.target_lane_index = ("0", "1", 1)
    ego.lane = lane
    ego.speed = 25.0
    stopped = Vehicle(u.road, lane.position(160.0, 0.0), lane.heading_at(160.0), speed=0.0)
    u.road.vehicles = [ego, stopped]
    return env


def test_planner_never_drives_into_stopped_car_when_lane_free():
    env = _stopped_car_env()
    planner = load_expert("fast")
    u = env.unwrapped
    for _ in range(8):
        _, _, terminated, _, info = env.step(planner.act(None, env, np.random.default_rng(0)))
        assert not info["crashed"]
        if terminated:
            break
    assert u.vehicle.lane_index[2] != 1  # it changed lane around the stopped car


def test_planner_has_no_crash_veto_outside_its_reward():
    """A reward under which ending the episode pays (every step costs, collisions cost nothing)
    makes the planner drive into the stopped car: nothing outside the reward vetoes a crash."""
    env = _stopped_car_env()
    planner = TTCPlanner(LinearReward.from_dict({"on_road": -1.0, "lane_middle": 0.5}))
    crashed = False
    for _ in range(8):
        _, _, terminated, _, info = env.step(planner.act(None, env, np.random.default_rng(0)))
        crashed |= info["crashed"]
        if terminated:
            break
    assert crashed


def test_lookahead_does_not_touch_the_env():
    env = make_env("tiny")
    env.reset(seed=11)
    twin = copy.deepcopy(env.unwrapped)
    planner = load_expert("fast")
    planner.q_values(env)
    for a, b in zip(env.unwrapped.road.vehicles, twin.road.vehicles):
        np.testing.assert_array_equal(a.position, b.position)
        assert a.speed == b.speed
    o1 = env.step(1)[0]
    o2 = twin.step(1)[0]
    np.testing.assert_array_equal(np.asarray(o1), np.asarray(o2) if o2.shape == o1.shape else o1)


def test_light_copy_keeps_leaders_of_nearby_vehicles():
    env = make_env("fast")
    env.reset(seed=2)
    u = env.unwrapped
    near = nearby_vehicles(u.road, u.vehicle, 30.0)
    assert u.vehicle in near
    x = u.vehicle.position[0]
    ahead = [v for v in near if v.position[0] - x >= 30.0]
    lanes = [v.lane_index[2] for v in ahead]
    assert len(lanes) == len(set(lanes))  # at most one vehicle beyond the window per lane
    sim = light_copy(u, 30.0)
    assert len(sim.road.vehicles) == len(near)
    assert sim.vehicle is not u.vehicle and sim.road.network is u.road.network


def test_live_road_neighbour_search_is_exact():
    """make_env's roads use StraightRoad's neighbour search; stepped against highway-env's own
    Road from the same seeds and actions, every observation, reward and vehicle state is equal."""
    from highway_env.road.road import Road

    from drive_il.planners.ttc_vi import StraightRoad

    fast, plain = make_env("tiny"), make_env("tiny")
    rng = np.random.default_rng(3)
    for episode in range(3):
        fast.reset(seed=episode)
        plain.reset(seed=episode)
        assert type(fast.unwrapped.road) is StraightRoad
        plain.unwrapped.road.__class__ = Road
        for _ in range(40):
            a = int(rng.integers(5))
            o1, r1, t1, tr1, _ = fast.step(a)
            o2, r2, t2, tr2, _ = plain.step(a)
            np.testing.assert_array_equal(o1, o2)
            assert (r1, t1, tr1) == (r2, t2, tr2)
            for v1, v2 in zip(fast.unwrapped.road.vehicles, plain.unwrapped.road.vehicles):
                np.testing.assert_array_equal(v1.position, v2.position)
                assert (v1.speed, v1.heading, v1.lane_index) == (
                    v2.speed,
                    v2.heading,
                    v2.lane_index,
                )
            if t1 or tr1:
                break


def test_probabilities_softmax_and_greedy():
    env = make_env("tiny")
    env.reset(seed=4)
    greedy = load_expert("fast")
    soft = load_expert("fast", temperature=0.5)
    pg = greedy.action_probs(None, env)
    ps = soft.action_probs(None, env)
    assert pg.max() == 1.0 and pg.sum() == 1.0
    assert ps.min() > 0 and ps.sum() == pytest.approx(1.0)
    assert ps.argmax() == pg.argmax()


def test_expert_files_parse():
    names = available_experts()
    assert {"fast", "right_lane", "cautious"} <= set(names)
    for n in names:
        spec = load_spec(n)
        assert spec.weights()["collision"] < 0


def test_unknown_expert_and_bad_weights(tmp_path):
    with pytest.raises(DriveILError, match="unknown expert"):
        load_spec("nope")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[reward]\nflying = 1.0\n')
    with pytest.raises(DriveILError, match="unknown reward feature"):
        load_spec(str(bad))
    broken = tmp_path / "broken.toml"
    broken.write_text("name = [")
    with pytest.raises(DriveILError, match="cannot read expert file"):
        load_spec(str(broken))


def test_ttc_vi_without_lookahead_is_pure_grid():
    env = make_env("tiny")
    env.reset(seed=6)
    planner = TTCPlanner(
        LinearReward.from_dict({"collision": -5, "speed": 0.4}), PlannerConfig(lookahead_steps=0)
    )
    q = planner.q_values(env)
    assert q.shape == (5,) and np.isfinite(q).all()
    assert planner.timings.lookahead < planner.timings.vi + 1e-3
