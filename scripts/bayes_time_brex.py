"""Time Bayesian REX's sampler: 100,000 Metropolis-Hastings steps (one chain, and four chains of
25,000) over Bradley-Terry preferences among 40 trajectories (every pair: 780 preferences) with
11 features: the sizes ``drive-il train brex`` builds from 20 demonstrations and 4 noise levels
of 5 rollouts. Run it on one core:

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 taskset -c 0 python scripts/bayes_time_brex.py
"""

from __future__ import annotations

import time

import numpy as np

from drive_il.algos.reward import brex
from drive_il.algos.reward.posterior import SamplerConfig, run_sampler


def main() -> None:
    rng = np.random.default_rng(0)
    m, k = 40, 11
    counts = rng.standard_normal((m, k)) * 5
    ranked = brex.Ranked(counts, rng.standard_normal(m), tuple(f"t{i}" for i in range(m)))
    pairs = ranked.pairs()
    log_density = brex.bradley_terry_log_likelihood(counts, pairs, 1.0)
    for chains, steps in ((1, 100_000), (4, 25_000)):
        cfg = SamplerConfig(chains=chains, samples=steps, burn_in=1000)
        t0 = time.perf_counter()
        ch = run_sampler(log_density, k, cfg, np.random.default_rng(1), False, "brex")
        d = ch.diagnostics()
        print(
            f"{chains} chain(s) x {steps} steps, {len(pairs)} pairs: "
            f"{time.perf_counter() - t0:.1f} s, acceptance {d['accept_rate']:.2f}, "
            f"R-hat {d['rhat_max']:.3f}, ESS min {d['ess_min']:.0f}"
        )


if __name__ == "__main__":
    main()
