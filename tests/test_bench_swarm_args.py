"""bench_swarm's size list and topology rule: what a run of the benchmark measures."""

from __future__ import annotations

import pytest

from benchmarks.bench_swarm import concrete_topology, parse_sizes
from manet_mesh.swarm.hosts import AUTO_ROUTER_NODES


def test_sizes_take_the_common_duration_unless_given_their_own() -> None:
    assert parse_sizes("10,48,98:60", 20.0) == [(10, 20.0), (48, 20.0), (98, 60.0)]
    assert parse_sizes("", 20.0) == []
    assert parse_sizes(" 7 , 9:2.5", 1.0) == [(7, 1.0), (9, 2.5)]


@pytest.mark.parametrize("bad", ["x", "10:", "10:y", "0", "5:0", "5:-1", "1.5"])
def test_a_bad_size_is_refused_naming_it(bad: str) -> None:
    with pytest.raises(SystemExit, match="--rt-sizes"):
        parse_sizes(f"10,{bad}" if bad != "10:" else bad, 20.0)


def test_auto_is_the_launchers_rule_per_size() -> None:
    assert concrete_topology("auto", AUTO_ROUTER_NODES) == "mesh"
    assert concrete_topology("auto", AUTO_ROUTER_NODES + 1) == "router"
    assert concrete_topology("mesh", 100) == "mesh"
    assert concrete_topology("router", 3) == "router"
