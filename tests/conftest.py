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


def _synthetic_grid(n: int = 3, seed: int = 0):
    """Random grid MDPs (3 speeds x 3 lanes x 10 time cells) of ``n`` states with lookahead
    rollouts: the inputs of Bayesian IRL's likelihood, without the simulator."""
    import torch

    from drive_il.algos.reward.maxent_grid import GridDemos, LookaheadDemos
    from drive_il.planners.ttc_vi import grid_transitions
    from drive_il.spaces import N_ACTIONS, N_FEATURES

    rng = np.random.default_rng(seed)
    shape = (3, 3, 10)
    s = int(np.prod(shape))
    nxt = np.broadcast_to(grid_transitions(shape).reshape(s, N_ACTIONS), (n, s, N_ACTIONS))
    t_idx = np.arange(s) % shape[2]
    done = (rng.random((n, s)) < 0.1) | (t_idx == shape[2] - 1)[None]
    k = 3
    look = LookaheadDemos(
        phi=torch.tensor(rng.standard_normal((n, N_ACTIONS, k, N_FEATURES)), dtype=torch.float32),
        steps=torch.tensor(rng.integers(1, k + 1, (n, N_ACTIONS))),
        crashed=torch.tensor(rng.random((n, N_ACTIONS)) < 0.3),
        end=torch.tensor(rng.integers(0, 9, (n, N_ACTIONS)) * shape[2] + 3),
        rep=torch.arange(N_ACTIONS).repeat(n, 1),
        radius=50.0,
    )
    return GridDemos(
        phi=torch.tensor(
            rng.standard_normal((n, *shape, N_ACTIONS, N_FEATURES)), dtype=torch.float32
        ),
        next_state=torch.tensor(np.ascontiguousarray(nxt)),
        done=torch.tensor(done),
        root=torch.tensor(rng.integers(0, 9, n) * shape[2]),
        acts=torch.tensor(rng.integers(0, N_ACTIONS, n)),
        episode=torch.zeros(n, dtype=torch.long),
        step=torch.arange(n),
        preset="tiny",
        seeds=(0,),
        lookahead=look,
    )


@pytest.fixture(scope="session")
def synthetic_grid() -> Callable[..., object]:
    """``synthetic_grid(n=3, seed=0)``: random :class:`~drive_il.algos.reward.maxent_grid.GridDemos`
    of ``n`` states (see :func:`_synthetic_grid`)."""
    return _synthetic_grid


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
