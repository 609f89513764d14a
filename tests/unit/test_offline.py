"""Offline RL learners (drive_il/algos/offline): fitted Q iteration recovers a known Q, CQL's
penalty lowers the Q of actions the log never took, BCQ keeps to the logged actions, filtered
BC keeps the best episodes, checkpoints are kept, and bad logs and configs are refused."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from drive_il.algos.base import Demos
from drive_il.algos.offline import bcq, cql, filtered_bc, fqi
from drive_il.algos.offline.common import Method, QConfig
from drive_il.algos.offline.data import Transitions, logged_transitions, top_episodes
from drive_il.errors import DriveILError
from drive_il.spaces import N_ACTIONS, N_FEATURES, OBS_DIM
from drive_il.types import Trajectory

GAMMA = 0.9
SMALL = QConfig(hidden_sizes=(16, 16), lr=5e-3, batch_size=32, steps=800, gamma=GAMMA,
                target_update=25, checkpoint_every=400, huber=False)  # fmt: skip


def chain(acts_per_state: list[list[int]], reps: int = 40) -> Transitions:
    """A 2-state chain: s0 -a-> s1 with reward 0.1 a; s1 -a-> end with reward 1 for FASTER (3),
    0 otherwise. ``acts_per_state[s]`` are the actions logged in state s, each ``reps`` times."""
    eye = np.eye(2, dtype=np.float32)
    rows = []
    for s, acts in enumerate(acts_per_state):
        for a in acts:
            r = 0.1 * a if s == 0 else float(a == 3)
            nxt = eye[1] if s == 0 else eye[0]
            rows += [(eye[s], a, r, nxt, float(s == 1))] * reps
    obs, acts, rews, next_obs, dones = (np.array(c) for c in zip(*rows))
    return Transitions(
        obs=obs.astype(np.float32),
        acts=acts.astype(np.int64),
        rews=rews.astype(np.float32),
        next_obs=next_obs.astype(np.float32),
        dones=dones.astype(np.float32),
        episode=np.zeros(len(acts), dtype=np.int64),
        starts=np.array([0]),
        obs_type="chain",
    )


ALL = list(range(N_ACTIONS))


def test_fqi_recovers_the_known_q_of_a_two_state_chain():
    from drive_il.algos.offline.qnet import fit_q

    fit = fit_q(SMALL, chain([ALL, ALL]), Method("fqi"), seed=0)
    q = fit.policy.q_values(np.eye(2, dtype=np.float32))
    q1 = np.array([0.0, 0.0, 0.0, 1.0, 0.0])
    q0 = 0.1 * np.arange(N_ACTIONS) + GAMMA * 1.0
    np.testing.assert_allclose(q[1], q1, atol=0.05)
    np.testing.assert_allclose(q[0], q0, atol=0.05)
    assert fit.policy.batch_probs(np.eye(2, dtype=np.float32)).argmax(1).tolist() == [4, 3]


def test_cql_penalty_lowers_q_of_unseen_actions():
    """Only IDLE (1) and FASTER (3) are logged in s0: CQL ranks the unseen actions below the
    logged ones; its penalty weight 0 is FQI, whose unseen Q-values stay where they started."""
    from drive_il.algos.offline.qnet import fit_q

    data = chain([[1, 3], ALL])
    s0 = np.eye(2, dtype=np.float32)[:1]
    unseen = [0, 2, 4]
    gaps = {}
    for alpha in (0.0, 1.0):
        fit = fit_q(SMALL, data, Method("cql", alpha=alpha), seed=0)
        q = fit.policy.q_values(s0)[0]
        gaps[alpha] = q[unseen].max() - q[[1, 3]].min()
    assert gaps[1.0] < -0.2
    assert gaps[1.0] < gaps[0.0] - 0.2


def test_bcq_keeps_to_logged_actions():
    """In s0 only SLOWER (4) is logged; FQI's greedy action there is whatever its unseen
    Q-values say, BCQ's is the logged one."""
    from drive_il.algos.offline.qnet import fit_q

    data = chain([[4], ALL])
    fit = fit_q(SMALL, data, Method("bcq", tau=0.3), seed=0)
    s = np.eye(2, dtype=np.float32)
    assert fit.policy.allowed(s[:1]).tolist() == [[False, False, False, False, True]]
    assert fit.policy.batch_probs(s).argmax(1).tolist() == [4, 3]


def test_checkpoints_every_k_steps_are_kept_and_load(tmp_path):
    from drive_il.algos.offline.qnet import policy_from_model
    from drive_il.algos.registry import load_model

    demos = Demos(tuple(_trajs([5.0, 1.0, 3.0])), preset="tiny")
    cfg = dataclasses.replace(cql.CQLConfig.fast(), q=dataclasses.replace(QConfig.fast(),
                              steps=50, checkpoint_every=20))  # fmt: skip
    res = cql.train(cfg, demos, seed=0)
    assert [r["step"] for r in res.records] == [20, 40, 50]
    assert [c["step"] for c in res.model["checkpoints"]] == [20, 40, 50]
    back = load_model(res.save(tmp_path / "m.pt"))
    obs = demos.trajectories[0].obs
    np.testing.assert_allclose(back.batch_probs(obs), res.policy.batch_probs(obs))
    last = policy_from_model(res.model, "last", checkpoint=2)
    np.testing.assert_allclose(last.q_values(obs), res.policy.q_values(obs))
    first = policy_from_model(res.model, "first", checkpoint=0)
    assert not np.allclose(first.q_values(obs), res.policy.q_values(obs))
    with pytest.raises(DriveILError, match="checkpoint 3 out of range"):
        policy_from_model(res.model, "x", checkpoint=3)


def test_same_seed_same_q():
    demos = Demos(tuple(_trajs([5.0, 1.0])), preset="tiny")
    a, b = (bcq.train(bcq.BCQConfig.fast(), demos, seed=3) for _ in range(2))
    obs = demos.trajectories[1].obs
    np.testing.assert_array_equal(a.policy.q_values(obs), b.policy.q_values(obs))


# -- data ----------------------------------------------------------------------------------------
def _trajs(returns: list[float], steps: int = 4, crash_last: bool = False) -> list[Trajectory]:
    rng = np.random.default_rng(0)
    out = []
    for i, ret in enumerate(returns):
        out.append(
            Trajectory(
                obs=rng.uniform(-1, 1, (steps + 1, OBS_DIM)).astype(np.float32),
                acts=rng.integers(0, N_ACTIONS, steps),
                rews=np.full(steps, ret / steps),
                features=np.zeros((steps, N_FEATURES)),
                behavior_probs=np.full((steps, N_ACTIONS), 1 / N_ACTIONS),
                terminated=crash_last and i == len(returns) - 1,
                truncated=not (crash_last and i == len(returns) - 1),
                seed=5_000_000 + i,
            )
        )
    return out


def test_transitions_bootstrap_through_truncation_not_termination():
    demos = Demos(tuple(_trajs([1.0, 2.0], steps=3, crash_last=True)))
    tr = logged_transitions(demos, "fqi")
    assert len(tr) == 6 and tr.dones.tolist() == [0, 0, 0, 0, 0, 1]
    assert tr.starts.tolist() == [0, 3]
    np.testing.assert_array_equal(tr.next_obs[2], demos.trajectories[0].obs[3])


def test_top_episodes_keeps_the_best_share_in_log_order():
    demos = Demos(tuple(_trajs([1.0, 5.0, 3.0, 4.0])))
    kept = top_episodes(demos, 0.5, "filtered-bc")
    assert [tr.ret for tr in kept] == pytest.approx([5.0, 4.0])
    assert len(top_episodes(demos, 0.01, "filtered-bc")) == 1
    assert len(top_episodes(demos, 1.0, "filtered-bc")) == 4


def test_filtered_bc_trains_on_the_kept_episodes():
    demos = Demos(tuple(_trajs([1.0, 5.0, 3.0, 4.0])), preset="tiny")
    res = filtered_bc.train(filtered_bc.FilteredBCConfig.fast(), demos, seed=0)
    assert res.algo == "filtered-bc" and res.stats["kept_episodes"] == 2
    assert res.stats["kept_min_return"] == pytest.approx(4.0)
    assert res.stats["n_train"] + res.stats["n_val"] == 8


# -- bad input -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("mod", "cfg"),
    [
        (fqi, fqi.FQIConfig),
        (cql, cql.CQLConfig),
        (bcq, bcq.BCQConfig),
        (filtered_bc, filtered_bc.FilteredBCConfig),
    ],
)
def test_log_without_rewards_or_steps_is_refused(mod, cfg):
    no_rewards = [dataclasses.replace(t, rews=np.full(4, np.nan)) for t in _trajs([1.0])]
    with pytest.raises(DriveILError, match="reward"):
        mod.train(cfg.fast(), Demos(tuple(no_rewards)), seed=0)
    with pytest.raises(DriveILError, match="at least 1 non-empty"):
        mod.train(cfg.fast(), Demos(()), seed=0)


@pytest.mark.parametrize(
    ("cfg", "needle"),
    [
        (cql.CQLConfig(alpha=-0.1), "alpha"),
        (cql.CQLConfig(alpha=float("nan")), "alpha"),
        (cql.CQLConfig(alpha=float("inf")), "alpha"),
        (filtered_bc.FilteredBCConfig(share=0.0), "share"),
        (filtered_bc.FilteredBCConfig(share=1.01), "share"),
        (filtered_bc.FilteredBCConfig(share=float("nan")), "share"),
        (bcq.BCQConfig(tau=-0.5), "tau"),
        (fqi.FQIConfig(q=QConfig(gamma=1.0)), "gamma"),
        (fqi.FQIConfig(q=QConfig(steps=0)), "steps"),
        (fqi.FQIConfig(q=QConfig(lr=0.0)), "lr"),
    ],
)
def test_bad_configs_are_one_line_errors(cfg, needle):
    with pytest.raises(DriveILError, match=needle) as e:
        cfg.validate()
    assert "\n" not in str(e.value)
