"""Saved models on disk: one ``torch.save`` dict per file, read back with
``torch.load(weights_only=True)`` (no arbitrary pickles: a crafted file cannot run code).

A checkpoint holds ``{"kind": learner name, "format": FORMAT, ...}``; :mod:`drive_il.algos.base`
writes the rest (config, summary, records, model). Writes are atomic (a temporary file in the
same folder, renamed into place), so an interrupted save never leaves half a model behind.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from drive_il.errors import DriveILError

FORMAT = 2
"""Version of the checkpoint layout; older files are refused with a one-line error."""


def plain(x: Any) -> Any:
    """Numpy scalars/arrays, tuples and paths as plain Python, so a checkpoint loads with
    ``torch.load(weights_only=True)`` (tensors pass through)."""
    import numpy as np

    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, Path):
        return str(x)
    return x


def save_checkpoint(path: str | Path, kind: str, payload: dict[str, Any]) -> Path:
    """Write ``{"kind", "format", **payload}`` to ``path`` atomically."""
    import torch

    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        torch.save({"kind": kind, "format": FORMAT, **payload}, tmp)
        tmp.replace(path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise DriveILError(f"cannot write model {path}: {e.strerror or e}") from None
    return path


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    first = text.splitlines()[0] if text else type(e).__name__
    # torch suggests "weights_only=False" for files it refuses: never advice to pass on for a
    # file of unknown origin.
    return first.split(" Re-running `torch.load` with")[0].split("weights_only")[0].rstrip(" .(")


def looks_like_checkpoint(path: Path) -> bool:
    """A cheap test before importing torch: ``torch.save`` writes a zip archive."""
    try:
        with path.open("rb") as f:
            return f.read(4) == b"PK\x03\x04"
    except OSError:
        return False


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint; one-line errors for missing, foreign, corrupt or outdated files."""
    import pickle
    import zipfile

    path = Path(path)
    if not path.is_file():
        raise DriveILError(f"model file not found: {path}")
    if not looks_like_checkpoint(path):
        raise DriveILError(f"cannot read model {path}: not a drive-il model file")
    import torch

    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, pickle.UnpicklingError, zipfile.BadZipFile, EOFError, OSError) as e:
        raise DriveILError(
            f"cannot read model {path}: not a drive-il model ({_first_line(e)})"
        ) from None
    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("kind"), str):
        raise DriveILError(f"cannot read model {path}: not a drive-il model file")
    if ckpt.get("format") != FORMAT:
        raise DriveILError(
            f"model {path} has format {ckpt.get('format')!r}, this drive-il reads format {FORMAT}: "
            "retrain it with this version"
        )
    return ckpt
