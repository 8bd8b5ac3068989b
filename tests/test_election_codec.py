"""The election's wire codec: every message round-trips, every malformed buffer is a Reject.

Round trips: hypothesis draws every field of every message kind (names of the roster,
epochs and nonces up to 2**40 - 1 (seqs up to 2**63 - 1), lengths from 0 to the largest
float, an infinite Stretched distance, lists from empty to MAX_LIST, Ack keys up to MAX_KEY
characters), and the exact bounds are checked one by one.  Malformed: every field of every
kind gets each wrong value of its kind (wrong type, NaN, infinity, out of bound, repeated
names, too long) and the Reject must name the field with the exact reason; the envelope,
the payload and the buffer's size likewise.  Nothing may raise: arbitrary bytes and
arbitrary values in every slot are fuzzed as well.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any, cast

import msgpack
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from manet_mesh.election.codec import (
    KINDS,
    MAX_KEY,
    MAX_LIST,
    MAX_T_SEND,
    TYPE,
    Elect,
    decode_election,
    encode_election,
)
from manet_mesh.election.messages import (
    Ack,
    Commit,
    Heard,
    Message,
    Probe,
    Report,
    Stretched,
    Token,
)
from manet_mesh.wire import EPOCH_LIMIT, MAX_MESSAGE_BYTES, WIRE_VERSION, Reject

ANTENNAS = tuple(f"antenna-{i}" for i in range(1, 9))
SHORT = tuple(f"{i:02x}" for i in range(MAX_LIST + 1))  # enough distinct names for any list
ROSTER = frozenset(("base", "agent", *ANTENNAS, *SHORT))
MAX_INT = 2**63 - 1  # seq
MAX_EPOCH = EPOCH_LIMIT - 1  # epoch, nonce
TINY = 5e-324  # the smallest positive float
BIG = sys.float_info.max
INF, NAN = math.inf, math.nan

NAME_FIELDS = ("src", "origin", "pred")
LIST_FIELDS = ("members", "chain", "path", "route", "order", "unchained")
BOOL_FIELDS = ("complete", "kept", "ok", "broken")
INT_FIELDS = ("epoch", "nonce")
EVERY_FIELD = frozenset((*NAME_FIELDS, *LIST_FIELDS, *BOOL_FIELDS, *INT_FIELDS, "to",
                         "agent_link", "links", "distance", "margin", "stage", "key", "agent"))

SAMPLES: dict[type[Message], Message] = {
    Token: Token("base", "antenna-1", 3, ("antenna-1", "antenna-2"), ("antenna-1",), (18.0,),
                 (("antenna-1", 7.5, True),), 2.0),
    Probe: Probe("base", "antenna-1", 3, ("antenna-1", "antenna-2"), (18.0,), ()),
    Report: Report("antenna-1", "base", 3, "probe", ("antenna-1",), (18.0,),
                   (("antenna-1", 7.5, False),), False),
    Ack: Ack("antenna-1", "base", 3, "token"),
    Commit: Commit("base", None, 3, ("antenna-1", "antenna-2"), "antenna-2", True, False, (),
                   (18.0, 18.0), 2.0),
    Stretched: Stretched("antenna-2", "antenna-1", 3, "antenna-2", "antenna-1", INF, True, 7),
}
EVERY_KIND_FIELD = [(cls, f.name) for cls in SAMPLES for f in dataclasses.fields(cls)]


def test_every_kind_is_covered_and_has_only_fields_the_codec_knows() -> None:
    assert set(KINDS.values()) == set(SAMPLES) and set(KINDS) == {c.__name__ for c in SAMPLES}
    assert {name for _, name in EVERY_KIND_FIELD} == EVERY_FIELD
    assert TYPE == "elect"


# -- round trips -----------------------------------------------------------------------------

names = st.sampled_from(sorted(ROSTER))
lengths = st.one_of(st.floats(min_value=0.0, allow_nan=False, allow_infinity=False),
                    st.sampled_from((0.0, -0.0, TINY, BIG)))
name_lists = st.lists(names, unique=True, max_size=20).map(tuple)
agent_lists = st.lists(st.tuples(names, lengths, st.booleans()), max_size=20).map(tuple)

FIELD_STRATEGY: dict[str, st.SearchStrategy[Any]] = {
    **{f: names for f in (*NAME_FIELDS, "to")},
    **{f: name_lists for f in LIST_FIELDS},
    **{f: st.booleans() for f in BOOL_FIELDS},
    **{f: st.integers(0, MAX_EPOCH) for f in INT_FIELDS},
    "agent_link": st.none() | names,
    "links": st.lists(lengths, max_size=20).map(tuple),
    "distance": st.one_of(st.just(INF), lengths),  # inf: the predecessor is not heard
    "margin": lengths,
    "stage": st.sampled_from(("walk", "probe")),
    "key": st.text(max_size=MAX_KEY),
    "agent": agent_lists,
}
OVERRIDE: dict[tuple[type[Message], str], st.SearchStrategy[Any]] = {
    (Commit, "to"): st.none(),
}


def message(cls: type[Message]) -> st.SearchStrategy[Message]:
    """Every field of `cls` drawn (defaults included), so no field escapes the round trip."""
    kw = {f.name: OVERRIDE.get((cls, f.name), FIELD_STRATEGY[f.name])
          for f in dataclasses.fields(cls)}
    return st.fixed_dictionaries(kw).map(lambda d: cls(**d))


messages = st.one_of([message(cls) for cls in SAMPLES])
seqs = st.integers(0, MAX_INT)
times = st.one_of(st.floats(0.0, MAX_T_SEND), st.integers(0, int(MAX_T_SEND)))


def _with(msg: Message, name: str, value: Any) -> Message:
    out: Message = dataclasses.replace(cast(Any, msg), **{name: value})
    return out


def roundtrip(msg: Message, seq: int = 1, t: float = 0.5) -> Elect | Reject:
    return decode_election(encode_election(msg, seq, t), ROSTER)


@given(msg=messages, seq=seqs, t=times)
@example(msg=SAMPLES[Stretched], seq=0, t=0.0)
@example(msg=SAMPLES[Commit], seq=MAX_INT, t=MAX_T_SEND)
def test_every_message_round_trips(msg: Message, seq: int, t: float) -> None:
    got = roundtrip(msg, seq, t)
    assert got == Elect(msg.src, seq, float(t), msg)
    assert isinstance(got, Elect) and type(got.t_send) is float


@pytest.mark.parametrize("value", [EPOCH_LIMIT, 2**63 - 1, -1])
def test_a_local_epoch_beyond_the_bound_raises_at_the_sender(value: int) -> None:
    with pytest.raises(ValueError, match=r"epoch = .* outside \[0, 2\*\*40\)"):
        encode_election(_with(SAMPLES[Commit], "epoch", value), 1, 0.5)


def test_a_stretched_report_with_an_infinite_distance_round_trips() -> None:
    """The predecessor is no longer heard: distance inf is a valid report, not garbage."""
    for broken in (True, False):
        msg = Stretched("antenna-2", "antenna-1", 3, "antenna-2", "antenna-1", INF, broken, 7)
        got = roundtrip(msg)
        assert isinstance(got, Elect) and got.msg == msg
        assert isinstance(got.msg, Stretched) and got.msg.distance == INF


@pytest.mark.parametrize(("cls", "name"), [(c, n) for c, n in EVERY_KIND_FIELD
                                           if n in INT_FIELDS])
@pytest.mark.parametrize("value", [0, 1, MAX_EPOCH])
def test_ints_round_trip_up_to_their_bound(cls: type[Message], name: str, value: int) -> None:
    msg = _with(SAMPLES[cls], name, value)
    assert roundtrip(msg, value) == Elect(msg.src, value, 0.5, msg)


def _full(name: str, size: int) -> tuple[Any, ...]:
    if name == "links":
        return (BIG,) * size
    if name == "agent":
        return (("00", 0.0, True),) * size  # the agent list may repeat a name
    return SHORT[:size]


LIST_CASES = [(c, n) for c, n in EVERY_KIND_FIELD if n in (*LIST_FIELDS, "links", "agent")]


@pytest.mark.parametrize(("cls", "name"), LIST_CASES)
@pytest.mark.parametrize("size", [0, 1, MAX_LIST])
def test_lists_round_trip_from_empty_to_their_bound(cls: type[Message], name: str,
                                                   size: int) -> None:
    msg = _with(SAMPLES[cls], name, _full(name, size))
    assert roundtrip(msg) == Elect(msg.src, 1, 0.5, msg)


LENGTH_CASES = [(c, n) for c, n in EVERY_KIND_FIELD if n in ("links", "distance", "margin",
                                                             "agent")]


@pytest.mark.parametrize(("cls", "name"), LENGTH_CASES)
@pytest.mark.parametrize("value", [0.0, -0.0, TINY, 24.0, BIG])
def test_lengths_round_trip_over_their_whole_range(cls: type[Message], name: str,
                                                  value: float) -> None:
    v: Any = value
    if name == "links":
        v = (value,)
    elif name == "agent":
        v = (("antenna-1", value, False),)
    msg = _with(SAMPLES[cls], name, v)
    assert roundtrip(msg) == Elect(msg.src, 1, 0.5, msg)


@pytest.mark.parametrize("key", ["", "token", "report:walk", "k" * MAX_KEY, "\U0001f4e1" * MAX_KEY])
def test_ack_keys_round_trip_up_to_their_bound(key: str) -> None:
    msg = Ack("antenna-1", "base", 3, key)
    assert roundtrip(msg) == Elect("antenna-1", 1, 0.5, msg)


@pytest.mark.parametrize("t", [0, 0.0, 1e-9, 12.3, MAX_T_SEND, int(MAX_T_SEND)])
def test_send_times_round_trip_up_to_their_bound(t: float) -> None:
    got = roundtrip(SAMPLES[Ack], 1, t)
    assert got == Elect("antenna-1", 1, float(t), SAMPLES[Ack])
    assert isinstance(got, Elect) and type(got.t_send) is float


def test_lengths_sent_as_ints_decode_as_floats() -> None:
    raw = _env(SAMPLES[Token])
    raw["p"]["f"].update(links=[18], margin=2)
    got = decode_election(msgpack.packb(raw), ROSTER)
    assert isinstance(got, Elect) and isinstance(got.msg, Token)
    assert got.msg == SAMPLES[Token] and type(got.msg.margin) is float
    assert type(got.msg.links[0]) is float


# -- the size bound --------------------------------------------------------------------------


def _sized(size: int) -> tuple[Token, frozenset[str]]:
    """A valid Token whose envelope is exactly `size` bytes (its addressee's name pads it)."""
    for pad in range(1, 1500):
        to = "t" * pad
        msg = Token("base", to, 3, SHORT[:MAX_LIST], SHORT[:MAX_LIST], (BIG,) * 150, (), 2.0)
        buf = msgpack.packb(_raw(msg), use_bin_type=True)
        if len(buf) == size:
            return msg, ROSTER | {to}
    raise AssertionError(f"no padding gives {size} B")


def test_a_message_of_exactly_the_size_bound_round_trips_and_one_byte_more_does_not() -> None:
    msg, roster = _sized(MAX_MESSAGE_BYTES)
    buf = encode_election(msg, 1, 0.5)
    assert len(buf) == MAX_MESSAGE_BYTES
    assert decode_election(buf, roster) == Elect("base", 1, 0.5, msg)
    big, roster = _sized(MAX_MESSAGE_BYTES + 1)
    with pytest.raises(ValueError, match=f"election Token is {MAX_MESSAGE_BYTES + 1} B > "):
        encode_election(big, 1, 0.5)
    over = msgpack.packb(_raw(big), use_bin_type=True)
    assert len(over) == MAX_MESSAGE_BYTES + 1
    assert decode_election(over, roster) == Reject(
        f"election message of {MAX_MESSAGE_BYTES + 1} B exceeds {MAX_MESSAGE_BYTES} B")


def test_encode_refuses_what_is_not_an_election_message() -> None:
    with pytest.raises(ValueError, match="not an election message: Heard"):
        encode_election(Heard((0.0, 0.0), 0.0), 1, 0.0)  # type: ignore[arg-type]


# -- malformed fields: a Reject naming the field, never an exception --------------------------

NAME = " is not a known node name"
NAMES = "[] is not a known node name"
LIST = f" is not a list of at most {MAX_LIST}"
INT = " is not an int in [0, 2**40)"
FINITE = " is not a finite length >= 0"
LENGTHS = "[] is not a finite length >= 0"
BOOL = " is not a bool"

Bad = list[tuple[Any, str]]  # (wrong value, the reason after the field's label)


def bad(reason: str, *values: Any) -> Bad:
    return [(v, reason) for v in values]


BAD_NAME: Bad = [
    (None, NAME), ("nobody", NAME), ("", NAME), (1, NAME), (1.5, NAME), (True, NAME),
    ([], NAME), (["base"], NAME), ({}, NAME)]
BAD_INT: Bad = [
    (-1, INT), (EPOCH_LIMIT, INT), (2**63 - 1, INT), (2**63, INT), (2**64 - 1, INT),
    (-(2**63), INT), (True, INT), (False, INT), (1.0, INT), (NAN, INT), (INF, INT),
    ("1", INT), (None, INT), ([], INT)]
BAD_NAME_LIST: Bad = [
    (None, LIST), ("antenna-1", LIST), ({}, LIST), (1, LIST),
    (["antenna-1"] * (MAX_LIST + 1), LIST), (list(SHORT[:MAX_LIST + 1]), LIST),
    ([1], NAMES), (["nobody"], NAMES), ([None], NAMES), ([["base"]], NAMES),
    (["antenna-1", "antenna-2", "antenna-1"], " repeats a name"),
    (["base", "base"], " repeats a name")]
BAD_LINKS: Bad = [
    (None, LIST), (1.0, LIST), ("x", LIST), ({}, LIST), ([0.0] * (MAX_LIST + 1), LIST),
    ([NAN], LENGTHS), ([INF], LENGTHS), ([-INF], LENGTHS), ([-1.0], LENGTHS),
    ([-TINY], LENGTHS), (["1"], LENGTHS), ([None], LENGTHS), ([True], LENGTHS),
    ([[1.0]], LENGTHS), ([18.0, NAN], LENGTHS)]
BAD_DISTANCE = bad(" is not a length >= 0", NAN, -INF, -1.0, -TINY, "1", None, True, [])
BAD_MARGIN = bad(FINITE, NAN, INF, -INF, -1.0, -TINY, "1", None, True, [2.0])
BAD_BOOL = bad(BOOL, 0, 1, None, "true", [], 1.0)
BAD_STAGE = bad(" is not walk or probe", "Walk", "", "walk ", "token", None, 1, ["walk"], True)
BAD_KEY = bad(f" is not a string of at most {MAX_KEY} characters",
              None, 1, [], True, "k" * (MAX_KEY + 1), ["token"])
ENTRY = "[] is not [name, distance, fresh]"
BAD_AGENT: Bad = [
    (None, LIST), ("x", LIST), ({}, LIST), ([["00", 0.0, True]] * (MAX_LIST + 1), LIST),
    ([None], ENTRY), ([[]], ENTRY), (["base"], ENTRY), ([["base", 1.0]], ENTRY),
    ([["base", 1.0, True, 1]], ENTRY), ([{"name": "base"}], ENTRY),
    ([["nobody", 1.0, True]], "[].name" + NAME), ([[1, 1.0, True]], "[].name" + NAME),
    ([[None, 1.0, True]], "[].name" + NAME),
    ([["base", NAN, True]], "[].distance" + FINITE),
    ([["base", INF, True]], "[].distance" + FINITE),
    ([["base", -1.0, True]], "[].distance" + FINITE),
    ([["base", "1", True]], "[].distance" + FINITE),
    ([["base", None, True]], "[].distance" + FINITE),
    ([["base", 1.0, 1]], "[].fresh" + BOOL), ([["base", 1.0, None]], "[].fresh" + BOOL),
    ([["base", 1.0, True], ["base", 1.0, "yes"]], "[].fresh" + BOOL)]

BAD: dict[str, list[tuple[Any, str]]] = {
    **{f: BAD_NAME for f in NAME_FIELDS},
    "to": BAD_NAME,  # None too: only a Commit is flooded
    "agent_link": [(v, r) for v, r in BAD_NAME if v is not None],
    **{f: BAD_INT for f in INT_FIELDS},
    **{f: BAD_NAME_LIST for f in LIST_FIELDS},
    "links": BAD_LINKS,
    "distance": BAD_DISTANCE,
    "margin": BAD_MARGIN,
    **{f: BAD_BOOL for f in BOOL_FIELDS},
    "stage": BAD_STAGE,
    "key": BAD_KEY,
    "agent": BAD_AGENT,
}
COMMIT_TO = bad(" is not null (a commit is flooded)", "base", "antenna-1", "nobody", "", 0,
                False, [])


def _plain(msg: Message) -> dict[str, Any]:
    def plain(v: Any) -> Any:
        return [plain(x) for x in v] if isinstance(v, tuple) else v
    return {f.name: plain(getattr(msg, f.name)) for f in dataclasses.fields(msg)}


def _raw(msg: Message) -> dict[str, Any]:
    """The envelope of `msg` as the wire format describes it (seq 1, sent at 0.5 s)."""
    return {"v": WIRE_VERSION, "type": TYPE, "src": msg.src, "seq": 1, "t_send": 0.5,
            "p": {"k": type(msg).__name__, "f": _plain(msg)}}


def _env(msg: Message) -> dict[str, Any]:
    """What encode_election sends for `msg`: exactly the wire format's envelope."""
    env: dict[str, Any] = msgpack.unpackb(encode_election(msg, 1, 0.5))
    assert env == _raw(msg)
    return env


def _decode(env: Any, roster: frozenset[str] = ROSTER) -> Elect | Reject:
    return decode_election(msgpack.packb(env, use_bin_type=True), roster)


BAD_CASES = [(cls, name, value, reason)
             for cls, name in EVERY_KIND_FIELD
             for value, reason in (COMMIT_TO if (cls, name) == (Commit, "to") else BAD[name])]


@pytest.mark.parametrize(("cls", "name", "value", "reason"), BAD_CASES,
                         ids=[f"{c.__name__}.{n}-{i}" for i, (c, n, _, _) in
                              enumerate(BAD_CASES)])
def test_every_wrong_value_of_every_field_is_a_reject_naming_it(
        cls: type[Message], name: str, value: Any, reason: str) -> None:
    env = _env(SAMPLES[cls])
    env["p"]["f"][name] = value
    got = _decode(env)
    assert got == Reject(f"elect.{cls.__name__}.{name}{reason}", SAMPLES[cls].src)


@pytest.mark.parametrize("cls", list(SAMPLES))
def test_a_payload_src_other_than_the_envelopes_is_refused(cls: type[Message]) -> None:
    env = _env(SAMPLES[cls])
    env["p"]["f"]["src"] = "agent"  # a known name, but not the sender's
    assert _decode(env) == Reject(f"elect.{cls.__name__}.src differs from the envelope's",
                                  SAMPLES[cls].src)
    env["src"] = "agent"  # the forged envelope src is the one counted, since it is known
    env["p"]["f"]["src"] = SAMPLES[cls].src
    assert _decode(env) == Reject(f"elect.{cls.__name__}.src differs from the envelope's",
                                  "agent")


@pytest.mark.parametrize(("cls", "name"), EVERY_KIND_FIELD)
def test_a_missing_field_is_refused_by_name(cls: type[Message], name: str) -> None:
    env = _env(SAMPLES[cls])
    del env["p"]["f"][name]
    assert _decode(env) == Reject(f"elect.{cls.__name__}.{name}: missing field",
                                  SAMPLES[cls].src)


@pytest.mark.parametrize("cls", list(SAMPLES))
@pytest.mark.parametrize("extra", ["extra", "Src", "", "k" * 60])
def test_an_unknown_field_is_refused_by_name(cls: type[Message], extra: str) -> None:
    env = _env(SAMPLES[cls])
    env["p"]["f"][extra] = 1
    assert _decode(env) == Reject(f"elect.{cls.__name__}.{extra!r:.40}: unknown field",
                                  SAMPLES[cls].src)


@pytest.mark.parametrize("cls", list(SAMPLES))
def test_fields_not_in_a_map_are_refused(cls: type[Message]) -> None:
    env = _env(SAMPLES[cls])
    for f in (None, [], list(_plain(SAMPLES[cls]).values()), "f", 1):
        env["p"]["f"] = f
        assert _decode(env) == Reject(f"elect.{cls.__name__}.f is not a map of fields",
                                      SAMPLES[cls].src)


@pytest.mark.parametrize("kind", ["Foo", "token", "", "Heard", "Elect", 1, None, [], True,
                                  ["Token"]])
def test_an_unknown_kind_is_refused(kind: Any) -> None:
    env = _env(SAMPLES[Token])
    env["p"]["k"] = kind
    assert _decode(env) == Reject("elect.k is not a message kind", "base")


@pytest.mark.parametrize("p", [None, [], "x", 1, {"k": "Token"}, {"f": {}},
                               {"k": "Token", "f": {}, "x": 1}, {}])
def test_a_payload_not_of_k_and_f_is_refused(p: Any) -> None:
    env = _env(SAMPLES[Token])
    env["p"] = p
    assert _decode(env) == Reject("elect.p is not a map of k and f", "base")


@pytest.mark.parametrize(("value", "ok"), [(0, True), (MAX_INT, True), (-1, False),
                                           (2**63, False), (True, False), (1.0, False),
                                           (None, False), ("1", False)])
def test_the_envelope_seq_is_an_int_below_2_63(value: Any, ok: bool) -> None:
    env = _env(SAMPLES[Ack])
    env["seq"] = value
    want = Elect("antenna-1", value, 0.5, SAMPLES[Ack]) if ok else Reject(
        "elect.seq is not an int >= 0", "antenna-1")
    assert _decode(env) == want


@pytest.mark.parametrize(("value", "ok"), [
    (0, True), (0.0, True), (MAX_T_SEND, True), (int(MAX_T_SEND), True), (-0.0, True),
    (-TINY, False), (-1, False), (math.nextafter(MAX_T_SEND, INF), False),
    (int(MAX_T_SEND) + 1, False), (NAN, False), (INF, False), (-INF, False), (True, False),
    (None, False), ("0", False), ([0.0], False)])
def test_the_envelope_send_time_is_within_its_bounds(value: Any, ok: bool) -> None:
    env = _env(SAMPLES[Ack])
    env["t_send"] = value
    want = Elect("antenna-1", 1, float(value), SAMPLES[Ack]) if ok else Reject(
        "elect.t_send is not a time in [0, 1e+09]", "antenna-1")
    assert _decode(env) == want


# -- malformed envelopes and buffers -----------------------------------------------------------

ENVELOPE = ("v", "type", "src", "seq", "t_send", "p")


@pytest.mark.parametrize("key", ENVELOPE)
def test_an_envelope_missing_a_key_is_refused_by_name(key: str) -> None:
    env = _env(SAMPLES[Ack])
    del env[key]
    assert _decode(env) == Reject(f"election envelope: missing key {key}")


@pytest.mark.parametrize("key", ["x", "V", "", "payload"])
def test_an_envelope_with_an_unknown_key_is_refused_by_name(key: str) -> None:
    env = _env(SAMPLES[Ack])
    env[key] = 1
    assert _decode(env) == Reject(f"election envelope: unknown key {key!r}")


@pytest.mark.parametrize("env", [None, 1, "elect", [], [1, "elect"], True, 1.5])
def test_an_envelope_that_is_not_a_map_is_refused(env: Any) -> None:
    assert _decode(env) == Reject("election envelope is not a map")


@pytest.mark.parametrize("v", [0, 2, -1, True, 1.0, "1", None, [1]])
def test_a_wrong_version_is_refused(v: Any) -> None:
    env = _env(SAMPLES[Ack])
    env["v"] = v
    assert _decode(env) == Reject(f"election envelope: v is {v!r}, not 1", "antenna-1")


@pytest.mark.parametrize("t", ["pose", "chain", "bye", "Elect", "", None, 1, ["elect"]])
def test_a_wrong_type_is_refused(t: Any) -> None:
    env = _env(SAMPLES[Ack])
    env["type"] = t
    assert _decode(env) == Reject(f"election envelope: type is {t!r}, not 'elect'",
                                  "antenna-1")


@pytest.mark.parametrize("src", ["nobody", "", 1, None, [], ["base"], {}, {"a": 1}, True])
def test_an_unknown_or_unhashable_envelope_src_is_refused_and_not_counted(src: Any) -> None:
    """With a frozenset roster, as the node process passes: no TypeError from `in`."""
    env = _env(SAMPLES[Ack])
    env["src"] = src
    assert _decode(env) == Reject("elect.Ack.src differs from the envelope's")
    env["v"] = 2
    assert _decode(env) == Reject("election envelope: v is 2, not 1")


def test_long_garbage_is_quoted_shortly_in_a_reason() -> None:
    env = _env(SAMPLES[Ack])
    env["type"] = "x" * 1000
    got = _decode(env)
    assert isinstance(got, Reject) and len(got.reason) < 100 and got.src == "antenna-1"


@pytest.mark.parametrize(("buf", "error"), [
    (b"", "ValueError"), (b"\xc1", "FormatError"), (b"\x92\x01", "ValueError"),
    (b"\x82\xa1v", "ValueError"), (b"\xdc\xff\xff", "ValueError"),  # 65535 items promised
    (b"\xc4\x01x", "ValueError"),  # binary data: none is allowed
    (b"\xd4\x01\x00", "ValueError"),  # an extension type: none is allowed
    (b"\x81\x01\x02", "ValueError"),  # a map key that is not a string
    (b"\x91" * 3000, "StackError"), (msgpack.packb({"v": 1})[:-1], "ValueError"),
    (b"\x93\x01\x02\x03extra", "ExtraData")])
def test_malformed_msgpack_is_refused(buf: bytes, error: str) -> None:
    assert decode_election(buf, ROSTER) == Reject(f"malformed msgpack: {error}")


@pytest.mark.parametrize("buf", [b"\xc4\x00", b"\xc7\x00\x05"])
def test_empty_binary_or_extension_values_are_not_an_envelope(buf: bytes) -> None:
    assert decode_election(buf, ROSTER) == Reject("election envelope is not a map")


def test_oversized_buffers_are_refused_before_unpacking() -> None:
    for size in (MAX_MESSAGE_BYTES + 1, 10 * MAX_MESSAGE_BYTES):
        assert decode_election(b"\xc1" * size, ROSTER) == Reject(
            f"election message of {size} B exceeds {MAX_MESSAGE_BYTES} B")
    got = decode_election(b"\xc1" * MAX_MESSAGE_BYTES, ROSTER)
    assert got == Reject("malformed msgpack: FormatError")  # this one was unpacked


# -- fuzz: nothing raises ----------------------------------------------------------------------

plain_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
    | st.text(max_size=20) | st.sampled_from(sorted(ROSTER)),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner,
                                                                max_size=4),
    max_leaves=12)


@given(buf=st.binary(max_size=2 * MAX_MESSAGE_BYTES))
def test_arbitrary_bytes_never_raise(buf: bytes) -> None:
    got = decode_election(buf, ROSTER)
    assert isinstance(got, (Elect, Reject))


@given(msg=messages, slot=st.integers(0, 100), value=plain_values)
def test_any_value_in_any_slot_never_raises_and_what_decodes_round_trips(
        msg: Message, slot: int, value: Any) -> None:
    env = _env(msg)
    f = env["p"]["f"]
    slots: list[tuple[dict[str, Any], str]] = [(env, k) for k in env] + [
        (env["p"], "k"), *((f, k) for k in f)]
    where, key = slots[slot % len(slots)]
    where[key] = value
    got = _decode(env)
    assert isinstance(got, (Elect, Reject))
    if isinstance(got, Elect):
        assert roundtrip(got.msg, got.seq, got.t_send) == got
    else:
        assert got.src in (None, msg.src, value)
