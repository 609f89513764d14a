"""Dataset save/load (Minari format) and converters, on synthetic trajectories."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drive_il.data import (
    FORMAT_VERSION,
    flatten,
    from_imitation,
    load_dataset,
    package_versions,
    read_metadata,
    save_dataset,
    to_imitation,
)
from drive_il.data import io as data_io
from drive_il.errors import DriveILError
from drive_il.spaces import N_ACTIONS, N_FEATURES
from drive_il.types import Trajectory

OBS_DIM = 125
ARRAYS = ("obs", "acts", "rews", "features", "behavior_probs")


def make_traj(rng: np.random.Generator, t: int, seed: int, **kw) -> Trajectory:
    fields = dict(
        obs=rng.standard_normal((t + 1, OBS_DIM)).astype(np.float32),
        acts=rng.integers(0, N_ACTIONS, size=t),
        rews=rng.random(t),
        features=rng.random((t, N_FEATURES)),
        behavior_probs=rng.dirichlet(np.ones(N_ACTIONS), size=t),
        terminated=bool(seed % 2),
        truncated=not bool(seed % 2),
        seed=seed,
    )
    fields.update(kw)
    return Trajectory(**fields)


@pytest.fixture
def trajs() -> list[Trajectory]:
    rng = np.random.default_rng(0)
    # Ragged lengths, including a length-1 episode.
    return [make_traj(rng, t, seed) for seed, t in zip([100, 101, 102, 103], [1, 5, 30, 12])]


@pytest.fixture
def saved(tmp_path: Path, trajs: list[Trajectory]) -> Path:
    return save_dataset(tmp_path / "fast-expert", trajs, {"expert": "fast", "preset": "tiny"})


def assert_same(a: Trajectory, b: Trajectory) -> None:
    for name in ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name
    assert (a.terminated, a.truncated, a.seed, a.obs_type) == (
        b.terminated,
        b.truncated,
        b.seed,
        b.obs_type,
    )
    assert type(b.terminated) is bool and type(b.seed) is int and type(b.obs_type) is str


# --- round trip --------------------------------------------------------------------------------


def test_round_trip_byte_identical(saved: Path, trajs: list[Trajectory]) -> None:
    loaded, meta = load_dataset(saved)
    assert [len(t) for t in loaded] == [1, 5, 30, 12]
    for a, b in zip(trajs, loaded):
        assert_same(a, b)
    assert meta["expert"] == "fast" and meta["preset"] == "tiny"


def test_round_trip_other_dtypes_and_shapes(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    trajs = [
        make_traj(
            rng,
            t,
            s,
            obs=rng.standard_normal((t + 1, 3, 3, 10)),  # float64, TTC-grid shaped
            acts=rng.integers(0, N_ACTIONS, size=t).astype(np.int32),
            rews=rng.random(t).astype(np.float32),
            features=rng.random((t, N_FEATURES)).astype(np.float32),
            obs_type="ttc",
        )
        for s, t in [(7, 1), (8, 4)]
    ]
    loaded, meta = load_dataset(save_dataset(tmp_path / "ttc", trajs, {}))
    for a, b in zip(trajs, loaded):
        assert_same(a, b)
    assert meta["obs_type"] == "ttc"


def test_metadata_round_trip_and_provenance(tmp_path: Path, trajs: list[Trajectory]) -> None:
    given = {
        "expert": "cautious",
        "seeds_range": (100, 104),  # tuple -> list
        "noise": np.float64(0.1),  # numpy scalar -> float
        "weights": np.arange(3),  # numpy array -> list
        "nested": {"a": [1, 2.5, None, "x"], "b": True},
        "created": "2024-01-01T00:00:00+00:00",  # caller's value wins over the default
    }
    path = save_dataset(tmp_path / "d", trajs, given)
    _, meta = load_dataset(path)
    assert meta["expert"] == "cautious"
    assert meta["seeds_range"] == [100, 104]
    assert meta["noise"] == 0.1 and type(meta["noise"]) is float
    assert meta["weights"] == [0, 1, 2]
    assert meta["nested"] == {"a": [1, 2.5, None, "x"], "b": True}
    assert meta["created"] == "2024-01-01T00:00:00+00:00"
    assert meta["seeds"] == [100, 101, 102, 103]
    assert meta["n_episodes"] == 4 and meta["n_steps"] == 48
    assert meta["obs_type"] == "features"
    assert meta["package_versions"] == json.loads(json.dumps(package_versions()))
    assert meta["drive_il_version"] == package_versions()["drive-il"]
    assert read_metadata(path) == meta
    # The loaded dict round-trips again unchanged (metadata is stored as-is).
    loaded2, meta2 = load_dataset(save_dataset(tmp_path / "d2", load_dataset(path)[0], meta))
    assert meta2 == meta


def test_metadata_not_serializable(tmp_path: Path, trajs: list[Trajectory]) -> None:
    with pytest.raises(DriveILError, match="JSON"):
        save_dataset(tmp_path / "d", trajs, {"policy": object()})
    assert not list(tmp_path.iterdir())


def test_package_versions() -> None:
    v = package_versions()
    for name in ("highway-env", "gymnasium", "imitation", "numpy", "torch", "drive-il"):
        assert name in v
    assert v["numpy"] == np.__version__


# --- overwrite and atomicity --------------------------------------------------------------------


def test_refuses_overwrite(saved: Path, trajs: list[Trajectory]) -> None:
    before = (saved / "data" / "main_data.hdf5").read_bytes()
    with pytest.raises(DriveILError, match="already exists.*overwrite=True"):
        save_dataset(saved, trajs[:1], {})
    assert (saved / "data" / "main_data.hdf5").read_bytes() == before
    save_dataset(saved, trajs[:1], {"v": 2}, overwrite=True)
    loaded, meta = load_dataset(saved)
    assert len(loaded) == 1 and meta["v"] == 2
    assert sorted(p.name for p in saved.parent.iterdir()) == [saved.name]  # no leftovers


def test_overwrite_refuses_non_dataset_dir(tmp_path: Path, trajs: list[Trajectory]) -> None:
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("important")
    with pytest.raises(DriveILError, match="not a dataset directory"):
        save_dataset(other, trajs, {}, overwrite=True)
    assert (other / "keep.txt").read_text() == "important"


def test_failed_write_keeps_existing_dataset(
    saved: Path, trajs: list[Trajectory], monkeypatch: pytest.MonkeyPatch
) -> None:
    before = {p.name: p.read_bytes() for p in (saved / "data").iterdir()}
    real = data_io._episode_buffer
    calls = []

    def failing(i, tr, *rest):
        calls.append(i)
        if i == 2:  # fail mid-write, after episodes 0 and 1 hit the HDF5 file
            raise RuntimeError("disk on fire")
        return real(i, tr, *rest)

    monkeypatch.setattr(data_io, "_episode_buffer", failing)
    with pytest.raises(RuntimeError, match="disk on fire"):
        save_dataset(saved, trajs, {"v": 2}, overwrite=True)
    assert calls == [0, 1, 2]
    assert {p.name: p.read_bytes() for p in (saved / "data").iterdir()} == before
    assert sorted(p.name for p in saved.parent.iterdir()) == [saved.name]  # temp dir removed
    loaded, _ = load_dataset(saved)
    assert len(loaded) == len(trajs)


def test_failed_first_write_leaves_nothing(
    tmp_path: Path, trajs: list[Trajectory], monkeypatch: pytest.MonkeyPatch
) -> None:
    def failing(i, tr, *rest):
        raise KeyboardInterrupt

    monkeypatch.setattr(data_io, "_episode_buffer", failing)
    with pytest.raises(KeyboardInterrupt):
        save_dataset(tmp_path / "new", trajs, {})
    assert not list(tmp_path.iterdir())


def test_save_validation(tmp_path: Path, trajs: list[Trajectory]) -> None:
    with pytest.raises(DriveILError, match="empty dataset"):
        save_dataset(tmp_path / "d", [], {})
    with pytest.raises(DriveILError, match="directory"):
        save_dataset(tmp_path / "d.hdf5", trajs, {})
    rng = np.random.default_rng(2)
    odd = make_traj(rng, 3, 9, obs=np.zeros((4, 7), np.float32))
    with pytest.raises(DriveILError, match="one observation space"):
        save_dataset(tmp_path / "d", [trajs[0], odd], {})
    with pytest.raises(DriveILError, match="no steps"):
        save_dataset(tmp_path / "d", [make_traj(rng, 0, 9)], {})
    assert not list(tmp_path.iterdir())


def test_trajectory_shape_errors_are_drive_il_errors() -> None:
    rng = np.random.default_rng(3)
    with pytest.raises(DriveILError, match="features shape"):
        make_traj(rng, 4, 1, features=np.zeros((4, N_FEATURES + 1)))


# --- load errors ------------------------------------------------------------------------------


def test_missing_path(tmp_path: Path) -> None:
    with pytest.raises(DriveILError, match="no dataset at .*does not exist"):
        load_dataset(tmp_path / "nope")


def test_not_a_dataset(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(DriveILError, match="not a drive-il dataset"):
        load_dataset(tmp_path / "empty")
    junk = tmp_path / "file.bin"
    junk.write_bytes(b"hello")
    with pytest.raises(DriveILError, match="not a drive-il dataset"):
        load_dataset(junk)


@pytest.mark.parametrize("damage", ["random", "truncated", "empty"])
def test_corrupt_hdf5(saved: Path, damage: str) -> None:
    main = saved / "data" / "main_data.hdf5"
    data = main.read_bytes()
    if damage == "random":
        main.write_bytes(np.random.default_rng(0).bytes(len(data)))
    elif damage == "truncated":
        main.write_bytes(data[: len(data) // 2])
    else:
        main.write_bytes(b"")
    with pytest.raises(DriveILError, match="corrupt dataset") as info:
        load_dataset(saved)
    assert "\n" not in str(info.value)


def test_corrupt_metadata(saved: Path) -> None:
    meta_file = saved / "data" / "metadata.json"
    meta_file.write_bytes(meta_file.read_bytes()[:100])
    with pytest.raises(DriveILError, match="corrupt dataset metadata"):
        load_dataset(saved)


def test_missing_episode(saved: Path) -> None:
    import h5py

    with h5py.File(saved / "data" / "main_data.hdf5", "a") as f:
        del f["episode_3"]
    with pytest.raises(DriveILError, match="corrupt dataset"):
        load_dataset(saved)


def _edit_metadata(saved: Path, edit) -> None:
    meta_file = saved / "data" / "metadata.json"
    raw = json.loads(meta_file.read_text())
    edit(raw)
    meta_file.write_text(json.dumps(raw))


def test_unsupported_version(saved: Path) -> None:
    _edit_metadata(saved, lambda raw: raw["drive_il"].update(format_version=FORMAT_VERSION + 1))
    with pytest.raises(DriveILError, match="unsupported drive-il dataset format version 2"):
        load_dataset(saved)


def test_foreign_minari_dataset(saved: Path) -> None:
    _edit_metadata(saved, lambda raw: raw.pop("drive_il"))
    with pytest.raises(DriveILError, match="Minari dataset but not a drive-il dataset"):
        load_dataset(saved)


def test_empty_dataset_on_load(saved: Path) -> None:
    _edit_metadata(saved, lambda raw: raw.update(total_episodes=0))
    with pytest.raises(DriveILError, match="empty dataset"):
        load_dataset(saved)


def test_bad_shapes_on_load(saved: Path) -> None:
    import h5py

    with h5py.File(saved / "data" / "main_data.hdf5", "a") as f:
        del f["episode_1/infos/features"]
        f["episode_1/infos/features"] = np.zeros((6, N_FEATURES + 2))
    with pytest.raises(DriveILError, match="invalid trajectory .*features shape"):
        load_dataset(saved)


# --- readable without drive-il ------------------------------------------------------------------


def test_readable_with_plain_h5py(saved: Path, trajs: list[Trajectory]) -> None:
    code = """
import json, sys, h5py
root = sys.argv[1]
meta = json.load(open(root + "/data/metadata.json"))
with h5py.File(root + "/data/main_data.hdf5", "r") as f:
    ep = f["episode_1"]
    out = {
        "n": len(f),
        "obs": list(ep["observations"].shape),
        "acts": ep["actions"][()].tolist(),
        "features": list(ep["infos/features"].shape),
        "probs": list(ep["infos/behavior_probs"].shape),
        "seed": int(ep.attrs["seed"]),
        "terminated": bool(ep.attrs["terminated"]),
        "obs_type": str(ep.attrs["obs_type"]),
        "expert": meta["drive_il"]["metadata"]["expert"],
        "drive_il_imported": "drive_il" in sys.modules,
    }
print(json.dumps(out))
"""
    res = subprocess.run(
        [sys.executable, "-c", code, str(saved)], capture_output=True, text=True, check=True
    )
    out = json.loads(res.stdout)
    tr = trajs[1]
    assert out == {
        "n": 4,
        "obs": [6, OBS_DIM],
        "acts": tr.acts.tolist(),
        "features": [6, N_FEATURES],  # T+1 rows: Minari's infos convention
        "probs": [6, N_ACTIONS],
        "seed": 101,
        "terminated": True,
        "obs_type": "features",
        "expert": "fast",
        "drive_il_imported": False,
    }


def test_readable_with_minari(saved: Path, trajs: list[Trajectory]) -> None:
    import minari

    ds = minari.MinariDataset(saved / "data")
    assert ds.total_episodes == 4 and ds.total_steps == 48
    assert ds.id == "drive-il/fast-expert-v0"
    ep = ds[2]
    tr = trajs[2]
    np.testing.assert_array_equal(ep.observations, tr.obs)
    np.testing.assert_array_equal(ep.actions, tr.acts)
    np.testing.assert_array_equal(ep.rewards, tr.rews)
    np.testing.assert_array_equal(ep.infos["features"][1:], tr.features)
    np.testing.assert_array_equal(ep.infos["behavior_probs"][1:], tr.behavior_probs)
    assert np.isnan(ep.infos["features"][0]).all()
    assert ep.terminations[-1] == tr.terminated and not ep.terminations[:-1].any()
    assert ep.truncations[-1] == tr.truncated
    assert ds.action_space.n == N_ACTIONS
    assert ds.observation_space.shape == (OBS_DIM,)
    # load_dataset also accepts the data/ directory itself.
    loaded, _ = load_dataset(saved / "data")
    assert_same(loaded[2], tr)


# --- converters ---------------------------------------------------------------------------------


def test_to_imitation(trajs: list[Trajectory]) -> None:
    from imitation.data.types import TrajectoryWithRew

    out = to_imitation(trajs)
    assert len(out) == len(trajs)
    for it, tr in zip(out, trajs):
        assert isinstance(it, TrajectoryWithRew)
        assert it.obs.dtype == np.float32 and it.obs.shape == (len(tr) + 1, OBS_DIM)
        assert it.acts.shape == (len(tr),) and np.issubdtype(it.acts.dtype, np.integer)
        assert it.rews.shape == (len(tr),) and np.issubdtype(it.rews.dtype, np.floating)
        assert it.infos is None
        assert it.terminal is tr.terminated
        np.testing.assert_array_equal(it.acts, tr.acts)
        np.testing.assert_array_equal(it.rews, tr.rews)


def test_to_imitation_casts_obs() -> None:
    rng = np.random.default_rng(4)
    tr = make_traj(rng, 3, 1, obs=rng.standard_normal((4, 5, 5)))
    (it,) = to_imitation([tr])
    assert it.obs.dtype == np.float32
    np.testing.assert_allclose(it.obs, tr.obs, rtol=1e-6)


def test_imitation_round_trip(trajs: list[Trajectory]) -> None:
    back = from_imitation(to_imitation(trajs, keep_extras=True))
    for a, b in zip(trajs, back):
        assert_same(a, b)
    with pytest.raises(DriveILError, match="keep_extras=True"):
        from_imitation(to_imitation(trajs))


def test_flatten(trajs: list[Trajectory]) -> None:
    obs, acts = flatten(trajs)
    n = sum(len(t) for t in trajs)
    assert obs.shape == (n, OBS_DIM) and obs.dtype == np.float32
    assert acts.shape == (n,)
    np.testing.assert_array_equal(obs[:1], trajs[0].obs[:1])  # length-1 episode: its reset obs
    np.testing.assert_array_equal(obs[1:6], trajs[1].obs[:5])
    np.testing.assert_array_equal(acts[1:6], trajs[1].acts)
    np.testing.assert_array_equal(obs[-12:], trajs[3].obs[:-1])
    with pytest.raises(DriveILError):
        flatten([])


@pytest.mark.parametrize(
    ("status", "expected"),
    [(" M drive_il/eval.py\n", "abc123-dirty"), ("", "abc123"), (None, "unknown")],
)
def test_git_commit_names_head_and_a_dirty_tree_once_per_process(monkeypatch, status, expected):
    calls = []

    def fake_run(argv, **kw):
        calls.append(argv[1])
        if status is None:
            raise OSError("no git")
        out = "abc123\n" if argv[1] == "rev-parse" else status
        return subprocess.CompletedProcess(argv, 0, stdout=out, stderr="")

    data_io.git_commit.cache_clear()
    monkeypatch.setattr(data_io.subprocess, "run", fake_run)
    try:
        assert data_io.git_commit() == expected
        n = len(calls)
        assert data_io.git_commit() == expected and len(calls) == n  # cached
    finally:
        data_io.git_commit.cache_clear()


def test_the_header_names_the_first_episode_without_rewards(
    tmp_path: Path, trajs: list[Trajectory]
) -> None:
    """An offline learner refuses a log without rewards from its header, before reading it; a
    prefix of rewarded episodes (``--episodes``) is accepted."""
    from drive_il.data.demos import DatasetSource

    rewarded = save_dataset(tmp_path / "ok", trajs, {})
    assert read_metadata(rewarded)["first_unrewarded_episode"] is None
    DatasetSource(rewarded).check_rewards("cql")
    holed = [*trajs[:2], dataclasses.replace(trajs[2], rews=np.full(30, np.nan)), trajs[3]]
    path = save_dataset(tmp_path / "holed", holed, {"first_unrewarded_episode": None})
    assert read_metadata(path)["first_unrewarded_episode"] == 2  # computed, never the caller's
    DatasetSource(path, episodes=2).check_rewards("cql")
    for episodes in (3, None):
        with pytest.raises(DriveILError, match="cql learns from logged rewards: episode 2"):
            DatasetSource(path, episodes=episodes).check_rewards("cql")


@pytest.mark.parametrize("terminated", [True, False])
def test_head_cuts_every_array_and_marks_the_cut_unfinished(terminated: bool) -> None:
    tr = make_traj(np.random.default_rng(3), 6, seed=int(terminated))
    cut = tr.head(2)
    assert len(cut) == 2 and cut.obs.shape[0] == 3 and cut.seed == tr.seed
    for name in ARRAYS:
        mine = getattr(cut, name)
        np.testing.assert_array_equal(mine, getattr(tr, name)[: len(mine)])
    assert not cut.terminated and not cut.truncated and not cut.dones.any()
    assert tr.head(6) is tr and tr.head(10) is tr  # no cut: the episode keeps its end
    assert tr.terminated == terminated


def test_demos_heads_cut_each_demonstration() -> None:
    from drive_il.algos.base import Demos

    rng = np.random.default_rng(4)
    demos = Demos((make_traj(rng, 5, seed=0), make_traj(rng, 2, seed=2)), expert="fast")
    cut = demos.heads(3)
    assert [len(tr) for tr in cut.trajectories] == [3, 2] and cut.steps == 5
    assert cut.expert == "fast" and demos.steps == 7
