"""The Zenoh edge with two real sessions on loopback."""

from __future__ import annotations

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
