"""Resolve a POLICY argument to a :class:`~drive_il.types.Policy`.

Forms: ``random``; ``expert:NAME`` (greedy) or ``expert:NAME@T`` (softmax with temperature T);
the path of a saved model; ``greedy:POLICY``, any of these acting with its most likely action
(e.g. a stochastic imitation peer evaluated as a deterministic policy). A saved model is a
``torch.save`` dict loaded with ``weights_only=True`` (no arbitrary pickles) holding at least
``{"kind": str, "format": 1}``; ``kind`` selects the loader in :data:`MODEL_LOADERS`.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from drive_il.errors import DriveILError
from drive_il.types import Policy, ProbsPolicy, RandomPolicy

MODEL_FORMAT = 1
MODEL_LOADERS: dict[str, str] = {
    "bc": "drive_il.algos.bc:policy_from_checkpoint",
    "dagger": "drive_il.algos.bc:policy_from_checkpoint",
    "imitation-bc": "drive_il.algos.bc:policy_from_checkpoint",
    "imitation-dagger": "drive_il.algos.bc:policy_from_checkpoint",
    "imitation-gail": "drive_il.algos.bc:policy_from_checkpoint",
    "apprenticeship": "drive_il.algos.apprenticeship:policy_from_checkpoint",
    "maxent": "drive_il.algos.maxent_irl:policy_from_checkpoint",
}


class Greedy(ProbsPolicy):
    """``policy`` acting with its most likely action: a deterministic policy whose
    distribution is the one-hot of ``policy``'s argmax (ties to IDLE, as the greedy planner
    breaks them)."""

    def __init__(self, policy: Policy, name: str | None = None) -> None:
        self.policy = policy
        self.name = name or policy.name
        if hasattr(policy, "obs_type"):  # off-policy evaluation reads it as "decides from obs"
            self.obs_type = policy.obs_type

    def action_probs(self, obs: Any, env: Any) -> Any:
        from drive_il.planners.ttc_vi import q_to_probs

        return q_to_probs(self.policy.action_probs(obs, env), 0.0)

    def batch_probs(self, obs: Any) -> Any:
        """One-hot rows for a batch of observations (observation-only policies)."""
        from drive_il.planners.ttc_vi import q_to_probs

        inner = getattr(self.policy, "batch_probs", None)
        if inner is None:
            raise DriveILError(f"policy {self.name} needs the simulator, not only observations")
        return q_to_probs(inner(obs), 0.0)


def observation_probs(policy: Policy, obs: Any) -> Any:
    """(N, N_ACTIONS) float64 distributions of an observation-only policy on a batch of
    observations: its ``batch_probs`` when it has one, else ``action_probs`` row by row."""
    import numpy as np

    batch = getattr(policy, "batch_probs", None)
    if batch is not None:
        return np.asarray(batch(obs), dtype=np.float64)
    return np.stack([np.asarray(policy.action_probs(o, None), dtype=np.float64) for o in obs])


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
    """Write a model checkpoint atomically (temp file, then rename)."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save({"kind": kind, "format": MODEL_FORMAT, **payload}, tmp)
    tmp.replace(path)
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint with ``weights_only=True``; one-line errors for missing/corrupt files."""
    import pickle
    import zipfile

    import torch

    path = Path(path)
    if not path.is_file():
        raise DriveILError(f"model file not found: {path}")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, pickle.UnpicklingError, zipfile.BadZipFile, EOFError, OSError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise DriveILError(
            f"cannot read model {path}: not a drive-il checkpoint ({first})"
        ) from None
    if not isinstance(ckpt, dict) or "kind" not in ckpt:
        raise DriveILError(f"cannot read model {path}: not a drive-il checkpoint")
    if ckpt.get("format") != MODEL_FORMAT:
        raise DriveILError(f"model {path}: unsupported format {ckpt.get('format')!r}")
    return ckpt


def load_policy(spec: str) -> Policy:
    """A policy from its command-line spec (see the module docstring)."""
    if spec == "random":
        return RandomPolicy()
    if spec.startswith("greedy:"):
        return Greedy(load_policy(spec[len("greedy:") :]), name=spec)
    if spec.startswith("expert:"):
        from drive_il.experts import load_expert

        name, _, temp = spec[len("expert:") :].partition("@")
        try:
            t = float(temp) if temp else 0.0
        except ValueError:
            raise DriveILError(f"bad temperature in policy {spec!r}") from None
        return load_expert(name, temperature=t)
    path = Path(spec)
    if not path.exists():
        raise DriveILError(
            f"unknown policy {spec!r}: use 'random', 'expert:NAME[@T]', a saved model path "
            "or 'greedy:' before one of them"
        )
    ckpt = load_checkpoint(path)
    kind = ckpt["kind"]
    if kind not in MODEL_LOADERS:
        raise DriveILError(f"model {path}: unknown kind {kind!r}")
    module, _, fn = MODEL_LOADERS[kind].partition(":")
    try:
        loader = getattr(importlib.import_module(module), fn)
    except (ImportError, AttributeError):
        raise DriveILError(f"model {path}: no loader for kind {kind!r} in this version") from None
    return loader(ckpt, name=path.stem)
