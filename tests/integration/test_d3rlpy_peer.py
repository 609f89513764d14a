"""d3rlpy's DiscreteCQL / DiscreteBCQ as peers of the offline learners: the converted policy
decides and values actions exactly as d3rlpy's own learner, the dataset keeps every logged
transition, global random state is left as found, and bad settings are one-line errors."""

from __future__ import annotations

import dataclasses
import random

import numpy as np
import pytest

from drive_il.algos import registry
from drive_il.algos.base import Demos
from drive_il.algos.offline.common import QConfig
from drive_il.algos.peers import d3rlpy_peer as peer
from drive_il.errors import DriveILError


@pytest.fixture(scope="module")
def log(tiny_expert_episodes) -> Demos:
    trajs = tuple(e.trajectory for e in tiny_expert_episodes[:3])
    return Demos(trajs, expert="fast", preset="tiny", obs_type="features")


def _cfg(algo: str):
    return (peer.D3rlpyCQLConfig if algo == "cql" else peer.D3rlpyBCQConfig).fast()


@pytest.mark.parametrize("algo", ["cql", "bcq"])
def test_converted_policy_matches_d3rlpys_own(algo, log):
    pytest.importorskip("d3rlpy")
    from drive_il.algos.offline.data import logged_transitions

    tr = logged_transitions(log, f"d3rlpy-{algo}")
    fit = peer.fit_d3rlpy(_cfg(algo), log, tr, seed=3)
    obs = tr.obs.reshape(len(tr), -1)
    theirs = np.stack([fit.algo.predict_value(obs, np.full(len(obs), a)) for a in range(5)], 1)
    np.testing.assert_allclose(fit.policy.q_values(obs), theirs, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(fit.policy.batch_probs(obs).argmax(1), fit.algo.predict(obs))
    # one record and one checkpoint per checkpoint_every steps
    q = _cfg(algo).q
    assert [r["step"] for r in fit.records] == list(
        range(q.checkpoint_every, q.steps + 1, q.checkpoint_every)
    )
    assert len(fit.model["checkpoints"]) == len(fit.records)
    if algo == "bcq":
        assert fit.records[-1]["bc_loss"] > 0 and fit.policy.tau == pytest.approx(0.3)
    else:
        assert fit.records[-1]["penalty"] > 0 and fit.policy.behavior is None


def test_dataset_keeps_every_transition_and_bootstraps_timeouts(log):
    d3 = pytest.importorskip("d3rlpy")
    ds = peer.mdp_dataset(d3, log)
    eps = ds.episodes
    assert [e.transition_count for e in eps] == [len(t) for t in log.trajectories]
    for e, t in zip(eps, log.trajectories, strict=True):
        assert bool(e.terminated) == bool(t.dones[-1])
        if not e.terminated:  # the final observation is the last transition's next state
            np.testing.assert_allclose(e.observations[len(t)], t.obs[len(t)].reshape(-1))


def test_same_seed_same_model_and_global_state_restored(log):
    pytest.importorskip("d3rlpy")
    from drive_il.algos.offline.data import logged_transitions

    tr = logged_transitions(log, "d3rlpy-cql")
    random.seed(11)
    np.random.seed(11)  # noqa: NPY002
    before = (random.random(), np.random.random())  # noqa: NPY002
    random.seed(11)
    np.random.seed(11)  # noqa: NPY002
    a = peer.fit_d3rlpy(_cfg("cql"), log, tr, seed=5)
    after = (random.random(), np.random.random())  # noqa: NPY002
    assert after == before
    b = peer.fit_d3rlpy(_cfg("cql"), log, tr, seed=5)
    obs = tr.obs.reshape(len(tr), -1)
    np.testing.assert_array_equal(a.policy.q_values(obs), b.policy.q_values(obs))


@pytest.mark.parametrize(
    ("kind", "change", "message"),
    [
        (peer.D3rlpyBCQConfig, {"tau": 0.0}, "tau must lie in (0, 1)"),
        (peer.D3rlpyBCQConfig, {"tau": 1.0}, "tau must lie in (0, 1)"),
        (peer.D3rlpyCQLConfig, {"alpha": -1.0}, "alpha (the CQL weight) must be >= 0"),
        (peer.D3rlpyCQLConfig, {"alpha": float("nan")}, "alpha"),
        (peer.D3rlpyCQLConfig, {"q": QConfig(steps=50, checkpoint_every=20)}, "a multiple of"),
        (peer.D3rlpyBCQConfig, {"q": QConfig(huber=False)}, "q.huber must be true"),
    ],
)
def test_bad_settings_are_one_line_errors(kind, change, message):
    with pytest.raises(DriveILError) as err:
        dataclasses.replace(kind(), **change).validate()
    assert message in str(err.value) and "\n" not in str(err.value)


def test_missing_package_is_a_one_line_error(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda n, *a: None if n == "d3rlpy" else real(n, *a)
    )
    entry = registry.get("d3rlpy-cql")
    assert not entry.available()
    with pytest.raises(DriveILError, match=r"d3rlpy-cql needs the package d3rlpy: pip install"):
        entry.check_available()
