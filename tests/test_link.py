"""The modelled radio link: range, LOS, loss, jitter, determinism, overrides, validation."""

from __future__ import annotations

import hashlib
import math
import random
import struct
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from manet_mesh.network.link import LinkModel, LinkParams
from manet_mesh.network.radio import radio_graph

NAMES = ("base", "antenna-1", "antenna-2", "agent")
R = {name: 20.0 for name in NAMES}
ORIGIN = (0.0, 0.0)


def model(params: LinkParams | None = None, seed: int = 1, **kw: Any) -> LinkModel:
    kw.setdefault("r_max", R)
    return LinkModel(params or LinkParams(), seed, **kw)


# -- range -----------------------------------------------------------------------------------


def test_range_cut_exactly_at_r_max() -> None:
    m = model()
    assert m.deliver("base", "agent", 0, ORIGIN, (20.0, 0.0),
            t_send=0.0) == 0.0  # touching the disk counts
    assert m.deliver("base", "agent", 0, ORIGIN, (12.0, 16.0),
            t_send=0.0) == 0.0  # 3-4-5, exactly 20
    assert m.deliver("base", "agent", 0, ORIGIN, (math.nextafter(20.0, math.inf), 0.0),
            t_send=0.0) is None
    assert m.deliver("base", "agent", 0, (5.0, 5.0), (5.0, 25.000001), t_send=0.0) is None
    assert m.deliver("base", "agent", 0, ORIGIN, ORIGIN, t_send=0.0) == 0.0


def test_asymmetric_r_max_uses_the_senders_range() -> None:
    m = model(r_max={"base": 30.0, "agent": 10.0})
    far = (25.0, 0.0)
    assert m.deliver("base", "agent", 0, ORIGIN, far, t_send=0.0) is not None  # base reaches agent
    assert m.deliver("agent", "base", 0, far, ORIGIN,
            t_send=0.0) is None  # agent does not reach base


coord = st.floats(-40.0, 40.0)
radius = st.sampled_from([8.0, 12.0, 30.0])


@given(st.lists(st.tuples(coord, coord, radius), min_size=2, max_size=6))
def test_range_agrees_with_radio_graph(nodes: list[tuple[float, float, float]]) -> None:
    names = [f"n{i}" for i in range(len(nodes))]
    m = LinkModel(LinkParams(), 0, {n: r for n, (_, _, r) in zip(names, nodes, strict=True)})
    g = radio_graph(np.array([[x, y] for x, y, _ in nodes]), np.array([r for _, _, r in nodes]))
    for i, (xi, yi, _) in enumerate(nodes):
        for j, (xj, yj, _) in enumerate(nodes):
            if i != j:
                got = m.deliver(names[i], names[j], 0, (xi, yi), (xj, yj), t_send=0.0) is not None
                assert got == bool(g[i, j]), (i, j)


def test_range_agrees_with_radio_graph_on_the_circle() -> None:
    """Receivers placed on the sender's circle land within an ulp of r_max, where math.hypot
    and numpy's hypot can disagree; deliver must still say exactly what radio_graph says."""
    rng = np.random.default_rng(0)
    inside = 0
    for _ in range(1500):
        r = float(rng.choice([8.0, 12.0, 17.3, 24.0, 30.0]))
        sx, sy = (float(v) for v in rng.uniform(-50.0, 50.0, 2))
        th = float(rng.uniform(0.0, 2.0 * math.pi))
        rx, ry = sx + r * math.cos(th), sy + r * math.sin(th)
        m = LinkModel(LinkParams(), 0, {"a": r, "b": r})
        g = radio_graph(np.array([[sx, sy], [rx, ry]]), np.array([r, r]))
        got = m.deliver("a", "b", 0, (sx, sy), (rx, ry), t_send=0.0) is not None
        assert got == bool(g[0, 1]), (sx, sy, rx, ry, r)
        inside += got
    assert 300 < inside < 1200  # both sides of the circle were exercised


# -- line of sight ---------------------------------------------------------------------------

WALL = (10.0, -5.0, 10.0, 5.0)  # vertical wall at x = 10 [m]


def test_los_attenuates_only_when_a_wall_cuts_the_line() -> None:
    m = model(LinkParams(los=True, los_factor=0.5), walls=[WALL])
    # 15 m through the wall: beyond 0.5 * 20 m
    assert m.deliver("base", "agent", 0, ORIGIN, (15.0, 0.0), t_send=0.0) is None
    # 9.9 m toward the wall at x = 10: the line stops short of it
    assert m.deliver("base", "agent", 0, ORIGIN, (9.9, 0.0), t_send=0.0) is not None
    # 15 m, line passing beside the wall (its bounding box overlaps, the segment does not)
    assert m.deliver("base", "agent", 0, (0.0, 6.0), (15.0, 6.0), t_send=0.0) is not None
    # diagonal past the wall's end
    assert m.deliver("base", "agent", 0, (0.0, 10.0), (15.0, 6.0), t_send=0.0) is not None
    # through the wall but within the attenuated range (<= 10 m)
    assert m.deliver("base", "agent", 0, (5.0, 0.0), (15.0, 0.0), t_send=0.0) is not None
    assert m.deliver("base", "agent", 0, (5.0, 0.0), (15.0001, 0.0), t_send=0.0) is None
    # touching the wall's end counts as cut
    assert m.deliver("base", "agent", 0, (0.0, 5.0), (15.0, 5.0), t_send=0.0) is None
    # symmetric in direction
    assert m.deliver("agent", "base", 0, (15.0, 0.0), ORIGIN, t_send=0.0) is None


def test_los_off_ignores_walls_and_several_walls_do_not_compound() -> None:
    assert model(LinkParams(los=False), walls=[WALL]).deliver(
        "base", "agent", 0, ORIGIN, (15.0, 0.0)
    , t_send=0.0) is not None  # fmt: skip
    two = model(LinkParams(los=True, los_factor=0.5), walls=[WALL, (12.0, -5.0, 12.0, 5.0)])
    assert two.deliver("base", "agent", 0, (3.0, 0.0), (13.0, 0.0),
            t_send=0.0) is not None  # 10 m = 0.5 r
    assert two.deliver("base", "agent", 0, (3.0, 0.0), (14.0, 0.0), t_send=0.0) is None


def test_los_factor_zero_blocks_everything_behind_a_wall() -> None:
    m = model(LinkParams(los=True, los_factor=0.0), walls=[WALL])
    assert m.deliver("base", "agent", 0, (9.0, 0.0), (11.0, 0.0), t_send=0.0) is None
    assert m.deliver("base", "agent", 0, (9.0, 0.0), (9.0, 19.0), t_send=0.0) is not None


# -- loss and jitter -------------------------------------------------------------------------


@pytest.mark.parametrize("p", [0.05, 0.3, 0.9])
def test_loss_rate_is_close_to_p(p: float) -> None:
    m = model(LinkParams(loss=p), seed=7)
    n = 20_000
    lost = sum(m.deliver("base", "agent", seq, ORIGIN, (5.0, 0.0),
            t_send=0.0) is None for seq in range(n))
    sigma = math.sqrt(p * (1 - p) / n)
    assert abs(lost / n - p) < 4 * sigma


def test_losses_are_independent_between_directions_and_receivers() -> None:
    m = model(LinkParams(loss=0.5), seed=3)
    ab = [m.deliver("base", "agent", s, ORIGIN, ORIGIN, t_send=0.0) is None for s in range(2000)]
    ba = [m.deliver("agent", "base", s, ORIGIN, ORIGIN, t_send=0.0) is None for s in range(2000)]
    ac = [m.deliver("base", "antenna-1", s, ORIGIN, ORIGIN,
            t_send=0.0) is None for s in range(2000)]
    for other in (ba, ac):
        agree = sum(x == y for x, y in zip(ab, other, strict=True)) / 2000
        assert 0.45 < agree < 0.55


def delays(params: LinkParams, n: int = 5000) -> list[float]:
    m = model(params, seed=11)
    out = [m.deliver("antenna-1", "antenna-2", s, ORIGIN, (1.0, 1.0), t_send=0.0) for s in range(n)]
    assert all(d is not None for d in out)
    return [d for d in out if d is not None]


def test_constant_jitter_is_exact() -> None:
    assert set(delays(LinkParams(tc=0.05, jitter=0.02, jitter_kind="constant"))) == {0.05 + 0.02}
    assert set(delays(LinkParams(tc=0.05))) == {0.05}
    assert set(delays(LinkParams())) == {0.0}


def test_uniform_jitter_is_bounded_and_spread() -> None:
    d = delays(LinkParams(tc=0.05, jitter=0.02, jitter_kind="uniform"))
    assert min(d) >= 0.05 and max(d) <= 0.07
    assert abs(sum(d) / len(d) - 0.06) < 0.0005
    assert min(d) < 0.0502 and max(d) > 0.0698  # covers the interval
    below_half = sum(x < 0.06 for x in d) / len(d)
    assert 0.47 < below_half < 0.53


def test_normal_jitter_is_half_normal_and_never_negative() -> None:
    d = delays(LinkParams(tc=0.0, jitter=0.01, jitter_kind="normal"), n=20_000)
    assert min(d) >= 0.0
    mean = sum(d) / len(d)
    assert abs(mean - 0.01 * math.sqrt(2 / math.pi)) < 0.0002  # E|N(0, s)| = s sqrt(2/pi)
    within_1sigma = sum(x <= 0.01 for x in d) / len(d)
    assert abs(within_1sigma - 0.6827) < 0.015
    assert all(math.isfinite(x) for x in d)


def test_delay_with_loss_and_jitter_uses_independent_draws() -> None:
    m = model(LinkParams(tc=0.1, jitter=0.1, loss=0.5), seed=5)
    kept = [m.deliver("base", "agent", s, ORIGIN, ORIGIN, t_send=0.0) for s in range(4000)]
    d = [x for x in kept if x is not None]
    # were jitter and loss the same draw, kept delays would all come from one half
    assert min(d) < 0.11 and max(d) > 0.19


# -- determinism -----------------------------------------------------------------------------


def test_fate_is_independent_of_call_order_and_instance() -> None:
    params = LinkParams(tc=0.01, jitter=0.05, loss=0.3)
    links = [(a, b) for a in NAMES for b in NAMES if a != b]
    calls = [(a, b, s) for a, b in links for s in range(200)]
    first = model(params, seed=42)
    expected = {c: first.deliver(c[0], c[1], c[2], ORIGIN, (3.0, 4.0), t_send=0.0) for c in calls}
    shuffled = calls[:]
    random.Random(0).shuffle(shuffled)
    second = model(params, seed=42)
    for c in shuffled:
        assert second.deliver(c[0], c[1], c[2], ORIGIN, (3.0, 4.0), t_send=0.0) == expected[c]
    # and repeated calls do not advance any hidden state
    assert first.deliver("base", "agent", 5, ORIGIN, (3.0, 4.0),
            t_send=0.0) == expected[("base", "agent", 5)]


def test_seed_changes_the_draws() -> None:
    a = model(LinkParams(jitter=1.0), seed=1)
    b = model(LinkParams(jitter=1.0), seed=2)
    same = sum(
        a.deliver("base", "agent", s, ORIGIN, ORIGIN, t_send=0.0)
        == b.deliver("base", "agent", s, ORIGIN, ORIGIN, t_send=0.0)
        for s in range(100)
    )
    assert same == 0
    neg = model(LinkParams(jitter=1.0), seed=-1)  # negative seeds are fine (two's complement)
    assert neg.deliver("base", "agent", 0, ORIGIN, ORIGIN, t_send=0.0) is not None


def test_draws_follow_the_documented_derivation() -> None:
    """Pins the stream so another implementation (or a later refactor) reproduces it."""
    seed, src, dst, seq = 12345, "antenna-1", "agent", 987654321
    m = model(seed=seed)
    s, d = src.encode(), dst.encode()
    msg = (
        b"manet-link/1" + seed.to_bytes(8, "little") + len(s).to_bytes(2, "little") + s
        + len(d).to_bytes(2, "little") + d + seq.to_bytes(8, "little")
    )  # fmt: skip
    words = struct.unpack("<3Q", hashlib.blake2b(msg, digest_size=24).digest())
    assert m.draws(src, dst, seq) == tuple((w >> 11) * 2.0**-53 for w in words)
    u = m.draws(src, dst, seq)
    assert all(0.0 <= x < 1.0 for x in u)
    # the same derivation gives the jitter
    j = model(LinkParams(tc=0.25, jitter=0.5), seed=seed)
    assert j.deliver(src, dst, seq, ORIGIN, ORIGIN, t_send=0.0) == 0.25 + 0.5 * u[1]


def test_names_are_length_prefixed_in_the_key() -> None:
    """("ab", "c") and ("a", "bc") must not share a stream."""
    m = LinkModel(LinkParams(), 0, {"ab": 1.0, "c": 1.0, "a": 1.0, "bc": 1.0})
    assert m.draws("ab", "c", 0) != m.draws("a", "bc", 0)


# -- overrides -------------------------------------------------------------------------------


def test_per_link_override_is_directional() -> None:
    slow = LinkParams(tc=0.5)
    m = model(LinkParams(tc=0.01), overrides={("antenna-1", "antenna-2"): slow})
    assert m.deliver("antenna-1", "antenna-2", 0, ORIGIN, ORIGIN, t_send=0.0) == 0.5
    assert m.deliver("antenna-2", "antenna-1", 0, ORIGIN, ORIGIN, t_send=0.0) == 0.01
    assert m.deliver("base", "antenna-2", 0, ORIGIN, ORIGIN, t_send=0.0) == 0.01
    assert m.params_for("antenna-1", "antenna-2") is slow
    assert m.params_for("base", "agent") == LinkParams(tc=0.01)


def test_override_can_switch_los_on_for_one_link() -> None:
    m = model(overrides={("base", "agent"): LinkParams(los=True)}, walls=[WALL])
    assert m.deliver("base", "agent", 0, ORIGIN, (15.0, 0.0), t_send=0.0) is None
    assert m.deliver("agent", "base", 0, (15.0, 0.0), ORIGIN, t_send=0.0) is not None
    assert m.in_range("agent", "base", (15.0, 0.0), ORIGIN)


def test_lossy_override() -> None:
    m = model(overrides={("base", "agent"): LinkParams(loss=0.999)})
    lost = sum(m.deliver("base", "agent", s, ORIGIN, ORIGIN,
            t_send=0.0) is None for s in range(1000))
    assert lost > 990
    assert all(m.deliver("agent", "base", s, ORIGIN, ORIGIN, t_send=0.0) == 0.0 for s in range(100))


# -- validation ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kw", "fragment"),
    [
        ({"tc": -0.1}, "LinkParams.tc must be >= 0"),
        ({"tc": float("nan")}, "LinkParams.tc must be a finite number"),
        ({"tc": float("inf")}, "LinkParams.tc must be a finite number"),
        ({"tc": True}, "LinkParams.tc must be a finite number"),
        ({"tc": "0.1"}, "LinkParams.tc must be a finite number"),
        ({"jitter": -1e-9}, "LinkParams.jitter must be >= 0"),
        ({"jitter_kind": "gauss"}, "LinkParams.jitter_kind must be one of"),
        ({"loss": 1.0}, "LinkParams.loss must be in [0, 1)"),
        ({"loss": -0.01}, "LinkParams.loss must be in [0, 1)"),
        ({"loss": float("nan")}, "LinkParams.loss must be a finite number"),
        ({"los": 1}, "LinkParams.los must be a bool"),
        ({"los_factor": 1.5}, "LinkParams.los_factor must be in [0, 1]"),
        ({"los_factor": -0.5}, "LinkParams.los_factor must be in [0, 1]"),
    ],
)
def test_params_validation_names_the_field(kw: dict[str, Any], fragment: str) -> None:
    with pytest.raises(ValueError) as info:
        LinkParams(**kw)
    assert fragment in str(info.value)


@pytest.mark.parametrize(
    ("kw", "fragment"),
    [
        ({"r_max": {"base": -1.0}}, "r_max['base']"),
        ({"r_max": {"base": float("nan")}}, "r_max['base']"),
        ({"r_max": {"": 1.0}}, "r_max keys"),
        ({"walls": [(0.0, 0.0, 1.0)]}, "walls[0]"),
        ({"walls": [(0.0, 0.0, 1.0, float("inf"))]}, "walls[0]"),
        ({"overrides": {("base", "mallory"): LinkParams()}}, "'mallory'"),
        ({"overrides": {("base",): LinkParams()}}, "(src, dst) pairs"),
        ({"overrides": {("base", "agent"): 0.1}}, "must be LinkParams"),
        ({"seed": True}, "seed must be an int"),
        ({"seed": 1.5}, "seed must be an int"),
        ({"params": {"tc": 0.1}}, "params must be LinkParams"),
    ],
)
def test_model_validation(kw: dict[str, Any], fragment: str) -> None:
    args: dict[str, Any] = {"params": LinkParams(), "seed": 0, "r_max": R, **kw}
    with pytest.raises(ValueError) as info:
        LinkModel(**args)
    assert fragment in str(info.value)


def test_deliver_raises_on_local_bugs() -> None:
    m = model()
    with pytest.raises(ValueError, match="unknown node 'mallory'"):
        m.deliver("mallory", "base", 0, ORIGIN, ORIGIN, t_send=0.0)
    with pytest.raises(ValueError, match="unknown node 'mallory'"):
        m.deliver("base", "mallory", 0, ORIGIN, ORIGIN, t_send=0.0)
    with pytest.raises(ValueError, match="seq"):
        m.deliver("base", "agent", -1, ORIGIN, ORIGIN, t_send=0.0)
    with pytest.raises(ValueError, match="seq"):
        m.deliver("base", "agent", True, ORIGIN, ORIGIN, t_send=0.0)
    with pytest.raises(ValueError, match="NaN"):
        m.deliver("base", "agent", 0, (float("nan"), 0.0), ORIGIN, t_send=0.0)
    with pytest.raises(ValueError, match="unknown node"):
        m.r_max("mallory")
    assert m.r_max("base") == 20.0


# -- T > T_c ---------------------------------------------------------------------------------


def test_tc_warning() -> None:
    assert LinkParams(tc=0.2).warn_if_tc_exceeds(0.3) is None
    w = LinkParams(tc=0.3).warn_if_tc_exceeds(0.3)
    assert w is not None and "T > T_c" in w and "0.3" in w
    w = LinkParams(tc=0.2, jitter=0.15).warn_if_tc_exceeds(0.3)
    assert w is not None and "uniform jitter" in w
    assert LinkParams(tc=0.2, jitter=0.09).warn_if_tc_exceeds(0.3) is None
    # normal jitter is judged at 3 sigma
    assert LinkParams(tc=0.2, jitter=0.03, jitter_kind="normal").warn_if_tc_exceeds(0.3) is None
    w = LinkParams(tc=0.2, jitter=0.04, jitter_kind="normal").warn_if_tc_exceeds(0.3)
    assert w is not None and "3 sigma" in w
    assert LinkParams(tc=1.0).warn_if_tc_exceeds(0.3) is not None
    with pytest.raises(ValueError, match="control step T"):
        LinkParams().warn_if_tc_exceeds(0.0)


def test_model_tc_warning_covers_overrides() -> None:
    m = model(LinkParams(tc=0.01), overrides={("base", "agent"): LinkParams(tc=0.4)})
    w = m.warn_if_tc_exceeds(0.3)
    assert w is not None and w.startswith("base -> agent:")
    assert model(LinkParams(tc=0.01)).warn_if_tc_exceeds(0.3) is None
