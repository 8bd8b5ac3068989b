"""The real-time supervisor sends its chain when it changes, not at every step.

At every step it woke all N processes at once (p99 of the pose latency 11.8x and 13.1x bare
Zenoh at 50 processes); a node adopts any chain of its epoch or newer when it arrives, so the
chain goes out when it changes, at the step after, every CHAIN_REPEAT, and after a join."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

from manet_mesh.node import ChainView
from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.bus import Inbound
from manet_mesh.swarm.inmemory import InMemorySwarm
from manet_mesh.swarm.process import CHAIN_REPEAT


def _records(out: Path, name: str, kind: str) -> list[dict[str, Any]]:
    return read_node_log(out / "nodes" / f"{name}.mcap", [kind]).leaf(kind)


def test_every_change_reaches_every_node_with_far_fewer_sends(tmp_path: Path) -> None:
    sc = load_scenario("two-walls")
    with InMemorySwarm(sc, tmp_path, {"clock": "realtime", "speed": 1.0, "tc": 0.05,
                                      "loss": 0.1, "chain": "supervisor",
                                      "duration": 30.0}) as sw:
        sw.run_realtime()
    steps = len(_records(tmp_path, "base", "state"))
    sends = sorted(r["t"] for r in _records(tmp_path, "base", "tx") if r["type"] == "chainmsg")
    epochs = [r["epoch"] for r in _records(tmp_path, "base", "chain")]
    assert len(epochs) >= 3, "the chain never changed: the test proves nothing"
    assert len(sends) < steps / 2, (len(sends), steps)
    gaps = [b - a for a, b in itertools.pairwise(sends)]
    assert max(gaps) <= CHAIN_REPEAT + sc.T + 1e-6, max(gaps)  # the timer: never silent
    for name in sw.names:  # the base's own chain records are its decisions, in order
        if name != "base":
            followed = [r["epoch"] for r in _records(tmp_path, name, "chain")]
            assert followed == epochs, name


def test_a_change_goes_out_twice_and_a_join_gets_the_chain_at_once(tmp_path: Path) -> None:
    sc = load_scenario("two-walls")
    T = sc.T
    with InMemorySwarm(sc, tmp_path, {"clock": "realtime", "chain": "supervisor"}) as sw:
        base = sw.procs["base"]
        a, b = ChainView(1, (1, 2), 2), ChainView(2, (1, 2, 3), 3)
        due = [base._chain_due(a, k * T) for k in range(3)]
        assert due == [True, True, False]  # the change, the step after, then quiet
        base._membership(Inbound("alive", base.tr.keys.alive("antenna-3", "new0"), b""))
        assert base._chain_due(a, 3 * T)  # a newcomer would wait for a chain otherwise
        assert not base._chain_due(a, 4 * T)
        k = 5
        while not base._chain_due(a, k * T):
            k += 1
        assert (k - 3) * T >= CHAIN_REPEAT - 1e-9 and (k - 4) * T < CHAIN_REPEAT
        assert base._chain_due(b, (k + 1) * T)  # another chain: at once
