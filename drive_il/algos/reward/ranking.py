"""Rankings of trajectories and the snippet pairs the ranking learners train on (T-REX, D-REX),
pure numpy.

* A **ranking** is a set of strict pairs ``(i, j)``: trajectory ``j`` is better than ``i``. From
  true returns (:func:`pairs_from_returns`: every pair with different returns, ties left out),
  from noise levels (D-REX: less noise ranks higher), or given as text (:func:`parse_ranking`:
  ``"0<3<5,2<3"``, chains of trajectory indices, checked for unknown indices, ties and cycles).
* **Flipped pairs** (:func:`flip_pairs`): a given share of the ranked trajectory pairs swapped,
  the ranking noise T-REX is meant to tolerate (Brown et al. 2019, section 5.3).
* **Snippet pairs with the progress prior** (:func:`sample_snippets`): for a ranked pair
  ``(i, j)`` and length ``l = min(L, T_i, T_j)``, the worse snippet starts at
  ``s_i ~ U{0 .. min(T_i, T_j) - l}`` and the better one no earlier, ``s_j ~ U{s_i .. T_j - l}``
  (Brown et al. 2019, appendix: a better trajectory's later part is better than a worse one's
  earlier part). A crash ends an episode, so a crashed trajectory is simply shorter: its
  snippets can hold its last step (the collision) and nothing after it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from drive_il.errors import DriveILError


def synthetic_answers(
    returns_a: np.ndarray,
    returns_b: np.ndarray,
    rng: np.random.Generator,
    *,
    rationality: float = 1.0,
    noise: float = 0.0,
) -> np.ndarray:
    """A synthetic labeler's answers (1: A preferred), drawn with the Bradley-Terry probability
    ``P(A > B) = sigmoid(rationality (R_A - R_B))``, then a ``noise`` share flipped (the
    labeler of preference learning and of T-REX's ``labels="returns"``)."""
    p = 1.0 / (1.0 + np.exp(-rationality * (returns_a - returns_b)))
    y = (rng.random(len(p)) < p).astype(np.float64)
    flip = rng.random(len(p)) < noise
    return np.where(flip, 1.0 - y, y)


def pairs_from_returns(returns: Sequence[float]) -> np.ndarray:
    """All ``(i, j)`` with ``returns[i] < returns[j]`` (ties give no pair): (P, 2) ints."""
    r = np.asarray(returns, dtype=float)
    i, j = np.nonzero(r[:, None] < r[None, :])
    return np.stack([i, j], axis=1).astype(int)


def pairs_from_levels(levels: Sequence[float]) -> np.ndarray:
    """D-REX's ranking: ``(i, j)`` whenever trajectory ``j`` had strictly less noise."""
    return pairs_from_returns([-float(x) for x in levels])


def parse_ranking(text: str, n: int | None = None) -> np.ndarray:
    """Chains ``"a<b<c,d<e"`` of trajectory indices (0 .. n-1) as strict pairs, closed under
    transitivity; one-line errors for an index out of range, a tie (``a<a``, or ``=``) and a
    cycle. ``n=None`` checks the syntax, ties and cycles only (before the trajectories are
    known)."""
    pairs: set[tuple[int, int]] = set()
    known = (
        n
        if n is not None
        else 1
        + max((int(x) for x in text.replace(",", "<").split("<") if x.strip().isdigit()), default=0)
    )
    for chain in (c.strip() for c in text.split(",")):
        if not chain:
            continue
        if "=" in chain or ">" in chain:
            raise DriveILError(f"ranking {chain!r}: use strict chains a<b<c (no ties, no '>')")
        try:
            idx = [int(x) for x in chain.split("<")]
        except ValueError:
            raise DriveILError(f"ranking {chain!r}: trajectory indices must be integers") from None
        bad = [x for x in idx if not 0 <= x < known]
        if bad:
            raise DriveILError(f"ranking names unknown trajectories {bad} (there are {known})")
        if len(idx) < 2:
            raise DriveILError(f"ranking {chain!r}: a chain needs two trajectories")
        for a, b in zip(idx, idx[1:]):
            if a == b:
                raise DriveILError(f"ranking {chain!r} ties trajectory {a} with itself")
            pairs.add((a, b))
    if not pairs:
        raise DriveILError("the ranking is empty")
    closed = transitive_closure(pairs, known)
    cyc = sorted(a for a, b in closed if a == b)
    if cyc:
        raise DriveILError(f"the ranking has a cycle through trajectory {cyc[0]}")
    return np.array(sorted(closed), dtype=int)


def transitive_closure(pairs: set[tuple[int, int]], n: int) -> set[tuple[int, int]]:
    """Every pair implied by ``pairs`` (Warshall on an n x n boolean matrix)."""
    m = np.zeros((n, n), dtype=bool)
    for a, b in pairs:
        m[a, b] = True
    for k in range(n):
        m |= m[:, k : k + 1] & m[k : k + 1, :]
    return {(int(a), int(b)) for a, b in zip(*np.nonzero(m))}


def flip_pairs(pairs: np.ndarray, share: float, rng: np.random.Generator) -> np.ndarray:
    """``pairs`` with ``round(share * P)`` of them, chosen at random, swapped."""
    if not 0.0 <= share <= 0.5:
        raise DriveILError(f"flip share must lie in [0, 0.5], got {share}")
    out = np.array(pairs, dtype=int, copy=True)
    k = int(round(share * len(out)))
    if k:
        idx = rng.choice(len(out), size=k, replace=False)
        out[idx] = out[idx][:, ::-1]
    return out


@dataclasses.dataclass(frozen=True)
class SnippetPairs:
    """``P`` snippet pairs padded to length ``L``: ``worse``/``better`` (P, L, k) features,
    ``mask`` (P, L) true on real steps (T-REX's snippets of a pair have the same length), and the
    trajectory pair and starts each came from. ``better_mask``, where given, is the better
    snippet's own mask (fragments of different lengths, as preference learning's past a crash);
    ``mask`` is then the worse one's."""

    worse: np.ndarray
    better: np.ndarray
    mask: np.ndarray
    traj: np.ndarray
    """(P, 2): (worse, better) trajectory indices."""
    starts: np.ndarray
    """(P, 2): the two snippets' first steps."""
    better_mask: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.mask)

    def masks(self) -> tuple[np.ndarray, np.ndarray]:
        """The worse and the better snippet's masks."""
        return self.mask, self.mask if self.better_mask is None else self.better_mask


def check_snippet_length(length: int, lengths: Sequence[int]) -> None:
    """A one-line error when ``length`` exceeds every trajectory (no snippet would fit)."""
    if length < 1:
        raise DriveILError(f"snippet length must be >= 1, got {length}")
    if not lengths or length > max(lengths):
        raise DriveILError(
            f"snippet length {length} is longer than every trajectory "
            f"(longest {max(lengths, default=0)} steps)"
        )


def sample_snippets(
    features: Sequence[np.ndarray],
    pairs: np.ndarray,
    n: int,
    length: int,
    rng: np.random.Generator,
    *,
    progress_prior: bool = True,
) -> SnippetPairs:
    """``n`` snippet pairs: a ranked trajectory pair drawn uniformly from ``pairs`` each time,
    snippets placed as in the module doc (without ``progress_prior``, both starts uniform)."""
    pairs = np.asarray(pairs, dtype=int)
    if pairs.ndim != 2 or pairs.shape[1:] != (2,) or len(pairs) == 0:
        raise DriveILError("no ranked pairs of trajectories to sample snippets from")
    lens = np.array([len(f) for f in features])
    if (lens[pairs] == 0).any():
        raise DriveILError("a ranked trajectory has no steps")
    k = features[0].shape[1]
    worse = np.zeros((n, length, k))
    better = np.zeros((n, length, k))
    mask = np.zeros((n, length), dtype=bool)
    traj = pairs[rng.integers(len(pairs), size=n)]
    starts = np.zeros((n, 2), dtype=int)
    for p, (i, j) in enumerate(traj):
        li, lj = int(lens[i]), int(lens[j])
        m = min(length, li, lj)
        si = int(rng.integers(0, min(li, lj) - m + 1))
        lo = si if progress_prior else 0
        sj = int(rng.integers(lo, lj - m + 1))
        worse[p, :m] = features[i][si : si + m]
        better[p, :m] = features[j][sj : sj + m]
        mask[p, :m] = True
        starts[p] = (si, sj)
    return SnippetPairs(worse, better, mask, traj, starts)
