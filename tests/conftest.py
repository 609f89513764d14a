"""Shared fixtures: seeded generator, one torch thread, expert demos cached per session."""

from __future__ import annotations

import os

import numpy as np
import pytest

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread() -> None:
    try:
        import torch
    except ImportError:  # pragma: no cover
        return
    torch.set_num_threads(1)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def expert():
    from drive_il.experts import load_expert

    return load_expert("fast")


@pytest.fixture(scope="session")
def tiny_expert_episodes(expert):
    """Four expert episodes on the tiny preset (features observations), collected once."""
    from drive_il.data.rollout import collect

    return collect(expert, "tiny", range(100, 104))
