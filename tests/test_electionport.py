"""The election port on its own: key checks, link judgement, release order, how a decision is
applied, and persistence before sending.  No transport: the port gets bytes and positions."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from manet_mesh.election.codec import encode_election
from manet_mesh.election.messages import Ack, Committed, Output, PersistEpoch
from manet_mesh.network.link import LinkModel, LinkParams
from manet_mesh.node import ChainView
from manet_mesh.scenario import Scenario, load_scenario
from manet_mesh.swarm.electionport import EPOCH_BLOCK, ElectionPort
from manet_mesh.swarm.options import resolve
from manet_mesh.wire import EPOCH_LIMIT


@pytest.fixture(scope="module")
def sc() -> Scenario:
    return load_scenario("two-walls")


@dataclass
class Fakes:
    sent: list[tuple[Any, float]] = field(default_factory=list)
    rejects: list[tuple[str, str | None]] = field(default_factory=list)
    followed: list[tuple[ChainView, str]] = field(default_factory=list)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    order: int = 0
    epoch_at_send: list[str] = field(default_factory=list)
    epoch_file: Path | None = None

    def send_election(self, msg: Any, now: float) -> None:
        self.sent.append((msg, now))
        if self.epoch_file is not None:
            self.epoch_at_send.append(self.epoch_file.read_text()
                                      if self.epoch_file.exists() else "")

    def event(self, t: float, node: str, kind: str, detail: str = "", /, **f: Any) -> None:
        self.events.append((t, kind, detail))

    def next_order(self) -> int:
        self.order += 1
        return self.order


def make_port(sc: Scenario, tmp_path: Path, name: str = "antenna-2", clock: str = "realtime",
              overrides: dict[tuple[str, str], LinkParams] | None = None,
              ) -> tuple[ElectionPort, Fakes]:
    names = [n.name for n in sc.nodes]
    opts = resolve({"clock": clock, "tc": 0.05})
    link = LinkModel(opts.link(), sc.seed, {n.name: n.r_max for n in sc.nodes}, sc.obstacles,
                     overrides=overrides or {})
    fakes = Fakes(epoch_file=tmp_path / "base.epoch")
    kind = "base" if name == "base" else "agent" if name == "agent" else "antenna"
    port = ElectionPort(name=name, kind=kind, names=names, scenario=sc,  # type: ignore[arg-type]
                        options=opts, epoch_file=tmp_path / "base.epoch", link=link,
                        outbox=fakes, log=fakes,  # type: ignore[arg-type]
                        reject=lambda r, s: fakes.rejects.append((r, s)),
                        order=fakes.next_order,
                        follow=lambda v, how: fakes.followed.append((v, how)))
    return port, fakes


def ack(src: str, to: str, seq: int, t: float, epoch: int = 1) -> bytes:
    return encode_election(Ack(src, to, epoch, f"k{seq}"), seq, t)


def record_deliveries(port: ElectionPort) -> list[Any]:
    got: list[Any] = []

    def on_message(msg: Any, now: float) -> Output:
        got.append((msg.src, now))
        return Output()

    port.node.on_message = on_message  # type: ignore[method-assign]
    return got


def test_a_message_on_another_senders_key_is_rejected_naming_both(sc: Scenario,
                                                                  tmp_path: Path) -> None:
    port, fakes = make_port(sc, tmp_path)
    port.on_inbound(ack("antenna-1", "antenna-2", 0, 1.0), "antenna-3", (0.0, 0.0), (1.0, 0.0))
    assert fakes.rejects == [("election src 'antenna-1' on the key of 'antenna-3'",
                              "antenna-3")]
    assert port.pending == []


def test_garbage_is_rejected_and_own_messages_ignored(sc: Scenario, tmp_path: Path) -> None:
    port, fakes = make_port(sc, tmp_path)
    port.on_inbound(b"\x00garbage", "antenna-1", (0.0, 0.0), (1.0, 0.0))
    assert len(fakes.rejects) == 1 and fakes.rejects[0][1] == "antenna-1"
    port.on_inbound(ack("antenna-2", "antenna-1", 0, 1.0), "antenna-2", (0.0, 0.0), (1, 0))
    assert len(fakes.rejects) == 1 and port.pending == []


def test_a_replayed_seq_is_rejected(sc: Scenario, tmp_path: Path) -> None:
    port, fakes = make_port(sc, tmp_path)
    port.on_inbound(ack("antenna-1", "antenna-2", 5, 1.0), "antenna-1", (0.0, 0.0), (1, 0))
    port.on_inbound(ack("antenna-1", "antenna-2", 5, 1.1), "antenna-1", (0.0, 0.0), (1, 0))
    assert len(port.pending) == 1 and len(fakes.rejects) == 1


def test_real_time_needs_the_senders_pose_and_range(sc: Scenario, tmp_path: Path) -> None:
    port, fakes = make_port(sc, tmp_path)
    port.on_inbound(ack("antenna-1", "antenna-2", 0, 1.0), "antenna-1", None, (0.0, 0.0))
    port.on_inbound(ack("antenna-3", "antenna-2", 0, 1.0), "antenna-3", (500.0, 0.0), (0, 0))
    assert port.pending == [] and fakes.rejects == []  # the radio dropped both, silently


def test_deliveries_are_released_by_their_delay_not_their_arrival(sc: Scenario,
                                                                  tmp_path: Path) -> None:
    slow = {("antenna-1", "antenna-2"): LinkParams(tc=0.2, jitter_kind="constant")}
    port, _ = make_port(sc, tmp_path, overrides=slow)
    got = record_deliveries(port)
    port.ticked_t = 0.0  # as after a first tick
    port.on_inbound(ack("antenna-1", "antenna-2", 0, 1.0), "antenna-1", (0.0, 0.0), (5, 0))
    port.on_inbound(ack("antenna-3", "antenna-2", 0, 1.0), "antenna-3", (0.0, 0.0), (5, 0))
    assert port.next_wake() == pytest.approx(1.05)
    port.release(1.05 - 1e-6)
    assert got == []
    port.release(1.05)
    assert got == [("antenna-3", 1.05)]
    port.release(1.3)
    assert got == [("antenna-3", 1.05), ("antenna-1", 1.3)]


def test_lockstep_holds_a_message_until_its_step_and_judges_it_there(sc: Scenario,
                                                                     tmp_path: Path) -> None:
    port, _ = make_port(sc, tmp_path, clock="lockstep")
    got = record_deliveries(port)
    port.on_inbound(ack("antenna-1", "antenna-2", 0, 0.3), "antenna-1", None, (0.0, 0.0))
    port.on_inbound(ack("antenna-3", "antenna-2", 0, 0.3), "antenna-3", None, (0.0, 0.0))
    assert got == []  # not ticked step 1 yet
    port.at_step({"antenna-1": (10.0, 0.0), "antenna-3": (900.0, 0.0)})
    port.tick(0.3, (0.0, 0.0), {}, frozenset({"antenna-2"}))
    assert [s for s, _ in got] == ["antenna-1"]  # antenna-3 was out of range at that step


def test_a_decision_is_followed_in_its_order_in_real_time(sc: Scenario,
                                                          tmp_path: Path) -> None:
    port, fakes = make_port(sc, tmp_path)
    d = Committed(4, ("antenna-7", "antenna-2", "antenna-5"), "antenna-5", complete=False)
    port.carry_out(Output(decision=d), 2.0)
    ((view, how),) = fakes.followed
    names = [n.name for n in sc.nodes]
    assert [names[i] for i in view.order] == ["antenna-7", "antenna-2", "antenna-5"]
    assert view.epoch == 4 and names[view.agent_link or 0] == "antenna-5"
    assert how == "partial"


def test_lockstep_decisions_wait_for_the_step_marker(sc: Scenario, tmp_path: Path) -> None:
    d = Committed(4, ("antenna-1",), None, complete=True, kept=True)
    antenna, fa = make_port(sc, tmp_path, clock="lockstep")
    antenna.carry_out(Output(decision=d), 2.0)
    assert fa.followed == [] and antenna.elected is None
    base, fb = make_port(sc, tmp_path, name="base", clock="lockstep")
    base.carry_out(Output(decision=d), 2.0)
    assert fb.followed == [] and base.elected == d and base.how(d) == "complete, kept"


def test_an_epoch_is_persisted_before_anything_of_it_is_sent(sc: Scenario,
                                                             tmp_path: Path) -> None:
    base, fakes = make_port(sc, tmp_path, name="base")
    base.carry_out(Output(messages=[Ack("base", "antenna-1", 7, "k")],
                          effects=[PersistEpoch(7)]), 1.0)
    ceiling = 7 + EPOCH_BLOCK - 1
    assert fakes.epoch_at_send and fakes.epoch_at_send[0] == str(ceiling)
    assert (tmp_path / "base.epoch").read_text() == str(ceiling)
    again, _ = make_port(sc, tmp_path, name="base")  # a restarted base reads it back
    assert again.node.durable == ceiling and again.node.seen == ceiling


def test_epochs_inside_the_reserved_block_need_no_write(sc: Scenario, tmp_path: Path) -> None:
    """One fsync per EPOCH_BLOCK epochs, and the file always bounds every epoch used, so a
    base restarted at any point starts above each epoch its predecessor sent."""
    base, fakes = make_port(sc, tmp_path, name="base")
    used = range(1, 2 * EPOCH_BLOCK + 3)
    for e in used:
        base.carry_out(Output(messages=[Ack("base", "antenna-1", e, "k")],
                              effects=[PersistEpoch(e)]), float(e))
        assert int(fakes.epoch_at_send[-1]) >= e  # durable before its first message
    assert base.epoch_writes == 3
    again, _ = make_port(sc, tmp_path, name="base")
    assert again.node.seen >= max(used)
    everyone = frozenset(n.name for n in sc.nodes)
    again.node.on_tick(0.0, (0.0, 0.0), {}, everyone)
    out = again.node.on_tick(100.0, (0.0, 0.0), {}, everyone)  # past the settle time
    assert out.effects and out.effects[0].epoch > max(used)


def test_the_reserved_ceiling_stays_encodable(sc: Scenario, tmp_path: Path) -> None:
    base, _ = make_port(sc, tmp_path, name="base")
    base.carry_out(Output(effects=[PersistEpoch(EPOCH_LIMIT - 5)]), 1.0)
    assert int((tmp_path / "base.epoch").read_text()) == EPOCH_LIMIT - 1


# -- the protocol's timing, and the port's edges (from mutation survivors) -------------------
def test_election_params_follow_the_documented_formulas(sc: Scenario) -> None:
    """docs/election.md: margins and timers per clock, n antennas, hop = T_c + jitter."""
    from manet_mesh.swarm.electionport import HOST_ALLOWANCE, PUMP_WAIT, election_params

    names = [n.name for n in sc.nodes]
    n, T, v = sc.n_antennas, sc.T, max(nd.v_max for nd in sc.nodes)
    for tc, jitter in ((0.0, 0.0), (0.05, 0.02), (0.4, 0.1)):
        hop = tc + jitter
        lock = election_params(names, sc, resolve({"clock": "lockstep", "tc": tc,
                                                   "jitter": jitter}))
        assert (lock.base, lock.agent, lock.antennas) == ("base", "agent", tuple(names[1:-1]))
        assert lock.r_max == {nd.name: nd.r_max for nd in sc.nodes}
        assert lock.margin == pytest.approx(2 * v * T)
        assert (lock.fresh, lock.period, lock.min_gap) == (pytest.approx(3 * T), T, 0.0)
        assert lock.resend == pytest.approx(max(T, 2.5 * hop))
        assert lock.round_timeout == pytest.approx(max(2.0, 3 * (3 * n + 1) * hop))
        assert lock.gossip_period == 1.0 and lock.settle == 0.0
        for speed in (1.0, 4.0):
            rt = election_params(names, sc, resolve({"clock": "realtime", "tc": tc,
                                                     "jitter": jitter, "speed": speed}))
            band = min(nd.r_max - nd.d_max for nd in sc.nodes if nd.kind == "antenna")
            assert rt.margin == pytest.approx(min(2 * v * (T + (3 * n + 1) * hop), band))
            assert rt.settle == pytest.approx(3 * T + 2 * hop + 2 * PUMP_WAIT * speed)
            pump = 2 * PUMP_WAIT * speed
            assert rt.fresh == pytest.approx(3 * T + hop + pump + HOST_ALLOWANCE * speed)
            assert (rt.period, rt.min_gap) == (1.0, T)
            virt = election_params(names, sc, resolve({"clock": "virtual", "tc": tc,
                                                       "jitter": jitter}))
            assert virt.fresh == pytest.approx(3 * T + hop)
            assert rt.resend == pytest.approx(max(0.1, 2.5 * hop + 2 * PUMP_WAIT * speed))
            assert rt.round_timeout == pytest.approx(max(2.0, 3 * (3 * n + 1) * hop
                                                         + (3 * n + 1) * pump))


def test_an_empty_epoch_file_reads_as_no_epoch(sc: Scenario, tmp_path: Path) -> None:
    (tmp_path / "base.epoch").write_text("")
    base, _ = make_port(sc, tmp_path, name="base")
    assert base.node.durable == 0


def test_notes_are_logged_with_text_and_fields(sc: Scenario, tmp_path: Path) -> None:
    from manet_mesh.election.messages import Note

    port, fakes = make_port(sc, tmp_path)
    port.carry_out(Output(events=[Note("round_started", 3, "period")]), 1.5)
    assert fakes.events == [(1.5, "round_started", "epoch 3: period")]


def test_a_chain_without_an_agent_link_is_followed_too(sc: Scenario, tmp_path: Path) -> None:
    port, fakes = make_port(sc, tmp_path)
    port.carry_out(Output(decision=Committed(2, ("antenna-1",), None, complete=False)), 1.0)
    ((view, _),) = fakes.followed
    assert view.agent_link is None and view.epoch == 2


def test_lockstep_drops_an_out_of_range_message_and_still_delivers_the_next(
        sc: Scenario, tmp_path: Path) -> None:
    port, _ = make_port(sc, tmp_path, clock="lockstep")
    got = record_deliveries(port)
    port.on_inbound(ack("antenna-3", "antenna-2", 0, 0.3), "antenna-3", None, (0.0, 0.0))
    port.on_inbound(ack("antenna-1", "antenna-2", 0, 0.3), "antenna-1", None, (0.0, 0.0))
    port.at_step({"antenna-1": (10.0, 0.0), "antenna-3": (900.0, 0.0)})
    port.tick(0.3, (0.0, 0.0), {}, frozenset({"antenna-2"}))
    assert [s for s, _ in got] == ["antenna-1"]


def test_lockstep_releases_a_late_message_of_a_ticked_step_at_once(sc: Scenario,
                                                                   tmp_path: Path) -> None:
    port, _ = make_port(sc, tmp_path, clock="lockstep")
    got = record_deliveries(port)
    port.at_step({"antenna-1": (10.0, 0.0)})
    port.tick(0.3, (0.0, 0.0), {}, frozenset({"antenna-2"}))
    port.on_inbound(ack("antenna-1", "antenna-2", 0, 0.3), "antenna-1", None, (0.0, 0.0))
    assert [s for s, _ in got] == ["antenna-1"]  # its step was ticked: handed over now
    port.on_inbound(ack("antenna-1", "antenna-2", 1, 0.6), "antenna-1", None, (0.0, 0.0))
    assert len(got) == 1  # the next step's waits for that step's tick


def test_a_stale_message_is_rejected_with_its_reason(sc: Scenario, tmp_path: Path) -> None:
    port, fakes = make_port(sc, tmp_path)
    port.on_inbound(ack("antenna-1", "antenna-2", 5, 1.0), "antenna-1", (0.0, 0.0), (1, 0))
    port.on_inbound(ack("antenna-1", "antenna-2", 4, 1.1), "antenna-1", (0.0, 0.0), (1, 0))
    ((reason, src),) = fakes.rejects
    assert src == "antenna-1" and "seq" in reason


def _spy_ticks(port: ElectionPort) -> list[tuple[float, Any, frozenset[str]]]:
    ticks: list[tuple[float, Any, frozenset[str]]] = []

    def on_tick(now: float, pos: Any, neighbours: Any, alive: frozenset[str]) -> Output:
        ticks.append((now, pos, alive))
        return Output()

    port.node.on_tick = on_tick  # type: ignore[method-assign]
    return ticks


def test_between_steps_ticks_only_when_a_timer_is_due_or_liveliness_changed(
        sc: Scenario, tmp_path: Path) -> None:
    port, _ = make_port(sc, tmp_path)
    ticks = _spy_ticks(port)
    alive = frozenset({"antenna-2", "base"})
    port.between(1.0, (0.0, 0.0), {}, alive)
    assert ticks == []  # before the first control step: nothing to time yet
    port.tick(1.0, (0.0, 0.0), {}, alive)
    due = {"t": 2.0}
    port.node.next_due = lambda: due["t"]  # type: ignore[method-assign]
    port.between(1.5, (3.0, 4.0), {}, alive)
    assert len(ticks) == 1  # not due, nothing changed
    port.between(2.0, (3.0, 4.0), {}, alive)
    assert ticks[-1] == (2.0, (3.0, 4.0), alive)  # due: ticked with its own position
    due["t"] = 10.0
    port.between(2.5, (3.0, 4.0), {}, alive | {"antenna-1"})
    assert len(ticks) == 3 and ticks[-1][2] == alive | {"antenna-1"}


def test_the_lockstep_base_gives_up_on_a_round_that_does_not_end(sc: Scenario,
                                                                 tmp_path: Path) -> None:
    from types import SimpleNamespace

    base, _ = make_port(sc, tmp_path, name="base", clock="lockstep")
    with pytest.raises(TimeoutError, match="no chain elected at step 7"):
        base.decide_for_next_step(7, 2.1, (0.0, 0.0), {}, lambda: frozenset({"base"}),
                                  lambda done: None)
    ticks = _spy_ticks(base)
    base.node.round = SimpleNamespace(members=("antenna-1",))  # type: ignore[assignment]
    pumped: list[bool] = []
    with pytest.raises(TimeoutError, match="round of step 8 did not end"):
        base.decide_for_next_step(8, 2.4, (5.0, 6.0), {}, lambda: frozenset({"base"}),
                                  lambda done: pumped.append(done()))
    # antenna-1 is not alive: each pass abandons and restarts, bounded by the roster size
    assert len(ticks) == len(sc.nodes) + 1 and all(tk[1] == (5.0, 6.0) for tk in ticks)
    assert pumped and all(pumped)
