"""Well-formed forgeries without `--secure` (issue 14): refused, logged, and nothing changes.

The forgeries an outside client made from `OUT/run.json` and the project's own codecs: a
base Commit with epoch 2**63 - 1 (it once hijacked the chain for the rest of the run), one
with epoch 10**9 (adopted by every node within 0.1 s), a Pose of antenna-3 at (900, 900)
with its live incarnation and a raised seq (its seq made the real poses "stale", the bridge
monitor judged the bridge on it).  Injected into a deterministic in-memory real-time run of
two-walls, every one must be refused at every node that hears it (malformed or suspicious,
counted and logged), and every node's states and chains must equal those of the same run
without them, step for step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import msgpack
import pytest

from manet_mesh.election.codec import encode_election
from manet_mesh.election.messages import Commit
from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.scenario import Scenario, load_scenario
from manet_mesh.swarm.inmemory import InMemorySwarm
from manet_mesh.wire import Pose, encode


@pytest.fixture(scope="module")
def two_walls() -> Scenario:
    return load_scenario("two-walls")


def _realtime(sc: Scenario, out: Path) -> InMemorySwarm:
    return InMemorySwarm(sc, out, {"clock": "realtime", "speed": 1.0, "tc": 0.05,
                                   "duration": 4.0})


def forged_commit(epoch: int, seq: int, t: float, order: tuple[str, ...]) -> bytes:
    """A base Commit as an outsider builds it: the codec's own bytes, the epoch patched in
    (encode_election refuses epochs beyond the bound at a real sender)."""
    real = encode_election(Commit("base", None, 1, order, order[0], True, False, (),
                                  (10.0,) * (len(order) + 1)), seq, t)
    env = msgpack.unpackb(real)
    env["p"]["f"]["epoch"] = epoch
    return bytes(msgpack.packb(env))


def _leaves(out: Path, name: str) -> tuple[list[Any], list[Any]]:
    log = read_node_log(out / "nodes" / f"{name}.mcap", ["state", "chain"])
    states = [(s["step"], tuple(s["pos"])) for s in log.leaf("state")]
    chains = [(c["epoch"], tuple(c["order"])) for c in log.leaf("chain")]
    return states, chains


def _events(out: Path, name: str, kind: str) -> list[dict[str, Any]]:
    return [e for e in read_node_log(out / "nodes" / f"{name}.mcap", []).events
            if e["kind"] == kind]


def test_forged_commits_and_a_far_pose_change_nothing(two_walls: Scenario,
                                                      tmp_path: Path) -> None:
    clean, attacked = tmp_path / "clean", tmp_path / "attacked"
    with _realtime(two_walls, clean) as sw:
        sw.run_realtime()
    names = sw.names
    reverse = tuple(reversed([n for n in names if n.startswith("antenna-")]))
    injected = 0
    with _realtime(two_walls, attacked) as sw:
        for t in sw.realtime_events():
            if injected == 0 and t >= 2.0:
                base_seq = sw.procs["base"].outbox.seq
                sw.bus.inject("elect", "base", forged_commit(2**63 - 1, base_seq + 5, t,
                                                             reverse))
                sw.bus.inject("elect", "base", forged_commit(10**9, base_seq + 6, t, reverse))
                a3 = sw.procs["antenna-3"]
                sw.bus.inject("msg", "antenna-3", encode(Pose(
                    "antenna-3", a3.outbox.seq + 3, t, int(t / two_walls.T), (900.0, 900.0),
                    (0.0, 0.0), False, None, a3.tr.incarnation)))
                injected = 3
    assert injected == 3
    heard_commits = []  # the radio carries a base message only to nodes in the base's range
    for name in names:
        assert _leaves(attacked, name) == _leaves(clean, name), name
        malformed = [e for e in _events(attacked, name, "malformed_message")
                     if "epoch" in str(e["fields"]["reason"])]
        suspicious = _events(attacked, name, "suspicious_message")
        reasons = [str(e["fields"]["reason"]) for e in suspicious]
        if name != "antenna-3":
            assert any("pose of antenna-3 moved" in r for r in reasons), (name, reasons)
        jumped = [r for r in reasons if "epoch 1000000000 jumps" in r]
        if name == "base":  # on its own key: malformed is found first, its own is ignored
            assert len(malformed) == 1 and not jumped, (malformed, reasons)
            continue
        assert len(malformed) == len(jumped) <= 1, (name, malformed, reasons)
        if malformed:  # 2**63 - 1: outside [0, 2**40); 10**9: more than 2**20 ahead
            heard_commits.append(name)
    assert not _events(attacked, "base", "disconnected")
    assert heard_commits
    # and the epochs followed are those of the real base
    _, chains = _leaves(attacked, "antenna-1")
    assert chains and max(e for e, _ in chains) < 1000
