"""Resolve a POLICY argument to a :class:`~drive_il.types.Policy`.

Forms (one grammar for ``eval``, ``video``, ``ope`` and the Python API)::

    random                       uniform over the five meta-actions
    expert:NAME                  the planner expert, greedy
    expert:NAME@T                softmax(Q / T) over the planner's Q-values (T >= 0; 0: greedy)
    expert:NAME+eps=E            epsilon-greedy: (1 - E) greedy + E uniform (0 <= E <= 1)
    expert:NAME@T+eps=E          the softmax mixed with a uniform share E
    rung:LADDER/RUNG             one rung of a ladder of suboptimal demonstrators
                                 (experts/ladder-NAME.toml; :mod:`drive_il.ladder`)
    PATH                         a model saved by any learner (``drive-il train ... --out PATH``)
    greedy:POLICY                any of these acting with its most likely action

A saved model loads with ``torch.load(weights_only=True)`` (no arbitrary pickles); its kind
selects the learner that rebuilds it (:func:`drive_il.algos.registry.load_model`). Every part
of a spec is checked before the policy is built: an unknown name, a NaN or negative
temperature, an epsilon outside [0, 1] are one-line errors.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from drive_il.errors import DriveILError
from drive_il.planners.config import q_to_probs
from drive_il.planners.noisy import EpsilonGreedyPolicy as EpsilonGreedyPolicy
from drive_il.planners.noisy import check_epsilon as check_epsilon
from drive_il.types import Policy, ProbsPolicy, RandomPolicy

if TYPE_CHECKING:
    from drive_il.ladder import LadderSpec, Rung

SPEC_FORMS = (
    "'random', 'expert:NAME[@T][+eps=E]', 'rung:LADDER/RUNG', a saved model path or 'greedy:POLICY'"
)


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
        return q_to_probs(self.policy.action_probs(obs, env), 0.0)

    def batch_probs(self, obs: Any) -> Any:
        """One-hot rows for a batch of observations (observation-only policies)."""
        inner = getattr(self.policy, "batch_probs", None)
        if inner is None:
            raise DriveILError(f"policy {self.name} needs the simulator, not only observations")
        return q_to_probs(inner(obs), 0.0)


def check_temperature(temperature: float) -> float:
    """A softmax temperature: finite and >= 0 (0: greedy)."""
    from drive_il.experts import check_temperature as check

    return check(temperature)


def behavior_spec(expert_name: str, *, temperature: float | None, epsilon: float | None) -> str:
    """The spec of a noisy expert: ``expert:NAME@T`` (softmax), ``expert:NAME+eps=E``
    (epsilon-greedy) or ``expert:NAME@T+eps=E`` (softmax mixed with a uniform share E)."""
    if temperature is None and epsilon is None:
        raise DriveILError(
            "give a temperature (softmax), an epsilon (epsilon-greedy) or both (softmax mixed "
            "with a uniform share epsilon)"
        )
    spec = f"expert:{expert_name}"
    if temperature is not None:
        spec += f"@{check_temperature(temperature):g}"
    if epsilon is not None:
        spec += f"+eps={check_epsilon(epsilon):g}"
    return spec


def behavior_policy(
    expert_name: str, *, temperature: float | None = None, epsilon: float | None = None
) -> Policy:
    """The noisy expert named by :func:`behavior_spec`."""
    from drive_il.experts import load_expert

    spec = behavior_spec(expert_name, temperature=temperature, epsilon=epsilon)
    if epsilon is None:
        return load_expert(expert_name, temperature=float(temperature or 0.0))
    return EpsilonGreedyPolicy(
        load_expert(expert_name), epsilon, name=spec, temperature=float(temperature or 0.0)
    )


def _number(text: str, what: str, spec: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise DriveILError(f"bad {what} {text!r} in policy {spec!r}") from None


def parse_expert_spec(spec: str) -> tuple[str, float | None, float | None]:
    """``expert:NAME[@T][+eps=E]`` -> (NAME, T or None, E or None), checked."""
    body = spec[len("expert:") :]
    body, has_eps, eps_text = body.partition("+eps=")
    name, has_t, t_text = body.partition("@")
    if not name:
        raise DriveILError(f"policy {spec!r} names no expert (expert:NAME)")
    temperature = epsilon = None
    try:
        if has_t:
            temperature = check_temperature(_number(t_text, "temperature", spec))
        if has_eps:
            epsilon = check_epsilon(_number(eps_text, "epsilon", spec))
    except DriveILError as e:
        raise DriveILError(f"policy {spec!r}: {e}") from None
    return name, temperature, epsilon


def parse_rung_spec(spec: str) -> tuple[LadderSpec, Rung]:
    """``rung:LADDER/RUNG`` -> (the ladder, its rung), checked: the ladder file parses and
    names the rung."""
    from drive_il.ladder import load_ladder

    ladder_name, slash, rung_name = spec[len("rung:") :].rpartition("/")
    if not slash or not ladder_name or not rung_name:
        raise DriveILError(f"policy {spec!r} names no rung (rung:LADDER/RUNG)")
    ladder = load_ladder(ladder_name)
    for rung in ladder.rungs:
        if rung.name == rung_name:
            return ladder, rung
    names = ", ".join(r.name for r in ladder.rungs)
    raise DriveILError(f"policy {spec!r}: ladder {ladder.name} has no rung {rung_name!r} ({names})")


def check_policy_spec(spec: str) -> None:
    """Cheap checks of a spec (names, numbers, file existence), before anything is loaded."""
    if not isinstance(spec, str) or not spec.strip():
        raise DriveILError(f"empty policy; use {SPEC_FORMS}")
    if spec == "random":
        return
    if spec.startswith("greedy:"):
        check_policy_spec(spec[len("greedy:") :])
        return
    if spec.startswith("expert:"):
        from drive_il.experts import load_spec

        name, _, _ = parse_expert_spec(spec)
        load_spec(name)
        return
    if spec.startswith("rung:"):
        parse_rung_spec(spec)
        return
    path = Path(spec)
    if not path.is_file():
        what = "is a folder" if path.is_dir() else "is not a file"
        raise DriveILError(f"unknown policy {spec!r} ({what}); use {SPEC_FORMS}")


def load_policy(spec: str) -> Policy:
    """A policy from its spec (see the module docstring)."""
    check_policy_spec(spec)
    if spec == "random":
        return RandomPolicy()
    if spec.startswith("greedy:"):
        return Greedy(load_policy(spec[len("greedy:") :]), name=spec)
    if spec.startswith("expert:"):
        name, temperature, epsilon = parse_expert_spec(spec)
        if epsilon is None:
            from drive_il.experts import load_expert

            return load_expert(name, temperature=temperature or 0.0)
        return behavior_policy(name, temperature=temperature, epsilon=epsilon)
    if spec.startswith("rung:"):
        ladder, rung = parse_rung_spec(spec)
        return rung.policy(ladder.name)
    from drive_il.algos.registry import load_model

    return load_model(spec)


def observation_probs(policy: Policy, obs: Any) -> Any:
    """(N, N_ACTIONS) float64 distributions of an observation-only policy on a batch of
    observations: its ``batch_probs`` when it has one, else ``action_probs`` row by row."""
    batch = getattr(policy, "batch_probs", None)
    if batch is not None:
        return np.asarray(batch(obs), dtype=np.float64)
    return np.stack([np.asarray(policy.action_probs(o, None), dtype=np.float64) for o in obs])


def plain(x: Any) -> Any:
    """Kept for the modules not yet moved: :func:`drive_il.checkpoints.plain`."""
    from drive_il.checkpoints import plain as _plain

    return _plain(x)


def save_checkpoint(path: str | Path, kind: str, payload: dict[str, Any]) -> Path:
    """Kept for the modules not yet moved: :func:`drive_il.checkpoints.save_checkpoint`."""
    from drive_il.checkpoints import save_checkpoint as _save

    return _save(path, kind, payload)
