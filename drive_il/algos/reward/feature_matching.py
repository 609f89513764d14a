"""Feature matching (Abbeel & Ng 2004): closed-form and exactly solved steps over feature
expectations ``mu``, pure numpy (scipy's NNLS imported when a program is solved).

* **projection**: ``mu_bar_i = mu_bar_{i-1} + c (mu_i - mu_bar_{i-1})``, ``c`` the orthogonal
  projection of ``mu_E`` onto the segment, clipped to [0, 1]; ``w_{i+1} = mu_E - mu_bar_i``,
  ``t_{i+1} = ||w_{i+1}||`` (:func:`projection_step`).
* **max-margin**: ``(w, t) = argmax_{||w||_2 <= B, t} t`` subject to ``w . mu_E >= w . mu_j + t``
  for all ``j``: the equivalent hard-margin SVM QP, solved with ``scipy.optimize.nnls`` (an exact
  active-set solver, via Lawson & Hanson's least-distance reduction) and certified against its
  dual, ``t = B * dist(mu_E, hull{mu_j})`` (:func:`max_margin_weights`).
* **mixture weights**: ``lambda = argmin_{simplex} ||sum_i lambda_i mu_i - mu_E||``
  (:func:`mixture_weights`).

Any solver failure or failed certificate raises :class:`~drive_il.errors.DriveILError`, never a
silently wrong answer. (SLSQP was tried first and failed on most degenerate instances the
apprenticeship loop produces: duplicate policies, speed one-hots summing to a constant.)
"""

from __future__ import annotations

import math

import numpy as np

from drive_il.errors import DriveILError


def _check_vectors(mu_e: np.ndarray, mus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mu_e = np.asarray(mu_e, dtype=float)
    mus = np.atleast_2d(np.asarray(mus, dtype=float))
    if mu_e.ndim != 1 or mus.ndim != 2 or mus.shape[0] == 0 or mus.shape[1] != mu_e.size:
        raise DriveILError(
            f"feature expectations must be mu_E (k,) and mus (n>=1, k); got {mu_e.shape}, "
            f"{mus.shape}"
        )
    if not (np.isfinite(mu_e).all() and np.isfinite(mus).all()):
        raise DriveILError("non-finite feature expectations")
    return mu_e, mus


def projection_step(
    mu_bar: np.ndarray, mu_new: np.ndarray, mu_e: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Abbeel & Ng's projection update: ``(mu_bar_i, w_{i+1}, t_{i+1}, c)``.

    ``mu_bar_i = mu_bar + c (mu_new - mu_bar)``, ``c = (mu_new - mu_bar) . (mu_E - mu_bar) /
    ||mu_new - mu_bar||^2`` clipped to [0, 1] (the orthogonal projection of ``mu_E`` onto the
    segment [mu_bar, mu_new]); ``w = mu_E - mu_bar_i``; ``t = ||w||``. ``c = 0`` when
    ``mu_new == mu_bar``.
    """
    mu_e, both = _check_vectors(mu_e, np.stack([np.asarray(mu_bar), np.asarray(mu_new)]))
    mu_bar, mu_new = both
    d = mu_new - mu_bar
    dd = float(d @ d)
    c = 0.0 if dd <= 1e-300 else float(np.clip(d @ (mu_e - mu_bar) / dd, 0.0, 1.0))
    mu_bar_new = mu_bar + c * d
    w = mu_e - mu_bar_new
    return mu_bar_new, w, float(np.linalg.norm(w)), c


def _ldp_nnls(
    mus: np.ndarray, mu_e: np.ndarray, maxiter: int | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Lawson & Hanson's least-distance program ``min ||v|| s.t. D v >= 1`` (rows of ``D`` the
    scaled ``mu_E - mu_j``) through one NNLS, ``u = argmin_{u >= 0} ||[D^T; 1^T] u - e_{k+1}||``.

    Returns ``(u, r, D, scale)``, ``r`` the NNLS residual: ``r = 0`` means the program is
    infeasible (mu_E in the hull, ``u`` is then the convex combination); otherwise
    ``v = -r[:k] / r[k]`` solves it and ``u / sum(u)`` are the weights of the hull point closest
    to mu_E (Lawson & Hanson 1974, ch. 23).
    """
    n, k = mus.shape
    d = mu_e[None, :] - mus
    scale = float(np.abs(d).max())
    if scale == 0.0:  # every mu_j equals mu_E
        return np.full(n, 1.0 / n), np.zeros(k + 1), d, 1.0
    ds = d / scale
    e = np.vstack([ds.T, np.ones((1, n))])
    f = np.zeros(k + 1)
    f[-1] = 1.0
    from scipy import optimize

    try:
        u, _ = optimize.nnls(e, f, maxiter=maxiter)
    except (RuntimeError, ValueError) as err:
        raise DriveILError(f"QP solver (scipy NNLS) failed: {err}") from None
    if not np.isfinite(u).all() or u.sum() <= 0:
        raise DriveILError("QP solver (scipy NNLS) returned a degenerate solution")
    return u, e @ u - f, ds, scale


def _check_simplex_optimal(lam: np.ndarray, ds: np.ndarray, tol: float) -> None:
    """First-order optimality of ``lam`` for ``min_{simplex} ||ds^T lam||^2`` (ds scaled)."""
    if lam.min() < -1e-12 or abs(lam.sum() - 1.0) > 1e-9:
        raise DriveILError(f"mixture-weight QP returned a point off the simplex: {lam}")
    g = 2.0 * ds @ (ds.T @ lam)
    if g.min() < float(lam @ g) - tol:
        raise DriveILError("mixture-weight QP stopped at a non-optimal point (KKT check failed)")


def mixture_weights(
    mus: np.ndarray, mu_e: np.ndarray, *, maxiter: int | None = None, tol: float = 1e-8
) -> tuple[np.ndarray, float]:
    """``lambda = argmin_{lambda in simplex} ||mus^T lambda - mu_E||`` and that distance.

    Solved exactly (active set) with ``scipy.optimize.nnls`` through the least-distance
    reduction of :func:`_ldp_nnls`, then checked: on the simplex and first-order optimal
    (``g_j >= lambda . g`` for every vertex j, ``g`` the gradient; tolerance ``tol`` on the
    problem scaled to max |entry| 1). DriveILError on solver failure or a failed check.
    (SLSQP, tried first, failed on most of the degenerate instances this loop produces, e.g.
    duplicate policies or the speed one-hots summing to a constant.)
    """
    mu_e, m = _check_vectors(mu_e, mus)
    if m.shape[0] == 1:
        return np.ones(1), float(np.linalg.norm(m[0] - mu_e))
    u, _, ds, _ = _ldp_nnls(m, mu_e, maxiter)
    lam = np.clip(u, 0.0, None) / u.sum()
    _check_simplex_optimal(lam, ds, tol)
    return lam, float(np.linalg.norm(m.T @ lam - mu_e))


def max_margin_weights(
    mu_e: np.ndarray,
    mus: np.ndarray,
    bound: float = 1.0,
    *,
    maxiter: int | None = None,
    tol: float = 1e-4,
    floor: float = 1e-6,
) -> tuple[np.ndarray, float]:
    """Abbeel & Ng's max-margin step: ``argmax_{||w||_2 <= bound, t} t`` s.t.
    ``w . mu_E >= w . mu_j + t`` for every row ``mu_j`` of ``mus``; returns ``(w, t)``.

    For ``t > 0`` this is the hard-margin SVM ``min ||v||^2`` s.t. ``v . (mu_E - mu_j) >= 1``
    (``w = bound v / ||v||``, ``t = bound / ||v||``), a quadratic program solved exactly with
    ``scipy.optimize.nnls`` (Lawson & Hanson's LDP reduction, :func:`_ldp_nnls`). The answer is
    certified, else DriveILError (never a silently wrong ``w``): the returned ``t`` is the
    margin ``w`` actually achieves, ``min_j w . (mu_E - mu_j)``, and it must equal
    ``bound * ||mu_E - mus^T lambda||`` for simplex weights ``lambda`` that pass the optimality
    check of :func:`mixture_weights` -- by weak duality no feasible ``w`` can beat that, so
    equality proves optimality (relative tolerance ``tol``). When ``mu_E`` lies
    in the convex hull of the ``mu_j`` no ``w`` separates it: the value is ``t = 0``, attained
    by ``w = 0``, which is returned; so is a hull distance below ``floor`` times the problem's
    scale (max |mu_E - mu_j| entry), where the SVM form is too ill-conditioned to certify.
    """
    mu_e, m = _check_vectors(mu_e, mus)
    if not (bound > 0 and math.isfinite(bound)):
        raise DriveILError(f"max-margin QP: the weight bound must be positive, got {bound}")
    k = mu_e.size
    u, r, ds, scale = _ldp_nnls(m, mu_e, maxiter)
    lam = np.clip(u, 0.0, None) / u.sum()
    _check_simplex_optimal(lam, ds, 1e-8)
    dist = float(np.linalg.norm(ds.T @ lam))  # scaled hull distance
    if dist <= floor:
        return np.zeros(k), 0.0  # mu_E (numerically) in the hull: no separating direction
    if not r[-1] < 0:
        raise DriveILError("max-margin QP: inconsistent NNLS residual (no separating w)")
    # v = -r[:k] / r[-1] solves the SVM form; only its direction matters (and dividing by the
    # tiny r[-1] of a nearly-inside mu_E would only add round-off to its length).
    v = r[:k]
    nv = float(np.linalg.norm(v))
    if not (np.isfinite(v).all() and nv > 0):
        raise DriveILError("max-margin QP returned degenerate weights")
    w = bound * v / nv
    t = float(((mu_e[None, :] - m) @ w).min())  # the margin w achieves (original units)
    if abs(t - bound * dist * scale) > tol * bound * dist * scale + 1e-9 * bound * scale:
        raise DriveILError(
            f"max-margin QP disagrees with its dual: t = {t:.6g}, bound * hull distance = "
            f"{bound * dist * scale:.6g}"
        )
    return w, t
