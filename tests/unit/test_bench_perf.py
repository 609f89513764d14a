"""The benchmark's exclusive timers (scripts/bench_perf.py)."""

from __future__ import annotations

import time
import types


def test_meter_times_are_exclusive_and_wrappers_respect_their_context(load_script):
    bench = load_script("bench_perf")
    m = bench.Meter()
    ns = types.SimpleNamespace(inner=lambda: time.sleep(0.02), outer=None)

    def outer():
        time.sleep(0.02)
        ns.inner()

    ns.outer = outer
    m.wrap(ns, "outer", "outer")
    m.wrap(ns, "inner", "inner", only_in={"outer"})
    ns.outer()
    ns.inner()  # outside "outer": not timed
    assert m.calls == {"outer": 1, "inner": 1}
    assert 0.015 < m.time["outer"] < 0.035 and 0.015 < m.time["inner"] < 0.035
    m.restore()
    assert ns.outer is outer


def test_medians_keep_equal_labels_and_take_numbers(load_script):
    bench = load_script("bench_perf")
    runs = [{"a": {"x": 1.0, "d": "h"}}, {"a": {"x": 3.0, "d": "h"}}, {"a": {"x": 2.0, "d": "h"}}]
    assert bench.medians(runs) == {"a.x": 2.0, "a.d": "h"}
