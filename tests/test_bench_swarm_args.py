"""bench_swarm's size list and topology rule: what a run of the benchmark measures."""

from __future__ import annotations

import math

import pytest

from benchmarks.bench_swarm import combine, concrete_topology, parse_sizes, swarm_first, verdict
from manet_mesh.swarm.hosts import AUTO_ROUTER_NODES


def test_sizes_take_the_common_duration_unless_given_their_own() -> None:
    assert parse_sizes("10,48,98:60", 20.0) == [(10, 20.0, 1), (48, 20.0, 1), (98, 60.0, 1)]
    assert parse_sizes("", 20.0) == []
    assert parse_sizes(" 7 , 9:2.5", 1.0) == [(7, 1.0, 1), (9, 2.5, 1)]


def test_a_size_may_be_run_several_times() -> None:
    assert parse_sizes("10x3,48:5x2", 20.0) == [(10, 20.0, 3), (48, 5.0, 2)]


@pytest.mark.parametrize("bad", ["x", "10:", "10:y", "0", "5:0", "5:-1", "1.5", "10x",
                                 "10x0", "10x1.5", "10:3x-1"])
def test_a_bad_size_is_refused_naming_it(bad: str) -> None:
    with pytest.raises(SystemExit, match="--rt-sizes"):
        parse_sizes(f"10,{bad}" if bad != "10:" else bad, 20.0)


def test_auto_is_the_launchers_rule_per_size() -> None:
    assert concrete_topology("auto", AUTO_ROUTER_NODES) == "mesh"
    assert concrete_topology("auto", AUTO_ROUTER_NODES + 1) == "router"
    assert concrete_topology("mesh", 100) == "mesh"
    assert concrete_topology("router", 3) == "router"


def test_runs_of_one_size_combine_to_their_median_and_their_worst() -> None:
    runs = [{"ratio_p99": r, "missed_pct": m, "bridge_held": b, "steps": 10.0,
             "start_to_t0_s": t, "status": 0.0}
            for r, m, b, t in [(1.5, 0.0, 1.0, 2.0), (2.5, 0.2, 0.0, 1.0), (1.8, 0.1, 1.0, 3.0)]]
    st = combine(runs)
    assert st["ratio_p99"] == 1.8  # the median run's ratio, not the mean (1.93)
    assert st["missed_pct"] == 0.2 and st["bridge_held"] == 0.0 and st["start_to_t0_s"] == 3.0
    assert st["steps"] == 30.0


def test_pairs_alternate_their_order_starting_with_the_swarm() -> None:
    # the first pair measures the pose size the bare-first pairs publish
    assert [swarm_first(i) for i in range(6)] == [True, False, True, False, True, False]


def pairs(ratios: list[float]) -> list[dict[str, float]]:
    return [{"ratio_p50": r, "ratio_p99": 2 * r, "missed_pct": 0.0, "steps": 1.0,
             "swarm_first": float(i % 2 == 0)} for i, r in enumerate(ratios)]


def test_six_pairs_give_an_interval_around_the_median_ratio() -> None:
    st = combine(pairs([1.0, 1.1, 0.9, 1.05, 0.95, 1.3]))
    assert st["ratio_p50"] == pytest.approx(1.025)
    assert 0.9 <= st["ratio_p50_ci_low"] < st["ratio_p50"] < st["ratio_p50_ci_high"] <= 1.3
    assert st["swarm_first"] == 3.0


def test_fewer_than_six_pairs_give_no_interval() -> None:
    st = combine(pairs([1.0, 1.1, 0.9]))
    assert math.isnan(st["ratio_p50_ci_low"]) and math.isnan(st["ratio_p50_ci_high"])
    assert verdict(st, "ratio_p50") == "met (median only)"
    assert verdict(combine(pairs([1.3, 1.4, 1.25])), "ratio_p50") == "missed (median only)"


@pytest.mark.parametrize(("ratios", "expected"), [
    ([1.0, 1.05, 0.95, 1.1, 1.0, 1.02], "met"),          # the whole interval under 1.2
    ([1.5, 1.6, 1.45, 1.7, 1.55, 1.5], "missed"),        # the whole interval over it
    ([0.9, 1.5, 1.0, 1.4, 1.1, 1.3], "undecided"),       # the interval holds 1.2
])
def test_the_verdict_is_the_intervals_not_the_medians(ratios: list[float],
                                                       expected: str) -> None:
    assert verdict(combine(pairs(ratios)), "ratio_p50") == expected
