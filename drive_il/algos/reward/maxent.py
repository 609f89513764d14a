"""Maximum-entropy inverse RL on the TTC-grid MDPs of the demonstrated states (Ziebart et al.
2008; deep: Wulfmeier et al. 2015).

Model
-----
Every demonstrated state ``s_t`` comes with its own small MDP, the TTC grid the planner builds
at that state (:mod:`~drive_il.algos.reward.maxent_grid`, rebuilt once per dataset by re-simulating
the demonstrations). ``r_theta(phi)`` is a bounded reward over the grid features
(:class:`~drive_il.algos.reward.nets.RewardNet`): an MLP (``model="deep"``) or a linear map
(``model="linear"``, the classic baseline) behind the same input standardization and the same
output bound ``B tanh(raw / B)``, one code path for both. Soft value iteration
(:mod:`~drive_il.algos.reward.soft_vi`) runs batched over many demonstrated states::

    Q(s, a) = r(phi(s, a)) + gamma (1 - done(s')) V(s'),   V(s) = tau logsumexp_a Q(s, a) / tau
    pi(a | s) = exp((Q(s, a) - V(s)) / tau)

Objective
---------
Training maximizes the mean log-likelihood of the demonstrated action at each state's root under
the soft-optimal policy of that state's grid MDP, ``log pi(a_t | root_t)``, differentiated
through soft value iteration (autograd; works for any reward model; for a linear reward it equals
the classic feature-count gradient, :func:`~drive_il.algos.reward.soft_vi.root_action_gradient`).
Actions that lead to the same grid successor from the root (e.g. LANE_LEFT in the leftmost lane
and IDLE) have equal Q-values; the likelihood is that of the demonstrated action's class (their
summed probability), which has the same gradient. A small L2 penalty on the reward values
(``reward_l2``), the output bound, Adam's weight decay and gradient clipping keep training
finite; a non-finite loss, reward or gradient raises :class:`~drive_il.errors.DriveILError`.

With ``lookahead_likelihood`` the action values are those the policy decides on: the planner's
``Q_look(a) = sum_{k < n_a} gamma^k r(phi_k(a)) + gamma^{n_a} V_soft(end_a)`` (its candidate's
simulated steps, stored once per dataset, then the soft grid value where the rollout ends; the
absorbing value after a crash), so the likelihood is that of the demonstrations under a
Boltzmann version of the very planner the reward will drive.

Terminal states
---------------
The planner values a done successor at 0 (a crash ends the episode). In a soft MDP that also
forfeits the entropy bonus ``tau log|A|`` a step, so the soft model prefers staying alive
whatever the reward, and the likelihood leaves the reward's level free; a reward below zero on
every step then makes the hard planner prefer to end the episode. Training therefore gives done
successors the soft value of an absorbing zero-reward state, ``tau log|A| / (1 - gamma)``
(``absorbing_entropy``, a constant: the gradients are unchanged), so that terminating costs
exactly the reward that would have followed, as it does for the planner.

Policy
------
The learned reward (numpy, :class:`~drive_il.algos.reward.model.LearnedReward`) parameterizes the
expert's planner: TTC-grid value iteration plus lookahead, hard argmax (or a softmax with
``planner.temperature``; a soft grid backup with ``soft_planning``).

Light to import: torch and the simulator load when training or a policy runs.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import TYPE_CHECKING, Any, Literal

from drive_il.algos.base import Demos, Result, at_least, check_finite_fields, records_curve
from drive_il.errors import DriveILError, one_of
from drive_il.planners.config import PlannerConfig, planner_field
from drive_il.spaces import N_FEATURES

if TYPE_CHECKING:
    import torch

    from drive_il.algos.reward.maxent_grid import GridDemos
    from drive_il.algos.reward.model import LearnedReward
    from drive_il.algos.reward.nets import RewardNet
    from drive_il.planners.ttc_vi import TTCPlanner

MODELS: tuple[Literal["deep", "linear"], ...] = ("deep", "linear")
HISTORY_KEYS = ("log_lik", "accuracy", "loss", "grad_norm", "reward_std", "wall_time_s")
"""Per-epoch figures of :func:`fit` (see :class:`MaxEntFit`)."""


# -- configuration -------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class MaxEntConfig:
    """MaxEnt IRL hyperparameters."""

    model: Literal["deep", "linear"] = "deep"
    """Reward model: ``deep`` (MLP over the features) or ``linear`` (``w . phi + b``)."""
    hidden_sizes: tuple[int, ...] = (32,)
    """Widths of the deep reward's hidden layers (ReLU); ignored by the linear reward. Chosen,
    with the weight decay, on validation seeds (``reports/maxent-50-h32``)."""
    lr: float = 3e-3
    """Adam learning rate."""
    weight_decay: float = 1e-3
    """Adam weight decay (L2 on the parameters)."""
    epochs: int = 40
    """Passes over the demonstrated states."""
    batch_size: int = 128
    """Demonstrated states (grid MDPs) per gradient step."""
    gamma: float = 0.9
    """Discount of the soft value iteration."""
    temperature: float = dataclasses.field(default=1.0, metadata={"flags": ("--soft-temperature",)})
    """Temperature tau of the soft value iteration and of the soft-optimal policy."""
    reward_bound: float = 10.0
    """Output bound B: ``r = B tanh(raw / B)`` (0: unbounded)."""
    reward_l2: float = 1e-3
    """Penalty on the mean squared reward over the batch's grid entries (reward scale)."""
    linear_skip: bool = False
    """Deep reward only: ``f(z) = w . z + b + g(z)`` -- a linear map beside the MLP ``g`` -- so the
    deep model contains the linear one, and ``residual_l2`` can hold the nonlinear part to what
    the demonstrations support."""
    residual_l2: float = 0.0
    """Penalty on the mean squared MLP part ``g`` over the batch's grid entries (with
    ``linear_skip``): 0 leaves ``g`` free, a large value fits the linear reward."""
    max_grad_norm: float = 10.0
    """Gradients are clipped to this global norm (0: no clipping); the norm before clipping is
    the one logged."""
    planner: PlannerConfig = planner_field()
    """Planner of the resulting policy (the expert's planner, scoring with the learned reward)."""
    absorbing_entropy: bool = True
    """In training, done successors (a certain collision, the grid's horizon) keep the soft value
    of an absorbing zero-reward state, ``tau log|A| / (1 - gamma)``, instead of 0. With 0,
    terminating also forfeits the entropy bonus (``tau log|A|`` a step), so the soft model values
    staying alive whatever the reward and the reward's level drifts; with the absorbing value
    the level means what it means to the planner: living pays iff the reward is > 0."""
    soft_planning: bool = False
    """The policy's grid value iteration is soft at ``temperature`` (as in training without
    ``absorbing_entropy``) instead of ``planner.soft_vi``."""
    lookahead_likelihood: bool = False
    """Explain each demonstrated action with the values the policy will decide on: the planner's
    lookahead ``Q_look(a)`` (the candidate's simulated steps, stored once per dataset, then the
    soft grid value where it ends; see
    :func:`~drive_il.algos.reward.soft_vi.lookahead_q_values`) instead of the grid root's soft Q.
    The demonstrator's choices that only its lookahead explains (a lane change that the grid calls
    safe but the simulation shows crashing) then constrain the reward. Off by default: validation
    seeds did not separate it from the grid likelihood (``reports/maxent-50-lookahead``)."""

    def policy_planner(self) -> PlannerConfig:
        """The planner configuration the IRL policy uses."""
        if self.soft_planning:
            return dataclasses.replace(self.planner, soft_vi=float(self.temperature))
        return self.planner

    @classmethod
    def fast(cls) -> MaxEntConfig:
        """Tiny setting for tests."""
        return cls(hidden_sizes=(16, 16), epochs=3, batch_size=32)

    def validate(self) -> None:
        check_finite_fields(self)
        one_of(self.model, MODELS, "reward model")
        if self.model == "deep" and (
            not self.hidden_sizes or any(int(h) < 1 for h in self.hidden_sizes)
        ):
            raise DriveILError(f"hidden_sizes must be positive widths, got {self.hidden_sizes}")
        if not (self.lr > 0 and self.weight_decay >= 0 and self.reward_l2 >= 0):
            raise DriveILError("lr must be > 0, weight_decay and reward_l2 >= 0")
        if self.residual_l2 < 0 or (self.residual_l2 > 0 and not self.linear_skip):
            raise DriveILError("residual_l2 must be >= 0 and needs linear_skip")
        at_least(self, 1, "epochs", "batch_size")
        if not 0.0 <= self.gamma <= 1.0:
            raise DriveILError(f"gamma must lie in [0, 1], got {self.gamma}")
        if not self.temperature > 0:
            raise DriveILError(f"temperature must be > 0, got {self.temperature}")
        if self.absorbing_entropy and self.gamma >= 1.0:
            raise DriveILError("absorbing_entropy needs gamma < 1")
        if self.reward_bound < 0 or self.max_grad_norm < 0:
            raise DriveILError("reward_bound and max_grad_norm must be >= 0")
        self.planner.validate()
        if self.lookahead_likelihood and self.planner.lookahead_steps < 1:
            raise DriveILError("lookahead_likelihood needs a planner with lookahead_steps >= 1")


# -- training ------------------------------------------------------------------------------------
@dataclasses.dataclass
class MaxEntFit:
    """A reward fitted by :func:`fit`: the torch module, its numpy twin and the learning curve."""

    net: RewardNet
    reward: LearnedReward
    history: dict[str, list[float]]
    """Per epoch: ``log_lik`` (mean log-likelihood of the demonstrated action class at the
    root), ``accuracy`` (greedy action in the demonstrated class), ``loss``, ``grad_norm`` (mean
    global norm before clipping), ``reward_std``, ``wall_time_s`` (cumulative)."""
    fit_time_s: float


def reward_model(cfg: MaxEntConfig, n_features: int = N_FEATURES) -> RewardNet:
    """The reward module of ``cfg`` (untrained)."""
    from drive_il.algos.reward.nets import reward_net

    if cfg.model == "linear":
        return reward_net((), cfg.reward_bound, n_features=n_features)
    return reward_net(cfg.hidden_sizes, cfg.reward_bound, cfg.linear_skip, n_features)


def _check_finite(x: torch.Tensor, what: str, where: str) -> None:
    import torch

    if not bool(torch.isfinite(x).all()):
        raise DriveILError(
            f"MaxEnt IRL: non-finite {what} at {where}; lower lr or temperature settings, or "
            "check the demonstrations (training stopped, nothing was saved)"
        )


def fit(cfg: MaxEntConfig, data: GridDemos, *, seed: int, progress: bool = False) -> MaxEntFit:
    """Fit ``r_theta`` so that the soft-optimal policies of the grid MDPs ``data`` explain the
    demonstrated actions (see the module doc). Pure: parameters are initialized under
    ``torch.random.fork_rng`` and minibatches come from an own generator."""
    import torch

    from drive_il.algos.reward.nets import learned_reward
    from drive_il.algos.reward.soft_vi import absorbing_soft_value, root_log_likelihood

    cfg.validate()
    look = data.lookahead if cfg.lookahead_likelihood else None
    if cfg.lookahead_likelihood and (
        look is None
        or look.steps_per_rollout != cfg.planner.lookahead_steps
        or look.radius != cfg.planner.lookahead_radius
    ):
        raise DriveILError(
            "lookahead_likelihood needs grid MDPs built with the policy's lookahead: "
            "build_grid_demos(..., lookahead=cfg.planner)"
        )

    n = len(data)
    n_t = data.grid_shape[2]
    classes = data.action_classes()
    v_abs = absorbing_soft_value(cfg.gamma, cfg.temperature) if cfg.absorbing_entropy else 0.0
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        net = reward_model(cfg, N_FEATURES)
    flat = data.phi.reshape(-1, N_FEATURES)
    mean = flat.mean(0)
    std = flat.std(0, unbiased=False)
    net.phi_mean.copy_(mean)
    net.phi_std.copy_(torch.where(std > 1e-6, std, torch.ones_like(std)))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(seed)

    hist: dict[str, list[float]] = {k: [] for k in HISTORY_KEYS}
    epochs: Any = range(cfg.epochs)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(epochs, desc=f"maxent-{cfg.model}", unit="epoch", leave=False)
        epochs = bar
    t_train = time.perf_counter()
    for epoch in epochs:
        perm = torch.randperm(n, generator=gen)
        sums = {"ll": 0.0, "hit": 0.0, "loss": 0.0, "gn": 0.0, "r2": 0.0, "r": 0.0, "m": 0}
        n_steps = 0
        for i in range(0, n, cfg.batch_size):
            idx = perm[i : i + cfg.batch_size]
            where = f"epoch {epoch + 1}, step {n_steps + 1}"
            phi = data.flat_phi(idx)
            ll, hit, r = root_log_likelihood(
                net,
                phi,
                data.next_state[idx],
                data.done[idx],
                data.root[idx],
                classes[idx],
                cfg.gamma,
                cfg.temperature,
                n_t,
                v_abs,
                None if look is None else (look.select(idx), data.acts[idx]),
            )
            _check_finite(r, "reward", where)
            loss = -ll.mean() + cfg.reward_l2 * (r**2).mean()
            if cfg.residual_l2 > 0:
                loss = loss + cfg.residual_l2 * (net.residual(phi) ** 2).mean()
            _check_finite(loss, "loss", where)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            grads = [p.grad for p in net.parameters() if p.grad is not None]
            gn = torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in grads]))
            _check_finite(gn, "gradient", where)
            if cfg.max_grad_norm > 0:
                torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
            opt.step()
            with torch.no_grad():
                b = len(idx)
                sums["ll"] += float(ll.sum())
                sums["hit"] += float(hit.float().sum())
                sums["loss"] += float(loss) * b
                sums["gn"] += float(gn)
                sums["r"] += float(r.sum())
                sums["r2"] += float((r**2).sum())
                sums["m"] += r.numel()
            n_steps += 1
        for p in net.parameters():
            _check_finite(p.detach(), "parameters", f"epoch {epoch + 1}")
        r_mean = sums["r"] / sums["m"]
        hist["log_lik"].append(sums["ll"] / n)
        hist["accuracy"].append(sums["hit"] / n)
        hist["loss"].append(sums["loss"] / n)
        hist["grad_norm"].append(sums["gn"] / n_steps)
        hist["reward_std"].append(math.sqrt(max(sums["r2"] / sums["m"] - r_mean**2, 0.0)))
        hist["wall_time_s"].append(time.perf_counter() - t_train)
        if bar is not None:
            bar.set_postfix(ll=f"{hist['log_lik'][-1]:.4f}", gn=f"{hist['grad_norm'][-1]:.3g}")
            bar.write(
                f"maxent-{cfg.model} epoch {epoch + 1}/{cfg.epochs}: "
                f"log_lik {hist['log_lik'][-1]:.4f}  acc {hist['accuracy'][-1]:.3f}  "
                f"grad_norm {hist['grad_norm'][-1]:.4g}",
                file=sys.stderr,
            )
    net.eval()
    return MaxEntFit(net, learned_reward(net), hist, time.perf_counter() - t_train)


def learner_name(cfg: MaxEntConfig) -> str:
    """The registered learner a config trains: ``maxent`` (deep) or ``maxent-linear``."""
    return "maxent-linear" if cfg.model == "linear" else "maxent"


def train(
    cfg: MaxEntConfig,
    demos: Demos,
    *,
    seed: int,
    progress: bool = False,
    workers: int = 1,
    grid: GridDemos | None = None,
) -> Result:
    """MaxEnt IRL on ``demos`` (re-simulated on ``demos.preset`` to build their grid MDPs, or
    ``grid``, built beforehand from these demonstrations, to train several models on one
    dataset). The policy is the planner with the learned reward, named ``maxent-MODEL``."""
    from drive_il.algos.reward.maxent_grid import build_grid_demos
    from drive_il.algos.reward.model import reward_state
    from drive_il.algos.reward.planner_policy import planner_policy
    from drive_il.checkpoints import plain
    from drive_il.envs import get_preset

    cfg.validate()
    t0 = time.perf_counter()
    env_steps = 0
    if grid is None:
        look_cfg = cfg.planner if cfg.lookahead_likelihood else None
        grid = build_grid_demos(
            demos.trajectories, demos.preset, lookahead=look_cfg, progress=progress
        )
        env_steps = len(grid)
    elif grid.preset != get_preset(demos.preset).name:
        raise DriveILError(
            f"grid MDPs were built on preset {grid.preset!r} but the demonstrations were "
            f"recorded on {demos.preset!r}"
        )
    elif grid.seeds != tuple(int(tr.seed) for tr in demos.trajectories):
        raise DriveILError("the grid MDPs were built from other demonstrations")
    build_time = time.perf_counter() - t0
    res = fit(cfg, grid, seed=seed, progress=progress)
    h = res.history
    stats: dict[str, Any] = {  # not "model": the bench's row names the saved file so
        "reward_model": cfg.model,
        "epochs": len(h["log_lik"]),
        "n_states": len(grid),
        "n_episodes": len(grid.seeds),
        "preset": grid.preset,
        "final_log_lik": h["log_lik"][-1],
        "final_accuracy": h["accuracy"][-1],
        "final_grad_norm": h["grad_norm"][-1],
        "build_time_s": build_time,
        "fit_time_s": res.fit_time_s,
    }
    if res.reward.is_linear:
        stats["weights"] = res.reward.linear_weights()
    records = [
        {"epoch": e + 1, **{k: h[k][e] for k in HISTORY_KEYS}} for e in range(len(h["log_lik"]))
    ]
    planner = cfg.policy_planner()
    return Result(
        algo=learner_name(cfg),
        policy=planner_policy(res.reward, planner, f"maxent-{cfg.model}"),
        config=cfg,
        model={"reward": reward_state(res.reward), "planner": plain(dataclasses.asdict(planner))},
        train_time_s=time.perf_counter() - t0,
        demos=len(demos),
        demo_steps=demos.steps,
        expert_labels=demos.steps,
        env_steps=env_steps,
        stats=stats,
        records=records,
    )


def load_policy(model: dict[str, Any], name: str) -> TTCPlanner:
    """The planner with the saved learned reward."""
    from drive_il.algos.base import config_from_dict
    from drive_il.algos.reward.model import reward_from_state
    from drive_il.algos.reward.planner_policy import planner_policy

    planner = config_from_dict(PlannerConfig, model["planner"])
    return planner_policy(reward_from_state(model["reward"]), planner, name)


# -- the bench's hooks ---------------------------------------------------------------------------
def bench_curves(res: Result) -> list[dict[str, Any]]:
    """The learning curve: the demonstrations' mean log-likelihood per epoch."""
    return records_curve(
        res,
        "maxent_learning_curve",
        "epoch",
        "log_lik",
        xlabel="epoch",
        ylabel="demonstrations' mean log-likelihood",
    )


def bench_tables(res: Result) -> dict[str, list[dict[str, Any]]]:
    """No table in the report (the learning curve is a plot)."""
    return {}
