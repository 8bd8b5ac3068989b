"""The plausibility guard (wire/plausible.py): honest traffic always passes, lies are named.

Honest: hypothesis draws trajectories at up to the speed limit (per-axis saturation, so up to
sqrt(2) v_max), election bursts between poses, reordering and loss on the way, and restarts
(a new incarnation numbering from k << 48); nothing may be judged suspicious.  Lies: the
forgeries tried from an outside client in issue 14 (a raised seq, a pose across the field,
a t_send from the future) are each refused with a reason that names what is wrong, and none
of them moves the sender's track, so the real sender's next message is still taken.
"""

from __future__ import annotations

import random

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from manet_mesh.election.core import EPOCH_JUMP
from manet_mesh.election.messages import Commit
from manet_mesh.wire.plausible import FUTURE_SLACK, SEQ_SLACK, PlausibilityGuard

T = 0.3  # [s]
V = {"antenna-3": 1.0, "base": 1.0, "agent": 0.5}  # [m/s]


def honest_stream(rng: random.Random, steps: int, burst: int, restarts: int,
                  v: float) -> list[tuple[int, float, tuple[float, float] | None, str]]:
    """(seq, t_send, pos or None, incarnation) as one sender's outbox numbers them."""
    out: list[tuple[int, float, tuple[float, float] | None, str]] = []
    x, y, seq, inc = 0.0, 0.0, 0, "inc-0"
    restart_at = sorted(rng.sample(range(1, steps), min(restarts, steps - 1)))
    for k in range(steps):
        if restart_at and k == restart_at[0]:
            start = len(restart_at) and (restarts - len(restart_at) + 1)
            restart_at.pop(0)
            seq, inc = start << 48, f"inc-{start}"
        t = k * T
        vx, vy = (max(-v, min(v, rng.uniform(-2 * v, 2 * v))) for _ in range(2))
        x, y = x + vx * T, y + vy * T  # per-axis saturation: |v| up to sqrt(2) v_max
        out.append((seq, t, (x, y), inc))
        seq += 1
        for j in range(rng.randint(0, burst)):  # election traffic between two poses
            out.append((seq, t + (j + 1) * T / (burst + 2), None, inc))
            seq += 1
    return out


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), burst=st.integers(0, 60),
       restarts=st.integers(0, 3), loss=st.floats(0.0, 0.9), swaps=st.floats(0.0, 0.3))
@example(seed=8033, burst=42, restarts=2, loss=0.5, swaps=0.25)  # no Pose before a restart
def test_honest_traffic_is_never_suspicious(seed: int, burst: int, restarts: int,
                                            loss: float, swaps: float) -> None:
    rng = random.Random(seed)
    stream = honest_stream(rng, 200, burst, restarts, V["antenna-3"])
    got = [m for m in stream if rng.random() >= loss]
    for i in range(len(got) - 1):  # reordering on the way
        if rng.random() < swaps:
            got[i], got[i + 1] = got[i + 1], got[i]
    g = PlausibilityGuard(T, V)
    for seq, t, pos, inc in got:
        now = t + rng.uniform(0.0, 0.5)  # received later, by a receiver's clock
        why = g.judge("antenna-3", seq, t, now, pos=pos,
                      incarnation=inc if pos is not None else None)
        assert why is None, why
    assert g.suspicious == 0


def primed() -> PlausibilityGuard:
    g = PlausibilityGuard(T, V)
    for k in range(10):
        assert g.judge("antenna-3", k, k * T, k * T, pos=(k * 0.3, 0.0),
                       incarnation="i") is None
    return g


def test_a_forged_pose_across_the_field_is_refused_and_moves_nothing() -> None:
    g = primed()
    why = g.judge("antenna-3", 10, 10 * T, 10 * T, pos=(900.0, 900.0), incarnation="i")
    assert why is not None and "moved" in why and "v_max 1 m/s" in why
    # the real antenna-3's next pose, with the same seq, is still taken
    assert g.judge("antenna-3", 10, 10 * T, 10 * T, pos=(3.0, 0.0), incarnation="i") is None
    assert g.suspicious == 1


def test_a_raised_seq_is_refused_and_the_real_sequence_goes_on() -> None:
    g = primed()
    why = g.judge("antenna-3", 10 + 1_000_000, 10 * T, 10 * T, pos=(3.0, 0.0),
                  incarnation="i")
    assert why is not None and "into a start" in why  # more than anyone numbers by 3 s
    t = 600.0  # [s] late in a run, a jump within the absolute bound but beyond the rate
    assert g.judge("antenna-3", 5000, t, t, pos=(3.0, 0.0), incarnation="i") is None
    why = g.judge("antenna-3", 5000 + 10_000, t + T, t + T, pos=(3.0, 0.0), incarnation="i")
    assert why is not None and "jumps 10000" in why
    assert g.judge("antenna-3", 5001, t + T, t + T, pos=(3.0, 0.0), incarnation="i") is None


def test_a_seq_further_into_its_start_than_anyone_could_number_is_refused_first_off() -> None:
    g = PlausibilityGuard(T, V)
    why = g.judge("base", SEQ_SLACK + 10_000, 3.0, 3.0)
    assert why is not None and "into a start" in why
    # the first message of a restart (start 2) is fine
    assert g.judge("base", (2 << 48) + 3, 3.0, 3.0) is None


def test_a_t_send_from_the_future_is_refused() -> None:
    g = primed()
    why = g.judge("antenna-3", 11, 100.0, 3.0, pos=(3.3, 0.0), incarnation="i")
    assert why is not None and "ahead of this node's clock" in why
    assert g.judge("antenna-3", 11, 3.0 + FUTURE_SLACK / 2, 3.0) is None  # skew tolerated


def test_a_pose_of_the_live_incarnation_cannot_claim_a_later_start() -> None:
    g = primed()
    why = g.judge("antenna-3", 1 << 48, 3.0, 3.0, pos=(3.0, 0.0), incarnation="i")
    assert why is not None and "jumps" in why
    assert g.judge("antenna-3", (1 << 48) + 1, 3.0, 3.0) is None  # an election message may


def test_a_restart_starts_a_fresh_track_anywhere() -> None:
    g = primed()
    assert g.judge("antenna-3", 1 << 48, 5.0, 5.0, pos=(50.0, 50.0), incarnation="j") is None
    g.forget("antenna-3")
    assert g.judge("antenna-3", 2 << 48, 6.0, 6.0, pos=(-50.0, 0.0), incarnation="k") is None


def test_a_bad_period_is_a_local_bug() -> None:
    with pytest.raises(ValueError, match="T must be > 0"):
        PlausibilityGuard(0.0, V)


def test_the_election_refuses_an_epoch_far_ahead_as_suspicious() -> None:
    from manet_mesh.election.protocol import ElectionNode
    from tests.test_election import params

    node = ElectionNode("antenna-1", "antenna", params=params(2))
    forged = Commit("base", None, EPOCH_JUMP + 1, ("antenna-1",), None, True, False, (),
                    (10.0,))
    out = node.on_message(forged, 1.0)
    assert [n.kind for n in out.events] == ["suspicious_message"]
    assert out.events[0].src == "base" and node.committed is None and node.seen == 0
    # one within the bound is adopted (the base may have run many rounds unheard)
    out = node.on_message(Commit("base", None, EPOCH_JUMP, ("antenna-1",), None, True,
                                 False, (), (10.0,)), 1.1)
    assert node.committed is not None and node.committed.epoch == EPOCH_JUMP


def test_a_base_with_no_epoch_left_starts_no_round_and_does_not_raise() -> None:
    """Reachable only through forged epochs (each within 2**20 of the last): the base's
    next epoch would not encode, so it says so instead of crashing at its send."""
    from manet_mesh.election.protocol import ElectionNode
    from manet_mesh.wire import EPOCH_LIMIT
    from tests.test_election import line, params, table

    pos = line(2)
    base = ElectionNode("base", "base", params=params(2), persisted_epoch=EPOCH_LIMIT - 1)
    notes = []
    for k in range(40):  # [s] well past settle and a round period
        t = 0.1 * k
        notes += base.on_tick(t, pos["base"], table(pos, "base", t), frozenset(pos)).events
    assert base.round is None and notes
    assert all(n.kind == "round_aborted" and "no epoch left" in n.reason for n in notes)


def test_the_outbox_never_numbers_into_the_next_start() -> None:
    from types import SimpleNamespace

    from manet_mesh.swarm.outbox import START_SEQ_BITS, Outbox
    from manet_mesh.wire import Bye

    sent: list[bytes] = []
    tr = SimpleNamespace(publish=sent.append,
                         publish_pose=lambda data, everyone=False: sent.append(data))
    log = SimpleNamespace(tx=lambda *a: None)
    box = Outbox(tr, log, start_number=2)  # type: ignore[arg-type]
    box.seq = (3 << START_SEQ_BITS) - 1  # the last number of start 2
    assert box.send(Bye("base", 0, 1.0, "x")).seq == (3 << START_SEQ_BITS) - 1
    with pytest.raises(RuntimeError, match="next start's numbers"):
        box.send(Bye("base", 0, 1.0, "x"))
    assert len(sent) == 1
