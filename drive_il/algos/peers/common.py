"""What the imitation library's learners share here: the SB3 policy they train, as a drive-il
:class:`~drive_il.types.Policy` (:class:`ImitationPolicy`), imitation's BC trainer built on it,
a logger that writes nothing, the vectorized envs, the SB3 PPO generator
(:func:`generator_venv`, :func:`ppo_learner`, :func:`seeded_globals`; imitation's GAIL and AIRL
and our own GAIL and AIRL with ``generator="ppo"`` build it here), and helpers (torch; imported
when a peer trains or a peer's model loads; imitation and stable-baselines3 only inside
functions).

An :class:`ImitationPolicy`'s ``action_probs`` come from the SB3 ``ActorCriticPolicy``'s own
distribution, ``policy.get_distribution(obs).distribution.probs``; observations are flattened
in C order, as for our behavioral cloning. Its saved model holds the SB3 policy's state dict
plus its architecture; :func:`policy_from_model` rebuilds the SB3 policy.

Determinism: imitation shuffles minibatches and SB3 samples learner actions with torch's global
generator, and SB3 seeds numpy's and Python's global generators too (PPO draws its minibatches
from numpy's); the learners therefore train inside ``torch.random.fork_rng`` seeded by the
caller (:func:`seeded_globals` for the PPO generator, which also restores numpy's and Python's
state), which leaves the caller's torch state untouched.
"""

from __future__ import annotations

import contextlib
import dataclasses
import warnings
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from drive_il.algos.cloning.arrays import flat_inputs
from drive_il.checkpoints import plain
from drive_il.errors import DriveILError
from drive_il.spaces import N_ACTIONS
from drive_il.types import ProbsPolicy, Trajectory

if TYPE_CHECKING:
    from drive_il.algos.base import Demos, Result
    from drive_il.algos.peers.config import ImitationBCConfig

ARCH_FAMILY = "sb3-actor-critic"
ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh}


# -- the SB3 policy as a drive-il policy ---------------------------------------------------------
def box(input_dim: int) -> Any:
    """A flat float32 observation space of ``input_dim`` entries."""
    import gymnasium as gym

    return gym.spaces.Box(-np.inf, np.inf, shape=(input_dim,), dtype=np.float32)


def build_sb3_policy(observation_space: Any, hidden_sizes: Sequence[int], activation: str) -> Any:
    """An SB3 ``ActorCriticPolicy`` over a flat Box (uses torch's global RNG for its init)."""
    import gymnasium as gym
    from stable_baselines3.common.policies import ActorCriticPolicy

    return ActorCriticPolicy(
        observation_space=observation_space,
        action_space=gym.spaces.Discrete(N_ACTIONS),
        # imitation's BC builds its own optimizer; this one is never used.
        lr_schedule=lambda _: 0.0,
        net_arch=[int(h) for h in hidden_sizes],
        activation_fn=ACTIVATIONS[activation],
    )


class ImitationPolicy(ProbsPolicy):
    """A trained SB3 policy as a drive-il policy; ``env`` is ignored."""

    def __init__(
        self,
        sb3_policy: Any,
        *,
        obs_type: str,
        obs_shape: tuple[int, ...],
        hidden_sizes: Sequence[int],
        activation: str,
        name: str = "imitation-bc",
        config: dict[str, Any] | None = None,
        history: dict[str, Any] | None = None,
    ) -> None:
        self.sb3_policy = sb3_policy
        self.obs_type = obs_type
        self.obs_shape = tuple(int(s) for s in obs_shape)
        self.input_dim = int(np.prod(self.obs_shape))
        self.hidden_sizes = [int(h) for h in hidden_sizes]
        self.activation = activation
        self.name = name
        self.config = config or {}
        self.history = history or {}

    @classmethod
    def snapshot(cls, sb3_policy: Any, **kw: Any) -> ImitationPolicy:
        """A copy of the current weights (the trainer keeps updating ``sb3_policy``); the copy's
        throw-away initialization leaves torch's global generator untouched."""
        with torch.random.fork_rng(devices=[]):
            fresh = build_sb3_policy(
                box(int(np.prod(kw["obs_shape"]))), kw["hidden_sizes"], kw["activation"]
            )
        fresh.load_state_dict(sb3_policy.state_dict())
        fresh.set_training_mode(False)
        return cls(fresh, **kw)

    def batch_probs(self, obs: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(flat_inputs(self, obs, batched=True))
        with torch.inference_mode():
            p = self.sb3_policy.get_distribution(x).distribution.probs.double().numpy()
        return p / p.sum(axis=1, keepdims=True)

    def action_probs(self, obs: np.ndarray, env: Any = None) -> np.ndarray:
        x = torch.from_numpy(flat_inputs(self, obs, batched=False))
        with torch.inference_mode():
            p = self.sb3_policy.get_distribution(x).distribution.probs[0].double().numpy()
        return p / p.sum()

    def arch(self) -> dict[str, Any]:
        return {
            "family": ARCH_FAMILY,
            "input_dim": self.input_dim,
            "obs_shape": list(self.obs_shape),
            "hidden_sizes": list(self.hidden_sizes),
            "activation": self.activation,
            "n_actions": N_ACTIONS,
        }

    def payload(self) -> dict[str, Any]:
        """What :func:`policy_from_model` rebuilds the policy from (tensors and plain data)."""
        state = self.sb3_policy.state_dict()
        return {
            "obs_type": self.obs_type,
            "arch": self.arch(),
            "config": plain(self.config),
            "state_dict": {k: v.detach().clone() for k, v in state.items()},
            "history": plain(self.history),
        }

    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["sb3_policy"] = {k: v.numpy().copy() for k, v in self.sb3_policy.state_dict().items()}
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        state = d.pop("sb3_policy")
        self.__dict__.update(d)
        pol = build_sb3_policy(box(self.input_dim), self.hidden_sizes, self.activation)
        pol.load_state_dict({k: torch.from_numpy(v) for k, v in state.items()})
        pol.set_training_mode(False)
        self.sb3_policy = pol


def policy_from_model(model: dict[str, Any], name: str) -> ImitationPolicy:
    """Rebuild an :class:`ImitationPolicy` from :meth:`ImitationPolicy.payload`."""
    arch = model["arch"]
    if arch.get("family") != ARCH_FAMILY:
        raise DriveILError(f"not an SB3 actor-critic policy (architecture {arch.get('family')!r})")
    if arch["activation"] not in ACTIVATIONS:
        raise DriveILError(f"unknown activation {arch['activation']!r}")
    pol = build_sb3_policy(box(int(arch["input_dim"])), arch["hidden_sizes"], arch["activation"])
    pol.load_state_dict(model["state_dict"])
    pol.set_training_mode(False)
    return ImitationPolicy(
        pol,
        obs_type=str(model["obs_type"]),
        obs_shape=tuple(arch["obs_shape"]),
        hidden_sizes=arch["hidden_sizes"],
        activation=str(arch["activation"]),
        name=name,
        config=model.get("config") or {},
        history=model.get("history") or {},
    )


def keep_round(every: int, index: int, rounds: int) -> bool:
    """Whether round ``index`` (0-based) of ``rounds`` is kept with ``ppo_snapshot_every=every``:
    every ``every``-th round and the last (none when ``every`` is 0)."""
    return bool(every) and ((index + 1) % every == 0 or index + 1 == rounds)


def round_snapshot(sb3_policy: Any, iteration: int, env_steps: int) -> dict[str, Any]:
    """A copy of an SB3 actor-critic's weights after a generator round, as the PPO-generator
    models keep them (``round_policies``, for the score against environment steps; ours and the
    imitation peers')."""
    state = sb3_policy.state_dict()
    return {
        "iteration": int(iteration),
        "env_steps": int(env_steps),
        "state_dict": {k: v.detach().clone() for k, v in state.items()},
    }


def round_policy(model: dict[str, Any], index: int, name: str) -> ImitationPolicy:
    """The ``index``-th kept round's actor of a PPO-generator model (:func:`round_snapshot`;
    ``ppo_snapshot_every``), as a policy: the final policy's architecture with that round's
    weights."""
    snap = model["round_policies"][index]
    return policy_from_model({**model, "state_dict": snap["state_dict"]}, name)


# -- imitation's pieces --------------------------------------------------------------------------
def quiet_logger(folder: str | None = None) -> Any:
    """An imitation logger that writes nothing (imitation's default prints to stdout and
    writes log files to a temporary folder). GAIL's per-phase loggers need a ``folder`` (they
    create empty subfolders in it)."""
    from imitation.util.logger import HierarchicalLogger
    from stable_baselines3.common.logger import Logger

    return HierarchicalLogger(Logger(folder=folder, output_formats=[]), format_strs=[])


@contextlib.contextmanager
def quiet() -> Iterator[None]:
    """Silence imitation's chatter: the HuggingFace ``datasets`` progress bars its demo files are
    written with, and its float(tensor) warning; restored afterwards."""
    import datasets

    was_disabled = datasets.is_progress_bar_enabled() is False
    datasets.disable_progress_bars()
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Converting a tensor with requires_grad")
            yield
    finally:
        if not was_disabled:
            datasets.enable_progress_bars()


def make_bc(cfg: ImitationBCConfig, observation_space: Any, n_samples: int, seed: int) -> Any:
    """imitation's BC with our SB3 policy (call under a seeded ``fork_rng``)."""
    import gymnasium as gym
    from imitation.algorithms import bc as imitation_bc

    policy = build_sb3_policy(observation_space, cfg.hidden_sizes, cfg.activation)
    return imitation_bc.BC(
        observation_space=observation_space,
        action_space=gym.spaces.Discrete(N_ACTIONS),
        rng=np.random.default_rng(seed),
        policy=policy,
        batch_size=max(1, min(cfg.batch_size, n_samples)),
        optimizer_kwargs={"lr": cfg.lr},
        ent_weight=cfg.ent_weight,
        l2_weight=cfg.l2_weight,
        device="cpu",
        custom_logger=quiet_logger(),
    )


def make_venv(preset: str, obs_type: str) -> tuple[Any, Any]:
    """A one-env ``DummyVecEnv`` (observations flattened) and the env it steps."""
    from gymnasium.wrappers import FlattenObservation
    from stable_baselines3.common.vec_env import DummyVecEnv

    from drive_il.envs import make_env

    env = make_env(preset, obs_type=obs_type)
    if len(env.observation_space.shape or ()) > 1:
        env = FlattenObservation(env)
    venv = DummyVecEnv([lambda: env])
    return venv, venv.envs[0]


# -- the PPO generator ---------------------------------------------------------------------------
@contextlib.contextmanager
def seeded_globals(seed: int) -> Iterator[None]:
    """Torch's, numpy's and Python's global generators seeded with ``seed`` inside the block and
    restored when it ends (SB3's ``set_random_seed`` seeds all three, and PPO draws its
    minibatches from numpy's)."""
    import random

    np_state = np.random.get_state()  # noqa: NPY002  (the global generator SB3 draws from)
    py_state = random.getstate()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        np.random.seed(seed)  # noqa: NPY002
        random.seed(seed)
        try:
            yield
        finally:
            np.random.set_state(np_state)  # noqa: NPY002
            random.setstate(py_state)


def generator_venv(
    preset: str, obs_type: str, n_envs: int, first_seed: int, wrap: Any = None
) -> Any:
    """The generator's ``DummyVecEnv`` of ``n_envs`` environments (stepped in turn, one process;
    each wrapped by ``wrap(env)`` when given): env ``i`` is reset with seed ``first_seed + i`` at
    its first reset and continues its own random stream afterwards. Episodes end where the
    environment ends them (a crash or the time limit): SB3 bootstraps a time-limit end from its
    value function and not a termination."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from drive_il.envs import make_env

    def one() -> Any:
        env = make_env(preset, obs_type=obs_type)
        return env if wrap is None else wrap(env)

    venv = DummyVecEnv([one] * n_envs)
    venv.seed(int(first_seed))
    return venv


def ppo_learner(
    venv: Any,
    *,
    n_steps: int,
    batch_size: int,
    lr: float,
    ent_coef: float,
    hidden_sizes: Sequence[int],
    activation: str,
    seed: int,
    n_epochs: int = 10,
    gamma: float = 0.99,
) -> Any:
    """SB3's PPO (clipped surrogate, GAE; SB3's defaults elsewhere) on ``venv`` whose actor and
    critic are MLPs of ``hidden_sizes`` and ``activation`` (:func:`build_sb3_policy`'s
    architecture, so :class:`ImitationPolicy` wraps its policy). Call under
    :func:`seeded_globals` (or a seeded ``fork_rng``): it seeds the global generators with
    ``seed``. Its logger writes nothing (SB3's default makes an empty ``SB3-<time>`` folder in
    the temporary directory at every ``learn``)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    learner = PPO(
        "MlpPolicy",
        venv,
        n_steps=int(n_steps),
        batch_size=int(batch_size),
        n_epochs=int(n_epochs),
        learning_rate=float(lr),
        ent_coef=float(ent_coef),
        gamma=float(gamma),
        policy_kwargs={
            "net_arch": [int(h) for h in hidden_sizes],
            "activation_fn": ACTIVATIONS[activation],
        },
        seed=int(seed),
        device="cpu",
        verbose=0,
    )
    learner.set_logger(Logger(folder=None, output_formats=[]))
    return learner


def flat_trajectories(demos: Sequence[Trajectory]) -> list[Trajectory]:
    """The non-empty demonstrations with observations flattened (C order), as imitation's
    trainers take them."""
    return [
        dataclasses.replace(tr, obs=np.asarray(tr.obs, np.float32).reshape(len(tr.obs), -1))
        for tr in demos
        if len(tr)
    ]


def fit_stats(policy: ImitationPolicy, obs: np.ndarray, acts: np.ndarray) -> tuple[float, float]:
    """(mean negative log-likelihood, accuracy) of ``policy`` on labeled observations."""
    p = policy.batch_probs(obs)
    loss = float(-np.log(np.maximum(p[np.arange(len(acts)), acts], 1e-12)).mean())
    return loss, float((p.argmax(1) == acts).mean())


def demos_result(
    algo: str,
    policy: ImitationPolicy,
    cfg: Any,
    demos: Demos,
    train_time_s: float,
    stats: dict[str, Any],
    env_steps: int = 0,
) -> Result:
    """The :class:`~drive_il.algos.base.Result` of a peer that learns from the demonstrations
    alone (every expert label a demonstrated step)."""
    from drive_il.algos.base import Result

    return Result(
        algo=algo,
        policy=policy,
        config=cfg,
        model=policy.payload(),
        train_time_s=train_time_s,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        env_steps=env_steps,
        stats=stats,
    )
