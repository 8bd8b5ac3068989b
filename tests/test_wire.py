"""Wire codec: round trips, every kind of remote garbage is a Reject, SeqFilter, fast paths."""

from __future__ import annotations

import copy
import json
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from manet_mesh import wire
from manet_mesh.wire import (
    MAX_MESSAGE_BYTES,
    WIRE_VERSION,
    Bye,
    ChainMsg,
    Message,
    Pose,
    Reject,
    SeqFilter,
    decode,
    encode,
    from_log_record,
    to_log_record,
)

ANTENNAS = tuple(f"antenna-{i}" for i in range(1, 9))
NAMES = ("base", *ANTENNAS, "agent")
KNOWN = frozenset(NAMES)
MAX_NODES = len(NAMES)


def dec(buf: bytes, known: frozenset[str] = KNOWN, max_nodes: int = MAX_NODES) -> Message | Reject:
    return decode(buf, known_sources=known, max_nodes=max_nodes)


def pose(**kw: Any) -> Pose:
    base: dict[str, Any] = dict(
        src="antenna-2", seq=7, t_send=12.5, step=41, pos=(3.25, -4.5), vel=(0.5, -1.25),
        held=False, done_at=None, incarnation="i-0001",
    )  # fmt: skip
    base.update(kw)
    return Pose(**base)


def chain(**kw: Any) -> ChainMsg:
    base: dict[str, Any] = dict(
        src="base", seq=3, t_send=12.0, applies_step=42, epoch=2,
        order=("antenna-1", "antenna-3", "antenna-2"), agent_link="antenna-2",
    )  # fmt: skip
    base.update(kw)
    return ChainMsg(**base)


def bye(**kw: Any) -> Bye:
    base: dict[str, Any] = dict(src="agent", seq=99, t_send=300.0, reason="route done")
    base.update(kw)
    return Bye(**base)


def envelope(msg: Message) -> dict[str, Any]:
    return copy.deepcopy(to_log_record(msg))


def pack(obj: Any) -> bytes:
    buf: bytes = msgpack.packb(obj, use_bin_type=True)
    return buf


def rejected(buf: bytes, *fragments: str, **kw: Any) -> Reject:
    out = dec(buf, **kw)
    assert isinstance(out, Reject), out
    for f in fragments:
        assert f in out.reason, (f, out.reason)
    return out


# -- strategies ------------------------------------------------------------------------------

names = st.sampled_from(NAMES)
times = st.floats(0.0, wire.MAX_T, allow_nan=False)
counts = st.integers(0, wire.SEQ_LIMIT - 1)
coords = st.floats(-wire.MAX_POS, wire.MAX_POS, allow_nan=False)
speeds = st.floats(-wire.MAX_VEL, wire.MAX_VEL, allow_nan=False)
texts = st.text(min_size=1, max_size=wire.MAX_NAME_CHARS)

poses = st.builds(
    Pose, src=names, seq=counts, t_send=times, step=counts, pos=st.tuples(coords, coords),
    vel=st.tuples(speeds, speeds), held=st.booleans(), done_at=st.none() | times,
    incarnation=texts,
)  # fmt: skip
chains = st.builds(
    ChainMsg, src=names, seq=counts, t_send=times, applies_step=counts,
    epoch=st.integers(0, wire.EPOCH_LIMIT - 1),
    order=st.lists(names, unique=True, max_size=MAX_NODES).map(tuple),
    agent_link=st.none() | names,
)  # fmt: skip
byes = st.builds(
    Bye, src=names, seq=counts, t_send=times, reason=st.text(max_size=wire.MAX_REASON_CHARS)
)
messages = poses | chains | byes


# -- round trips -----------------------------------------------------------------------------


@given(messages)
def test_round_trip_every_message_type(msg: Message) -> None:
    buf = encode(msg)
    assert len(buf) <= MAX_MESSAGE_BYTES
    assert dec(buf) == msg


@given(messages)
def test_log_record_round_trip_through_json(msg: Message) -> None:
    rec = to_log_record(msg)
    text = json.dumps(rec, allow_nan=False)  # JSON-friendly: no NaN, no tuples needed
    assert from_log_record(json.loads(text), known_sources=KNOWN, max_nodes=MAX_NODES) == msg
    assert from_log_record(rec) == msg
    # the log record is the wire envelope
    assert msgpack.unpackb(encode(msg)) == json.loads(text)


def test_envelope_layout_is_as_documented() -> None:
    obj = msgpack.unpackb(encode(pose()))
    assert obj == {
        "v": WIRE_VERSION, "type": "pose", "src": "antenna-2", "seq": 7, "t_send": 12.5,
        "p": {"step": 41, "pos": [3.25, -4.5], "vel": [0.5, -1.25], "held": False,
              "done_at": None, "incarnation": "i-0001"},
    }  # fmt: skip
    assert msgpack.unpackb(encode(chain()))["p"] == {
        "applies_step": 42, "epoch": 2, "order": ["antenna-1", "antenna-3", "antenna-2"],
        "agent_link": "antenna-2",
    }  # fmt: skip
    assert msgpack.unpackb(encode(bye()))["p"] == {"reason": "route done"}


def test_numpy_and_int_values_encode_as_plain_floats() -> None:
    msg = pose(
        seq=np.int64(5), t_send=3, step=np.int32(2), pos=np.array([1.0, 2.0]),
        vel=(np.float32(0.5), 0), held=np.bool_(True), done_at=np.float64(4.0),
    )  # fmt: skip
    out = dec(encode(msg))
    assert out == pose(seq=5, t_send=3.0, step=2, pos=(1.0, 2.0), vel=(0.5, 0.0), held=True,
                       done_at=4.0)  # fmt: skip
    assert isinstance(out, Pose)
    assert type(out.t_send) is float and type(out.vel[1]) is float and type(out.seq) is int


def test_ints_where_floats_belong_are_accepted_on_receipt() -> None:
    env = envelope(pose())
    env["t_send"] = 12
    env["p"]["pos"] = [3, -4]
    out = dec(pack(env))
    assert isinstance(out, Pose)
    assert out.t_send == 12.0 and type(out.t_send) is float and out.pos == (3.0, -4.0)


def test_other_key_order_is_still_valid() -> None:
    env = envelope(chain())
    shuffled = {k: env[k] for k in reversed(list(env))}
    shuffled["p"] = {k: env["p"][k] for k in reversed(list(env["p"]))}
    assert dec(pack(shuffled)) == chain()


def test_decode_accepts_bytearray_and_memoryview() -> None:
    buf = encode(pose())
    assert dec(bytearray(buf)) == pose()  # type: ignore[arg-type]
    assert dec(memoryview(buf)) == pose()  # type: ignore[arg-type]


def test_messages_are_frozen() -> None:
    msg = pose()
    with pytest.raises(AttributeError):
        msg.seq = 8  # type: ignore[misc]


# -- garbage is a Reject ---------------------------------------------------------------------


@given(st.binary(max_size=MAX_MESSAGE_BYTES + 10))
@example(b"")
@example(b"\xc1")  # never-used msgpack byte
@example(b"\x81\x01\x02")  # int map key
@example(b"\x81\x91\x01\x02")  # array as map key
@example(b"\xd6\xff\x00\x00\x00\x00")  # timestamp ext
@example(b"\xc4\x03abc")  # bin
@example(b"\x93\x01\x02")  # short array
@example(b"\xc0\xc0")  # extra data
def test_random_bytes_never_raise(buf: bytes) -> None:
    out = dec(buf)
    assert isinstance(out, Reject | Pose | ChainMsg | Bye)


@given(messages)
def test_random_bytes_appended_or_flipped_never_raise(msg: Message) -> None:
    buf = encode(msg)
    assert isinstance(dec(buf + b"\x00"), Reject)  # trailing data
    for i in range(0, len(buf), 7):
        flipped = buf[:i] + bytes([buf[i] ^ 0xFF]) + buf[i + 1 :]
        dec(flipped)  # must not raise


@pytest.mark.parametrize("msg", [pose(), chain(), bye()], ids=["pose", "chain", "bye"])
def test_every_truncation_is_rejected(msg: Message) -> None:
    buf = encode(msg)
    for n in range(len(buf)):
        out = dec(buf[:n])
        assert isinstance(out, Reject), n
        assert out.src is None


def test_oversized_buffer_is_rejected_before_unpacking() -> None:
    rejected(b"\x00" * (MAX_MESSAGE_BYTES + 1), "exceeds", str(MAX_MESSAGE_BYTES))
    # a huge but otherwise valid-looking bye
    env = envelope(bye())
    env["p"]["reason"] = "x" * MAX_MESSAGE_BYTES
    rejected(pack(env), "exceeds")


@pytest.mark.parametrize(
    "buf",
    [
        b"\x91" * 3000 + b"\xc0",  # arrays nested 3000 deep
        b"\x81\xa1a" * 1300 + b"\xc0",  # maps nested 1300 deep
        b"\xdd\xff\xff\xff\xff",  # array header claiming 2**32 - 1 entries
        b"\xdf\xff\xff\xff\xff",  # map header claiming 2**32 - 1 entries
        b"\xdb\xff\xff\xff\xff",  # str header claiming 4 GiB
    ],
    ids=["deep-arrays", "deep-maps", "huge-array-header", "huge-map-header", "huge-str-header"],
)
def test_hostile_containers_are_rejected(buf: bytes) -> None:
    rejected(buf, "malformed msgpack")


def test_non_utf8_strings_are_rejected() -> None:
    good = encode(pose())
    bad = good.replace(b"\xa9antenna-2", b"\xa9antenna-\xff")
    assert bad != good
    rejected(bad, "malformed msgpack", "UnicodeDecodeError")


def test_non_map_envelopes() -> None:
    for obj in (None, 1, "pose", [1, 2, 3], 1.5, True):
        rejected(pack(obj), "envelope must be a map")


def test_wrong_version() -> None:
    env = envelope(pose())
    env["v"] = 2
    assert rejected(pack(env)).reason == "unsupported version 2"
    env["v"] = 0
    rejected(pack(env), "unsupported version 0")
    env["v"] = True
    rejected(pack(env), "envelope.v must be an int")
    env["v"] = "1"
    rejected(pack(env), "envelope.v")
    # a v2 envelope with other keys still says "version"
    rejected(pack({"v": 2, "kind": "pose"}), "unsupported version 2")


def test_unknown_type() -> None:
    env = envelope(pose())
    env["type"] = "posee"
    rejected(pack(env), "unknown message type 'posee'")
    env["type"] = 7
    rejected(pack(env), "unknown message type 7")


def test_unknown_or_spoofed_src() -> None:
    env = envelope(pose())
    env["src"] = "mallory"
    out = rejected(pack(env), "unknown src 'mallory'", "pose")
    assert out.src is None  # an unverified name is not reported as the sender
    env["src"] = "antenna-2" * 400  # long strings are shortened in reasons
    out = rejected(pack(env), "unknown src")
    assert len(out.reason) < 120
    # a roster without antenna-2 makes an otherwise valid message a reject
    rejected(encode(pose()), "unknown src 'antenna-2'", known=frozenset({"base"}))


def test_reject_names_the_sender_once_it_is_known() -> None:
    env = envelope(pose())
    env["p"]["pos"] = [float("nan"), 0.0]
    out = rejected(pack(env), "pose.pos[0] is not finite")
    assert out.src == "antenna-2"


@pytest.mark.parametrize("where", ["envelope", "payload"])
@pytest.mark.parametrize("msg", [pose(), chain(), bye()], ids=["pose", "chain", "bye"])
def test_extra_and_missing_keys(msg: Message, where: str) -> None:
    env = envelope(msg)
    target = env if where == "envelope" else env["p"]
    label = msg.TYPE if where == "envelope" else f"{msg.TYPE}.p"
    extra = copy.deepcopy(env)
    (extra if where == "envelope" else extra["p"])["zz"] = 1
    rejected(pack(extra), label, "unexpected keys ['zz']")
    for key in list(target):
        missing = copy.deepcopy(env)
        del (missing if where == "envelope" else missing["p"])[key]
        if where == "envelope" and key == "type":
            rejected(pack(missing), "envelope: missing keys ['type']")
        elif where == "envelope" and key == "v":
            rejected(pack(missing), "missing keys ['v']")
        else:
            rejected(pack(missing), label, f"missing keys ['{key}']")


def test_bytes_map_key_is_rejected() -> None:
    env: dict[Any, Any] = envelope(pose())
    env[b""] = 1  # bin keys pass strict_map_key; the validator still refuses them
    rejected(pack(env), "unexpected keys [b'']")


NAN, INF = float("nan"), float("inf")
BIG = 2**63

# (message, field path, bad value, fragments expected in the reason)
BAD_FIELDS: list[tuple[Message, tuple[str, ...], Any, tuple[str, ...]]] = []
for m in (pose(), chain(), bye()):
    ty = m.TYPE
    for value, frag in [(True, "must be an int"), (1.0, "must be an int"), ("1", "must be an int"),
                        (None, "must be an int"), ([], "must be an int"), (-1, "outside"),
                        (BIG, "outside")]:  # fmt: skip
        BAD_FIELDS.append((m, ("seq",), value, (f"{ty}.seq", frag)))
    for value, frag in [(True, "must be a number"), ("0", "must be a number"),
                        (None, "must be a number"), (NAN, "is not finite"), (INF, "is not finite"),
                        (-INF, "is not finite"), (-0.5, "outside"), (2e9, "outside"),
                        (2**64 - 1, "outside")]:  # fmt: skip
        BAD_FIELDS.append((m, ("t_send",), value, (f"{ty}.t_send", frag)))
    for value, frag in [(1, "src must be a string"), (None, "src must be a string"),
                        (["base"], "src must be a string"), (True, "src must be a string"),
                        ("", "unknown src ''")]:  # fmt: skip
        BAD_FIELDS.append((m, ("src",), value, (ty, frag)))
    for value in ([], None, "x", 1):
        BAD_FIELDS.append((m, ("p",), value, (f"{ty}.p must be a map",)))
p_ = pose()
for value, frag in [(True, "must be an int"), (False, "must be an int"), (1.5, "must be an int"),
                    (None, "must be an int"), ("3", "must be an int"), (-1, "outside"),
                    (BIG, "outside")]:  # fmt: skip
    BAD_FIELDS.append((p_, ("p", "step"), value, ("pose.step", frag)))
for field, bound in (("pos", 2e6), ("vel", 2e3)):
    for value, frag in [
        ([1.0], f"pose.{field} must have 2 entries"),
        ([1.0, 2.0, 3.0], f"pose.{field} must have 2 entries"),
        ("ab", f"pose.{field} must be an array"),
        (None, f"pose.{field} must be an array"),
        ({"x": 1.0}, f"pose.{field} must be an array"),
        ([NAN, 0.0], f"pose.{field}[0] is not finite"),
        ([0.0, INF], f"pose.{field}[1] is not finite"),
        ([0.0, -INF], f"pose.{field}[1] is not finite"),
        ([True, 0.0], f"pose.{field}[0] must be a number"),
        ([0.0, "1"], f"pose.{field}[1] must be a number"),
        ([bound, 0.0], f"pose.{field}[0] = "),
        ([0.0, -bound], f"pose.{field}[1] = "),
        ([0.0, 2**64 - 1], f"pose.{field}[1] = "),
    ]:
        BAD_FIELDS.append((p_, ("p", field), value, (frag,)))
for value in (0, 1, None, "true", 1.0):
    BAD_FIELDS.append((p_, ("p", "held"), value, ("pose.held must be a bool",)))
for value, frag in [(NAN, "is not finite"), (INF, "is not finite"), (-1.0, "outside"),
                    ("x", "must be a number"), (True, "must be a number"),
                    (2e9, "outside")]:  # fmt: skip
    BAD_FIELDS.append((p_, ("p", "done_at"), value, ("pose.done_at", frag)))
for value, frag in [("", "has 0 chars"), ("x" * 65, "has 65 chars"), (1, "must be a string"),
                    (None, "must be a string"), (["i"], "must be a string")]:  # fmt: skip
    BAD_FIELDS.append((p_, ("p", "incarnation"), value, ("pose.incarnation", frag)))
c_ = chain()
for field in ("applies_step", "epoch"):
    for value, frag in [(True, "must be an int"), (1.5, "must be an int"),
                        (None, "must be an int"), ("3", "must be an int"), (-1, "outside"),
                        (BIG, "outside")]:  # fmt: skip
        BAD_FIELDS.append((c_, ("p", field), value, (f"chain.{field}", frag)))
for value in (wire.EPOCH_LIMIT, 2**63 - 1):  # far inside int64, so the next one encodes
    BAD_FIELDS.append((c_, ("p", "epoch"), value, ("chain.epoch", "outside [0, 2**40)")))
for value, frag in [
    ("antenna-1", "chain.order must be an array"),
    (None, "chain.order must be an array"),
    ([1], "chain.order[0] must be a string"),
    (["antenna-1", None], "chain.order[1] must be a string"),
    (["antenna-1", "mallory"], "chain.order[1]: unknown node 'mallory'"),
    (["antenna-1", "antenna-2", "antenna-1"], "chain.order lists 'antenna-1' twice"),
    ([*NAMES, "antenna-1"], f"chain.order has {MAX_NODES + 1} entries > max_nodes {MAX_NODES}"),
]:
    BAD_FIELDS.append((c_, ("p", "order"), value, (frag,)))
for value, frag in [(1, "chain.agent_link must be a string"),
                    (True, "chain.agent_link must be a string"),
                    ("nobody", "chain.agent_link: unknown node 'nobody'"),
                    ("", "chain.agent_link: unknown node ''")]:  # fmt: skip
    BAD_FIELDS.append((c_, ("p", "agent_link"), value, (frag,)))
for value, frag in [(1, "must be a string"), (None, "must be a string"),
                    ("x" * 257, "has 257 chars"), (["why"], "must be a string")]:  # fmt: skip
    BAD_FIELDS.append((bye(), ("p", "reason"), value, ("bye.reason", frag)))


@pytest.mark.parametrize(
    ("msg", "path", "value", "fragments"),
    BAD_FIELDS,
    ids=[f"{m.TYPE}.{'.'.join(p)}={v!r:.20}" for m, p, v, _ in BAD_FIELDS],
)
def test_wrong_value_in_each_field_is_rejected(
    msg: Message, path: tuple[str, ...], value: Any, fragments: tuple[str, ...]
) -> None:
    env = envelope(msg)
    target = env
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    out = rejected(pack(env), *fragments)
    assert msg.TYPE in out.reason
    # every field check runs after src was verified, so the sender is named
    assert out.src == (msg.src if path != ("src",) else None)


def _fields(msg: Message) -> dict[str, Any]:
    return {name: getattr(msg, name) for name in msg.__dataclass_fields__ if name != "TYPE"}


def test_huge_order_list() -> None:
    # 900 names of 1-2 chars fit in 4 KB: the length check must come from max_nodes
    alphabet = "abcdefghijklmnopqrstuvwxyz0123456789"
    roster = frozenset([*alphabet, *(a + b for a in alphabet for b in alphabet)][:900])
    big = {**envelope(chain()), "p": {"applies_step": 1, "epoch": 1, "order": sorted(roster),
                                     "agent_link": None}}  # fmt: skip
    buf = pack(big)
    assert len(buf) <= MAX_MESSAGE_BYTES
    roster_all = roster | {"base"}
    rejected(buf, "chain.order has 900 entries > max_nodes 50", known=roster_all, max_nodes=50)
    out = dec(buf, known=roster_all, max_nodes=900)
    assert isinstance(out, ChainMsg) and len(out.order) == 900
    # an array header claiming more entries than the buffer could hold
    header = pack({**envelope(chain()), "p": {"applies_step": 1, "epoch": 1, "order": [],
                                             "agent_link": None}})  # fmt: skip
    hostile = header.replace(b"\xa5order\x90", b"\xa5order\xdd\x00\x01\x00\x00")
    assert hostile != header
    rejected(hostile, "malformed msgpack")


def test_empty_order_and_no_agent_link_are_valid() -> None:
    msg = chain(order=(), agent_link=None)
    assert dec(encode(msg)) == msg


def test_max_nodes_zero_and_negative() -> None:
    assert dec(encode(chain(order=())), max_nodes=0) == chain(order=())
    with pytest.raises(ValueError, match="max_nodes"):
        dec(encode(pose()), max_nodes=-1)


def test_non_bytes_argument_is_a_local_bug() -> None:
    with pytest.raises(TypeError):
        decode("not bytes", known_sources=KNOWN, max_nodes=3)  # type: ignore[arg-type]


# -- encode refuses local bugs ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("msg", "fragment"),
    [
        (pose(pos=(float("nan"), 0.0)), "pose.pos[0] is not finite"),
        (pose(vel=(0.0, float("inf"))), "pose.vel[1] is not finite"),
        (pose(t_send=float("nan")), "pose.t_send is not finite"),
        (pose(done_at=float("nan")), "pose.done_at is not finite"),
        (pose(seq=-1), "pose.seq"),
        (pose(seq=True), "pose.seq must be an int"),
        (pose(step=1.0), "pose.step must be an int"),
        (pose(held=1), "pose.held must be a bool"),
        (pose(pos=(1.0,)), "pose.pos must have 2 entries"),
        (pose(pos=None), "pose.pos must be an array"),
        (pose(pos=(2e6, 0.0)), "pose.pos[0]"),
        (pose(incarnation=""), "pose.incarnation"),
        (pose(src=""), "pose.src"),
        (pose(src="x" * 65), "pose.src"),
        (chain(order=("antenna-1", "antenna-1")), "twice"),
        (chain(order="antenna-1"), "chain.order must be an array"),
        (chain(epoch=-3), "chain.epoch"),
        (chain(agent_link=""), "chain.agent_link"),
        (bye(reason="x" * 300), "bye.reason"),
        (bye(seq=2**63), "bye.seq"),
    ],
)
def test_encode_raises_on_local_bugs(msg: Message, fragment: str) -> None:
    with pytest.raises(ValueError, match="invalid") as info:
        encode(msg)
    assert fragment in str(info.value)
    with pytest.raises(ValueError):
        to_log_record(msg)


def test_encode_raises_on_oversized_message() -> None:
    long_names = tuple(f"{i:03d}" + "n" * 60 for i in range(100))
    with pytest.raises(ValueError, match="B >"):
        encode(chain(order=long_names, agent_link=None))


def test_encode_rejects_non_messages() -> None:
    with pytest.raises(TypeError):
        encode(Reject("x"))  # type: ignore[arg-type]


def test_from_log_record_raises_on_bad_records() -> None:
    rec = to_log_record(pose())
    with pytest.raises(ValueError, match=r"pose\.held"):
        from_log_record({**rec, "p": {**rec["p"], "held": "no"}})
    with pytest.raises(ValueError, match="unknown src"):
        from_log_record(rec, known_sources={"base"})


# -- fast paths agree with the reference validator -------------------------------------------

field_values = st.one_of(
    st.none(), st.booleans(), st.integers(-3, 3), st.sampled_from([2**63, 2**64 - 1, -(2**63)]),
    st.floats(), st.sampled_from([0.0, 1.0, 1e6, 1e6 + 1, 1e3, 1e9, -1e-300]),
    st.sampled_from((*NAMES, "mallory", "", "x" * 70)), st.lists(st.floats(), max_size=3),
    st.lists(st.sampled_from((*NAMES, "mallory")), max_size=4),
    st.dictionaries(st.text(), st.none(), max_size=2),
)  # fmt: skip


@st.composite
def mutated_envelopes(draw: st.DrawFn) -> dict[str, Any]:
    env = envelope(draw(messages))
    for _ in range(draw(st.integers(1, 3))):
        target = draw(st.sampled_from(["env", "p"]))
        d = env if target == "env" or type(env.get("p")) is not dict else env["p"]
        keys = list(d)
        if not keys:
            break
        d[draw(st.sampled_from(keys))] = draw(field_values)
    return env


@given(mutated_envelopes())
def test_fast_decode_path_agrees_with_reference(env: dict[str, Any]) -> None:
    reference, reason, _ = wire.validate._parse(env, KNOWN, MAX_NODES)
    fast = wire.fastpath._fast(env, KNOWN, MAX_NODES)
    if fast is not None:
        assert fast == reference, reason
        assert type(fast) is type(reference)
    try:
        buf = pack(env)
    except (OverflowError, ValueError):
        return
    out = dec(buf)
    if reference is not None:
        assert out == reference
    else:
        assert (isinstance(out, Reject) and out.reason == reason) or len(buf) > MAX_MESSAGE_BYTES


@given(mutated_envelopes())
def test_fast_encode_path_agrees_with_reference(env: dict[str, Any]) -> None:
    reference, _, _ = wire.validate._parse(env, None, None)
    if reference is None:
        return
    checked = wire.codec._checked_envelope(reference)
    assert wire.fastpath._fast_envelope(reference) in (None, checked)
    assert dec(encode(reference)) == reference or reference.src not in KNOWN


def test_fast_constructors_equal_the_dataclass_ones() -> None:
    p = pose(done_at=3.0)
    assert wire.messages._new_pose(*_fields(p).values()) == p
    c = chain()
    assert wire.messages._new_chain(*_fields(c).values()) == c
    assert hash(wire.messages._new_pose(*_fields(p).values())) == hash(p)


# -- SeqFilter -------------------------------------------------------------------------------


def test_seq_filter_rejects_stale_and_duplicates() -> None:
    f = SeqFilter()
    assert f.accept(pose(seq=7)) is None
    stale = f.accept(pose(seq=5))
    assert stale == Reject("stale seq 5 <= 7 from antenna-2", "antenna-2")
    dup = f.accept(pose(seq=7))
    assert dup is not None and dup.reason == "duplicate seq 7 from antenna-2"
    assert f.accept(pose(seq=8)) is None
    assert f.last_seq("antenna-2") == 8
    # seq is per sender, across message types
    assert f.accept(bye(src="antenna-2", seq=8)) is not None
    assert f.accept(bye(src="antenna-2", seq=9)) is None
    # senders are independent
    assert f.accept(chain(seq=0)) is None
    assert f.accept(chain(seq=0)) is not None
    assert f.last_seq("base") == 0 and f.last_seq("agent") is None


def test_seq_filter_resets_on_new_incarnation() -> None:
    f = SeqFilter()
    assert f.accept(pose(seq=100, incarnation="old")) is None
    assert f.incarnation("antenna-2") == "old"
    # the restarted process starts again at 0
    assert f.accept(pose(seq=0, incarnation="new")) is None
    assert f.incarnation("antenna-2") == "new"
    assert f.accept(pose(seq=1, incarnation="new")) is None
    assert f.accept(pose(seq=1, incarnation="new")) is not None
    # a late message of the dead instance cannot flip the sender back
    late = f.accept(pose(seq=101, incarnation="old"))
    assert late is not None and "retired incarnation 'old'" in late.reason
    assert f.incarnation("antenna-2") == "new"
    # non-pose messages are judged against the current incarnation's count
    assert f.accept(bye(src="antenna-2", seq=1)) is not None
    assert f.accept(bye(src="antenna-2", seq=2)) is None


def test_seq_filter_retired_memory_is_bounded_and_forget() -> None:
    f = SeqFilter(retired_memory=2)
    for i in range(4):
        assert f.accept(pose(seq=0, incarnation=f"i{i}")) is None
    # i0 fell out of the memory of 2 retired ids (i1, i2); i3 is current
    assert f.accept(pose(seq=5, incarnation="i1")) is not None
    assert f.accept(pose(seq=5, incarnation="i0")) is None
    f.forget("antenna-2")
    assert f.last_seq("antenna-2") is None and f.incarnation("antenna-2") is None
    assert f.accept(pose(seq=0, incarnation="i1")) is None
    with pytest.raises(ValueError):
        SeqFilter(retired_memory=-1)


@given(st.lists(st.integers(0, 50), max_size=60))
def test_seq_filter_accepts_exactly_the_strictly_increasing_subsequence(seqs: list[int]) -> None:
    f = SeqFilter()
    best = -1
    for s in seqs:
        accepted = f.accept(pose(seq=s)) is None
        assert accepted == (s > best)
        best = max(best, s)


def test_reasons_are_short_for_hostile_strings() -> None:
    env = envelope(pose())
    env["p"]["incarnation"] = "\u2603" * 1000
    out = rejected(pack(env), "pose.incarnation has 1000 chars")
    assert len(out.reason) < 100


def test_from_log_record_survives_huge_json_ints() -> None:
    rec = to_log_record(pose())
    for bad in ({**rec, "t_send": 10**400}, {**rec, "p": {**rec["p"], "pos": [10**400, 0]}}):
        with pytest.raises(ValueError, match="outside"):
            from_log_record(bad)


def test_unencodable_string_raises_and_leaves_the_packer_usable() -> None:
    with pytest.raises(ValueError):
        encode(pose(incarnation="\ud800"))  # lone surrogate: not UTF-8
    assert dec(encode(pose())) == pose()
