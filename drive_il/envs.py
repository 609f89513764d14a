"""Environment presets: one name -> one highway-env configuration.

Presets
-------
``tiny``  highway-fast dynamics, 3 lanes, 8 vehicles, 8 s: for tests.
``fast``  highway-fast-v0 as shipped (3 lanes, 20 vehicles, 30 s, 5 Hz simulation): the default
          for training and benchmarks.
``full``  highway-v0 as shipped (4 lanes, 50 vehicles, 40 s, 15 Hz simulation): final evaluation
          and transfer.

Observation types
-----------------
``kinematics`` highway-env Kinematics (5 vehicles x [presence, x, y, vx, vy]).
``ttc``        highway-env TimeToCollision (3 speeds x 3 relative lanes x horizon).
``features``   drive-il's hand-crafted vector, :func:`drive_il.features.observation_features`.

Rendering is always off-screen (``offscreen_rendering=True``). SDL's ``offscreen`` video driver
and ``dummy`` audio driver are the defaults (:func:`quiet_sdl`): no display or sound device is
probed, so SDL prints no "XDG_RUNTIME_DIR is invalid" or ALSA errors. ``SDL_VIDEODRIVER=dummy`` is
never set, since highway-env then draws black frames.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from drive_il.errors import DriveILError, one_of

if TYPE_CHECKING:
    import gymnasium as gym

OBS_TYPES = ("kinematics", "ttc", "features")


@dataclasses.dataclass(frozen=True)
class EnvPreset:
    """A named highway-env configuration."""

    name: str
    env_id: str
    overrides: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def config(self, obs_type: str = "features", render: bool = False) -> dict[str, Any]:
        """Full highway-env config dict for this preset and observation type."""
        cfg: dict[str, Any] = dict(self.overrides)
        if obs_type == "kinematics":
            cfg["observation"] = {"type": "Kinematics"}
        elif obs_type == "ttc":
            cfg["observation"] = {"type": "TimeToCollision", "horizon": 10}
        elif obs_type == "features":
            # The feature vector is computed from the simulator state by a wrapper; the cheapest
            # native observation underneath.
            cfg["observation"] = {"type": "TimeToCollision", "horizon": 10}
        else:
            raise DriveILError(f"unknown observation type {obs_type!r}; choose from {OBS_TYPES}")
        cfg["offscreen_rendering"] = True
        if render:
            cfg.update({"screen_width": 600, "screen_height": 150, "scaling": 5.5})
        return cfg


PRESETS: Mapping[str, EnvPreset] = MappingProxyType(
    {
        "tiny": EnvPreset(
            "tiny", "highway-fast-v0", MappingProxyType({"vehicles_count": 8, "duration": 8})
        ),
        "fast": EnvPreset("fast", "highway-fast-v0", MappingProxyType({})),
        "full": EnvPreset("full", "highway-v0", MappingProxyType({})),
    }
)


def get_preset(preset: str | EnvPreset) -> EnvPreset:
    """Look a preset up by name (an :class:`EnvPreset` passes through)."""
    if isinstance(preset, EnvPreset):
        return preset
    one_of(preset, PRESETS, "preset")
    return PRESETS[preset]


@functools.cache
def _feature_observation() -> type:
    """The wrapper class that replaces the native observation by
    :func:`drive_il.features.observation_features` (built on first use: gymnasium is imported
    only when an environment is made).

    The native TimeToCollision observation underneath takes its grid from the features' per-step
    cache (:func:`drive_il.features.share_ttc_grid`: the same values, computed once a step).
    """
    import gymnasium as gym
    import numpy as np

    from drive_il.features import observation_features, share_ttc_grid
    from drive_il.spaces import OBS_DIM

    class FeatureObservation(gym.ObservationWrapper):
        def __init__(self, env: gym.Env) -> None:
            super().__init__(env)
            self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(OBS_DIM,), dtype=np.float32)

        def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
            obs, info = self.env.reset(**kwargs)
            share_ttc_grid(self.env.unwrapped)
            return self.observation(obs), info

        def observation(self, observation: Any) -> Any:
            return observation_features(self.env.unwrapped)

    return FeatureObservation


_STEPS = [0]
"""Environment steps taken in this process (every env :func:`make_env` built)."""


def env_steps_taken() -> int:
    """Environment steps taken so far by the envs :func:`make_env` built, in this process and in
    the pool workers it ran through :func:`counted_imap` (the planner's lookahead simulates on
    copies of the road and is not counted)."""
    return _STEPS[0]


def _counted(fn: Callable[[Any], Any], job: Any) -> tuple[Any, int]:
    before = _STEPS[0]
    out = fn(job)
    return out, _STEPS[0] - before


def counted_imap(pool: Any, fn: Callable[[Any], Any], jobs: Iterable[Any]) -> Iterator[Any]:
    """``pool.imap(fn, jobs)`` (in order, one job a task) that adds the env steps each job took
    in its worker to this process's :func:`env_steps_taken`."""
    for out, steps in pool.imap(functools.partial(_counted, fn), jobs, chunksize=1):
        _STEPS[0] += steps
        yield out


@functools.cache
def _step_counter() -> type:
    """The wrapper that counts :func:`env_steps_taken` and gives each new road the exact faster
    neighbour search (:func:`~drive_il.planners.ttc_vi.use_straight_road`); built on first use,
    as :func:`_feature_observation`."""
    import gymnasium as gym

    from drive_il.planners.ttc_vi import use_straight_road

    class StepCounter(gym.Wrapper):
        def reset(self, **kwargs: Any) -> Any:
            out = self.env.reset(**kwargs)
            use_straight_road(self.env.unwrapped)  # the same steps, faster
            return out

        def step(self, action: Any) -> Any:
            _STEPS[0] += 1
            return self.env.step(action)

    return StepCounter


def quiet_sdl() -> None:
    """Default SDL to drivers that need no display or sound card (the user's settings win)."""
    import os

    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")


def make_env(
    preset: str | EnvPreset = "fast", *, obs_type: str = "features", render: bool = False
) -> gym.Env:
    """Create the environment of a preset.

    ``render=True`` gives ``render_mode="rgb_array"`` with off-screen rendering.
    """
    p = get_preset(preset)
    quiet_sdl()
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the environments)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make(
            p.env_id,
            config=p.config(obs_type, render),
            render_mode="rgb_array" if render else None,
        )
    env = _step_counter()(env)
    if obs_type == "features":
        env = _feature_observation()(env)
    env.drive_il_obs_type = obs_type  # type: ignore[attr-defined]  # labels trajectories
    env.drive_il_preset = p.name  # type: ignore[attr-defined]
    return env


def obs_shape(preset: str | EnvPreset, obs_type: str) -> tuple[int, ...]:
    """Observation shape of a preset and observation type (without stepping)."""
    env = make_env(preset, obs_type=obs_type)
    try:
        shape = env.observation_space.shape
        assert shape is not None
        return tuple(shape)
    finally:
        env.close()
