"""The Zenoh edge with two real sessions on loopback."""

from __future__ import annotations

import contextlib
import queue
import time

import pytest

from manet_mesh.swarm.bus import ElectionFirst, Inbound
from manet_mesh.swarm.launcher import free_port
from manet_mesh.swarm.transport import Transport


def _next_alive(tr: Transport, deadline: float) -> Inbound | None:
    while time.monotonic() < deadline:
        try:
            item = tr.inbox.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            return None
        if item.kind == "alive":
            return item
    return None


def test_asking_again_for_live_tokens_reports_them_as_alive_items() -> None:
    hub = f"tcp/127.0.0.1:{free_port()}"
    with (Transport("t-run", "base", "inc0", listen=hub, connect=[]),
          Transport("t-run", "agent", "inc1", listen="tcp/127.0.0.1:0", connect=[hub]) as tr):
        first = _next_alive(tr, time.monotonic() + 10.0)  # the subscriber's history
        assert first is not None
        assert {tr.keys.member_of(first.key)} <= {("base", "inc0"), ("agent", "inc1")}
        for _ in range(100):  # drain what the history (and any late declaration) delivered
            if _next_alive(tr, time.monotonic() + 0.5) is None:
                break
        tr.query_alive(timeout=2.0)
        seen: set[tuple[str, str] | None] = set()
        deadline = time.monotonic() + 10.0
        while ("base", "inc0") not in seen and (item := _next_alive(tr, deadline)):
            seen.add(tr.keys.member_of(item.key))
        assert ("base", "inc0") in seen


def test_the_inbox_hands_election_items_first_each_kind_in_arrival_order() -> None:
    box = ElectionFirst(maxsize=4)
    items = [Inbound("msg", "p1", b"1"), Inbound("elect", "e1", b"2"),
             Inbound("alive", "a1", b""), Inbound("elect", "e2", b"3")]
    for it in items:
        box.put_nowait(it)
    with pytest.raises(queue.Full):
        box.put_nowait(Inbound("msg", "p2", b"4"))
    got = [box.get_nowait().key for _ in range(box.qsize())]
    assert got == ["e1", "e2", "p1", "a1"]
    assert box.empty()


def test_with_cells_poses_wait_quietly_and_everything_else_wakes_the_loop() -> None:
    """Real time with cells: a pose goes to `quiet_poses` (the loop is not woken for it),
    an election broadcast and a chain to the inbox; and a node does not hear itself."""
    from manet_mesh.swarm.cells import CellGrid

    hub = f"tcp/127.0.0.1:{free_port()}"
    grid = CellGrid(30.0)
    with (Transport("q-run", "antenna-1", "i1", listen=hub, connect=[], grid=grid) as a,
          Transport("q-run", "antenna-2", "i2", listen="tcp/127.0.0.1:0", connect=[hub],
                    grid=grid) as b):
        a.move((5.0, 5.0))
        b.move((20.0, 5.0))
        deadline = time.monotonic() + 20.0
        while not b.quiet_poses and time.monotonic() < deadline:
            a.publish_pose(b"pose")  # again until b's cell subscriptions have reached a
            time.sleep(0.05)  # the publication rate of this probe, not synchronisation
        assert b.quiet_poses, "no pose reached antenna-2's quiet inbox"
        assert b.quiet_poses[0].arrived is not None
        a.publish_election(b"elect")
        a.publish(b"chain")
        kinds: set[str] = set()
        while {"elect", "msg"} - kinds and time.monotonic() < deadline:
            with contextlib.suppress(queue.Empty):
                item = b.inbox.get(timeout=max(0.0, deadline - time.monotonic()))
                if item.kind in ("elect", "msg"):
                    assert item.payload != b"pose", "a pose woke the loop"
                    kinds.add(item.kind)
        assert kinds == {"elect", "msg"}
        assert not any(i.payload == b"pose" for i in a.quiet_poses), "a heard itself"
        while True:
            try:
                item = a.inbox.get_nowait()
            except queue.Empty:
                break
            assert item.kind not in ("msg", "elect"), f"a heard its own {item.payload!r}"
