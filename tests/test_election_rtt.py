"""Measured hop round trips lengthen the election's resend and round timers (election/rtt.py)."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from manet_mesh.election.messages import Ack, ElectionParams, Token
from manet_mesh.election.protocol import ElectionNode
from manet_mesh.election.rtt import RttEstimator
from tests.test_election import line, params, table


def test_the_estimator_follows_rfc_6298() -> None:
    e = RttEstimator()
    assert e.rto(0.1) == 0.1  # no sample: the configured floor
    e.sample(0.2)
    assert (e.srtt, e.rttvar) == (0.2, 0.1)
    assert e.rto(0.1) == pytest.approx(0.2 + 4 * 0.1)
    e.sample(0.4)
    assert e.rttvar == pytest.approx(0.75 * 0.1 + 0.25 * 0.2)
    assert e.srtt == pytest.approx(0.875 * 0.2 + 0.125 * 0.4)
    e.sample(-1.0)  # a clock step: ignored
    assert e.samples == 2


@given(st.lists(st.floats(0.0, 10.0), min_size=1, max_size=50), st.floats(0.0, 5.0))
def test_the_measured_timer_never_drops_below_the_configured_one(
        rtts: list[float], floor: float) -> None:
    e = RttEstimator()
    for r in rtts:
        e.sample(r)
    assert e.rto(floor) >= floor
    assert e.srtt is not None and min(rtts) - 1e-9 <= e.srtt <= max(rtts) + 1e-9


def _walking_base(p: ElectionParams) -> tuple[ElectionNode, Token]:
    pos = line(2)
    base = ElectionNode("base", "base", params=p)
    base.on_tick(0.0, pos["base"], table(pos, "base", 0.0), frozenset(pos))
    tok = base.persisted(1, 0.0).messages[0]
    assert isinstance(tok, Token)
    return base, tok


@pytest.mark.parametrize("measured", [False, True])
def test_an_acked_hop_sets_the_resend_interval_and_round_timeout(measured: bool) -> None:
    p = params(2, resend=0.1, round_timeout=2.0, measured_timers=measured)
    base, _ = _walking_base(p)
    base.on_message(Ack("antenna-1", "base", 1, "token"), 0.3)  # a 0.3 s round trip
    assert base.resend_after() == pytest.approx(0.3 + 4 * 0.15 if measured else 0.1)
    # 3 (3n + 1) one-way hops of half the measured interval: 3 * 7 * 0.45 = 9.45 s
    assert base.round_timeout() == pytest.approx(9.45 if measured else 2.0)
    assert base.next_due() == pytest.approx(9.45 if measured else 2.0)


def test_the_ack_of_a_resent_hop_is_no_sample() -> None:
    """Karn's rule: which copy an Ack answers is unknown once a hop was resent."""
    p = params(2, resend=0.1, measured_timers=True)
    base, tok = _walking_base(p)
    pos = line(2)
    out = base.on_tick(0.1, pos["base"], table(pos, "base", 0.1), frozenset(pos))
    assert tok in out.messages  # resent after the configured 0.1 s
    base.on_message(Ack("antenna-1", "base", 1, "token"), 0.5)
    assert base.rtt.samples == 0 and base.resend_after() == 0.1
