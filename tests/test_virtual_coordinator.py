"""The virtual clock's control plane, sans-IO: the Grant/Done codec and the Coordinator.

No processes, no Zenoh, no clocks: reports are fed to the Coordinator by hand and the grants
it returns are checked against its invariants (coordinator.py, I1-I4).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from typing import Any

import msgpack
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

from manet_mesh.swarm.coordinator import LEASE, Coordinator
from manet_mesh.swarm.faults import Fault
from manet_mesh.swarm.grants import (
    INF_KEY,
    MAX_VT_BYTES,
    VT_VERSION,
    Done,
    Grant,
    Key,
    decode_done,
    decode_grant,
    encode_done,
    encode_grant,
)

ROSTER = ("base", "antenna-1", "antenna-2", "agent")
NAMES = frozenset(ROSTER)
DROP = object()  # a field left out of the envelope
KILL = Fault("kill", "antenna-1", 3.0)


# -- helpers --------------------------------------------------------------------------------
def ready_all(c: Coordinator, nexts: dict[str, Key], sent: dict[str, int] | None = None
              ) -> Grant:
    """Every roster member's ready report; the first grant (asserted to come only last)."""
    return feed(c, -1, {n: Done(-1, n, (sent or {}).get(n, 0), k) for n, k in nexts.items()})


def feed(c: Coordinator, window: int, reports: dict[str, Done] | Sequence[Done]) -> Grant:
    """The reports of one window in the order given: None for all but the last, then a grant."""
    ds = list(reports.values()) if isinstance(reports, dict) else list(reports)
    for d in ds[:-1]:
        assert c.on_done(d) is None, f"granted before every report of window {window}: {d}"
    g = c.on_done(ds[-1])
    assert g is not None, f"no grant after the last report of window {window}"
    return g


def same(window: int, key: Key, names: Sequence[str] = ROSTER, sent: int = 0) -> list[Done]:
    return [Done(window, n, sent, key) for n in names]


def started(members: Sequence[str] = ROSTER, faults: Sequence[Fault] = (),
            first: Key = (0.0, 0)) -> tuple[Coordinator, Grant]:
    c = Coordinator(members, faults)
    g = ready_all(c, dict.fromkeys(members, first))
    assert g.window == 0 and g.key == first
    return c, g


# -- 1. the codec ---------------------------------------------------------------------------
GRANTS = [
    Grant(0, (0.0, 0), until=(0.0, 1)),
    Grant(0, (0.0, 0), end=True, until=(0.0, 1)),
    Grant(17, (2.5, 3), {"base": 3, "antenna-1": 0, "agent": 12}, lost=("antenna-1",),
          back=("antenna-2",), left=("agent", "base"), kill=("antenna-1",),
          paused=("antenna-2",), until=(2.75, 0)),
    Grant(2**40, (1e9, 2**31), dict.fromkeys(ROSTER, 2**33), end=True, until=(1e9, 2**31 + 7)),
]
DONES = [
    Done(-1, "base", 0, (0.0, 0)),
    Done(0, "agent", 5, (0.25, 2)),
    Done(7, "antenna-1", 12, INF_KEY, dying=True),
    Done(8, "antenna-2", 3, INF_KEY, finished=True),
]


@pytest.mark.parametrize("g", GRANTS)
def test_grant_round_trip(g: Grant) -> None:
    assert decode_grant(encode_grant(g), NAMES) == g


def test_grant_without_until_is_a_single_key_window() -> None:
    g = Grant(3, (1.5, 2), {"base": 1})
    assert g.bound == (1.5, 3)
    assert decode_grant(encode_grant(g), NAMES) == dataclasses.replace(g, until=(1.5, 3))


@pytest.mark.parametrize("d", DONES)
def test_done_round_trip(d: Done) -> None:
    back = decode_done(encode_done(d), NAMES)
    assert back == d
    assert isinstance(back, Done) and type(back.next[0]) is float


@given(window=st.integers(-1, 2**40), name=st.sampled_from(ROSTER), sent=st.integers(0, 2**40),
       key=st.one_of(st.just(INF_KEY), st.tuples(st.floats(0.0, 1e6), st.integers(0, 2**20))),
       dying=st.booleans(), finished=st.booleans())
@settings(max_examples=50, deadline=None)
def test_done_round_trip_any(window: int, name: str, sent: int, key: Key, dying: bool,
                             finished: bool) -> None:
    d = Done(window, name, sent, key, dying, finished)
    assert decode_done(encode_done(d), NAMES) == d


def _env(buf: bytes) -> dict[str, Any]:
    env = msgpack.unpackb(buf, raw=False)
    assert isinstance(env, dict)
    return env


def _mutated(buf: bytes, field: str, value: object) -> bytes:
    env = _env(buf)
    if value is DROP:
        del env[field]
    else:
        env[field] = value
    return bytes(msgpack.packb(env))


GOOD_GRANT = encode_grant(GRANTS[2])
GOOD_DONE = encode_done(DONES[1])


@pytest.mark.parametrize(("field", "value"), [
    ("v", VT_VERSION + 1), ("v", 0), ("v", "1"), ("v", DROP),
    # a bool is not the version, as it is not an integer anywhere else (True == 1 in Python)
    ("v", True),
    ("type", "done"), ("type", DROP),
    ("window", -1), ("window", True), ("window", 1.0), ("window", "3"), ("window", DROP),
    ("t", math.nan), ("t", math.inf), ("t", -math.inf), ("t", -1.0), ("t", True), ("t", "2.5"),
    ("t", DROP),
    ("m", -1), ("m", True), ("m", 0.0), ("m", DROP),
    ("expect", []), ("expect", {"ghost": 1}), ("expect", {"base": -1}),
    ("expect", {"base": True}), ("expect", {"base": 1.0}), ("expect", DROP),
    ("lost", ["ghost"]), ("lost", "base"), ("lost", DROP),
    ("back", [1]), ("back", None),
    ("left", ["base", "ghost"]), ("left", {"base": 1}),
    ("kill", ["ghost"]), ("kill", [None]),
    ("paused", ["ghost"]), ("paused", DROP),
    ("end", 1), ("end", None), ("end", "false"), ("end", DROP),
    ("ut", math.nan), ("ut", math.inf), ("ut", -1.0), ("ut", True), ("ut", DROP),
    ("um", -1), ("um", True), ("um", 1.5), ("um", DROP),
])
def test_malformed_grant_names_the_field(field: str, value: object) -> None:
    got = decode_grant(_mutated(GOOD_GRANT, field, value), NAMES)
    assert isinstance(got, str), f"grant.{field} = {value!r} accepted: {got}"
    says = {"ut": "until.t", "um": "until.m"}.get(field, field)
    assert got.startswith(f"grant.{says}:"), got


@pytest.mark.parametrize("until", [(2.5, 3), (2.5, 2), (2.0, 9), (0.0, 0)])
def test_grant_until_must_be_after_the_key(until: Key) -> None:
    buf = _mutated(_mutated(GOOD_GRANT, "ut", until[0]), "um", until[1])  # key (2.5, 3)
    got = decode_grant(buf, NAMES)
    assert isinstance(got, str) and got.startswith("grant.until:"), got


@pytest.mark.parametrize(("field", "value"), [
    ("v", VT_VERSION + 1), ("v", None), ("v", DROP),
    ("v", True),  # see test_malformed_grant_names_the_field
    ("type", "grant"), ("type", DROP),
    ("window", -2), ("window", True), ("window", 0.0), ("window", DROP),
    ("name", "ghost"), ("name", 3), ("name", ""), ("name", DROP),
    ("sent", -1), ("sent", True), ("sent", 1.5), ("sent", DROP),
    ("t", math.nan), ("t", -math.inf), ("t", -0.5), ("t", False), ("t", DROP),
    ("m", -1), ("m", True), ("m", 1.0), ("m", DROP),
    ("dying", 1), ("dying", None), ("dying", DROP),
    ("finished", "yes"), ("finished", 0), ("finished", DROP),
])
def test_malformed_done_names_the_field(field: str, value: object) -> None:
    got = decode_done(_mutated(GOOD_DONE, field, value), NAMES)
    assert isinstance(got, str), f"done.{field} = {value!r} accepted: {got}"
    assert got.startswith(f"done.{field}:"), got


def test_a_name_outside_the_roster_is_refused() -> None:
    """The same bytes decode for one roster and not for another."""
    small = frozenset({"base", "agent"})
    assert isinstance(decode_grant(GOOD_GRANT, NAMES), Grant)
    got = decode_grant(GOOD_GRANT, small)
    assert isinstance(got, str) and got.startswith("grant.expect:"), got
    d = encode_done(Done(3, "antenna-1", 0, (1.0, 0)))
    got = decode_done(d, small)
    assert isinstance(got, str) and got.startswith("done.name:"), got


ENVELOPES = [
    (b"", "not msgpack"),
    (b"\xc1", "not msgpack"),  # a byte msgpack never uses
    (GOOD_GRANT[:-1], "not msgpack"),  # truncated
    (GOOD_GRANT + b"\x00", "not msgpack"),  # trailing bytes
    (bytes(msgpack.packb([1, 2])), "expected a map, got list"),
    (bytes(msgpack.packb(3)), "expected a map, got int"),
    (bytes(msgpack.packb(None)), "expected a map, got NoneType"),
    (b"\x00" * (MAX_VT_BYTES + 1), "exceeds"),
]


@pytest.mark.parametrize(("buf", "says"), ENVELOPES)
@pytest.mark.parametrize("kind", ["grant", "done"])
def test_garbage_envelope_is_a_reason(kind: str, buf: bytes, says: str) -> None:
    got = (decode_grant if kind == "grant" else decode_done)(buf, NAMES)
    assert isinstance(got, str), got
    assert got.startswith(kind) and says in got, got


def _padded(n: int) -> bytes:
    """A valid Done of exactly n bytes (an unknown key is ignored)."""
    env = _env(GOOD_DONE)
    env["pad"] = ""
    base = len(msgpack.packb(env))
    env["pad"] = "x" * (n - base - 2)  # str16: 3 header bytes instead of fixstr's 1
    buf = bytes(msgpack.packb(env))
    assert len(buf) == n
    return buf


def test_size_limit_is_inclusive() -> None:
    assert decode_done(_padded(MAX_VT_BYTES), NAMES) == DONES[1]
    got = decode_done(_padded(MAX_VT_BYTES + 1), NAMES)
    assert isinstance(got, str) and "exceeds" in got, got


# -- 2. the coordinator: windows, keys, reports -----------------------------------------------
def test_first_grant_waits_for_every_ready_report() -> None:
    c = Coordinator(ROSTER)
    assert c.on_done(Done(0, "base", 0, (0.0, 0))) is None  # a window report before any grant
    assert c.rejects == 1
    nexts = {"base": (0.5, 1), "antenna-1": (0.5, 0), "antenna-2": (3.0, 0), "agent": INF_KEY}
    sent = {"base": 2, "antenna-1": 1, "antenna-2": 0, "agent": 4}
    for n in ROSTER[:-1]:
        assert c.on_done(Done(-1, n, sent[n], nexts[n])) is None
        assert c.on_done(Done(-1, n, sent[n], nexts[n])) is None  # repeated: still waiting
    g = c.on_done(Done(-1, "agent", sent["agent"], nexts["agent"]))
    assert g == Grant(0, (0.5, 0), sent, until=(0.5, 1))
    assert c.on_done(Done(-1, "agent", 4, (0.0, 0))) is None  # a late repeat of ready
    assert c.rejects == 2


def test_a_ready_report_from_outside_the_roster_does_not_count() -> None:
    c = Coordinator(("base", "agent"))
    assert c.on_done(Done(-1, "base", 0, (0.0, 0))) is None
    assert c.on_done(Done(-1, "ghost", 0, (0.0, 0))) is None
    g = c.on_done(Done(-1, "agent", 0, (1.0, 0)))
    assert g is not None and g.key == (0.0, 0) and set(g.expect) == {"base", "agent"}


def test_next_window_only_after_every_member_reported() -> None:
    c, g = started()
    for w in range(5):
        assert g.window == w
        g = feed(c, w, same(w, (float(w + 1), 0)))
        assert g.window == w + 1 and g.key == (float(w + 1), 0) and not g.end
        assert g.until == (float(w + 1), 1)  # no lookahead: the window is its key alone
    assert c.grants == 6


@pytest.mark.parametrize(("nexts", "key"), [
    ([(1.0, 2), (1.0, 1), (2.0, 0), INF_KEY], (1.0, 1)),
    ([(3.0, 0), (0.75, 4), (0.75, 5), (0.8, 0)], (0.75, 4)),
    ([INF_KEY, INF_KEY, (9.0, 0), INF_KEY], (9.0, 0)),
])
def test_grant_key_is_the_minimum_of_reported_nexts(nexts: list[Key], key: Key) -> None:
    c, _ = started()
    g = feed(c, 0, [Done(0, n, 0, k) for n, k in zip(ROSTER, nexts, strict=True)])
    assert g.key == key


@pytest.mark.parametrize(("reported", "key"), [
    ((0.5, 0), (1.0, 2)),  # earlier than the last grant
    ((1.0, 0), (1.0, 2)),
    ((1.0, 1), (1.0, 2)),  # equal to the last grant
    ((1.0, 2), (1.0, 2)),
    ((1.0, 5), (1.0, 5)),  # later: as reported
])
def test_keys_strictly_increase(reported: Key, key: Key) -> None:
    c, _ = started()
    g = feed(c, 0, same(0, (1.0, 1)))
    assert g.key == (1.0, 1)
    g = feed(c, 1, [*same(1, (4.0, 0), ROSTER[:-1]), Done(1, ROSTER[-1], 0, reported)])
    assert g.key == key and g.window == 2


def test_stale_duplicate_and_stranger_reports_are_ignored_and_counted() -> None:
    c, _ = started()
    g = feed(c, 0, same(0, (1.0, 0)))
    assert g.window == 1 and c.rejects == 0
    assert c.on_done(Done(1, "base", 3, (2.0, 0))) is None
    assert c.on_done(Done(1, "base", 99, (1.0, 1))) is None  # duplicate: not the content
    assert c.on_done(Done(0, "antenna-1", 99, (1.0, 1))) is None  # stale
    assert c.on_done(Done(2, "antenna-1", 99, (1.0, 1))) is None  # from the future
    assert c.on_done(Done(-1, "antenna-2", 99, (1.0, 1))) is None  # a ready, too late
    assert c.rejects == 4
    assert c.on_done(Done(1, "antenna-1", 1, (2.5, 0))) is None
    assert c.on_done(Done(1, "antenna-2", 2, (2.0, 1))) is None
    g = c.on_done(Done(1, "agent", 4, (3.0, 0)))
    assert g == Grant(2, (2.0, 0), {"base": 3, "antenna-1": 1, "antenna-2": 2, "agent": 4},
                      until=(2.0, 1))
    assert c.rejects == 4


def test_expect_is_every_member_s_reported_sent_count() -> None:
    c = Coordinator(ROSTER)
    g = ready_all(c, dict.fromkeys(ROSTER, (0.0, 0)), {"base": 1, "agent": 2})
    assert g.expect == {"base": 1, "antenna-1": 0, "antenna-2": 0, "agent": 2}
    sent = {"base": 5, "antenna-1": 3, "antenna-2": 0, "agent": 9}
    g = feed(c, 0, [Done(0, n, sent[n], (1.0, 0)) for n in reversed(ROSTER)])
    assert g.expect == sent


@pytest.mark.parametrize(("key", "until"), [
    ((0.0, 0), (0.0, 1)),  # the base's barrier (kT, 1)
    ((0.0, 1), (0.0, 2)),  # the others' barrier (kT, 2)
    ((0.5, 0), (0.8, 0)),  # the lookahead
    ((0.9, 0), (1.0, 1)),  # the next barrier comes first
    ((1.0, 2), (1.3, 0)),
    ((2.8, 0), (3.0, 0)),  # the kill's key
    ((3.0, 0), (3.0, 1)),
])
def test_window_ends_at_the_lookahead_or_the_next_barrier(key: Key, until: Key) -> None:
    c = Coordinator(ROSTER, [KILL], lookahead=0.3, step=1.0)
    g = ready_all(c, dict.fromkeys(ROSTER, key))
    assert g.key == key and g.until == until


@given(t=st.floats(0.0, 20.0), m=st.integers(0, 3), lookahead=st.floats(0.01, 2.0))
@settings(max_examples=50, deadline=None)
def test_window_never_spans_a_barrier_or_a_fault(t: float, m: int, lookahead: float) -> None:
    """until: after the key, at most the lookahead on, with no barrier (kT, 1), (kT, 2) and
    no fault key strictly inside."""
    faults = [KILL, Fault("pause", "antenna-2", 4.25, 3.0)]
    c = Coordinator(ROSTER, faults, lookahead=lookahead, step=0.5)
    g = ready_all(c, dict.fromkeys(ROSTER, (t, m)))
    assert g.until is not None and g.key <= (t, m)  # a fault's key may come first
    assert g.key < g.until <= (g.key[0] + lookahead, 0)
    inside = [(k * 0.5, j) for k in range(45) for j in (1, 2)] + [
        (3.0, 0), (4.25, 0), (6.25, 0), (7.25, 0)]
    assert not [b for b in inside if g.key < b < g.until], g


# -- 3. determinism ---------------------------------------------------------------------------
KEYS = st.one_of(
    st.just(INF_KEY),
    st.tuples(st.sampled_from([0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 7.0]), st.integers(0, 3)),
    st.tuples(st.floats(0.0, 10.0), st.integers(0, 3)),
)
REPORT = st.tuples(KEYS, st.integers(0, 1000), st.sampled_from(["", "", "", "dying", "finished"]))
WINDOWS = st.lists(st.fixed_dictionaries(dict.fromkeys(ROSTER, REPORT)), min_size=2, max_size=6)
SCHEDULES: list[list[Fault]] = [
    [],
    [Fault("kill", "antenna-2", 3.0)],
    [Fault("pause", "antenna-1", 2.0, 5.0), Fault("kill", "agent", 1.0)],
]


def _run(windows: list[dict[str, tuple[Key, int, str]]], orders: list[Sequence[str]],
         faults: Sequence[Fault], flags: bool) -> list[Grant]:
    """windows[0] are the ready reports, windows[i] those of window i - 1, each fed in
    orders[i] (members that reported dying or finished are left out afterwards)."""
    c = Coordinator(ROSTER, faults)
    awaited = list(ROSTER)
    grants: list[Grant] = []
    for i, (contents, order) in enumerate(zip(windows, orders, strict=True)):
        w = i - 1
        ds = []
        for n in order:
            if n in awaited:
                nxt, sent, flag = contents[n]
                flag = flag if flags and w >= 0 else ""
                ds.append(Done(w, n, sent, nxt, dying=flag == "dying",
                               finished=flag == "finished"))
        g = feed(c, w, ds)
        awaited = [n for n in awaited if not (contents[n][2] and flags and w >= 0)]
        grants.append(g)
        if g.end:
            break
    return grants


def _orders(data: st.DataObject, n: int) -> list[Sequence[str]]:
    return [data.draw(st.permutations(ROSTER)) for _ in range(n)]


@pytest.mark.parametrize("faults", SCHEDULES)
@given(windows=WINDOWS, data=st.data())
@settings(max_examples=50, deadline=None)
def test_arrival_order_does_not_change_the_grants(
        faults: list[Fault], windows: list[dict[str, tuple[Key, int, str]]],
        data: st.DataObject) -> None:
    """I3 for reports without dying/finished: next keys and sent counts only."""
    base = _run(windows, [ROSTER] * len(windows), faults, flags=False)
    assert base == _run(windows, _orders(data, len(windows)), faults, flags=False)
    live = [g.key for g in base if not g.end]
    assert all(a < b for a, b in itertools.pairwise(live)), live  # I2


# SUSPECTED BUG (coordinator.py, Coordinator._grant): `lost` / `left` of members that report
# dying / finished are listed in the order their reports arrived (the insertion order of
# `self.leaving`), so two members that finish in the same window give different grants for
# the two arrival orders, which I3 forbids.  See test_leavers_are_listed_independently_...
# No shrinking: on this state space it takes minutes, and the smallest case is that test.
@pytest.mark.parametrize("faults", SCHEDULES)
@given(windows=WINDOWS, data=st.data())
@settings(max_examples=50, deadline=None,
          phases=(Phase.explicit, Phase.reuse, Phase.generate))
def test_arrival_order_does_not_change_the_grants_with_leavers(
        faults: list[Fault], windows: list[dict[str, tuple[Key, int, str]]],
        data: st.DataObject) -> None:
    """I3 for any report contents, dying and finished included."""
    base = _run(windows, [ROSTER] * len(windows), faults, flags=True)
    assert base == _run(windows, _orders(data, len(windows)), faults, flags=True)


@given(windows=WINDOWS, data=st.data())
@settings(max_examples=50, deadline=None)
def test_grant_is_the_minimum_next_or_one_micro_step_on(
        windows: list[dict[str, tuple[Key, int, str]]], data: st.DataObject) -> None:
    """I2 without faults: each grant is min(next) over the members' reports, raised to
    (t, m + 1) of the last grant when not later; expect is the sent counts."""
    grants = _run(windows, _orders(data, len(windows)), (), flags=False)
    last: Key | None = None
    for contents, g in zip(windows, grants, strict=False):
        assert g.expect == {n: contents[n][1] for n in ROSTER}
        low = min(contents[n][0] for n in ROSTER)
        if low == INF_KEY:
            assert g.end
            break
        want = low if last is None or low > last else (last[0], last[1] + 1)
        assert g.key == want and not g.end
        last = g.key


# SUSPECTED BUG (same as above), the smallest case: base and antenna-1 finish in window 0.
def test_leavers_are_listed_independently_of_arrival_order() -> None:
    grants = []
    for order in (ROSTER, tuple(reversed(ROSTER))):
        c, _ = started()
        ds = {n: Done(0, n, 1, INF_KEY, finished=True) for n in ("base", "antenna-1")}
        ds |= {n: Done(0, n, 1, (1.0, 0)) for n in ("antenna-2", "agent")}
        grants.append(feed(c, 0, [ds[n] for n in order]))
    assert set(grants[0].left) == {"base", "antenna-1"}
    assert grants[0] == grants[1]


# -- 4. faults, exits and the end ---------------------------------------------------------------
OTHERS = ("base", "antenna-2", "agent")


def test_kill_lands_at_its_key_and_the_victim_is_awaited_once_more() -> None:
    c, _ = started(faults=[KILL])
    g = feed(c, 0, same(0, (1.0, 0)))
    assert g.key == (1.0, 0) and g.kill == () and g.lost == ()
    g = feed(c, 1, same(1, (5.0, 0)))  # every member's next is after the kill
    assert g.window == 2 and g.key == (3.0, 0)
    assert g.kill == ("antenna-1",) and "antenna-1" in g.lost
    # I4: it is awaited in the window it is told, so its last messages are counted
    for d in same(2, (5.0, 0), OTHERS):
        assert c.on_done(d) is None
    g2 = c.on_done(Done(2, "antenna-1", 7, INF_KEY, dying=True))
    assert g2 is not None and g2.window == 3 and g2.key == (5.0, 0)
    assert g2.expect["antenna-1"] == 7 and g2.kill == ()
    assert "antenna-1" in g2.lost  # I4: named in the next grant
    # dropped: window 3 is granted on the others' reports alone
    assert c.on_done(Done(3, "antenna-1", 7, (5.0, 1))) is None
    assert c.rejects == 1
    g3 = feed(c, 3, same(3, (6.0, 0), OTHERS))
    assert g3.window == 4 and g3.key == (6.0, 0) and "antenna-1" not in g3.lost


@pytest.mark.parametrize("nxt", [(3.0, 0), (3.0, 1), (3.5, 0), INF_KEY])
def test_kill_comes_before_anything_else_at_its_time(nxt: Key) -> None:
    c, _ = started(faults=[KILL])
    g = feed(c, 0, same(0, nxt))
    assert g.key == (3.0, 0) and g.kill == ("antenna-1",) and not g.end


def test_a_finished_member_is_left_and_no_longer_awaited() -> None:
    c, _ = started()
    g = feed(c, 0, [*same(0, (1.0, 0), OTHERS), Done(0, "antenna-1", 4, INF_KEY,
                                                   finished=True)])
    assert g.left == ("antenna-1",) and g.lost == () and g.expect["antenna-1"] == 4
    g = feed(c, 1, same(1, (2.0, 0), OTHERS))
    assert g.window == 2 and g.left == ()


def test_exit_of_an_awaited_member_releases_the_window() -> None:
    c, _ = started()
    g = feed(c, 0, same(0, (1.0, 0)))
    assert c.on_done(Done(1, "base", 0, (2.0, 0))) is None
    assert c.on_exit("antenna-1") is None  # others still awaited
    assert c.on_done(Done(1, "antenna-2", 0, (3.0, 0))) is None
    g = c.on_exit("agent")  # was the last one awaited
    assert g is not None and g.window == 2 and g.key == (2.0, 0)
    assert set(g.lost) == {"antenna-1", "agent"}
    assert c.on_exit("agent") is None and c.on_exit("ghost") is None
    g = feed(c, 2, same(2, (4.0, 0), ("base", "antenna-2")))
    assert g.lost == ()


def test_an_exited_member_s_last_next_is_no_candidate() -> None:
    c, _ = started()
    g = feed(c, 0, [*same(0, (5.0, 0), OTHERS), Done(0, "antenna-1", 0, (1.0, 0))])
    assert g.key == (1.0, 0)
    for d in same(1, (5.0, 0), OTHERS):
        assert c.on_done(d) is None
    g = c.on_exit("antenna-1")
    assert g is not None and g.key == (5.0, 0) and g.lost == ("antenna-1",)


# SUSPECTED BUG (coordinator.py, Coordinator.on_exit): a member whose report said `finished`
# (it said Bye) and whose process then ends before the window is granted is moved from
# `leaving` to `dropped`, so it is announced `lost` instead of `left` (I4).
def test_exit_after_a_finished_report_is_still_left() -> None:
    c, _ = started()
    assert c.on_done(Done(0, "antenna-1", 2, INF_KEY, finished=True)) is None
    assert c.on_exit("antenna-1") is None
    g = feed(c, 0, same(0, (1.0, 0), OTHERS))
    assert g.left == ("antenna-1",) and g.lost == ()


def test_exit_after_a_dying_report_is_lost_once() -> None:
    c, _ = started(faults=[Fault("kill", "antenna-1", 0.5)])
    g = feed(c, 0, same(0, (1.0, 0)))
    assert g.kill == ("antenna-1",)
    assert c.on_done(Done(1, "antenna-1", 2, INF_KEY, dying=True)) is None
    assert c.on_exit("antenna-1") is None
    g = feed(c, 1, same(1, (2.0, 0), OTHERS))
    assert g.lost == ("antenna-1",) and g.left == ()


PAUSE = Fault("pause", "antenna-1", 2.0, 5.0)


def _step_after(t: float) -> Key:
    """The others' step every 1.5 s: never at a fault's key, so the coordinator must add it."""
    return (1.5 * (math.floor(t / 1.5 + 1e-9) + 1), 0)


def _advance(g: Grant, until: Key) -> None:
    """A guard for the loops below: a grant creeping by micro steps fails, not hangs."""
    assert g.window < 50, f"no progress towards {until}: {g}"


def _paused_run(faults: Sequence[Fault], until: float) -> list[Grant]:
    """antenna-1 reports (t, m + 1) from every window it is paused in, as if it would act
    at once: a next key the coordinator must ignore."""
    c, g = started(faults=faults)
    grants = [g]
    while g.key[0] < until:
        _advance(g, (until, 0))
        w, (t, m) = g.window, g.key
        ds = [Done(w, n, 0, (t, m + 1) if n == "antenna-1" and n in g.paused
                   else _step_after(t)) for n in ROSTER]
        g = feed(c, w, ds)  # the paused member is awaited too
        grants.append(g)
    return grants


def test_pause_freezes_then_lost_after_the_lease_then_back() -> None:
    assert LEASE == 2.0
    grants = _paused_run([PAUSE], until=9.0)
    keys = [g.key for g in grants]
    assert keys == [(0.0, 0), (1.5, 0), (2.0, 0), (3.0, 0), (4.0, 0), (4.5, 0), (6.0, 0),
                    (7.0, 0), (7.5, 0), (9.0, 0)]
    for g in grants:
        t = g.key[0]
        assert g.paused == (("antenna-1",) if 2.0 <= t < 7.0 else ()), g
        assert g.lost == (("antenna-1",) if t == 2.0 + LEASE else ()), g
        assert g.back == (("antenna-1",) if t == 7.0 else ()), g
        assert not g.end


def test_pause_shorter_than_the_lease_is_never_lost() -> None:
    grants = _paused_run([Fault("pause", "antenna-1", 2.0, 1.0)], until=6.0)
    assert [g.key for g in grants] == [(0.0, 0), (1.5, 0), (2.0, 0), (3.0, 0), (4.5, 0),
                                       (6.0, 0)]
    assert [g.paused for g in grants] == [(), (), ("antenna-1",), (), (), ()]
    assert all(g.lost == () and g.back == () for g in grants)


def test_a_paused_member_is_still_awaited() -> None:
    c, _ = started(faults=[PAUSE])
    g = feed(c, 0, same(0, (2.0, 0)))
    assert g.key == (2.0, 0) and g.paused == ("antenna-1",)
    for d in same(1, (3.0, 0), OTHERS):
        assert c.on_done(d) is None
    g = c.on_done(Done(1, "antenna-1", 0, (2.0, 1)))
    assert g is not None and g.key == (3.0, 0)


# SUSPECTED BUG (coordinator.py, Coordinator._grant, the pause loop): a paused member that
# was announced lost and whose process then ends (on_exit) is still announced `back` when
# its pause would have ended: `if p.name not in self.members and not p.lost: continue`
# keeps processing the pause of a member that is gone.
def test_a_member_gone_during_its_pause_never_comes_back() -> None:
    c, g = started(faults=[PAUSE])
    while g.key < (5.0, 0):
        _advance(g, (5.0, 0))
        g = feed(c, g.window, same(g.window, _step_after(g.key[0])))
    assert g.key == (6.0, 0) and g.paused == ("antenna-1",)
    for d in same(g.window, _step_after(6.0), OTHERS):
        assert c.on_done(d) is None
    g = c.on_exit("antenna-1")  # at (7.0, 0): the pause would end here
    assert g is not None and g.key == (7.0, 0)
    grants = [g]
    while g.key < (9.0, 0):
        _advance(g, (9.0, 0))
        g = feed(c, g.window, same(g.window, _step_after(g.key[0]), OTHERS))
        grants.append(g)
    for g in grants:
        assert "antenna-1" not in g.back, g
        assert "antenna-1" not in g.paused, g


def test_run_ends_when_every_next_key_is_inf() -> None:
    c, _ = started()
    g = feed(c, 0, same(0, (1.0, 0)))
    g = feed(c, 1, same(1, INF_KEY))
    assert g.end and g.window == 2
    assert c.ended
    assert c.on_done(Done(2, "base", 0, (3.0, 0))) is None
    assert c.on_exit("base") is None


def test_run_ends_at_once_when_every_ready_key_is_inf() -> None:
    c = Coordinator(("base", "agent"))
    g = ready_all(c, {"base": INF_KEY, "agent": INF_KEY})
    assert g.end and g.window == 0


def test_run_ends_when_no_member_remains() -> None:
    c, _ = started()
    g = feed(c, 0, [Done(0, n, 1, INF_KEY, finished=True) for n in ROSTER])
    assert g.end and set(g.left) == set(ROSTER)
    c, _ = started(("base", "agent"))
    assert c.on_exit("base") is None
    g = c.on_exit("agent")
    assert g is not None and g.end and set(g.lost) == {"base", "agent"}


def test_run_does_not_end_while_a_member_has_a_finite_next() -> None:
    c, _ = started()
    g = feed(c, 0, [*same(0, INF_KEY, OTHERS), Done(0, "antenna-1", 0, (50.0, 0))])
    assert not g.end and g.key == (50.0, 0)
