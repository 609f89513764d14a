"""Metropolis-Hastings for reward posteriors, and the diagnostics a user needs to trust it.
Pure numpy (light).

Sampler (Ramachandran & Amir 2007; Brown et al. 2020, as in Brown's public ``birl`` and
``bayesianrex`` code): several chains, each a random walk
``w' = normalize(w + sigma eps)``, ``eps ~ N(0, I)``, on the unit sphere of reward weights
(``sphere=True``; the proposal density depends only on the angle between ``w`` and ``w'``, so it
is symmetric and the acceptance probability is ``min(1, p(w') / p(w))`` for a density with
respect to the uniform measure on the sphere), or the plain Gaussian random walk
``w' = w + sigma eps`` in R^d (``sphere=False``). The log-density is evaluated for all chains at
once (``log_density(W (C, d)) -> (C,)``), so a batched likelihood pays one call per step.

During burn-in the step adapts (Roberts & Rosenthal's batch rule, ``log sigma += (a_batch -
target) / sqrt(batch number)`` per chain, ``a_batch`` the acceptance rate of the last
:data:`ADAPT_BATCH` steps) towards ``target_accept``; after burn-in it is fixed, so the kept
samples come from a time-homogeneous chain. Every ``thin``-th state after burn-in is kept.

With ``adapt_cov`` (Euclidean walk only: a full-covariance step projected on the sphere would not
be symmetric) the proposal also learns the target's shape (Haario, Saksman & Tamminen 2001):
at half and again at three quarters of the burn-in, ``w' = w + sigma L eps`` with ``L L^T``
the pooled covariance of all chains' states over the preceding quarter of the burn-in and
``sigma`` reset to ``2.38 / sqrt(d)``, then adapted as above until burn-in ends (fixed
afterwards). A posterior that is
sharp along some directions and flat along others (nearly collinear features) then mixes at
the rate of a well-conditioned one.

Diagnostics (Gelman et al., *Bayesian Data Analysis*, 3rd ed., ch. 11; Vehtari et al. 2021):

* split R-hat: each chain cut in halves, ``R = sqrt(((n - 1) / n W + B / n) / W)`` with ``W``
  the mean within-half variance and ``B / n`` the variance of the half means;
* effective sample size: ``C n / (1 + 2 sum_t rho_t)``, ``rho_t = 1 - (W - mean_c acov_c(t)) /
  var_plus`` summed over Geyer's initial positive sequence (pairs ``rho_{2k} + rho_{2k+1}`` while
  positive, made monotone).

High-confidence quantiles (Brown & Niekum 2018): the upper ``1 - delta`` confidence bound on the
``alpha``-quantile of a loss from N posterior samples is the sorted loss of rank
``k = ceil(N alpha + z_{1 - delta} sqrt(N alpha (1 - alpha)) - 0.5)`` (1-based, clipped to
1 .. N; the normal approximation of the binomial order-statistic bound; :func:`var_bound`).
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from drive_il.errors import DriveILError

LogDensity = Callable[[np.ndarray], np.ndarray]
"""(C, d) parameters -> (C,) log-densities (up to a constant; -inf outside the support)."""

ADAPT_BATCH = 50
"""Steps per step-size adaptation during burn-in."""
MIN_STEP, MAX_STEP = 1e-6, 10.0


@dataclasses.dataclass(frozen=True, eq=False)
class Chains:
    """The kept states of C chains: ``samples`` (C, N, d), ``log_post`` (C, N)."""

    samples: np.ndarray
    log_post: np.ndarray
    accept_rate: np.ndarray
    """(C,) acceptance rate of the steps after burn-in."""
    step: np.ndarray
    """(C,) proposal step after adaptation."""
    iterations: int
    """Steps per chain, burn-in included."""
    burn_in: int
    thin: int
    time_s: float
    """Wall time of the sampling."""
    chol: np.ndarray | None = None
    """(d, d) covariance factor of the proposal after adaptation (None: isotropic)."""
    last_state: np.ndarray | None = None
    """(C, d) the chains' final states in the sampler's own space (a warm start's init)."""

    @property
    def n_chains(self) -> int:
        return int(self.samples.shape[0])

    def flat(self) -> np.ndarray:
        """All kept samples (C N, d)."""
        return self.samples.reshape(-1, self.samples.shape[-1])

    def map_sample(self) -> np.ndarray:
        """The kept sample of highest log-posterior (d,)."""
        c, i = np.unravel_index(int(np.argmax(self.log_post)), self.log_post.shape)
        return self.samples[c, i].copy()

    def diagnostics(self) -> dict[str, Any]:
        """Acceptance, the worst split R-hat and the smallest ESS over coordinates, per chain
        steps (what ``drive-il train birl`` prints)."""
        rhat = split_rhat(self.samples)
        ess = effective_sample_size(self.samples)
        return {
            "chains": self.n_chains,
            "kept_per_chain": int(self.samples.shape[1]),
            "iterations": self.iterations,
            "burn_in": self.burn_in,
            "thin": self.thin,
            "accept_rate": float(np.mean(self.accept_rate)),
            "accept_rate_min": float(np.min(self.accept_rate)),
            "step": float(np.mean(self.step)),
            "rhat_max": float(np.nanmax(rhat)) if np.isfinite(rhat).any() else float("nan"),
            "ess_min": float(np.nanmin(ess)) if np.isfinite(ess).any() else float("nan"),
            "sampling_time_s": self.time_s,
        }


def check_sampler_args(chains: int, iterations: int, burn_in: int, thin: int, step: float) -> None:
    """One-line errors for settings the sampler cannot run (configs call it in ``validate``)."""
    for name, v in (("chains", chains), ("samples", iterations), ("thin", thin)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise DriveILError(f"{name} must be an integer >= 1, got {v!r}")
    if isinstance(burn_in, bool) or not isinstance(burn_in, (int, np.integer)) or burn_in < 0:
        raise DriveILError(f"burn_in must be an integer >= 0, got {burn_in!r}")
    if burn_in >= iterations:
        raise DriveILError(
            f"burn_in ({burn_in}) must be less than the number of samples ({iterations})"
        )
    if not (math.isfinite(step) and 0.0 < step <= 1.0):
        raise DriveILError(f"proposal step must lie in (0, 1], got {step}")


def unit_rows(w: np.ndarray) -> np.ndarray:
    """Rows scaled to unit L2 norm (a zero row is an error: it has no direction)."""
    w = np.asarray(w, dtype=float)
    n = np.linalg.norm(w, axis=-1, keepdims=True)
    if (n <= 0).any() or not np.isfinite(n).all():
        raise DriveILError("a reward weight vector is zero or not finite: it has no direction")
    return w / n


def propose(
    w: np.ndarray,
    step: np.ndarray,
    rng: np.random.Generator,
    sphere: bool,
    chol: np.ndarray | None = None,
) -> np.ndarray:
    """One proposal per row of ``w`` (C, d) with per-chain steps ``step`` (C,) and, when given,
    the covariance factor ``chol`` (d, d) of the step."""
    eps = rng.standard_normal(w.shape)
    if chol is not None:
        eps = eps @ chol.T
    out = w + step[:, None] * eps
    if sphere:
        n = np.linalg.norm(out, axis=-1, keepdims=True)
        out = out / np.where(n > 0, n, 1.0)
    return out


def covariance_factor(x: np.ndarray) -> np.ndarray:
    """Cholesky factor of the covariance of states ``x`` (N, d), with a small ridge so that a
    direction the states never moved along keeps a positive step."""
    d = x.shape[1]
    cov = np.cov(x, rowvar=False).reshape(d, d)
    ridge = 1e-6 * max(float(np.trace(cov)) / d, 1e-12)
    return np.linalg.cholesky(cov + ridge * np.eye(d))


def metropolis_hastings(
    log_density: LogDensity,
    init: np.ndarray,
    *,
    iterations: int,
    burn_in: int,
    thin: int = 1,
    step: float = 0.05,
    rng: np.random.Generator,
    sphere: bool = True,
    adapt: bool = True,
    adapt_cov: bool = False,
    target_accept: float = 0.45,
    progress: bool = False,
    desc: str = "mcmc",
    init_step: np.ndarray | None = None,
    init_chol: np.ndarray | None = None,
) -> Chains:
    """Run ``C = len(init)`` chains for ``iterations`` steps each (see the module doc); keep
    every ``thin``-th state after ``burn_in``. ``init`` (C, d) is projected on the sphere when
    ``sphere``; its log-density must be finite. ``init_step`` (C,) and ``init_chol`` (d, d;
    Euclidean walk only) continue an earlier run's adapted proposal (a warm start): the step
    keeps adapting during burn-in, the covariance factor stays as given unless ``adapt_cov``."""
    check_sampler_args(len(init), iterations, burn_in, thin, step)
    if not 0.0 < target_accept < 1.0:
        raise DriveILError(f"target acceptance must lie in (0, 1), got {target_accept}")
    if adapt_cov and sphere:
        raise DriveILError("a covariance-adapted proposal needs the Euclidean walk (sphere=False)")
    w = unit_rows(init) if sphere else np.asarray(init, dtype=float).copy()
    n_c, d = w.shape
    lp = np.asarray(log_density(w), dtype=float)
    if lp.shape != (n_c,) or not np.isfinite(lp).all():
        raise DriveILError("the initial states' log-density is not finite")
    steps = np.full(n_c, float(step)) if init_step is None else np.array(init_step, dtype=float)
    if steps.shape != (n_c,) or not (np.isfinite(steps) & (steps > 0)).all():
        raise DriveILError(f"init_step must hold {n_c} positive steps")
    if init_chol is not None and (sphere or np.shape(init_chol) != (d, d)):
        raise DriveILError(f"init_chol must be a ({d}, {d}) factor of the Euclidean walk")
    n_keep = (iterations - burn_in) // thin
    samples = np.zeros((n_c, n_keep, d))
    lps = np.zeros((n_c, n_keep))
    accepted = np.zeros(n_c)
    batch_acc = np.zeros(n_c)
    it: Any = range(iterations)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=desc, unit="step", leave=False, mininterval=1.0)
    t0 = time.perf_counter()
    j = 0
    chol = None if init_chol is None else np.asarray(init_chol, dtype=float)
    quarter = burn_in // 4
    history = np.zeros((n_c, quarter, d)) if adapt_cov and quarter >= 2 else None
    for i in it:
        if history is not None and i in (2 * quarter, 3 * quarter):
            chol = covariance_factor(history.reshape(-1, d))
            steps = np.full(n_c, 2.38 / math.sqrt(d))
        prop = propose(w, steps, rng, sphere, chol)
        lp_prop = np.asarray(log_density(prop), dtype=float)
        ratio = np.where(np.isnan(lp_prop), -np.inf, lp_prop - lp)
        accept = np.log(rng.random(n_c)) < ratio
        w = np.where(accept[:, None], prop, w)
        lp = np.where(accept, lp_prop, lp)
        if history is not None and quarter <= i < 3 * quarter:
            history[:, i % quarter] = w  # the last quarter of burn-in steps before i
        if i < burn_in:
            batch_acc += accept
            if adapt and (i + 1) % ADAPT_BATCH == 0:
                k = (i + 1) // ADAPT_BATCH
                rate = batch_acc / ADAPT_BATCH
                steps = np.clip(steps * np.exp((rate - target_accept) / math.sqrt(k)), *_bounds())
                batch_acc[:] = 0.0
            continue
        accepted += accept
        if (i - burn_in + 1) % thin == 0 and j < n_keep:
            samples[:, j] = w
            lps[:, j] = lp
            j += 1
    return Chains(
        samples=samples,
        log_post=lps,
        accept_rate=accepted / max(iterations - burn_in, 1),
        step=steps,
        iterations=iterations,
        burn_in=burn_in,
        thin=thin,
        time_s=time.perf_counter() - t0,
        chol=chol,
        last_state=w.copy(),
    )


def _bounds() -> tuple[float, float]:
    return MIN_STEP, MAX_STEP


# -- diagnostics ---------------------------------------------------------------------------------
def _as_chains(x: np.ndarray) -> np.ndarray:
    """(C, N) or (C, N, d) -> (d, C, N)."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 2:
        x = x[..., None]
    if x.ndim != 3:
        raise DriveILError(f"chains must have shape (C, N) or (C, N, d), got {x.shape}")
    return np.moveaxis(x, -1, 0)


def _split(x: np.ndarray) -> np.ndarray:
    """(d, C, N) -> (d, 2C, N // 2): each chain's two halves (a middle odd state dropped)."""
    n = x.shape[-1] // 2
    return np.concatenate([x[..., :n], x[..., x.shape[-1] - n :]], axis=1)


def split_rhat(x: np.ndarray) -> np.ndarray:
    """Split R-hat per coordinate of chains ``x`` (C, N[, d]) -> (d,) (NaN with fewer than 4
    states per chain, or a coordinate constant in every chain)."""
    y = _split(_as_chains(x))
    n = y.shape[-1]
    if n < 2:
        return np.full(y.shape[0], np.nan)
    w = y.var(axis=-1, ddof=1).mean(axis=-1)
    b_n = y.mean(axis=-1).var(axis=-1, ddof=1)
    var_plus = (n - 1) / n * w + b_n
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.sqrt(var_plus / w)
    return np.where(w > 0, r, np.nan)


def _autocov(x: np.ndarray) -> np.ndarray:
    """Autocovariances (biased, lag 0 .. N-1) along the last axis, by FFT."""
    n = x.shape[-1]
    z = x - x.mean(axis=-1, keepdims=True)
    size = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(z, n=size, axis=-1)
    return np.fft.irfft(f * np.conj(f), n=size, axis=-1)[..., :n] / n


def effective_sample_size(x: np.ndarray) -> np.ndarray:
    """Effective sample size per coordinate of chains ``x`` (C, N[, d]) -> (d,), computed on
    the split chains (see the module doc)."""
    y = _split(_as_chains(x))
    d, m, n = y.shape
    out = np.full(d, np.nan)
    if n < 4:
        return out
    acov = _autocov(y)  # (d, m, n)
    w = (acov[..., 0] * n / (n - 1)).mean(axis=-1)
    var_plus = (n - 1) / n * w + y.mean(axis=-1).var(axis=-1, ddof=1)
    for j in range(d):
        if not var_plus[j] > 0:
            continue
        rho = 1.0 - (w[j] - acov[j].mean(axis=0)) / var_plus[j]
        rho[0] = 1.0
        pairs = rho[: n - n % 2].reshape(-1, 2).sum(axis=1)
        stop = np.flatnonzero(pairs <= 0)
        pairs = pairs[: stop[0]] if stop.size else pairs
        pairs = np.minimum.accumulate(pairs)
        tau = -1.0 + 2.0 * pairs.sum()
        out[j] = m * n / max(tau, 1.0 / math.log10(max(m * n, 10)))
    return out


# -- high-confidence quantiles -------------------------------------------------------------------
def var_rank(n: int, alpha: float, delta: float) -> int:
    """1-based rank ``k = ceil(n alpha + z_{1-delta} sqrt(n alpha (1 - alpha)) - 0.5)`` of the
    upper ``1 - delta`` confidence bound on the ``alpha``-quantile of ``n`` samples, clipped to
    1 .. n (``delta = 0.5``: the plain empirical quantile)."""
    if n < 1:
        raise DriveILError("a quantile bound needs at least one sample")
    if not (0.0 < alpha < 1.0 and 0.0 < delta < 1.0):
        raise DriveILError(f"alpha and delta must lie in (0, 1), got {alpha}, {delta}")
    z = statistics.NormalDist().inv_cdf(1.0 - delta)
    k = math.ceil(n * alpha + z * math.sqrt(n * alpha * (1 - alpha)) - 0.5)
    return int(min(max(k, 1), n))


def var_bound(losses: np.ndarray, alpha: float, delta: float = 0.05) -> float:
    """High-confidence upper bound on the ``alpha``-quantile (alpha-VaR) of ``losses``: the
    sorted loss of rank :func:`var_rank`."""
    x = np.sort(np.asarray(losses, dtype=float).reshape(-1))
    return float(x[var_rank(x.size, alpha, delta) - 1])


def lower_bound(values: np.ndarray, alpha: float, delta: float = 0.05) -> float:
    """High-confidence lower bound on the ``alpha``-quantile of ``values``:
    ``-var_bound(-values, 1 - alpha, delta)``."""
    return -var_bound(-np.asarray(values, dtype=float), 1.0 - alpha, delta)
