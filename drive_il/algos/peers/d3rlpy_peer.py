"""d3rlpy's discrete CQL and BCQ (Seno & Imai 2022, "d3rlpy: an offline deep reinforcement
learning library") on the same logged transitions, observations and network sizes as ours
(:mod:`drive_il.algos.offline.cql`, :mod:`~drive_il.algos.offline.bcq`): the peer of the
offline learners, as imitation's learners are the peers of BC, DAgger and GAIL.

    CQL:  min_Q  alpha E_s [log sum_a exp Q(s, a) - Q(s, a_data)] + Huber TD error
    BCQ:  a* = argmax_{a : G(a|s) / max_b G(b|s) > tau} Q(s, a),  G fitted by cross-entropy

d3rlpy trains; the result is converted into this package's Q-network policy
(:class:`~drive_il.algos.offline.qnet.QPolicy`): the encoder's and head's weights are copied
layer by layer and its standard observation scaler becomes the network's input standardization
(``(x - mean) / (std + eps)``), so a saved model loads, evaluates and is selected among its
checkpoints without d3rlpy, and decides exactly as d3rlpy's own ``predict`` (a test checks it).

The dataset: an episode that ended in a crash is ``terminal`` at its last step; one cut by the
time limit gets its final observation as an extra row flagged ``timeout`` (with a placeholder
action and reward that d3rlpy never uses: its transitions stop one row before a timeout), so
every logged transition bootstraps from its true next observation, as ours do.

d3rlpy 2.5.0 is the release that coexists with gymnasium 0.29 and imitation 1.0.1 (2.6 and
later require gymnasium >= 1.0): ``pip install "drive-il[d3rlpy]"``. It imports the old ``gym``
package, whose import notice and logging are silenced here.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from typing import TYPE_CHECKING, Any, ClassVar, Self

from drive_il.algos.base import Demos, Result, check_finite_fields, in_range, require
from drive_il.algos.offline.common import RECORDS_COLUMNS, QConfig
from drive_il.algos.offline.learn import load_q_policy as load_policy
from drive_il.algos.offline.learn import q_curves as bench_curves
from drive_il.algos.offline.learn import q_result
from drive_il.errors import DriveILError

if TYPE_CHECKING:
    from drive_il.algos.offline.data import Transitions

__all__ = [
    "RECORDS_COLUMNS",
    "D3rlpyBCQConfig",
    "D3rlpyCQLConfig",
    "bench_curves",
    "load_policy",
    "train",
]

REQUIREMENT = "d3rlpy==2.5.0"


@dataclasses.dataclass(frozen=True)
class _D3rlpyConfig:
    """What d3rlpy's discrete CQL and BCQ share: our Q-network settings."""

    algo: ClassVar[str]
    q: QConfig = dataclasses.field(default_factory=QConfig)
    """The Q-network and its training (``steps`` a multiple of ``checkpoint_every``; Huber
    loss, as d3rlpy's discrete Q-functions)"""

    @classmethod
    def fast(cls) -> Self:
        """Tiny setting for tests."""
        return cls(q=QConfig.fast())

    def validate(self) -> None:
        check_finite_fields(self)
        self.check_own()
        q = self.q
        q.validate()
        require(q.huber, "q.huber must be true: d3rlpy's discrete Q-functions use Huber")
        require(
            q.steps % q.checkpoint_every == 0,
            f"q.steps ({q.steps}) must be a multiple of q.checkpoint_every "
            f"({q.checkpoint_every}): d3rlpy checkpoints at the end of its epochs",
        )

    def check_own(self) -> None:
        """The learner's own fields."""

    @property
    def learner(self) -> str:
        """Its registry name, ``d3rlpy-<algo>``."""
        return f"d3rlpy-{self.algo}"


@dataclasses.dataclass(frozen=True)
class D3rlpyCQLConfig(_D3rlpyConfig):
    """d3rlpy's DiscreteCQL with our Q-network settings."""

    algo: ClassVar[str] = "cql"
    alpha: float = 1.0
    """Weight of the conservative penalty (>= 0)."""

    def check_own(self) -> None:
        require(self.alpha >= 0, f"alpha (the CQL weight) must be >= 0, got {self.alpha}")


@dataclasses.dataclass(frozen=True)
class D3rlpyBCQConfig(_D3rlpyConfig):
    """d3rlpy's DiscreteBCQ with our Q-network settings."""

    algo: ClassVar[str] = "bcq"
    tau: float = 0.3
    """d3rlpy's ``action_flexibility``, in (0, 1): an action is allowed where
    ``G(a|s) / max_b G(b|s) > tau``."""

    def check_own(self) -> None:
        in_range("tau", self.tau, 0.0, 1.0, lo_open=True, hi_open=True)


D3rlpyConfig = D3rlpyCQLConfig | D3rlpyBCQConfig


def train(
    cfg: D3rlpyConfig, demos: Demos, *, seed: int, progress: bool = False, workers: int = 1
) -> Result:
    """d3rlpy's ``cfg.algo`` on the logged transitions of ``demos``; the policy is ours
    (see the module docstring)."""
    from drive_il.algos.offline.data import logged_transitions

    cfg.validate()
    tr = logged_transitions(demos, cfg.learner)
    fit = fit_d3rlpy(cfg, demos, tr, seed=seed, progress=progress)
    return q_result(cfg.learner, cfg, demos, len(tr), fit)


def _import_d3rlpy(name: str) -> Any:
    """d3rlpy, quietly (the old gym package prints a notice on import and d3rlpy logs every
    fit to stdout); a one-line error where it is not installed."""
    import io
    import logging
    import os

    sdl = os.environ.get("SDL_AUDIODRIVER")
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            import d3rlpy
    except ImportError:
        raise DriveILError(f"{name} needs {REQUIREMENT}: pip install 'drive-il[d3rlpy]'") from None
    finally:  # gym sets SDL_AUDIODRIVER on import
        if sdl is None:
            os.environ.pop("SDL_AUDIODRIVER", None)
        else:
            os.environ["SDL_AUDIODRIVER"] = sdl
    import structlog

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
    return d3rlpy


def mdp_dataset(d3: Any, demos: Demos) -> Any:
    """The log as d3rlpy's ``MDPDataset`` (see the module docstring for the timeout rows)."""
    import numpy as np

    from drive_il.spaces import IDLE, N_ACTIONS

    obs, acts, rews, terms, outs = [], [], [], [], []
    for tr in demos.trajectories:
        n = len(tr)
        if n == 0:
            continue
        crashed = bool(tr.dones[-1])
        rows = n if crashed else n + 1
        obs.append(np.asarray(tr.obs[:rows], dtype=np.float32).reshape(rows, -1))
        acts.append(np.append(np.asarray(tr.acts[:n], dtype=np.int64), [IDLE] * (rows - n)))
        rews.append(np.append(np.asarray(tr.rews[:n], dtype=np.float32), [0.0] * (rows - n)))
        end = np.zeros(rows, dtype=np.float32)
        end[-1] = 1.0
        terms.append(end if crashed else np.zeros(rows, dtype=np.float32))
        outs.append(np.zeros(rows, dtype=np.float32) if crashed else end)
    return d3.dataset.MDPDataset(
        np.concatenate(obs),
        np.concatenate(acts),
        np.concatenate(rews),
        np.concatenate(terms),
        np.concatenate(outs),
        action_space=d3.ActionSpace.DISCRETE,
        action_size=N_ACTIONS,
    )


def make_algo(d3: Any, cfg: D3rlpyConfig) -> Any:
    """The d3rlpy learner of ``cfg`` (on the CPU)."""
    common = {
        "learning_rate": cfg.q.lr,
        "optim_factory": d3.models.optimizers.AdamFactory(weight_decay=cfg.q.weight_decay),
        "encoder_factory": d3.models.encoders.VectorEncoderFactory(
            hidden_units=[int(h) for h in cfg.q.hidden_sizes]
        ),
        "batch_size": cfg.q.batch_size,
        "gamma": cfg.q.gamma,
        "target_update_interval": cfg.q.target_update,
        "observation_scaler": d3.preprocessing.StandardObservationScaler(),
    }
    if isinstance(cfg, D3rlpyCQLConfig):
        return d3.algos.DiscreteCQLConfig(alpha=cfg.alpha, **common).create(device="cpu:0")
    return d3.algos.DiscreteBCQConfig(action_flexibility=cfg.tau, **common).create(device="cpu:0")


def to_mlp(head: Any, scaler: Any, input_dim: int, sizes: tuple[int, ...]) -> Any:
    """d3rlpy's ``encoder -> fc`` module (a Q-function or the BCQ imitator) as our
    :class:`~drive_il.algos.cloning.mlp.MLP`, its scaler folded into the standardization."""
    import torch

    from drive_il.algos.cloning.mlp import MLP

    theirs = [m for m in head._encoder._layers if isinstance(m, torch.nn.Linear)] + [head._fc]
    net = MLP(input_dim, sizes)
    ours = [m for m in net.net if isinstance(m, torch.nn.Linear)]
    if len(theirs) != len(ours):
        raise DriveILError(f"d3rlpy network has {len(theirs)} layers, expected {len(ours)}")
    with torch.no_grad():
        for a, b in zip(ours, theirs, strict=True):
            a.weight.copy_(b.weight)
            a.bias.copy_(b.bias)
        net.obs_mean.copy_(torch.as_tensor(scaler.mean, dtype=torch.float32))
        net.obs_std.copy_(torch.as_tensor(scaler.std + scaler.eps, dtype=torch.float32))
    return net.eval()


@dataclasses.dataclass
class D3rlpyFit:
    """The converted policy, the model payload with every checkpoint, one record per
    checkpoint, the training time (d3rlpy loaded) and d3rlpy's own trained learner (``algo``:
    not saved)."""

    policy: Any
    model: dict[str, Any]
    records: list[dict[str, Any]]
    wall_time_s: float
    algo: Any


def fit_d3rlpy(
    cfg: D3rlpyConfig, demos: Demos, tr: Transitions, *, seed: int, progress: bool = False
) -> D3rlpyFit:
    """Train d3rlpy's learner on the log ``demos`` (``tr``: its checked transitions) under
    ``seed`` and convert it (see the module docstring). ``d3rlpy.seed`` reseeds Python's,
    numpy's and torch's global generators (its replay buffer samples from numpy's): the fit runs
    under ``seed`` and they are restored afterwards."""
    from drive_il.algos.peers.common import seeded_globals

    with seeded_globals(seed):
        return _fit(_import_d3rlpy(cfg.learner), cfg, demos, tr, progress=progress)


def _fit(d3: Any, cfg: D3rlpyConfig, demos: Demos, tr: Transitions, *, progress: bool
         ) -> D3rlpyFit:  # fmt: skip
    import numpy as np
    import torch

    from drive_il.algos.offline.qnet import QPolicy, _Probe, _weights

    t0 = time.perf_counter()
    name = cfg.learner
    sizes = tuple(int(h) for h in cfg.q.hidden_sizes)
    input_dim = int(np.prod(tr.obs.shape[1:]))
    tau = cfg.tau if isinstance(cfg, D3rlpyBCQConfig) else None
    algo = make_algo(d3, cfg)
    x = torch.from_numpy(tr.obs.reshape(len(tr), -1))
    probe = _Probe(x, torch.from_numpy(tr.acts), torch.from_numpy(tr.starts), tr.obs_type)

    def nets() -> tuple[Any, Any]:
        mods = algo.impl.modules
        q = to_mlp(mods.q_funcs[0], algo.observation_scaler, input_dim, sizes)
        g = None
        if tau is not None:
            g = to_mlp(mods.imitator, algo.observation_scaler, input_dim, sizes)
        return q, g

    records: list[dict[str, Any]] = []
    checkpoints: list[dict[str, Any]] = []
    every = cfg.q.checkpoint_every
    fitter = algo.fitter(
        mdp_dataset(d3, demos),
        n_steps=cfg.q.steps,
        n_steps_per_epoch=every,
        logger_adapter=d3.logging.NoopAdapterFactory(),
        show_progress=progress,
        save_interval=cfg.q.steps + 1,
    )
    for epoch, metrics in fitter:
        q, g = nets()
        rec = {
            "step": epoch * every,
            "td_loss": float(metrics["td_loss"]),
            "penalty": float(metrics.get("conservative_loss", 0.0)),
            "bc_loss": float(metrics.get("imitator_loss", 0.0)),
            **probe(q, g, tau),
        }
        records.append(rec)
        checkpoints.append({"step": rec["step"], **_weights(q, g)})
        if not all(np.isfinite(v) for v in rec.values()):
            raise DriveILError(f"{name} diverged at step {rec['step']}: {rec}")
    q, g = nets()
    policy = QPolicy(q, obs_type=tr.obs_type, obs_shape=tuple(tr.obs.shape[1:]),
                     hidden_sizes=sizes, behavior=g, tau=tau, name=name)  # fmt: skip
    model = {**policy.payload(), "checkpoints": checkpoints}
    return D3rlpyFit(policy, model, records, time.perf_counter() - t0, algo)
