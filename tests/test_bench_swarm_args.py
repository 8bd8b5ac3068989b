"""bench_swarm's size list and topology rule: what a run of the benchmark measures."""

from __future__ import annotations

import pytest

from benchmarks.bench_swarm import combine, concrete_topology, parse_sizes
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
