"""Policy-selection metrics (drive_il.ope.ranking) against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from drive_il.errors import DriveILError
from drive_il.ope import ranking

# Three policies; the estimates rank them exactly backwards.
#   truth     [10, 30, 20]   best: policy 1 (30), worst: policy 0 (10)
#   estimate  [ 3,  1,  2]   ranked: policy 0, then 2, then 1
# Spearman: rank differences d = [2, -2, 0] -> 1 - 6 * 8 / (3 * 8) = -1.
# regret@1: 30 - 10 = 20 (/ max 30, / range 20); regret@2: 30 - max(10, 20) = 10; regret@3: 0.
EST = [3.0, 1.0, 2.0]
TRUTH = [10.0, 30.0, 20.0]


def test_spearman_hand_computed() -> None:
    assert ranking.spearman(EST, TRUTH) == pytest.approx(-1.0)
    assert ranking.spearman(TRUTH, TRUTH) == pytest.approx(1.0)
    # 4 policies, one swap of neighbours: d = [0, 0, 1, -1] -> 1 - 6 * 2 / (4 * 15) = 0.8
    assert ranking.spearman([1, 2, 4, 3], [1, 2, 3, 4]) == pytest.approx(0.8)


def test_spearman_needs_three_policies_and_propagates_nan() -> None:
    assert np.isnan(ranking.spearman([1.0, 2.0], [1.0, 2.0]))
    assert np.isnan(ranking.spearman([1.0, np.nan, 3.0], [1.0, 2.0, 3.0]))


def test_spearman_is_scipys(rng: np.random.Generator) -> None:
    est, truth = rng.normal(size=9), rng.normal(size=9)
    assert ranking.spearman(est, truth) == float(stats.spearmanr(est, truth)[0])


@pytest.mark.parametrize(
    "k,normalize,expected",
    [
        (1, "none", 20.0),
        (1, "max", 20.0 / 30.0),
        (1, "range", 1.0),
        (2, "none", 10.0),
        (2, "max", 10.0 / 30.0),
        (3, "none", 0.0),
        (5, "none", 0.0),  # more than there are policies: all of them, the best included
    ],
)
def test_regret_at_k_hand_computed(k: int, normalize: str, expected: float) -> None:
    got = ranking.regret_at_k(EST, TRUTH, k, normalize=normalize)  # type: ignore[arg-type]
    assert got == pytest.approx(expected)


def test_regret_is_zero_when_the_best_is_ranked_first() -> None:
    assert ranking.regret_at_k(TRUTH, TRUTH, 1) == 0.0
    assert ranking.regret_at_k([0.0, 5.0, 1.0], TRUTH, 1, normalize="max") == 0.0


def test_top_k_breaks_ties_in_the_order_given() -> None:
    np.testing.assert_array_equal(ranking.top_k([1.0, 1.0, 0.0, 1.0], 2), [0, 1])
    # the first of the tied estimates is chosen: truth 5, best 7 -> regret 2
    assert ranking.regret_at_k([1.0, 1.0, 0.0], [5.0, 7.0, 6.0], 1) == 2.0


def test_regret_at_1_is_the_unnormalized_form_the_bench_used(rng: np.random.Generator) -> None:
    """The formula the bench and the OPE script computed before this module, to the last bit."""
    for _ in range(20):
        est, truth = list(rng.normal(size=6)), list(rng.normal(size=6))
        old = float(max(truth) - truth[int(np.argmax(est))])
        assert ranking.regret_at_k(est, truth, 1) == old
        span = max(truth) - min(truth)
        assert ranking.regret_at_k(est, truth, 1, normalize="range") == old / span


def test_regret_nan_and_zero_scale() -> None:
    assert np.isnan(ranking.regret_at_k([1.0, np.nan], [1.0, 2.0]))
    assert np.isnan(ranking.regret_at_k([1.0, 2.0], [np.nan, 2.0]))
    assert np.isnan(ranking.regret_at_k([1.0, 2.0], [3.0, 3.0], normalize="range"))
    assert np.isnan(ranking.regret_at_k([2.0, 1.0], [-1.0, 0.0], normalize="max"))  # max 0
    assert ranking.regret_at_k([2.0, 1.0], [-1.0, 1.0], normalize="max") == pytest.approx(2.0)


def test_normalized_abs_error_hand_computed() -> None:
    # |errors| [1, 2]: mean 1.5, over the range 10 - 0 given, or the truth's own range 4 - 0
    assert ranking.normalized_abs_error([1.0, 2.0], [0.0, 4.0], low=0.0, high=10.0) == 0.15
    assert ranking.normalized_abs_error([1.0, 2.0], [0.0, 4.0]) == pytest.approx(1.5 / 4)
    # the benchmark's normalized score: random 7 -> 0, expert 27 -> 1
    err = ranking.normalized_abs_error([25.0, 10.0], [27.0, 7.0], low=7.0, high=27.0)
    assert err == pytest.approx((2 / 20 + 3 / 20) / 2)
    assert np.isnan(ranking.normalized_abs_error([1.0], [2.0]))  # one policy: no range


@pytest.mark.parametrize(
    "call,needle",
    [
        (lambda: ranking.spearman([1.0, 2.0, 3.0], [1.0, 2.0]), "one estimate and one true"),
        (lambda: ranking.regret_at_k([], []), "one estimate and one true"),
        (lambda: ranking.regret_at_k([[1.0]], [[1.0]]), "one estimate and one true"),
        (lambda: ranking.regret_at_k(EST, TRUTH, 0), "k must be an integer >= 1"),
        (lambda: ranking.regret_at_k(EST, TRUTH, 1.5), "k must be an integer >= 1"),
        (lambda: ranking.regret_at_k(EST, TRUTH, normalize="best"), "normalize must be"),
    ],
)
def test_bad_input_is_a_one_line_error(call, needle: str) -> None:
    with pytest.raises(DriveILError, match=needle):
        call()


def test_selection_metrics_by_hand() -> None:
    truth = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    est = [1.0, 2.0, 3.0, 4.0, 6.5, 5.5]  # the two best swapped
    m = ranking.selection_metrics(est, truth)
    assert m["policies"] == 6
    assert m["spearman"] == pytest.approx(1 - 6 * 2 / (6 * 35))
    assert m["regret_at_1"] == pytest.approx(1.0)
    assert m["regret_at_1_normalized"] == pytest.approx(1.0 / 5.0)
    assert m["regret_at_5"] == 0.0 and m["regret_at_5_normalized"] == 0.0
    assert m["normalized_abs_error"] == pytest.approx((1.5 + 0.5) / 6 / 5)


def test_selection_table_groups_in_order_of_appearance() -> None:
    rows = [
        {"estimator": e, "value": v, "truth": t}
        for e, v, t in [
            ("wdr", 1, 1),
            ("wdr", 2, 2),
            ("wdr", 3, 3),
            ("is", 3, 1),
            ("is", 2, 2),
            ("is", 1, 3),
        ]  # fmt: skip
    ]
    table = ranking.selection_table(rows, ks=(1,))
    assert [r["estimator"] for r in table] == ["wdr", "is"]
    assert table[0]["spearman"] == pytest.approx(1.0) and table[1]["spearman"] == pytest.approx(-1)
    assert table[1]["regret_at_1"] == pytest.approx(2.0) and "regret_at_5" not in table[1]
