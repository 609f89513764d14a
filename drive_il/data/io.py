"""Dataset save/load in Minari's on-disk format (HDF5 backend).

A drive-il dataset is a list of :class:`drive_il.types.Trajectory` plus a metadata dict. It is
stored as a standard `Minari <https://minari.farama.org>`_ 0.5 dataset directory, so it can be read
with Minari, or with ``json`` and ``h5py`` alone, without drive-il::

    <path>/                        the directory passed to save_dataset (e.g. data/fast-expert)
      data/
        metadata.json              Minari metadata (JSON) + a "drive_il" entry, see below
        main_data.hdf5             one group per episode

``metadata.json`` holds Minari's keys (``dataset_id``, ``minari_version``, ``data_format`` =
``"hdf5"``, ``total_episodes``, ``total_steps``, ``observation_space``, ``action_space``, ...)
and ``"drive_il": {"format": "drive-il-minari", "format_version": 1, "metadata": {...}}``,
where ``metadata`` is the caller's dict (expert, preset, obs_type, seeds, package versions,
creation time, ...).

``main_data.hdf5`` has groups ``episode_0`` ... ``episode_{n-1}`` (in order), each with:

=========================  ===========  ===============================================
dataset / attribute        shape        meaning
=========================  ===========  ===============================================
``observations``           (T+1, ...)   obs, the reset observation first
``actions``                (T,)         discrete meta-actions (0..4)
``rewards``                (T,)         env rewards
``terminations``           (T,) bool    True only at the last step of a terminated episode
``truncations``            (T,) bool    True only at the last step of a truncated episode
``infos/features``         (T+1, k)     row 0 is padding (NaN), row t+1 = phi(s_t, a_t)
``infos/behavior_probs``   (T+1, 5)     row 0 is padding (NaN), row t+1 = pi_b(. | s_t)
attr ``seed``              int          reset seed: reset(seed) + actions re-simulates it
attr ``terminated``        bool         episode ended by termination (e.g. crash)
attr ``truncated``         bool         episode ended by the time limit
attr ``obs_type``          str          "features", "kinematics" or "ttc"
attr ``total_steps``, ``id``            Minari's own
=========================  ===========  ===============================================

The info rows follow Minari's convention that ``infos`` has T+1 entries (the reset info first):
per-step extras therefore sit at index t+1; drive-il drops the padding row on load. Arrays keep
their dtype, so a save/load round trip is byte-identical.

Optional extras (``save_dataset(..., extras=...)``, read back by :func:`load_extras`): per-step
arrays ``infos/NAME`` of shape (T+1, ...) with the same padding row, and per-episode scalar
attributes. Logs of several behavior policies (:mod:`drive_il.ope.loggers`) store there every
logger's action distribution at every step (``infos/logger_probs`` (T+1, L, 5)), the
equivalence classes of the actions (``infos/action_classes`` (T+1, 5)) and the logger that
drove the episode (attr ``logger``). A dataset without extras reads as before, and readers
that know nothing of extras (Minari, an older drive-il) read a dataset with them unchanged.

Reading without drive-il::

    import minari
    ds = minari.MinariDataset("data/fast-expert/data")
    ep = ds[0]   # ep.observations, ep.actions, ep.infos["features"][1:], ...

    import h5py, json
    meta = json.load(open("data/fast-expert/data/metadata.json"))["drive_il"]["metadata"]
    with h5py.File("data/fast-expert/data/main_data.hdf5") as f:
        obs = f["episode_0/observations"][()]

Copying ``<path>`` to ``$MINARI_DATASETS_PATH/<dataset_id>`` (default ``~/.minari/datasets``)
makes it loadable with ``minari.load_dataset(dataset_id)``.

Writes are atomic: the dataset is built in a temporary directory next to ``<path>`` and renamed
into place, so a crash never leaves a half-written dataset at ``<path>``; an existing dataset is
only replaced with ``overwrite=True``, and is kept if the write fails.
"""

from __future__ import annotations

import datetime
import functools
import importlib.metadata
import json
import os
import platform
import re
import shutil
import subprocess
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from drive_il.errors import DriveILError
from drive_il.spaces import N_ACTIONS
from drive_il.types import Trajectory

FORMAT_NAME = "drive-il-minari"
FORMAT_VERSION = 1
"""Version of the layout above; bumped on any incompatible change."""

DATA_DIR = "data"
METADATA_FILE = "metadata.json"
MAIN_FILE = "main_data.hdf5"
EXTRA_INFOS = ("features", "behavior_probs")
_EPISODE_ATTRS = ("id", "seed", "total_steps", "terminated", "truncated", "obs_type")
"""Attributes every episode group has (Minari's and drive-il's own); extras may not reuse them."""

_PROVENANCE_PACKAGES = (
    "drive-il",
    "highway-env",
    "gymnasium",
    "imitation",
    "stable-baselines3",
    "numpy",
    "torch",
    "minari",
    "h5py",
)


def package_versions() -> dict[str, str | None]:
    """Installed versions of the packages that shape the data (None when not installed)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in _PROVENANCE_PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions


@functools.cache
def git_commit() -> str:
    """HEAD of the repository this package is checked out from, with ``-dirty`` when tracked
    files differ from it ('unknown' outside a checkout or without git): the provenance line of
    every benchmark report and manifest. Cached: the first call of a process answers for all of
    it, and :func:`drive_il.cli.exit_code` makes that call before a command or script runs, so a
    report names the code it was started with even when HEAD moves during a long run."""
    here = Path(__file__).resolve().parent

    def git(*argv: str) -> subprocess.CompletedProcess[str] | None:
        try:
            return subprocess.run(
                ["git", *argv], capture_output=True, text=True, timeout=10, cwd=here
            )
        except (OSError, subprocess.SubprocessError):
            return None

    head = git("rev-parse", "HEAD")
    if head is None or head.returncode != 0 or not head.stdout.strip():
        return "unknown"
    status = git("status", "--porcelain", "--untracked-files=no")
    dirty = status is not None and status.returncode == 0 and bool(status.stdout.strip())
    return head.stdout.strip() + ("-dirty" if dirty else "")


# ---------------------------------------------------------------------------------------------
# saving


def save_dataset(
    path: str | os.PathLike[str],
    trajectories: Sequence[Trajectory],
    metadata: dict[str, Any] | None = None,
    *,
    overwrite: bool = False,
    dataset_id: str | None = None,
    extras: Sequence[Mapping[str, Any]] | None = None,
) -> Path:
    """Write ``trajectories`` and ``metadata`` as a Minari dataset directory at ``path``.

    ``metadata`` must be JSON-serializable (numpy scalars/arrays, tuples, sets and paths are
    converted); drive-il adds, unless given, ``created`` (UTC ISO time), ``drive_il_version``,
    ``package_versions``, ``n_episodes``, ``n_steps``, ``seeds`` and ``obs_type`` (when all
    episodes share one). ``dataset_id`` (Minari's name, default ``drive-il/<dir name>-v0``)
    matters only for ``minari.load_dataset``. ``extras``, one mapping per trajectory (all with
    the same names), adds per-step arrays (an array whose first axis has the episode's T rows:
    ``infos/NAME``) and per-episode scalars (an int, float, bool or str: an attribute of the
    episode group); see the module docstring and :func:`load_extras`. Returns the dataset
    directory.
    """
    path = Path(path)
    if path.suffix.lower() in (".hdf5", ".h5"):
        raise DriveILError(
            f"{path}: a dataset is a directory (Minari format); pass e.g. {path.with_suffix('')}"
        )
    trajs = list(trajectories)
    _check_trajectories(trajs)
    more = _checked_extras(trajs, extras)
    meta = _complete_metadata(trajs, dict(metadata or {}))
    meta = _to_json_compatible(meta)
    if dataset_id is None:
        dataset_id = _default_dataset_id(path)
    _check_target(path, overwrite)

    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    # Absolute: Minari 0.5.3's get_size() breaks on relative data paths.
    prefix = f".{path.name}.tmp-{os.getpid()}-"
    tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=path.parent)).resolve()
    tmp.chmod(0o777 & ~_umask())  # mkdtemp makes it 0700; give it a normal directory's mode
    try:
        _write_minari(tmp, trajs, meta, dataset_id, more)
        _publish(tmp, path, overwrite)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Clean up after a killed writer of ``path`` (its process is gone): its unfinished copy
    ``.NAME.tmp-PID-*`` is removed; the previous dataset it had moved aside,
    ``.NAME.old-PID-*``, is put back if ``path`` is missing (killed between the two renames),
    else removed. Returns the folders removed or restored."""
    done = []
    for kind in ("tmp", "old"):
        for p in sorted(path.parent.glob(f".{path.name}.{kind}-*")):
            pid_text = p.name[len(f".{path.name}.{kind}-") :].split("-", 1)[0]
            if not p.is_dir() or (pid_text.isdigit() and _alive(int(pid_text))):
                continue
            if kind == "old" and not path.exists():
                os.rename(p, path)
            else:
                shutil.rmtree(p, ignore_errors=True)
            done.append(p)
    return done


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _check_trajectories(trajs: list[Trajectory]) -> None:
    if not trajs:
        raise DriveILError("cannot save an empty dataset (no trajectories)")
    first = trajs[0]
    for i, tr in enumerate(trajs):
        if not isinstance(tr, Trajectory):
            raise DriveILError(f"trajectory {i} is a {type(tr).__name__}, not a Trajectory")
        if len(tr) == 0:
            raise DriveILError(f"trajectory {i} (seed {tr.seed}) has no steps; cannot save it")
        if tr.obs.shape[1:] != first.obs.shape[1:] or tr.obs.dtype != first.obs.dtype:
            raise DriveILError(
                f"trajectory {i} has observations {tr.obs.shape[1:]} {tr.obs.dtype}, trajectory "
                f"0 has {first.obs.shape[1:]} {first.obs.dtype}: one dataset, one observation space"
            )
    dtype = first.obs.dtype
    if dtype == np.uint8:
        # Minari's HDF5 writer JPEG-encodes uint8 arrays (lossy); drive-il obs are float32.
        raise DriveILError("uint8 observations are not supported (Minari stores them as JPEG)")
    if not (np.issubdtype(dtype, np.floating) or np.issubdtype(dtype, np.integer)):
        raise DriveILError(f"unsupported observation dtype {dtype}")


def _checked_extras(
    trajs: list[Trajectory], extras: Sequence[Mapping[str, Any]] | None
) -> list[tuple[dict[str, np.ndarray], dict[str, Any]]]:
    """Per trajectory, (per-step arrays, per-episode scalars) of ``extras``, checked: one
    mapping per trajectory, the same names in each, no reserved name, arrays with T rows."""
    if extras is None:
        return [({}, {}) for _ in trajs]
    extras = list(extras)
    if len(extras) != len(trajs):
        raise DriveILError(f"extras for {len(extras)} episodes, but {len(trajs)} trajectories")
    names = sorted(extras[0]) if extras else []
    out = []
    for i, (tr, ex) in enumerate(zip(trajs, extras)):
        if sorted(ex) != names:
            raise DriveILError(f"extras of episode {i} are {sorted(ex)}, of episode 0 {names}")
        steps: dict[str, np.ndarray] = {}
        scalars: dict[str, Any] = {}
        for name, value in ex.items():
            if name in EXTRA_INFOS or name in _EPISODE_ATTRS or not name.isidentifier():
                raise DriveILError(f"extra {name!r}: reserved or not a plain name")
            if isinstance(value, str | bool | int | float | np.generic):
                scalars[name] = value.item() if isinstance(value, np.generic) else value
                continue
            arr = np.asarray(value)
            if arr.ndim == 0 or arr.shape[0] != len(tr) or arr.dtype.kind not in "biuf":
                raise DriveILError(
                    f"extra {name!r} of episode {i}: need a numeric array with {len(tr)} rows "
                    f"(one a step) or a scalar, got {arr.dtype} {arr.shape}"
                )
            steps[name] = arr
        out.append((steps, scalars))
    return out


def _complete_metadata(trajs: list[Trajectory], meta: dict[str, Any]) -> dict[str, Any]:
    versions = package_versions()
    meta.setdefault("created", datetime.datetime.now(datetime.UTC).isoformat())
    meta.setdefault("drive_il_version", versions["drive-il"])
    meta.setdefault("package_versions", versions)
    meta.setdefault("n_episodes", len(trajs))
    meta.setdefault("n_steps", sum(len(t) for t in trajs))
    meta.setdefault("seeds", [int(t.seed) for t in trajs])
    obs_types = {t.obs_type for t in trajs}
    if len(obs_types) == 1:
        meta.setdefault("obs_type", obs_types.pop())
    # A fact of these episodes (never the caller's): lets an offline learner refuse a log
    # without rewards from its header, before the episodes are read.
    meta["first_unrewarded_episode"] = next(
        (i for i, t in enumerate(trajs) if not np.isfinite(np.asarray(t.rews)).all()), None
    )
    return meta


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj, key=repr)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serializable")


def _to_json_compatible(meta: dict[str, Any]) -> dict[str, Any]:
    try:
        text = json.dumps(meta, default=_json_default, allow_nan=True)
    except (TypeError, ValueError) as e:
        raise DriveILError(f"dataset metadata is not JSON-serializable: {e}") from None
    return json.loads(text)


def _default_dataset_id(path: Path) -> str:
    name = re.sub(r"[^A-Za-z0-9_.-]+", "-", path.resolve().name).strip("-.") or "dataset"
    name = re.sub(r"-v\d+$", "", name)
    return f"drive-il/{name}-v0"


def _is_dataset_dir(path: Path) -> bool:
    return (path / DATA_DIR / METADATA_FILE).is_file()


def _check_target(path: Path, overwrite: bool) -> None:
    if not path.exists() and not path.is_symlink():
        return
    if not overwrite:
        raise DriveILError(f"{path} already exists; pass overwrite=True to replace it")
    if not path.is_dir() or not _is_dataset_dir(path):
        raise DriveILError(f"{path} exists and is not a dataset directory; refusing to replace it")


def _space_bounds(dtype: np.dtype) -> tuple[float, float]:
    if np.issubdtype(dtype, np.floating):
        return -np.inf, np.inf
    info = np.iinfo(dtype)
    return info.min, info.max


def _episode_buffer(i: int, tr: Trajectory, steps: dict[str, np.ndarray]) -> Any:
    from minari.data_collector import EpisodeBuffer

    t = len(tr)
    terminations = np.zeros(t, dtype=bool)
    truncations = np.zeros(t, dtype=bool)
    terminations[-1] = tr.terminated
    truncations[-1] = tr.truncated
    infos = {key: _pad_first(getattr(tr, key)) for key in EXTRA_INFOS}
    infos.update({key: _pad_first(a) for key, a in steps.items()})
    return EpisodeBuffer(
        id=i,
        seed=int(tr.seed),
        observations=tr.obs,
        actions=tr.acts,
        rewards=tr.rews,
        terminations=terminations,
        truncations=truncations,
        infos=infos,
    )


def _pad_first(a: np.ndarray) -> np.ndarray:
    """Prepend the reset-info padding row (NaN for floats, 0 otherwise)."""
    pad = np.full((1, *a.shape[1:]), np.nan if np.issubdtype(a.dtype, np.floating) else 0)
    return np.concatenate([pad.astype(a.dtype), a])


def _write_minari(
    root: Path,
    trajs: list[Trajectory],
    meta: dict[str, Any],
    dsid: str,
    extras: list[tuple[dict[str, np.ndarray], dict[str, Any]]],
) -> None:
    import gymnasium as gym
    import minari
    from minari.dataset.minari_storage import MinariStorage

    first = trajs[0]
    low, high = _space_bounds(first.obs.dtype)
    observation_space = gym.spaces.Box(
        low, high, shape=first.obs.shape[1:], dtype=first.obs.dtype.type
    )
    action_space = gym.spaces.Discrete(N_ACTIONS)
    data_path = root / DATA_DIR
    storage = MinariStorage.new(
        data_path,
        observation_space=observation_space,
        action_space=action_space,
        data_format="hdf5",
    )
    versions = meta.get("package_versions") or {}
    requirements = [
        f"{name}=={versions[name]}"
        for name in ("highway-env", "gymnasium")
        if isinstance(versions, dict) and versions.get(name)
    ]
    expert = meta.get("expert")
    storage.update_metadata(
        {
            "dataset_id": dsid,
            "minari_version": minari.__version__,
            "algorithm_name": str(expert) if expert is not None else "drive-il",
            "description": str(meta.get("description", "drive-il driving demonstrations")),
            "requirements": requirements,
            "drive_il": {
                "format": FORMAT_NAME,
                "format_version": FORMAT_VERSION,
                "metadata": meta,
            },
        }
    )

    def buffers() -> Iterator[Any]:
        for i, (tr, (steps, _)) in enumerate(zip(trajs, extras)):
            yield _episode_buffer(i, tr, steps)

    storage.update_episodes(buffers())
    storage.update_episode_metadata(
        [
            {
                "terminated": bool(tr.terminated),
                "truncated": bool(tr.truncated),
                "obs_type": tr.obs_type,
                **scalars,
            }
            for tr, (_, scalars) in zip(trajs, extras)
        ]
    )
    for name in (METADATA_FILE, MAIN_FILE):
        with open(data_path / name, "rb") as f:
            os.fsync(f.fileno())


def _publish(tmp: Path, path: Path, overwrite: bool) -> None:
    """Rename the finished temporary dataset to ``path`` (replacing an old one if allowed)."""
    if not path.exists():
        try:
            os.rename(tmp, path)
        except OSError as e:
            raise DriveILError(f"cannot write dataset to {path}: {e}") from None
        return
    _check_target(path, overwrite)
    backup = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-{os.getpid()}-", dir=path.parent))
    backup.rmdir()
    os.rename(path, backup)
    try:
        os.rename(tmp, path)
    except BaseException:
        os.rename(backup, path)
        raise
    shutil.rmtree(backup, ignore_errors=True)


# ---------------------------------------------------------------------------------------------
# loading


def _data_dir(path: Path) -> Path:
    if not path.exists():
        raise DriveILError(f"no dataset at {path} (path does not exist)")
    if path.is_dir() and (path / METADATA_FILE).is_file():
        return path
    if path.is_dir() and (path / DATA_DIR / METADATA_FILE).is_file():
        return path / DATA_DIR
    raise DriveILError(
        f"{path} is not a drive-il dataset (expected a Minari dataset directory with "
        f"{DATA_DIR}/{METADATA_FILE})"
    )


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def read_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The metadata dict of a saved dataset, without reading the episodes."""
    return _read_header(_data_dir(Path(path)), Path(path))[0]


def _read_header(data_dir: Path, path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(drive-il metadata, Minari metadata) of a dataset, checking format and version."""
    try:
        with open(data_dir / METADATA_FILE, encoding="utf-8") as f:
            raw = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DriveILError(f"{path}: corrupt dataset metadata ({_one_line(e)})") from None
    if not isinstance(raw, dict):
        raise DriveILError(f"{path}: corrupt dataset metadata (not a JSON object)")
    block = raw.get("drive_il")
    if not isinstance(block, dict) or block.get("format") != FORMAT_NAME:
        raise DriveILError(f"{path} is a Minari dataset but not a drive-il dataset")
    version = block.get("format_version")
    if version != FORMAT_VERSION:
        raise DriveILError(
            f"{path}: unsupported drive-il dataset format version {version!r} "
            f"(this drive-il reads version {FORMAT_VERSION})"
        )
    if raw.get("data_format") != "hdf5":
        raise DriveILError(f"{path}: unsupported Minari data format {raw.get('data_format')!r}")
    meta = block.get("metadata")
    if not isinstance(meta, dict):
        raise DriveILError(f"{path}: corrupt dataset metadata (drive_il.metadata missing)")
    return meta, raw


def dataset_header(path: str | os.PathLike[str]) -> tuple[dict[str, Any], int]:
    """(metadata, number of episodes) of a saved dataset, checked, without reading episodes."""
    path = Path(path)
    data_dir = _data_dir(path)
    meta, raw = _read_header(data_dir, path)
    if not (data_dir / MAIN_FILE).is_file():
        raise DriveILError(f"{path}: corrupt dataset ({DATA_DIR}/{MAIN_FILE} is missing)")
    n = raw.get("total_episodes")
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        raise DriveILError(f"{path}: corrupt dataset metadata (total_episodes={n!r})")
    if n == 0:
        raise DriveILError(f"{path}: empty dataset (0 episodes)")
    return meta, n


def load_dataset(path: str | os.PathLike[str]) -> tuple[list[Trajectory], dict[str, Any]]:
    """Read a dataset written by :func:`save_dataset`: ``(trajectories, metadata)``.

    ``path`` is the dataset directory (or its ``data/`` subdirectory). Raises
    :class:`~drive_il.envs.DriveILError` on a missing, foreign, corrupt, empty or
    newer-format dataset.
    """
    import h5py

    path = Path(path)
    data_dir = _data_dir(path)
    meta, raw = _read_header(data_dir, path)
    main = data_dir / MAIN_FILE
    if not main.is_file():
        raise DriveILError(f"{path}: corrupt dataset ({DATA_DIR}/{MAIN_FILE} is missing)")
    n = raw.get("total_episodes")
    if not isinstance(n, int) or n < 0:
        raise DriveILError(f"{path}: corrupt dataset metadata (total_episodes={n!r})")
    if n == 0:
        raise DriveILError(f"{path}: empty dataset (0 episodes)")
    trajs: list[Trajectory] = []
    try:
        with h5py.File(main, "r") as f:
            if len(f.keys()) != n:
                raise DriveILError(
                    f"{path}: corrupt dataset ({len(f.keys())} episodes in {MAIN_FILE}, "
                    f"{n} in {METADATA_FILE})"
                )
            for i in range(n):
                trajs.append(_read_episode(f[f"episode_{i}"]))
    except DriveILError:
        raise
    except (OSError, KeyError, ValueError, TypeError, IndexError) as e:
        raise DriveILError(f"{path}: corrupt dataset ({_one_line(e)})") from None
    return trajs, meta


def load_extras(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The extras of a saved dataset (see :func:`save_dataset`), one dict per episode: per-step
    arrays (padding row dropped) and per-episode scalars by name; empty dicts for a dataset
    saved without extras. Raises :class:`~drive_il.errors.DriveILError` like
    :func:`load_dataset`."""
    import h5py

    path = Path(path)
    _, n = dataset_header(path)
    out: list[dict[str, Any]] = []
    try:
        with h5py.File(_data_dir(path) / MAIN_FILE, "r") as f:
            for i in range(n):
                group = f[f"episode_{i}"]
                ex: dict[str, Any] = {
                    key: group[f"infos/{key}"][()][1:]
                    for key in group["infos"]
                    if key not in EXTRA_INFOS
                }
                for key, value in group.attrs.items():
                    if key not in _EPISODE_ATTRS:
                        ex[key] = value.decode() if isinstance(value, bytes) else _plain(value)
                out.append(ex)
    except (OSError, KeyError, ValueError, TypeError, IndexError) as e:
        raise DriveILError(f"{path}: corrupt dataset ({_one_line(e)})") from None
    return out


def _plain(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def _read_episode(group: Any) -> Trajectory:
    attrs = group.attrs
    extras = {key: group[f"infos/{key}"][()][1:] for key in EXTRA_INFOS}
    obs_type = attrs["obs_type"]
    if isinstance(obs_type, bytes):
        obs_type = obs_type.decode()
    return Trajectory(
        obs=group["observations"][()],
        acts=group["actions"][()],
        rews=group["rewards"][()],
        features=extras["features"],
        behavior_probs=extras["behavior_probs"],
        terminated=bool(attrs["terminated"]),
        truncated=bool(attrs["truncated"]),
        seed=int(attrs["seed"]),
        obs_type=str(obs_type),
    )


__all__ = [
    "FORMAT_VERSION",
    "load_dataset",
    "load_extras",
    "package_versions",
    "read_metadata",
    "save_dataset",
]
