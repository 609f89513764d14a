"""The Metropolis-Hastings sampler and its diagnostics against targets with exact moments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drive_il.algos.reward import mcmc
from drive_il.errors import DriveILError


def test_von_mises_fisher_mean_on_the_sphere():
    """vMF on S^2: E[x] = (coth k - 1/k) mu (exact); the proposal on the sphere is symmetric."""
    kappa = 5.0
    mu = mcmc.unit_rows(np.array([[1.0, -2.0, 0.5]]))[0]
    rng = np.random.default_rng(0)
    init = rng.standard_normal((4, 3))
    ch = mcmc.metropolis_hastings(
        lambda w: kappa * (w @ mu), init, iterations=5_000, burn_in=1_000, step=0.5, rng=rng
    )
    a3 = 1.0 / math.tanh(kappa) - 1.0 / kappa
    np.testing.assert_allclose(ch.flat().mean(0), a3 * mu, atol=0.02)
    np.testing.assert_allclose(np.linalg.norm(ch.samples, axis=-1), 1.0, atol=1e-12)
    d = ch.diagnostics()
    assert d["rhat_max"] < 1.02 and d["ess_min"] > 500
    assert 0.3 < d["accept_rate"] < 0.6  # adapted towards 0.45 during burn-in
    assert ch.samples.shape == (4, 4_000, 3)


def test_gaussian_moments_in_euclidean_space():
    m = np.array([1.0, -2.0, 0.0])
    sd = np.array([0.5, 1.0, 2.0])
    rng = np.random.default_rng(1)
    ch = mcmc.metropolis_hastings(
        lambda w: -0.5 * (((w - m) / sd) ** 2).sum(-1),
        np.zeros((4, 3)),
        iterations=8_000,
        burn_in=1_000,
        thin=2,
        step=1.0,
        rng=rng,
        sphere=False,
    )
    x = ch.flat()
    assert (np.abs(x.mean(0) - m) < 0.1 * sd).all()
    np.testing.assert_allclose(x.std(0), sd, rtol=0.1)
    assert ch.samples.shape == (4, 3_500, 3)


def test_map_sample_is_the_highest_kept_log_density():
    rng = np.random.default_rng(2)
    ch = mcmc.metropolis_hastings(
        lambda w: -((w - 1.0) ** 2).sum(-1), np.zeros((2, 2)), iterations=300, burn_in=100,
        rng=rng, sphere=False,
    )  # fmt: skip
    c, i = np.unravel_index(np.argmax(ch.log_post), ch.log_post.shape)
    np.testing.assert_array_equal(ch.map_sample(), ch.samples[c, i])


def test_rejected_nan_and_minus_infinity():
    """Proposals outside the support (-inf or NaN log-density) are never accepted."""
    rng = np.random.default_rng(3)

    def lp(w):
        out = -0.5 * (w**2).sum(-1)
        out[w[:, 0] < 0] = -np.inf
        out[w[:, 1] > 2] = np.nan
        return out

    ch = mcmc.metropolis_hastings(
        lp, np.full((2, 2), 0.5), iterations=2_000, burn_in=100, step=1.0, rng=rng, sphere=False
    )
    assert (ch.flat()[:, 0] >= 0).all() and (ch.flat()[:, 1] <= 2).all()


def test_same_seed_same_chains():
    def run():
        return mcmc.metropolis_hastings(
            lambda w: 3.0 * w[:, 0], np.ones((3, 4)), iterations=500, burn_in=100,
            rng=np.random.default_rng(7),
        ).samples  # fmt: skip

    np.testing.assert_array_equal(run(), run())


def test_split_rhat_and_ess_on_known_chains():
    rng = np.random.default_rng(4)
    iid = rng.standard_normal((4, 4000))
    assert abs(mcmc.split_rhat(iid)[0] - 1.0) < 0.01
    assert mcmc.effective_sample_size(iid)[0] == pytest.approx(16_000, rel=0.1)
    shifted = iid + np.arange(4)[:, None]
    assert mcmc.split_rhat(shifted)[0] > 1.5
    # AR(1) with coefficient phi: ESS / N = (1 - phi) / (1 + phi).
    phi = 0.9
    x = np.zeros((4, 20_000))
    e = rng.standard_normal(x.shape)
    for t in range(1, x.shape[1]):
        x[:, t] = phi * x[:, t - 1] + e[:, t]
    ess = mcmc.effective_sample_size(x)[0]
    assert ess == pytest.approx(80_000 * (1 - phi) / (1 + phi), rel=0.15)
    # A trend within each chain: the split halves disagree.
    trend = iid * 0.1 + np.linspace(0, 1, 4000)[None]
    assert mcmc.split_rhat(trend)[0] > 1.5
    # Per coordinate: (C, N, d) -> (d,).
    both = np.stack([iid, shifted], axis=-1)
    assert mcmc.split_rhat(both).shape == (2,)


def test_var_rank_and_bounds_by_hand():
    # 100 * 0.95 + 1.6449 * sqrt(100 * 0.95 * 0.05) - 0.5 = 98.08 -> 99
    assert mcmc.var_rank(100, 0.95, 0.05) == 99
    assert mcmc.var_rank(100, 0.95, 0.5) == 95  # z = 0: the nearest-rank quantile
    assert mcmc.var_rank(3, 0.99, 0.05) == 3  # clipped to n
    losses = np.arange(1.0, 101.0)[::-1]
    assert mcmc.var_bound(losses, 0.95, 0.05) == 99.0
    assert mcmc.lower_bound(np.arange(1.0, 101.0), 0.05, 0.05) == 2.0
    assert mcmc.lower_bound(np.arange(1.0, 101.0), 0.05, 0.5) == 6.0


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"chains": 0}, "chains must be an integer >= 1"),
        ({"iterations": 0}, "samples must be an integer >= 1"),
        ({"burn_in": 10, "iterations": 10}, "burn_in (10) must be less than"),
        ({"burn_in": -1}, "burn_in must be an integer >= 0"),
        ({"thin": 0}, "thin must be an integer >= 1"),
        ({"step": 0.0}, "proposal step must lie in (0, 1]"),
        ({"step": 1.5}, "proposal step must lie in (0, 1]"),
        ({"step": float("nan")}, "proposal step must lie in (0, 1]"),
    ],
)
def test_sampler_arguments_are_checked(kw, msg):
    args = {"chains": 2, "iterations": 10, "burn_in": 1, "thin": 1, "step": 0.1} | kw
    with pytest.raises(DriveILError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        mcmc.check_sampler_args(**args)


def test_bad_initial_state():
    with pytest.raises(DriveILError, match="no direction"):
        mcmc.metropolis_hastings(
            lambda w: w[:, 0], np.zeros((2, 3)), iterations=5, burn_in=1,
            rng=np.random.default_rng(0),
        )  # fmt: skip
    with pytest.raises(DriveILError, match="initial states"):
        mcmc.metropolis_hastings(
            lambda w: np.full(len(w), -np.inf), np.ones((2, 3)), iterations=5, burn_in=1,
            rng=np.random.default_rng(0),
        )  # fmt: skip


def test_adapted_covariance_on_an_ill_conditioned_gaussian():
    """Sd 0.01 and 3 along two correlated directions: the covariance-adapted walk recovers the
    moments and mixes far better than the isotropic one at the same cost."""
    rot = np.array([[1.0, 1.0], [-1.0, 1.0]]) / math.sqrt(2)
    cov = rot @ np.diag([0.01**2, 3.0**2]) @ rot.T
    prec = np.linalg.inv(cov)

    def lp(w):
        return -0.5 * np.einsum("ci,ij,cj->c", w, prec, w)

    kw = dict(iterations=6_000, burn_in=2_000, step=0.1, sphere=False, target_accept=0.25)
    ad = mcmc.metropolis_hastings(
        lp, np.zeros((4, 2)), rng=np.random.default_rng(5), adapt_cov=True, **kw
    )
    iso = mcmc.metropolis_hastings(lp, np.zeros((4, 2)), rng=np.random.default_rng(5), **kw)
    np.testing.assert_allclose(np.cov(ad.flat(), rowvar=False), cov, rtol=0.2, atol=1e-3)
    assert ad.diagnostics()["ess_min"] > 10 * iso.diagnostics()["ess_min"]
    assert ad.diagnostics()["rhat_max"] < 1.05
    with pytest.raises(DriveILError, match="Euclidean"):
        mcmc.metropolis_hastings(lp, np.ones((2, 2)), rng=np.random.default_rng(0),
                                 iterations=10, burn_in=4, adapt_cov=True)  # fmt: skip
