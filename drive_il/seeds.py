"""Every seed range in one place. The bands never overlap, so no evaluation episode was ever
seen in training, and final figures come from a band nobody looked at while developing.

==============  ======================  =====================================================
band            seeds                   used for
==============  ======================  =====================================================
training        [0, 200_000)            demonstrations and a learner's own training episodes:
                                        training seed ``s`` owns ``[s * 10_000, (s + 1) * 10_000)``
validation      [200_000, 500_000)      choosing defaults and hyperparameters
rollouts        [500_000, 1_000_000)    learners' extra rollouts (apprenticeship's feature
                                        expectations, graded demonstrations, timing runs)
evaluation      [1_000_000, 5_000_000)  the numbers in reports
logs            [5_000_000, 6_000_000)  behaviour logs for off-policy evaluation
holdout         [9_000_000, 10_000_000) final acceptance figures, measured once
==============  ======================  =====================================================

An environment episode is fully determined by its seed and the actions taken
(``reset(seed=s)``), so these ranges are all the bookkeeping that fairness needs.
"""

from __future__ import annotations

import dataclasses

from drive_il.errors import DriveILError


@dataclasses.dataclass(frozen=True)
class SeedBand:
    """A half-open range of episode seeds ``[start, stop)`` with one purpose."""

    name: str
    start: int
    stop: int

    def __contains__(self, seed: object) -> bool:
        return isinstance(seed, int) and self.start <= seed < self.stop

    def holds(self, first: int, count: int) -> bool:
        """Whether ``first .. first + count - 1`` all lie in the band."""
        return self.start <= first and first + count <= self.stop

    def __str__(self) -> str:
        return f"{self.name} seeds [{self.start:,}, {self.stop:,})"


TRAINING = SeedBand("training", 0, 200_000)
VALIDATION = SeedBand("validation", 200_000, 500_000)
ROLLOUTS = SeedBand("rollout", 500_000, 1_000_000)
EVALUATION = SeedBand("evaluation", 1_000_000, 5_000_000)
LOGS = SeedBand("logging", 5_000_000, 6_000_000)
HOLDOUT = SeedBand("holdout", 9_000_000, 10_000_000)
BANDS = (TRAINING, VALIDATION, ROLLOUTS, EVALUATION, LOGS, HOLDOUT)

TRAIN_SEED_BASE = TRAINING.start
VALIDATION_SEED_BASE = VALIDATION.start
ROLLOUT_SEED_BASE = ROLLOUTS.start
EVAL_SEED_BASE = EVALUATION.start
LOG_SEED_BASE = LOGS.start
LOG_SEED_END = LOGS.stop
TEST_SEED_BASE = HOLDOUT.start

DEMO_SEED_STRIDE = 10_000
"""Episode seeds per training seed: training seed ``s`` owns ``[s * stride, (s + 1) * stride)``."""
MAX_TRAINING_SEED = TRAINING.stop // DEMO_SEED_STRIDE - 1
"""The largest training seed (its block still lies in the training band)."""
MAX_EPISODES = 100_000
"""Upper bound on the episodes of one command (a seed list is built up front)."""


def band_of(seed: int) -> SeedBand | None:
    """The band holding ``seed`` (None between bands)."""
    return next((b for b in BANDS if seed in b), None)


def check_training_seed(seed: int) -> int:
    """``seed`` if it is a training seed (0 .. :data:`MAX_TRAINING_SEED`), else a one-line
    error: its episode block would reach the validation or evaluation seeds."""
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise DriveILError(f"training seed must be an integer, got {seed!r}")
    if not 0 <= seed <= MAX_TRAINING_SEED:
        raise DriveILError(
            f"training seed {seed} is out of range: training seeds are 0 .. {MAX_TRAINING_SEED} "
            f"(seed s owns episode seeds [s * {DEMO_SEED_STRIDE}, (s + 1) * {DEMO_SEED_STRIDE}), "
            f"all in the {TRAINING})"
        )
    return seed


def check_count(episodes: int, what: str = "episodes") -> int:
    """``episodes`` if it lies in 1 .. :data:`MAX_EPISODES`."""
    if isinstance(episodes, bool) or not isinstance(episodes, int):
        raise DriveILError(f"{what} must be an integer, got {episodes!r}")
    if not 1 <= episodes <= MAX_EPISODES:
        raise DriveILError(f"{what} must lie in 1 .. {MAX_EPISODES:,}, got {episodes}")
    return episodes


def episode_block(seed: int) -> range:
    """All episode seeds of training seed ``seed``."""
    first = check_training_seed(seed) * DEMO_SEED_STRIDE
    return range(first, first + DEMO_SEED_STRIDE)


def demo_seeds(seed: int, episodes: int) -> list[int]:
    """The first ``episodes`` seeds of training seed ``seed``'s block: demonstration sets of
    one training seed are nested (a smaller budget is a prefix), and different training seeds'
    sets are disjoint."""
    check_count(episodes)
    if episodes > DEMO_SEED_STRIDE:
        raise DriveILError(
            f"{episodes} demonstrations exceed the {DEMO_SEED_STRIDE} episode seeds a training "
            "seed owns"
        )
    return list(episode_block(seed)[:episodes])


def seed_range(first: int, episodes: int, allowed: tuple[SeedBand, ...], what: str) -> list[int]:
    """``first .. first + episodes - 1`` if they all lie in one of the ``allowed`` bands."""
    check_count(episodes)
    if isinstance(first, bool) or not isinstance(first, int):
        raise DriveILError(f"{what} seed must be an integer, got {first!r}")
    if not any(b.holds(first, episodes) for b in allowed):
        where = band_of(first)
        at = f" (seed {first:,} is a {where.name} seed)" if where else ""
        raise DriveILError(
            f"{what} seeds {first:,} .. {first + episodes - 1:,} must lie within one of: "
            + "; ".join(map(str, allowed))
            + at
        )
    return list(range(first, first + episodes))


def eval_seeds(episodes: int, seed: int = EVAL_SEED_BASE) -> list[int]:
    """Seeds of an evaluation: in the validation, evaluation or holdout band."""
    return seed_range(seed, episodes, (VALIDATION, EVALUATION, HOLDOUT), "evaluation")


def log_seeds(episodes: int, seed: int = LOG_SEED_BASE) -> list[int]:
    """Seeds of a behavior log: in the logging band."""
    return seed_range(seed, episodes, (LOGS,), "logged behavior")
