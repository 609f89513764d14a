"""scripts/bayes_active.py's pure helpers: the posteriors of a run, the queries needed to reach
the target, the curve table."""

from __future__ import annotations

import types

import pytest


@pytest.fixture(scope="module")
def script(load_script):
    return load_script("bayes_active")


def test_posteriors_are_the_initial_one_then_one_per_round(script):
    res = types.SimpleNamespace(
        model={"initial_weights": [1.0, 0.0]},
        records=[
            {"queries_cumulative": 10, "weights": [0.5, 0.5]},
            {"queries_cumulative": 20, "weights": [0.0, 1.0]},
        ],
    )
    assert script.posteriors(res) == [(0, [1.0, 0.0]), (10, [0.5, 0.5]), (20, [0.0, 1.0])]


def test_queries_to_reach_the_target(script):
    assert script.queries_to_reach([(20, 0.95), (0, 0.5), (10, 0.91)]) == 10
    assert script.queries_to_reach([(0, 0.92)]) == 0
    assert script.queries_to_reach([(0, 0.5), (10, 0.89)]) is None


def test_curve_table_groups_seeds_by_selection_and_queries(script):
    rows = [
        {"selection": "random", "queries": 0, "normalized": 0.5},
        {"selection": "random", "queries": 0, "normalized": 0.7},
        {"selection": "uncertainty", "queries": 10, "normalized": 0.9},
    ]
    assert script.curve_table(rows) == {"random": {0: [0.5, 0.7]}, "uncertainty": {10: [0.9]}}
