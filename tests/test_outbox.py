"""The outbox: one number per message, its tx record stamped just before the put, a pose
with the agent's done_at to everyone."""

from __future__ import annotations

import time
from typing import Any

from manet_mesh.election.messages import Token
from manet_mesh.swarm.outbox import Outbox
from manet_mesh.wire import Bye, Pose


class _Transport:
    def __init__(self) -> None:
        self.puts: list[tuple[str, float]] = []  # (what, wall time of the put)

    def publish(self, payload: bytes) -> None:
        self.puts.append(("msg", time.time()))

    def publish_pose(self, payload: bytes, everyone: bool = False) -> None:
        self.puts.append(("all" if everyone else "pose", time.time()))

    def publish_election(self, payload: bytes, to: str | None = None) -> None:
        self.puts.append(("elect", time.time()))


class _Log:
    def __init__(self) -> None:
        self.records: list[tuple[Any, ...]] = []

    def tx(self, t: float, msg_type: str, seq: int, nbytes: int,
           wall: float | None = None) -> None:
        self.records.append((t, msg_type, seq, nbytes, wall))


def _pose(done_at: float | None = None) -> Pose:
    return Pose("agent", 0, 1.5, 5, (1.0, 2.0), (0.0, 0.5), False, done_at, "inc")


def test_each_record_is_written_at_its_send_stamped_before_its_put() -> None:
    tr, log = _Transport(), _Log()
    box = Outbox(tr, log)  # type: ignore[arg-type]
    box.send(_pose())
    box.send_election(Token("agent", "base", 3, ("antenna-1",), ("antenna-1",), (5.0,), ()),
                      1.6)
    assert len(log.records) == 2  # written at each send
    box.send(Bye("agent", 0, 1.7, "end"))
    assert [r[1] for r in log.records] == ["pose", "elect-token", "bye"]
    assert [r[2] for r in log.records] == [0, 1, 2]  # the numbers the messages carried
    for rec, (_, put_at) in zip(log.records, tr.puts, strict=True):
        assert rec[4] is not None and rec[4] <= put_at  # stamped before its put


def test_a_pose_with_done_at_goes_to_everyone() -> None:
    tr, log = _Transport(), _Log()
    box = Outbox(tr, log)  # type: ignore[arg-type]
    box.send(_pose())
    box.send(_pose(done_at=1.2))
    assert [w for w, _ in tr.puts] == ["pose", "all"]
