"""Shared fixtures: seeded generator, one torch thread, expert demos cached per session."""

from __future__ import annotations

import importlib.util
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread() -> None:
    try:
        import torch
    except ImportError:  # pragma: no cover
        return
    torch.set_num_threads(1)


def _load_script(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    if name in sys.modules:
        return sys.modules[name]
    mod = importlib.util.module_from_spec(spec)
    # Registered before it runs: dataclasses look their module up in sys.modules.
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        del sys.modules[name]
        raise
    return mod


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """``probe_name`` runs over every row of ``scripts/probe_bad_input.py``'s table."""
    if "probe_name" in metafunc.fixturenames:
        names = [p.name for p in _load_script("probe_bad_input").probes()]
        metafunc.parametrize("probe_name", names)


@pytest.fixture(scope="session")
def load_script() -> Callable[[str], ModuleType]:
    """``load_script("NAME")`` imports ``scripts/NAME.py`` (the scripts are not a package)."""
    return _load_script


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def _trajectory(obs: np.ndarray, **fields: object):
    from drive_il.spaces import N_ACTIONS, N_FEATURES
    from drive_il.types import Trajectory

    t = len(obs) - 1
    defaults: dict[str, object] = {
        "acts": np.ones(t, dtype=np.int64),
        "rews": np.ones(t),
        "features": np.zeros((t, N_FEATURES)),
        "behavior_probs": np.full((t, N_ACTIONS), 1.0 / N_ACTIONS),
        "terminated": False,
        "truncated": True,
        "seed": 0,
    }
    return Trajectory(obs=np.asarray(obs, dtype=np.float32), **(defaults | fields))  # type: ignore[arg-type]


@pytest.fixture(scope="session")
def make_trajectory() -> Callable[..., object]:
    """``make_trajectory(obs, **fields)``: a Trajectory of ``len(obs) - 1`` steps, IDLE actions,
    reward 1, zero features and uniform behavior probabilities unless ``fields`` say otherwise."""
    return _trajectory


@pytest.fixture(scope="session")
def expert():
    from drive_il.experts import load_expert

    return load_expert("fast")


@pytest.fixture(scope="session")
def tiny_expert_episodes(expert):
    """Four expert episodes on the tiny preset (features observations), collected once."""
    from drive_il.data.rollout import collect

    return collect(expert, "tiny", range(100, 104))
