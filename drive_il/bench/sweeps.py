"""Sweep presets: ``smoke`` (CI, < 3 min on 2 cores), ``quick`` (< 20 min), ``full`` (a cluster).

A sweep is built from the algorithms of :func:`drive_il.bench.runs.algorithms`; learners
that are not registered (not yet part of this version) are left out, never faked.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from drive_il.bench.store import RunSpec, make_spec
from drive_il.errors import DriveILError, one_of

REFERENCE_ALGOS = ("expert", "random", "demos", "ope")
"""Registered run kinds that are not learners (references, data, the OPE phase)."""


@dataclasses.dataclass(frozen=True)
class SweepPreset:
    name: str
    preset: str
    """Training preset."""
    eval_presets: tuple[str, ...]
    """Evaluation presets (the first is the main one; others test transfer)."""
    seeds: tuple[int, ...]
    budgets: tuple[int, ...]
    """Expert demonstration episodes for the learners."""
    eval_episodes: int
    transfer_eval_episodes: int
    learners: tuple[str, ...]
    styles: tuple[str, ...] = ("fast",)
    """Expert styles evaluated as references."""
    compounding_episodes: int = 0
    """Expert-labeled evaluation episodes for BC/DAgger's compounding-error curves (largest
    budget only; 0: none)."""
    round_eval: int = 0
    """Evaluation episodes after each DAgger round (0: none)."""
    planner_learner_seeds: tuple[int, ...] = (0,)
    """Seeds of the planner-based learners (apprenticeship, MaxEnt), run at the largest budget
    only: each of their evaluation episodes costs a planner decision per step."""
    learner_options: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()
    """Per-learner options, e.g. (("apprenticeship", (("iterations", 10),)),)."""
    ope_episodes: int = 0
    """Logged behavior episodes for the off-policy evaluation of the learned policies (0: none)."""
    expert: str = "fast"
    """The demonstrator: it gives the demonstrations and DAgger's labels, logs the OPE behavior
    data, and normalizes the scores (1 = its return on the evaluation seeds)."""


SWEEPS: dict[str, SweepPreset] = {
    "smoke": SweepPreset(
        name="smoke",
        preset="tiny",
        eval_presets=("tiny",),
        seeds=(0,),
        budgets=(4,),
        eval_episodes=6,
        transfer_eval_episodes=0,
        learners=(
            "bc",
            "dagger",
            "imitation-bc",
            "apprenticeship",
            "maxent",
            "mwal",
            "trex",
            "preferences",
            "birl",
            "brex",
            "gcl",
            "gail",
            "airl",
        ),
        compounding_episodes=2,
        round_eval=2,
        ope_episodes=10,
        learner_options=(
            ("apprenticeship", (("iterations", 2), ("mu_episodes", 2))),
            ("maxent", (("epochs", 3),)),
            ("trex", (("snippet_length", 4),)),  # the tiny preset's episodes are 8 steps
            ("gail", (("batch_size", 16),)),  # 4 demonstrations: 32 demonstrated steps
            ("airl", (("batch_size", 16),)),
        ),
    ),
    "quick": SweepPreset(
        name="quick",
        preset="fast",
        eval_presets=("fast",),
        seeds=(0, 1, 2),
        budgets=(5, 20),
        eval_episodes=20,
        transfer_eval_episodes=0,
        learners=(
            "bc",
            "dagger",
            "imitation-bc",
            "imitation-dagger",
            "apprenticeship",
            "maxent",
            "maxent-linear",
        ),
        styles=("fast", "right_lane", "cautious"),
        compounding_episodes=10,
        round_eval=5,
        ope_episodes=50,
        learner_options=(
            ("apprenticeship", (("iterations", 6), ("mu_episodes", 6))),
            ("maxent", (("epochs", 30),)),
            ("maxent-linear", (("epochs", 30),)),
        ),
    ),
    "offline": SweepPreset(
        name="offline",
        preset="fast",
        eval_presets=("fast",),
        seeds=(0, 1, 2),
        budgets=(20,),
        eval_episodes=50,
        transfer_eval_episodes=0,
        learners=("bc", "bc-greedy", "filtered-bc", "fqi", "cql", "bcq"),
    ),
    "full": SweepPreset(
        name="full",
        preset="fast",
        eval_presets=("fast", "full"),
        seeds=(0, 1, 2, 3, 4),
        budgets=(1, 2, 5, 10, 25, 50),
        eval_episodes=100,
        transfer_eval_episodes=30,
        learners=(
            "bc",
            "dagger",
            "imitation-bc",
            "imitation-dagger",
            "apprenticeship",
            "maxent",
            "maxent-linear",
            "imitation-gail",
            "imitation-airl",
            "gcl",
            "gail",
            "airl",
            "mwal",
            "trex",
            "drex",
            "preferences",
            "imitation-preferences",
            "birl",
            "brex",
        ),
        styles=("fast", "right_lane", "cautious", "middle_lane", "nasty"),
        compounding_episodes=30,
        round_eval=20,
        ope_episodes=200,
        planner_learner_seeds=(0, 1, 2),
        learner_options=(("apprenticeship", (("iterations", 20), ("mu_episodes", 20))),),
    ),
}


OVERRIDABLE = ("learners", "budgets", "seeds", "styles", "eval_episodes", "expert")
"""Sweep fields ``drive-il bench`` can override from the command line."""


def sweep_preset(name: str, overrides: dict[str, Any] | None = None) -> SweepPreset:
    """The sweep preset ``name`` with ``overrides`` (fields of :data:`OVERRIDABLE`) applied and
    checked: known learners, styles and demonstrator, positive budgets and episode counts, seeds
    >= 0. The demonstrator stays among the styles: the normalized score needs it."""
    from drive_il.algos.registry import LEARNERS
    from drive_il.bench.runs import algorithms
    from drive_il.experts import DEFAULT_EXPERT, available_experts

    algos = algorithms()

    one_of(name, SWEEPS, "bench preset")
    ov = {k: v for k, v in (overrides or {}).items() if v is not None}
    bad = sorted(set(ov) - set(OVERRIDABLE))
    if bad:
        raise DriveILError(f"cannot override sweep field(s) {bad}; choose from {OVERRIDABLE}")
    for key in ("learners", "budgets", "seeds", "styles"):
        if key in ov:
            ov[key] = tuple(ov[key])
            if not ov[key] and key != "styles":
                raise DriveILError(f"--{key} needs at least one value")
    unknown = [a for a in ov.get("learners", ()) if a not in algos or a in REFERENCE_ALGOS]
    if unknown:
        learners = sorted(a for a in algos if a not in REFERENCE_ALGOS)
        raise DriveILError(f"unknown learner(s) {unknown}; choose from {', '.join(learners)}")
    for a in ov.get("learners", ()):
        if a in LEARNERS:
            LEARNERS[a].check_available()
    styles = [s for s in ov.get("styles", ()) if s not in available_experts()]
    if styles:
        raise DriveILError(f"unknown expert style(s) {styles}; choose from {available_experts()}")
    expert = ov.get("expert", DEFAULT_EXPERT)
    one_of(expert, available_experts(), "expert")
    styles_now = ov.get("styles", SWEEPS[name].styles)
    if expert not in styles_now:
        # The normalized score is measured against the demonstrator on the same seeds.
        ov["styles"] = (expert, *styles_now)
    from drive_il.seeds import DEMO_SEED_STRIDE, MAX_EPISODES, MAX_TRAINING_SEED

    if any(not 1 <= int(b) <= DEMO_SEED_STRIDE for b in ov.get("budgets", ())):
        raise DriveILError(
            f"budgets must lie in 1 .. {DEMO_SEED_STRIDE} demonstration episodes, "
            f"got {ov['budgets']}"
        )
    if any(not 0 <= int(x) <= MAX_TRAINING_SEED for x in ov.get("seeds", ())):
        raise DriveILError(
            f"training seeds must lie in 0 .. {MAX_TRAINING_SEED} (their episode seeds stay "
            f"below the validation and evaluation seeds), got {ov['seeds']}"
        )
    if "eval_episodes" in ov and not 1 <= int(ov["eval_episodes"]) <= MAX_EPISODES:
        raise DriveILError(
            f"eval episodes must lie in 1 .. {MAX_EPISODES}, got {ov['eval_episodes']}"
        )
    return dataclasses.replace(SWEEPS[name], **ov)


def build_sweep(name: str, overrides: dict[str, Any] | None = None) -> list[RunSpec]:
    """The runs of a sweep preset (with ``overrides``, see :func:`sweep_preset`), phase by
    phase."""
    return sweep_runs(sweep_preset(name, overrides))


def sweep_runs(sw: SweepPreset) -> list[RunSpec]:
    """The runs of a checked sweep (from :func:`sweep_preset`), phase by phase."""
    from drive_il.bench.runs import algorithms

    algos = algorithms()

    specs: list[RunSpec] = []
    main_eval = sw.eval_presets[0]
    for ev in sw.eval_presets:
        n = sw.eval_episodes if ev == main_eval else sw.transfer_eval_episodes
        for style in sw.styles:
            specs.append(
                make_spec(
                    "expert",
                    phase=1,
                    seed=0,
                    budget=0,
                    preset=sw.preset,
                    eval_preset=ev,
                    eval_episodes=n,
                    options={"expert": style, "label": style},
                )
            )
        specs.append(
            make_spec(
                "random",
                phase=1,
                seed=0,
                budget=0,
                preset=sw.preset,
                eval_preset=ev,
                eval_episodes=n,
            )
        )
    for seed in sw.seeds:
        specs.append(
            make_spec(
                "demos",
                phase=0,
                seed=seed,
                budget=max(sw.budgets),
                preset=sw.preset,
                eval_preset=main_eval,
                eval_episodes=0,
                options={"expert": sw.expert},
            )
        )
    learners = [a for a in sw.learners if a in algos]
    transfer = {}
    if len(sw.eval_presets) > 1 and sw.transfer_eval_episodes > 0:
        transfer = {"transfer": sw.eval_presets[1], "transfer_episodes": sw.transfer_eval_episodes}
    from drive_il.algos.registry import LEARNERS

    for algo in learners:
        entry = LEARNERS.get(algo)
        demonstrator = entry.demonstrator if entry is not None else None
        opts: dict[str, Any] = {"expert": demonstrator or sw.expert, **transfer}
        if algo in ("bc", "dagger") and sw.compounding_episodes:
            opts.update(compounding=sw.compounding_episodes, curves_budget=max(sw.budgets))
        if algo == "dagger" and sw.round_eval:
            opts["round_eval"] = sw.round_eval
        opts.update(dict(sw.learner_options).get(algo, ()))
        planner_based = is_planner_based(algo)
        for seed in sw.planner_learner_seeds if planner_based else sw.seeds:
            for budget in (max(sw.budgets),) if planner_based else sw.budgets:
                specs.append(
                    make_spec(
                        algo,
                        seed=seed,
                        budget=budget,
                        preset=sw.preset,
                        eval_preset=main_eval,
                        eval_episodes=sw.eval_episodes,
                        options=opts,
                    )
                )
    if sw.ope_episodes and "ope" in algos:
        specs.append(
            make_spec(
                "ope",
                phase=2,
                seed=0,
                budget=sw.ope_episodes,
                preset=sw.preset,
                eval_preset=main_eval,
                eval_episodes=0,
                options={"expert": sw.expert},
            )
        )
    return specs


def is_planner_based(algo: str) -> bool:
    """Whether a registered learner's policy is the planner driven by a learned reward (its
    registry entry's ``planner_based``): each of its evaluation episodes costs a planner
    decision per step."""
    from drive_il.algos.registry import LEARNERS

    entry = LEARNERS.get(algo)
    return entry is not None and entry.planner_based


def skipped_learners(sw: SweepPreset) -> Sequence[str]:
    """Learners a sweep asks for that this version does not provide."""
    from drive_il.bench.runs import algorithms

    algos = algorithms()

    return [a for a in sw.learners if a not in algos]
