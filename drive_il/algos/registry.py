"""Every learner, one line each. The command line (``drive-il train NAME``), the benchmark
(``drive-il bench --learners NAME``) and the model loader all read this table, so adding a
learner is one module (see :mod:`drive_il.algos.base`) plus one line here.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from drive_il.errors import DriveILError, one_of

if TYPE_CHECKING:  # the table loads without numpy: the command line lists it at start-up
    from drive_il.algos.base import Demos, LearnerModule
    from drive_il.types import Policy

FAMILIES = {
    "cloning": "behavioral cloning and DAgger",
    "reward": "inverse RL and reward learning: a learned reward drives the planner",
    "peers": "the imitation library's learners on the same data",
    "offline": "offline RL on a logged dataset with rewards (drive-il log)",
}


@dataclasses.dataclass(frozen=True)
class Learner:
    """One registered learner."""

    name: str
    """The name on the command line, in the bench and in saved models (their ``kind``)."""
    module: str
    """The module that implements the contract."""
    config: str
    """Its config dataclass's name in that module."""
    family: str
    """A key of :data:`FAMILIES`."""
    help: str
    """One line for ``drive-il train --help``."""
    min_demos: int = 1
    """Fewest demonstrations it can learn from (0: it can start without any)."""
    queries_expert: bool = False
    """Asks the expert for labels while training (needs ``--expert``)."""
    planner_based: bool = False
    """Its policy is the planner driven by a learned reward (each decision searches the
    simulator; evaluation costs a planner decision per step), with its default config (``gail``
    and ``airl`` with ``generator="ppo"`` give the PPO actor instead)."""
    defaults: tuple[tuple[str, Any], ...] = ()
    """Config values this entry sets (e.g. ``maxent-linear``: ``model='linear'``)."""
    fixed: tuple[str, ...] = ()
    """Config fields that make the entry what it is (``airl``'s ``variant``): set by
    :attr:`defaults` and not offered as options of ``drive-il train NAME``, so that ``train
    airl`` always trains AIRL."""
    demonstrator: str | None = None
    """The demonstrator the bench gives it instead of the sweep's expert (the ranking learners
    learn from a ladder of suboptimal demonstrators, :mod:`drive_il.ladder`)."""
    logged: bool = False
    """Learns from a logged dataset with rewards: ``drive-il train NAME --logged PATH``."""
    requires: str | None = None
    """An optional package it needs (its extra's name); without it, training is a one-line
    error and the tests skip it."""

    def available(self) -> bool:
        """Whether :attr:`requires` is importable (always, where nothing is required)."""
        import importlib.util

        return self.requires is None or importlib.util.find_spec(self.requires) is not None

    def check_available(self) -> None:
        """A one-line error where :attr:`requires` is not installed."""
        if not self.available():
            raise DriveILError(
                f"{self.name} needs the package {self.requires}: pip install "
                f"'drive-il[{self.requires}]'"
            )

    def load(self) -> LearnerModule:
        mod: Any = importlib.import_module(self.module)
        return mod

    def config_class(self) -> type:
        return getattr(importlib.import_module(self.module), self.config)

    def default_config(self) -> Any:
        return dataclasses.replace(self.config_class()(), **dict(self.defaults))

    def check_demos(self, cfg: Any, demos: Demos) -> None:
        """The checks that need the demonstrations, made before training (and before torch
        loads): at least :attr:`min_demos` of them, then the module's own ``check_demos(cfg,
        demos)`` hook if it has one (a one-line :class:`DriveILError` each)."""
        demos.require(self.min_demos, self.name)
        hook = getattr(self.load(), "check_demos", None)
        if hook is not None:
            hook(cfg, demos)


LEARNERS: dict[str, Learner] = {
    entry.name: entry
    for entry in (
        Learner(
            "bc", "drive_il.algos.cloning.bc", "BCConfig", "cloning", "behavioral cloning (MLP)"
        ),
        Learner(
            "bc-greedy",
            "drive_il.algos.cloning.bc",
            "BCConfig",
            "cloning",
            "behavioral cloning acting on its most likely action (bc --greedy)",
            defaults=(("greedy", True),),
            fixed=("greedy",),
        ),
        Learner(
            "dagger",
            "drive_il.algos.cloning.dagger",
            "DAggerConfig",
            "cloning",
            "DAgger (Ross et al. 2011): the expert labels the learner's own states",
            min_demos=0,
            queries_expert=True,
        ),
        Learner(
            "imitation-bc",
            "drive_il.algos.peers.bc",
            "ImitationBCConfig",
            "peers",
            "imitation library's BC on the same data",
        ),
        Learner(
            "imitation-dagger",
            "drive_il.algos.peers.dagger",
            "ImitationDAggerConfig",
            "peers",
            "imitation library's DAgger with the planner expert",
            min_demos=0,
            queries_expert=True,
        ),
        Learner(
            "imitation-gail",
            "drive_il.algos.peers.gail",
            "ImitationGAILConfig",
            "peers",
            "imitation library's GAIL (Ho & Ermon 2016) with a PPO generator",
        ),
        Learner(
            "imitation-airl",
            "drive_il.algos.peers.airl",
            "ImitationGAILConfig",
            "peers",
            "imitation library's AIRL (Fu et al. 2018) with a PPO generator",
        ),
        Learner(
            "apprenticeship",
            "drive_il.algos.reward.apprenticeship",
            "ApprenticeshipConfig",
            "reward",
            "apprenticeship learning (Abbeel & Ng 2004): projection or max-margin",
            planner_based=True,
        ),
        Learner(
            "maxent",
            "drive_il.algos.reward.maxent",
            "MaxEntConfig",
            "reward",
            "MaxEnt IRL (Ziebart 2008; deep: Wulfmeier 2015)",
            planner_based=True,
        ),
        Learner(
            "maxent-linear",
            "drive_il.algos.reward.maxent",
            "MaxEntConfig",
            "reward",
            "MaxEnt IRL with a linear reward (Ziebart 2008)",
            planner_based=True,
            defaults=(("model", "linear"),),
            fixed=("model",),
        ),
        Learner(
            "birl",
            "drive_il.algos.reward.birl",
            "BIRLConfig",
            "reward",
            "Bayesian IRL (Ramachandran & Amir 2007): MCMC over a linear reward",
            planner_based=True,
        ),
        Learner(
            "brex",
            "drive_il.algos.reward.brex",
            "BREXConfig",
            "reward",
            "Bayesian REX (Brown et al. 2020): MCMC from preferences over noisy expert rollouts",
            queries_expert=True,
            planner_based=True,
        ),
        Learner(
            "birl-active",
            "drive_il.algos.reward.active_birl",
            "ActiveBIRLConfig",
            "reward",
            "active Bayesian IRL (Lopes et al. 2009): the expert labels the learner's states where "
            "the posterior is least sure of the best action",
            queries_expert=True,
            planner_based=True,
        ),
        Learner(
            "birl-sufficient",
            "drive_il.algos.reward.sufficiency",
            "SufficiencyConfig",
            "reward",
            "demonstration sufficiency (Trinh, Chen & Brown 2024): Bayesian IRL on one more "
            "demonstration at a time until the VaR of the normalized EVD is below a threshold",
            planner_based=True,
        ),
        Learner(
            "trex",
            "drive_il.algos.reward.trex",
            "TREXConfig",
            "reward",
            "T-REX (Brown et al. 2019): a reward from ranked demonstrations (Bradley-Terry on "
            "snippets)",
            min_demos=2,
            planner_based=True,
            demonstrator="ladder-fast",
        ),
        Learner(
            "drex",
            "drive_il.algos.reward.drex",
            "DREXConfig",
            "reward",
            "D-REX (Brown et al. 2019): T-REX on BC rollouts ranked by injected noise",
            planner_based=True,
            demonstrator="ladder-fast",
        ),
        Learner(
            "preferences",
            "drive_il.algos.reward.preferences",
            "PreferencesConfig",
            "reward",
            "preference learning (Christiano et al. 2017): a labeler compares fragments of the "
            "learner's own driving",
            min_demos=0,
            planner_based=True,
        ),
        Learner(
            "imitation-preferences",
            "drive_il.algos.peers.preferences",
            "ImitationPreferencesConfig",
            "peers",
            "imitation library's preference comparisons on the ranked demonstrations, its reward "
            "driving the planner",
            min_demos=2,
            planner_based=True,
            demonstrator="ladder-fast",
        ),
        Learner(
            "mwal",
            "drive_il.algos.reward.mwal",
            "MWALConfig",
            "reward",
            "MWAL (Syed & Schapire 2007): multiplicative weights over sign-known features",
            planner_based=True,
            demonstrator="ladder-fast",
        ),
        Learner(
            "filtered-bc",
            "drive_il.algos.offline.filtered_bc",
            "FilteredBCConfig",
            "offline",
            "filtered BC: behavioral cloning on the top share of logged episodes by return",
            logged=True,
        ),
        Learner(
            "fqi",
            "drive_il.algos.offline.fqi",
            "FQIConfig",
            "offline",
            "naive offline DQN / fitted Q iteration with a target network (Ernst et al. 2005)",
            logged=True,
        ),
        Learner(
            "cql",
            "drive_il.algos.offline.cql",
            "CQLConfig",
            "offline",
            "discrete conservative Q-learning (Kumar et al. 2020)",
            logged=True,
        ),
        Learner(
            "bcq",
            "drive_il.algos.offline.bcq",
            "BCQConfig",
            "offline",
            "discrete batch-constrained Q-learning (Fujimoto et al. 2019)",
            logged=True,
        ),
        Learner(
            "d3rlpy-cql",
            "drive_il.algos.peers.d3rlpy_peer",
            "D3rlpyCQLConfig",
            "peers",
            "d3rlpy's DiscreteCQL on the same log (pip install 'drive-il[d3rlpy]')",
            logged=True,
            requires="d3rlpy",
        ),
        Learner(
            "d3rlpy-bcq",
            "drive_il.algos.peers.d3rlpy_peer",
            "D3rlpyBCQConfig",
            "peers",
            "d3rlpy's DiscreteBCQ on the same log (pip install 'drive-il[d3rlpy]')",
            logged=True,
            requires="d3rlpy",
        ),
        Learner(
            "gcl",
            "drive_il.algos.reward.gcl",
            "GCLConfig",
            "reward",
            "guided cost learning (Finn et al. 2016): MaxEnt IRL with an importance-sampled "
            "partition function",
            planner_based=True,
        ),
        Learner(
            "gail",
            "drive_il.algos.reward.adversarial",
            "AdversarialConfig",
            "reward",
            "GAIL (Ho & Ermon 2016): the planner driven by the discriminator's reward as "
            "generator, or PPO on the observation (--generator ppo)",
            planner_based=True,
            defaults=(("variant", "gail"),),
            fixed=("variant",),
        ),
        Learner(
            "airl",
            "drive_il.algos.reward.adversarial",
            "AdversarialConfig",
            "reward",
            "AIRL (Fu et al. 2018): D = exp f / (exp f + pi), the planner driven by the recovered "
            "reward g, or PPO on f - log pi (--generator ppo)",
            planner_based=True,
            defaults=(
                ("variant", "airl"),
                ("replay_iterations", 1),
                ("ppo_ent_coef", 0.0),
                ("ppo_disc_steps", 50),
                ("ppo_disc_batch_size", 128),
                ("ppo_disc_lr", 3e-3),
            ),
            fixed=("variant",),
        ),
    )
}


def get(name: str) -> Learner:
    """The registered learner ``name``; a one-line error listing the known ones otherwise."""
    one_of(name, LEARNERS, "learner")
    return LEARNERS[name]


def register(entry: Learner) -> Learner:
    """Add a learner at run time (an example or a plug-in); the name must be new."""
    if entry.name in LEARNERS:
        raise DriveILError(f"learner {entry.name!r} is already registered")
    one_of(entry.family, FAMILIES, "learner family")
    LEARNERS[entry.name] = entry
    return entry


def policy_from_checkpoint(ckpt: Mapping[str, Any], name: str) -> Policy:
    """The policy of a loaded checkpoint (see :func:`drive_il.checkpoints.load_checkpoint`)."""
    kind = ckpt["kind"]
    if kind not in LEARNERS:
        raise DriveILError(f"model {name}: unknown kind {kind!r} (not a learner of this version)")
    model = ckpt.get("model")
    if not isinstance(model, dict):
        raise DriveILError(f"model {name}: corrupt file (no model payload)")
    from drive_il.algos.base import first_non_finite

    bad = first_non_finite(model)
    if bad is not None:
        raise DriveILError(f"model {name}: not finite at {bad}")
    try:
        return LEARNERS[kind].load().load_policy(model, name)
    except DriveILError as e:
        raise DriveILError(f"model {name}: corrupt {kind} model ({e})") from None
    except (KeyError, TypeError, ValueError, IndexError, RuntimeError, AttributeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise DriveILError(f"model {name}: corrupt {kind} model ({first})") from None


def load_model(path: str | Path, name: str | None = None) -> Policy:
    """The policy saved at ``path`` by any learner (:meth:`drive_il.algos.base.Result.save`)."""
    from drive_il.checkpoints import load_checkpoint

    ckpt = load_checkpoint(path)
    return policy_from_checkpoint(ckpt, name or Path(path).stem)


def saved_config(ckpt: Mapping[str, Any]) -> Any:
    """The config a checkpoint was trained with, as its dataclass."""
    from drive_il.algos.base import config_from_dict

    return config_from_dict(get(ckpt["kind"]).config_class(), ckpt.get("config") or {})
