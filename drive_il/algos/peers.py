"""Peers from the imitation library (1.0.1), on exactly the data and observations our learners get.

* :func:`train_bc` -- ``imitation.algorithms.bc.BC`` on the same demonstrations
  (:func:`drive_il.data.to_imitation`), observations flattened in C order as in
  :mod:`drive_il.algos.bc`. It trains for a fixed number of epochs on all demonstrations (no
  validation split, no early stopping, no input standardization: that is imitation's BC), with
  its own loss (negative log-likelihood minus ``ent_weight`` times entropy plus ``l2_weight``
  times the squared parameter norm). The policy is an SB3 ``ActorCriticPolicy`` with the same
  hidden sizes and activation as our BC by default, so the comparison is about the training
  procedure, not capacity.
* :func:`train_gail` -- imitation's ``GAIL`` (Ho & Ermon 2016) with an SB3 ``PPO`` generator on
  the same demonstrations; it needs on the order of 10^5 environment steps, so the benchmark
  runs it in the ``full`` sweep only.
* :func:`train_dagger` -- imitation's own DAgger machinery: a ``DAggerTrainer`` (dataset
  aggregation on disk in a temporary scratch directory, BC warm-started each round, beta from
  imitation's ``LinearBetaSchedule`` / ``ExponentialBetaSchedule``, the same formulas as ours)
  whose ``InteractiveTrajectoryCollector`` steps a ``DummyVecEnv`` over one drive-il env. We hold
  a reference to that env, so the planner expert labels every step from the live simulator
  state (a plain callable or an SB3 policy could not see it); the collector executes the
  expert's action with probability beta and the learner's sampled action otherwise, and saves
  the expert's labels. Each episode is reset with an explicit training seed (the same seeds
  :mod:`drive_il.algos.dagger` uses, all below ``EVAL_SEED_BASE``) instead of imitation's
  unseeded auto-resets. ``SimpleDAggerTrainer`` is not used: its rollouts auto-reset without
  seeds and its expert must be an SB3 policy with an ``observation_space``.

Both return an :class:`ImitationPolicy`: a drive-il :class:`~drive_il.types.Policy` whose
``action_probs`` come from ``policy.get_distribution(obs).distribution.probs``. Saved
checkpoints (kinds ``imitation-bc``, ``imitation-dagger``) hold the SB3 policy's state dict plus
its architecture, and load with ``torch.load(weights_only=True)``; the SB3 policy is rebuilt.

Determinism: imitation shuffles minibatches and SB3 samples learner actions with torch's global
generator; training therefore runs inside ``torch.random.fork_rng`` seeded with ``seed``, which
leaves the caller's global state untouched.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import sys
import time
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from drive_il.algos.bc import _check_arrays, demos_to_arrays
from drive_il.algos.dagger import (
    BETA_SCHEDULES,
    disagreement,
    expert_regret,
    tie_labeler,
    training_seeds,
)
from drive_il.envs import OBS_TYPES, get_preset
from drive_il.errors import DriveILError
from drive_il.planners.ttc_vi import q_to_probs
from drive_il.policies import plain
from drive_il.spaces import N_ACTIONS
from drive_il.types import Policy, ProbsPolicy, Trajectory

ARCH_FAMILY = "sb3-actor-critic"
ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh}


@dataclasses.dataclass(frozen=True)
class ImitationBCConfig:
    """imitation's BC hyperparameters."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of the SB3 policy's hidden layers (policy and value nets alike)."""
    activation: str = "relu"
    """Hidden-layer activation: relu (as our BC) or tanh (SB3's default)."""
    lr: float = 1e-3
    """Adam learning rate."""
    batch_size: int = 64
    """Minibatch size (lowered to the dataset size when the dataset is smaller)."""
    n_epochs: int = 30
    """Passes over the demonstrations (imitation's BC has no early stopping)."""
    ent_weight: float = 1e-3
    """Entropy bonus weight (imitation's default)."""
    l2_weight: float = 0.0
    """L2 penalty on the parameters (imitation's default)."""

    @classmethod
    def fast(cls) -> ImitationBCConfig:
        """Tiny preset for tests."""
        return cls(hidden_sizes=(32, 32), batch_size=16, n_epochs=4)

    def validate(self) -> None:
        if not self.hidden_sizes or any(int(h) < 1 for h in self.hidden_sizes):
            raise DriveILError(f"hidden_sizes must be positive widths, got {self.hidden_sizes}")
        if self.activation not in ACTIVATIONS:
            raise DriveILError(
                f"unknown activation {self.activation!r}; choose from {list(ACTIVATIONS)}"
            )
        if self.lr <= 0 or self.batch_size < 1 or self.n_epochs < 1:
            raise DriveILError("lr must be > 0, batch_size and n_epochs >= 1")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden_sizes"] = [int(h) for h in self.hidden_sizes]
        return d


@dataclasses.dataclass(frozen=True)
class ImitationDAggerConfig:
    """imitation's DAgger settings (mirroring :class:`drive_il.algos.dagger.DAggerConfig`)."""

    rounds: int = 10
    """Aggregation rounds (round 0 rolls out the expert alone)."""
    episodes_per_round: int = 10
    """Expert-labeled episodes collected per round."""
    beta: str = "linear"
    """Beta schedule: linear (beta_i = max(0, 1 - i/N)) or exponential (beta_i = p^i)."""
    beta_rampdown: int = 5
    """N of the linear schedule: rounds until beta reaches 0."""
    beta_decay: float = 0.5
    """p of the exponential schedule."""
    bc: ImitationBCConfig = dataclasses.field(
        default_factory=lambda: ImitationBCConfig(n_epochs=10)
    )
    """imitation BC settings; ``n_epochs`` is per round (warm-started)."""
    eval_episodes: int = 10
    """Evaluation episodes per round (evaluation seeds; 0: no evaluation)."""
    preset: str = "fast"
    """Environment preset."""
    obs_type: str = "features"
    """Observation type the learner decides on."""

    @classmethod
    def fast(cls) -> ImitationDAggerConfig:
        """Tiny preset for tests."""
        return cls(
            rounds=2,
            episodes_per_round=2,
            beta_rampdown=2,
            bc=ImitationBCConfig.fast(),
            eval_episodes=2,
            preset="tiny",
        )

    def validate(self) -> None:
        if self.rounds < 1 or self.episodes_per_round < 1 or self.eval_episodes < 0:
            raise DriveILError("rounds and episodes_per_round must be >= 1, eval_episodes >= 0")
        if self.beta not in BETA_SCHEDULES:
            raise DriveILError(f"unknown beta schedule {self.beta!r}; choose from {BETA_SCHEDULES}")
        if self.beta == "linear" and self.beta_rampdown < 1:
            raise DriveILError("linear beta needs beta_rampdown >= 1")
        if self.beta == "exponential" and not 0.0 < self.beta_decay <= 1.0:
            raise DriveILError("imitation's exponential beta needs 0 < beta_decay <= 1")
        if self.obs_type not in OBS_TYPES:
            raise DriveILError(
                f"unknown observation type {self.obs_type!r}; choose from {OBS_TYPES}"
            )
        get_preset(self.preset)
        self.bc.validate()

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["bc"] = self.bc.to_dict()
        return d


@dataclasses.dataclass(frozen=True)
class ImitationGAILConfig:
    """imitation's GAIL (Ho & Ermon 2016) with an SB3 PPO generator."""

    total_timesteps: int = 200_000
    """Generator environment steps in all (GAIL needs many: sized for the ``full`` sweep)."""
    n_envs: int = 4
    """Environments of the generator's ``DummyVecEnv`` (stepped in turn, one process)."""
    ppo_n_steps: int = 256
    """PPO rollout length per environment and update."""
    ppo_batch_size: int = 64
    """PPO minibatch size."""
    ppo_lr: float = 3e-4
    """PPO learning rate."""
    ppo_ent_coef: float = 0.01
    """PPO entropy bonus."""
    demo_batch_size: int = 256
    """Expert transitions per discriminator update."""
    n_disc_updates_per_round: int = 4
    """Discriminator updates per generator rollout."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Policy and value network widths (the same as our BC's)."""
    activation: str = "relu"
    """Hidden activation: relu or tanh."""
    preset: str = "fast"
    """Environment preset."""
    obs_type: str = "features"
    """Observation type."""

    @classmethod
    def fast(cls) -> ImitationGAILConfig:
        """Tiny preset for tests."""
        return cls(
            total_timesteps=128,
            n_envs=2,
            ppo_n_steps=32,
            ppo_batch_size=32,
            demo_batch_size=16,
            n_disc_updates_per_round=1,
            hidden_sizes=(16,),
            preset="tiny",
        )

    def validate(self) -> None:
        if min(self.total_timesteps, self.n_envs, self.ppo_n_steps, self.ppo_batch_size) < 1:
            raise DriveILError("GAIL step, environment and batch counts must be >= 1")
        if self.demo_batch_size < 1 or self.n_disc_updates_per_round < 1:
            raise DriveILError("demo_batch_size and n_disc_updates_per_round must be >= 1")
        if self.ppo_lr <= 0:
            raise DriveILError(f"ppo_lr must be > 0, got {self.ppo_lr}")
        if self.activation not in ACTIVATIONS:
            raise DriveILError(f"activation must be one of {sorted(ACTIVATIONS)}")
        if self.obs_type not in OBS_TYPES:
            raise DriveILError(f"unknown observation type {self.obs_type!r}")
        if self.obs_type != "features":
            raise DriveILError("imitation-gail is wired for the 'features' observation only")
        get_preset(self.preset)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden_sizes"] = [int(h) for h in self.hidden_sizes]
        return d


# -- the SB3 policy as a drive-il policy ---------------------------------------------------------
def _box(input_dim: int) -> Any:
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
        """A copy of the current weights (the trainer keeps updating ``sb3_policy``)."""
        fresh = build_sb3_policy(
            _box(int(np.prod(kw["obs_shape"]))), kw["hidden_sizes"], kw["activation"]
        )
        fresh.load_state_dict(sb3_policy.state_dict())
        fresh.set_training_mode(False)
        return cls(fresh, **kw)

    def _check(self, obs: np.ndarray, batched: bool) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        n = x.shape[0] if batched and x.ndim > 0 else 1
        if x.size != n * self.input_dim:
            raise DriveILError(
                f"policy {self.name} expects {self.obs_type} observations of shape "
                f"{self.obs_shape}, got shape {x.shape}"
            )
        return x.reshape(n, self.input_dim)

    def batch_probs(self, obs: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(self._check(obs, batched=True))
        with torch.inference_mode():
            p = self.sb3_policy.get_distribution(x).distribution.probs.double().numpy()
        return p / p.sum(axis=1, keepdims=True)

    def action_probs(self, obs: np.ndarray, env: Any = None) -> np.ndarray:
        x = torch.from_numpy(self._check(obs, batched=False))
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

    def payload(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        state = self.sb3_policy.state_dict()
        return {
            "name": self.name,
            "obs_type": self.obs_type,
            "arch": self.arch(),
            "config": plain(self.config),
            "state_dict": {k: v.detach().clone() for k, v in state.items()},
            "history": plain(self.history),
            "extra": plain(extra or {}),
        }

    def save(
        self, path: str | Path, kind: str = "imitation-bc", extra: dict[str, Any] | None = None
    ) -> Path:
        from drive_il.policies import save_checkpoint

        return save_checkpoint(path, kind, self.payload(extra))

    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["sb3_policy"] = {k: v.numpy().copy() for k, v in self.sb3_policy.state_dict().items()}
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        state = d.pop("sb3_policy")
        self.__dict__.update(d)
        pol = build_sb3_policy(_box(self.input_dim), self.hidden_sizes, self.activation)
        pol.load_state_dict({k: torch.from_numpy(v) for k, v in state.items()})
        pol.set_training_mode(False)
        self.sb3_policy = pol


def policy_from_checkpoint(ckpt: dict[str, Any], name: str | None = None) -> ImitationPolicy:
    """Rebuild an :class:`ImitationPolicy` from a checkpoint dict."""
    try:
        arch = ckpt["arch"]
        if arch["family"] != ARCH_FAMILY:
            raise DriveILError(f"unknown model architecture {arch['family']!r}")
        pol = build_sb3_policy(
            _box(int(arch["input_dim"])), arch["hidden_sizes"], arch["activation"]
        )
        pol.load_state_dict(ckpt["state_dict"])
        pol.set_training_mode(False)
        return ImitationPolicy(
            pol,
            obs_type=str(ckpt["obs_type"]),
            obs_shape=tuple(arch["obs_shape"]),
            hidden_sizes=arch["hidden_sizes"],
            activation=str(arch["activation"]),
            name=name or str(ckpt.get("name", ckpt.get("kind", "imitation"))),
            config=ckpt.get("config") or {},
            history=ckpt.get("history") or {},
        )
    except (KeyError, TypeError, RuntimeError, ValueError) as e:
        if isinstance(e, DriveILError):
            raise
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise DriveILError(f"corrupt {ckpt.get('kind', 'imitation')} checkpoint: {first}") from None


# -- helpers -------------------------------------------------------------------------------------
def quiet_logger(folder: str | None = None) -> Any:
    """An imitation logger that writes nothing (imitation's default prints to stdout and
    writes log files to a temporary folder). GAIL's per-phase loggers need a ``folder`` (they
    create empty subfolders in it)."""
    from imitation.util.logger import HierarchicalLogger
    from stable_baselines3.common.logger import Logger

    return HierarchicalLogger(Logger(folder=folder, output_formats=[]), format_strs=[])


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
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


def _flat_trajectories(demos: Sequence[Trajectory]) -> list[Trajectory]:
    return [
        dataclasses.replace(tr, obs=np.asarray(tr.obs, np.float32).reshape(len(tr.obs), -1))
        for tr in demos
        if len(tr)
    ]


def _fit_stats(policy: ImitationPolicy, obs: np.ndarray, acts: np.ndarray) -> tuple[float, float]:
    p = policy.batch_probs(obs)
    loss = float(-np.log(np.maximum(p[np.arange(len(acts)), acts], 1e-12)).mean())
    return loss, float((p.argmax(1) == acts).mean())


def _make_bc(cfg: ImitationBCConfig, observation_space: Any, n_samples: int, seed: int) -> Any:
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


@dataclasses.dataclass
class PeerResult:
    """A trained peer policy and its history (BC) or per-round records (DAgger)."""

    policy: ImitationPolicy
    history: dict[str, Any]
    records: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    config: Any = None
    wall_time_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        h = self.history
        if "total_timesteps" in h:  # GAIL
            return {"total_timesteps": h["total_timesteps"], "wall_time_s": self.wall_time_s}
        if self.records:
            last = self.records[-1]
            return {
                "rounds": len(self.records),
                "epochs_per_round": last["epochs"],
                "labels": last["labels_cumulative"],
                "dataset_size": last["dataset_size"],
                "final_disagreement": last["disagreement"],
                "eval_return": last["eval_return"],
                "eval_crash_rate": last["eval_crash_rate"],
                "train_accuracy": last["train_accuracy"],
                "wall_time_s": self.wall_time_s,
            }
        return {
            "epochs": h["epochs"],
            "train_accuracy": h["train_acc"][-1],
            "train_loss": h["train_loss"][-1],
            "n_train": h["n_train"],
            "wall_time_s": self.wall_time_s,
        }

    def save(
        self, path: str | Path, kind: str | None = None, extra: dict[str, Any] | None = None
    ) -> Path:
        kind = kind or ("imitation-dagger" if self.records else "imitation-bc")
        info: dict[str, Any] = dict(extra or {})
        if self.records:
            info["records"] = self.records
        return self.policy.save(path, kind=kind, extra=info)


# -- imitation BC --------------------------------------------------------------------------------
def train_bc(
    cfg: ImitationBCConfig,
    demos: Sequence[Trajectory],
    *,
    seed: int,
    obs_type: str | None = None,
    name: str = "imitation-bc",
    progress: bool = False,
) -> PeerResult:
    """imitation's ``bc.BC`` on ``demos`` (all of them; see the module docstring)."""
    from drive_il.data import to_imitation

    cfg.validate()
    obs, acts, _, kind = demos_to_arrays(demos, obs_type=obs_type)
    x, y = _check_arrays(obs, acts)
    obs_shape = tuple(obs.shape[1:])
    trajs = to_imitation(_flat_trajectories(demos))
    meta: dict[str, Any] = {
        "obs_type": kind,
        "obs_shape": obs_shape,
        "hidden_sizes": cfg.hidden_sizes,
        "activation": cfg.activation,
        "name": name,
        "config": cfg.to_dict(),
    }
    hist: dict[str, Any] = {"train_loss": [], "train_acc": []}
    with torch.random.fork_rng(devices=[]), _quiet():
        torch.manual_seed(seed)
        t0 = time.perf_counter()
        trainer = _make_bc(cfg, _box(x.shape[1]), len(y), seed)
        trainer.set_demonstrations(trajs)
        view = ImitationPolicy(trainer.policy, **{k: v for k, v in meta.items()})

        def on_epoch_end() -> None:
            loss, acc = _fit_stats(view, x, y)
            hist["train_loss"].append(loss)
            hist["train_acc"].append(acc)

        trainer.train(n_epochs=cfg.n_epochs, on_epoch_end=on_epoch_end, progress_bar=progress)
        wall = time.perf_counter() - t0
    hist.update(epochs=cfg.n_epochs, n_train=int(len(y)), wall_time_s=wall)
    policy = ImitationPolicy.snapshot(trainer.policy, **meta, history=hist)
    return PeerResult(policy, hist, config=cfg, wall_time_s=wall)


# -- imitation DAgger ----------------------------------------------------------------------------
def _make_venv(preset: str, obs_type: str) -> tuple[Any, Any]:
    """A one-env ``DummyVecEnv`` (observations flattened) and the env it steps."""
    from gymnasium.wrappers import FlattenObservation
    from stable_baselines3.common.vec_env import DummyVecEnv

    from drive_il.envs import make_env

    env = make_env(preset, obs_type=obs_type)
    if len(env.observation_space.shape or ()) > 1:
        env = FlattenObservation(env)
    venv = DummyVecEnv([lambda: env])
    return venv, venv.envs[0]


def train_dagger(
    cfg: ImitationDAggerConfig,
    *,
    expert: Policy,
    seed: int,
    initial_demos: Sequence[Trajectory] | None = None,
    workers: int = 1,
    progress: bool = False,
    name: str = "imitation-dagger",
) -> PeerResult:
    """imitation's DAgger with our planner expert (see the module docstring).

    Records have the keys of :func:`drive_il.algos.dagger.train`'s records that apply.
    ``workers`` parallelizes the per-round evaluation only; collection is sequential (one env).
    """
    import tempfile

    from imitation.algorithms import dagger as imitation_dagger

    from drive_il.eval import evaluate
    from drive_il.seeds import EVAL_SEED_BASE

    cfg.validate()
    t_start = time.perf_counter()
    labeler = tie_labeler(expert)  # its argmax labels; its ties show equivalent actions
    used: set[int] = set()
    n_initial = 0
    agg_obs: list[np.ndarray] = []
    agg_lab: list[np.ndarray] = []
    if initial_demos:
        obs0, acts0, _, _ = demos_to_arrays(initial_demos, obs_type=cfg.obs_type)
        agg_obs.append(obs0.reshape(len(obs0), -1))
        agg_lab.append(acts0)
        n_initial = len(obs0)
        used = {int(tr.seed) for tr in initial_demos}
    all_seeds = training_seeds(seed, cfg.rounds * cfg.episodes_per_round, used)
    schedule: Any = (
        imitation_dagger.LinearBetaSchedule(cfg.beta_rampdown)
        if cfg.beta == "linear"
        else imitation_dagger.ExponentialBetaSchedule(cfg.beta_decay)
    )
    venv, live = _make_venv(cfg.preset, cfg.obs_type)
    from drive_il.algos.bc import OBS_SHAPES

    obs_shape = OBS_SHAPES[cfg.obs_type]
    meta: dict[str, Any] = {
        "obs_type": cfg.obs_type,
        "obs_shape": obs_shape,
        "hidden_sizes": cfg.bc.hidden_sizes,
        "activation": cfg.bc.activation,
        "name": name,
        "config": cfg.to_dict(),
    }
    records: list[dict[str, Any]] = []
    labels_total = n_initial
    dataset_size = n_initial
    hist: dict[str, Any] = {}
    rounds: Any = range(cfg.rounds)
    if progress:
        from tqdm import tqdm

        rounds = tqdm(rounds, desc=f"imitation-dagger {expert.name}", unit="round", leave=False)
    try:
        with (
            tempfile.TemporaryDirectory(prefix="drive-il-imitation-dagger-") as scratch,
            torch.random.fork_rng(devices=[]),
            _quiet(),
        ):
            torch.manual_seed(seed)
            bc_trainer = _make_bc(cfg.bc, venv.observation_space, cfg.bc.batch_size, seed)
            trainer = imitation_dagger.DAggerTrainer(
                venv=venv,
                scratch_dir=scratch,
                rng=np.random.default_rng(seed),
                beta_schedule=schedule,
                bc_trainer=bc_trainer,
                custom_logger=quiet_logger(),
            )
            if initial_demos:
                from drive_il.data import to_imitation

                round0 = trainer._demo_dir_path_for_round(0)
                for i, traj in enumerate(to_imitation(_flat_trajectories(initial_demos))):
                    imitation_dagger._save_dagger_demo(
                        traj, i, round0, np.random.default_rng(seed + i), prefix="initial_data"
                    )
            for r in rounds:
                t0 = time.perf_counter()
                collector = trainer.create_trajectory_collector()
                beta = float(collector.beta)
                seeds = all_seeds[r * cfg.episodes_per_round : (r + 1) * cfg.episodes_per_round]
                obs_l, lab_l, dist_l, rets, crashes = [], [], [], [], []
                for s in seeds:
                    collector.seed(s)  # the env's next reset seed and the beta coin's generator
                    obs: Any = collector.reset()
                    done, ret, crashed = False, 0.0, False
                    while not done:
                        p = np.asarray(labeler.action_probs(obs[0], live), np.float64)
                        a = int(q_to_probs(p, 0.0).argmax())  # the greedy expert's action
                        obs_l.append(np.asarray(obs[0], np.float32))
                        lab_l.append(a)
                        dist_l.append(p)
                        obs, rews, dones, infos = collector.step(np.array([a]))
                        done = bool(dones[0])
                        ret += float(rews[0])
                        crashed = bool(infos[0].get("crashed", False))
                    rets.append(ret)
                    crashes.append(crashed)
                obs_new = np.stack(obs_l)
                lab_new = np.asarray(lab_l, np.int64)
                dis = reg = None
                if r > 0:
                    cur = ImitationPolicy(trainer.policy, **meta)
                    dist_new = np.stack(dist_l)
                    dis = disagreement(cur, obs_new, dist_new)
                    if labeler is not expert:  # softmax(Q / 1) labels of a planner
                        reg = expert_regret(cur, obs_new, dist_new, 1.0)
                labels_total += len(lab_new)
                dataset_size += len(lab_new)
                agg_obs.append(obs_new)
                agg_lab.append(lab_new)
                t1 = time.perf_counter()
                # imitation drops incomplete batches and needs one full batch: cap the batch
                # size by the aggregated dataset (only matters for tiny test runs)
                bc_trainer.batch_size = bc_trainer.minibatch_size = min(
                    cfg.bc.batch_size, dataset_size
                )
                try:
                    trainer.extend_and_update(
                        {
                            "n_epochs": cfg.bc.n_epochs,
                            "progress_bar": False,
                            "log_rollouts_venv": None,
                        }
                    )
                except ValueError as e:  # e.g. fewer transitions than one batch
                    raise DriveILError(f"imitation DAgger round {r}: {e}") from None
                t2 = time.perf_counter()
                snap = ImitationPolicy.snapshot(trainer.policy, **meta)
                fit_loss, fit_acc = _fit_stats(
                    snap, np.concatenate(agg_obs), np.concatenate(agg_lab)
                )
                ev_ret = ev_crash = None
                t_eval = 0.0
                if cfg.eval_episodes:
                    df = evaluate(
                        snap,
                        cfg.preset,
                        cfg.eval_episodes,
                        EVAL_SEED_BASE,
                        obs_type=cfg.obs_type,
                        workers=workers,
                    )
                    ev_ret, ev_crash = float(df["return"].mean()), float(df["crashed"].mean())
                    t_eval = time.perf_counter() - t2
                records.append(
                    {
                        "round": r,
                        "beta": beta,
                        "episodes": len(seeds),
                        "first_seed": seeds[0],
                        "last_seed": seeds[-1],
                        "steps": int(len(lab_new)),
                        "labels_cumulative": int(labels_total),
                        "dataset_size": int(dataset_size),
                        "disagreement": dis,
                        "regret": reg,
                        "behavior_return": float(np.mean(rets)),
                        "behavior_crash_rate": float(np.mean(crashes)),
                        "epochs": cfg.bc.n_epochs,
                        "train_accuracy": fit_acc,
                        "train_loss": fit_loss,
                        "val_accuracy": None,
                        "eval_return": ev_ret,
                        "eval_crash_rate": ev_crash,
                        "eval_episodes": cfg.eval_episodes,
                        "collect_time_s": t1 - t0,
                        "train_time_s": t2 - t1,
                        "eval_time_s": t_eval,
                        "wall_time_s": time.perf_counter() - t0,
                    }
                )
                if progress and hasattr(rounds, "set_postfix"):
                    rounds.set_postfix(labels=labels_total, ret=ev_ret)
            final = ImitationPolicy.snapshot(trainer.policy, **meta)
    finally:
        venv.close()
    hist = {"epochs": cfg.bc.n_epochs * cfg.rounds, "n_train": dataset_size}
    final.history = hist
    return PeerResult(
        final, hist, records=records, config=cfg, wall_time_s=time.perf_counter() - t_start
    )


# -- imitation GAIL ------------------------------------------------------------------------------
def train_gail(
    cfg: ImitationGAILConfig,
    demos: Sequence[Trajectory],
    *,
    seed: int,
    name: str = "imitation-gail",
    progress: bool = False,
) -> PeerResult:
    """imitation's ``GAIL`` on ``demos``: a ``BasicRewardNet`` discriminator over (s, a) with a
    running input normalization, an SB3 ``PPO`` generator whose actor has our BC's
    architecture, variable-horizon episodes allowed (crashes end them early). The generator's
    environments are seeded ``seed, seed + 1, ...`` at their first reset and continue their own
    random streams afterwards; ``seed`` must keep those below ``EVAL_SEED_BASE``."""
    import tempfile

    from imitation.algorithms.adversarial.gail import GAIL
    from imitation.rewards.reward_nets import BasicRewardNet
    from imitation.util.networks import RunningNorm
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from drive_il.algos.bc import OBS_SHAPES
    from drive_il.data import to_imitation
    from drive_il.envs import make_env
    from drive_il.seeds import EVAL_SEED_BASE

    cfg.validate()
    obs, _, _, kind = demos_to_arrays(demos, obs_type=cfg.obs_type)
    if len(obs) < cfg.demo_batch_size:
        raise DriveILError(
            f"GAIL needs at least demo_batch_size={cfg.demo_batch_size} demonstrated transitions, "
            f"got {len(obs)}"
        )
    if not 0 <= seed or seed + cfg.n_envs > EVAL_SEED_BASE:
        raise DriveILError(f"GAIL seeds must lie in [0, {EVAL_SEED_BASE}), got {seed}")
    t0 = time.perf_counter()
    with (
        tempfile.TemporaryDirectory(prefix="drive-il-gail-") as scratch,
        torch.random.fork_rng(devices=[]),
        _quiet(),
    ):
        torch.manual_seed(seed)
        venv = DummyVecEnv([lambda: make_env(cfg.preset, obs_type=cfg.obs_type)] * cfg.n_envs)
        venv.seed(seed)
        learner = PPO(
            "MlpPolicy",
            venv,
            n_steps=cfg.ppo_n_steps,
            batch_size=cfg.ppo_batch_size,
            learning_rate=cfg.ppo_lr,
            ent_coef=cfg.ppo_ent_coef,
            policy_kwargs={
                "net_arch": [int(h) for h in cfg.hidden_sizes],
                "activation_fn": ACTIVATIONS[cfg.activation],
            },
            seed=seed,
            device="cpu",
            verbose=0,
        )
        reward_net = BasicRewardNet(
            venv.observation_space, venv.action_space, normalize_input_layer=RunningNorm
        )
        trainer = GAIL(
            demonstrations=to_imitation(_flat_trajectories(demos)),
            demo_batch_size=cfg.demo_batch_size,
            gen_replay_buffer_capacity=cfg.ppo_n_steps * cfg.n_envs,
            n_disc_updates_per_round=cfg.n_disc_updates_per_round,
            venv=venv,
            gen_algo=learner,
            reward_net=reward_net,
            allow_variable_horizon=True,
            log_dir=scratch,
            custom_logger=quiet_logger(scratch),
        )
        with contextlib.redirect_stderr(sys.stderr if progress else io.StringIO()):
            trainer.train(cfg.total_timesteps)  # its round bar writes to stderr
        venv.close()
    wall = time.perf_counter() - t0
    hist: dict[str, Any] = {"total_timesteps": int(learner.num_timesteps), "wall_time_s": wall}
    policy = ImitationPolicy.snapshot(
        learner.policy,
        obs_type=kind,
        obs_shape=OBS_SHAPES[kind],
        hidden_sizes=cfg.hidden_sizes,
        activation=cfg.activation,
        name=name,
        config=cfg.to_dict(),
        history=hist,
    )
    return PeerResult(policy, hist, config=cfg, wall_time_s=wall)


__all__ = [
    "ImitationGAILConfig",
    "train_gail",
    "ImitationBCConfig",
    "ImitationDAggerConfig",
    "ImitationPolicy",
    "PeerResult",
    "build_sb3_policy",
    "policy_from_checkpoint",
    "quiet_logger",
    "train_bc",
    "train_dagger",
]
