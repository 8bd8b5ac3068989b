"""Link faults and link options (docs/faults.md): partitions and degraded windows of t_send,
Gilbert-Elliott burst loss, reordering, duplication; their flags, the schedule file, the
nemesis; an in-process virtual run with a partition that cuts the chain."""

from __future__ import annotations

import itertools
import math
import random
import re
from pathlib import Path
from typing import Any

import pytest

from manet_mesh.network.link import Degrade, LinkModel, LinkParams, Partition
from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.scenario import ScenarioError, load_scenario
from manet_mesh.swarm.faultfile import load_fault_file, load_schedule
from manet_mesh.swarm.faults import Fault, parse_fault, validate
from manet_mesh.swarm.inmemory import InMemorySwarm
from manet_mesh.swarm.nemesis import draw, draw_campaign, parse_nemesis
from manet_mesh.swarm.options import OptionError
from manet_mesh.swarm.plan import plan_launch
from manet_mesh.swarm.restart import Restart

ROOT = Path(__file__).resolve().parents[1]
NAMES = ("base", "antenna-1", "antenna-2", "antenna-3", "agent")
R = {n: 50.0 for n in NAMES}
ORIGIN = (0.0, 0.0)
NEAR = (1.0, 1.0)


def model(params: LinkParams | None = None, seed: int = 3, **kw: Any) -> LinkModel:
    return LinkModel(params or LinkParams(), seed, R, **kw)


# -- the link model ---------------------------------------------------------------------------
def test_every_fate_is_independent_of_call_order() -> None:
    """Burst loss is a chain over seqs, but the state at seq k is a function of (seed, src,
    dst, k): asking in any order, or twice, or on a fresh model gives the same answers."""
    params = LinkParams(tc=0.05, jitter=0.02, loss=0.05, burst_p=0.1, burst_r=0.3,
                        burst_loss=0.9, reorder=0.2, reorder_delay=0.7, duplicate=0.1)
    windows: dict[str, Any] = {
        "partitions": [Partition(2.0, 4.0, (frozenset({"base"}), frozenset({"agent"})))],
        "degrades": [Degrade(1.0, 3.0, frozenset({("antenna-1", "antenna-2")}), tc=0.4,
                             loss=0.5)]}
    calls = [(a, b, s, s * 0.01) for a, b in itertools.permutations(NAMES, 2)
             for s in range(500)]
    first = model(params, **windows)
    want = {c: (first.deliver(*c[:3], ORIGIN, NEAR, t_send=c[3]), first.duplicated(*c[:3]))
            for c in calls}
    shuffled = calls[:]
    random.Random(1).shuffle(shuffled)
    second = model(params, **windows)
    for c in shuffled:
        assert (second.deliver(*c[:3], ORIGIN, NEAR, t_send=c[3]), second.duplicated(*c[:3])) \
            == want[c]
    assert first.deliver("base", "agent", 7, ORIGIN, NEAR, t_send=0.07) == want[
        ("base", "agent", 7, 0.07)][0]


def test_no_fault_keeps_the_first_stream_bit_for_bit() -> None:
    """The new options off, the model draws exactly as before (u0 loss, u1 jitter)."""
    m = model(LinkParams(tc=0.1, jitter=0.3, loss=0.2))
    for seq in range(200):
        u = m.draws("antenna-1", "agent", seq)
        got = m.deliver("antenna-1", "agent", seq, ORIGIN, NEAR, t_send=5.0)
        assert got == (None if u[0] < 0.2 else 0.1 + 0.3 * u[1])


def test_a_partition_drops_exactly_the_cross_group_messages_inside_its_window() -> None:
    cut = Partition(10.0, 20.0, (frozenset({"base", "antenna-1"}),
                                 frozenset({"antenna-2", "antenna-3"})))
    m = model(partitions=[cut])
    for a, b in itertools.permutations(NAMES, 2):
        across = {a, b} <= {"base", "antenna-1", "antenna-2", "antenna-3"} and (
            (a in ("base", "antenna-1")) != (b in ("base", "antenna-1")))
        for t in (0.0, 9.999, 10.0, 15.0, 19.999, 20.0, 30.0):
            inside = 10.0 <= t < 20.0
            got = m.deliver(a, b, 0, ORIGIN, NEAR, t_send=t)
            assert (got is None) == (across and inside), (a, b, t)
            if got is None:
                assert m.why_not(a, b, ORIGIN, NEAR, t) == "partitioned"
    assert ("base", "antenna-2") in m.cut_links(12.0) and m.cut_links(25.0) == []
    assert ("agent", "base") not in m.cut_links(12.0)  # in no group: not cut off


def test_a_degrade_changes_delay_and_loss_only_inside_its_window() -> None:
    d = Degrade(5.0, 8.0, frozenset({("antenna-1", "antenna-2")}), tc=0.5, loss=0.9)
    m = model(LinkParams(tc=0.05), degrades=[d])
    plain = model(LinkParams(tc=0.05))
    for seq in range(300):
        for t in (4.99, 5.0, 7.99, 8.0):
            inside = 5.0 <= t < 8.0
            got = m.deliver("antenna-1", "antenna-2", seq, ORIGIN, NEAR, t_send=t)
            if inside:
                assert got in (None, 0.5)
            else:
                assert got == plain.deliver("antenna-1", "antenna-2", seq, ORIGIN, NEAR, t_send=t)
            # the other direction and other links are untouched
            assert m.deliver("antenna-2", "antenna-1", seq, ORIGIN, NEAR, t_send=t) == 0.05
    lost = sum(m.deliver("antenna-1", "antenna-2", s, ORIGIN, NEAR, t_send=6.0) is None
               for s in range(2000))
    assert 0.85 < lost / 2000 < 0.95
    assert m.min_delay() == 0.05
    assert model(LinkParams(tc=0.3), degrades=[Degrade(0, 1, None, tc=0.1)]).min_delay() == 0.1


def test_gilbert_elliott_loss_rate_is_the_stationary_one() -> None:
    """p = 0.05, r = 0.2, loss 0.8 in the bad state: long-run rate p/(p+r) * 0.8 = 0.16; over
    40,000 messages the bursts make the rate's sd about 4x the Bernoulli one (bad spells of
    1/r = 5 messages): the bound 0.02 is > 5 sd.  And the losses come in bursts."""
    p, r, bad_loss = 0.05, 0.2, 0.8
    params = LinkParams(burst_p=p, burst_r=r, burst_loss=bad_loss)
    assert params.burst_rate() == pytest.approx(p / (p + r) * bad_loss)
    m = model(params, seed=11)
    n = 40_000
    lost = [m.deliver("antenna-1", "agent", s, ORIGIN, NEAR, t_send=0.0) is None for s in range(n)]
    assert abs(sum(lost) / n - params.burst_rate()) < 0.02
    # bursty: P(lost | previous lost) far above the mean rate
    after = [b for a, b in itertools.pairwise(lost) if a]
    assert sum(after) / len(after) > 0.5
    # a restarted sender (seqs from 1 << 48) does not walk the chain from 0
    assert m.deliver("antenna-1", "agent", (1 << 48) + 3, ORIGIN, NEAR, t_send=0.0) in (None, 0.0)


def test_reordering_inverts_seqs_and_never_shortens_a_delay() -> None:
    m = model(LinkParams(tc=0.1, reorder=0.3, reorder_delay=1.0))
    sends = [(s * 0.3, s) for s in range(400)]  # one message per control step
    arrivals = []
    for t, s in sends:
        d = m.deliver("antenna-1", "antenna-2", s, ORIGIN, NEAR, t_send=t)
        assert d is not None and 0.1 <= d <= 1.1
        arrivals.append((t + d, s))
    order = [s for _, s in sorted(arrivals)]
    inversions = sum(a > b for a, b in itertools.pairwise(order))
    assert inversions > 20
    assert m.params.worst_delay() == pytest.approx(1.1)


def test_duplication_draws_a_seeded_share() -> None:
    m = model(LinkParams(duplicate=0.25))
    share = sum(m.duplicated("base", "agent", s) for s in range(8000)) / 8000
    assert abs(share - 0.25) < 0.03
    assert not any(model().duplicated("base", "agent", s) for s in range(100))


@pytest.mark.parametrize(("kw", "says"), [
    ({"burst_p": 1.5}, "burst_p must be in [0, 1]"),
    ({"burst_r": 0.0}, "burst_r must be in (0, 1]"),
    ({"reorder_delay": -1.0}, "reorder_delay must be >= 0"),
    ({"duplicate": 1.0}, "duplicate must be in [0, 1)"),
])
def test_link_option_validation_names_the_field(kw: dict[str, float], says: str) -> None:
    with pytest.raises(ValueError, match=r"LinkParams\." + says.split()[0]) as err:
        LinkParams(**kw)  # type: ignore[arg-type]
    assert says in str(err.value)


# -- flags ------------------------------------------------------------------------------------
def test_parse_partition_and_degrade_and_their_spec_round_trip() -> None:
    p = parse_fault("partition", "base,antenna-1|*@30+10")
    assert p == Fault("partition", "", 30.0, 10.0, groups=(("base", "antenna-1"), ("*",)))
    d = parse_fault("degrade", "antenna-1-antenna-2,base>agent@20+5 tc=0.2 loss=0.3")
    assert d.links == ("antenna-1-antenna-2", "base>agent") and d.tc == 0.2 and d.loss == 0.3
    for f in (p, d):
        kind, _, text = f.spec()[2:].partition(" ")
        assert parse_fault(kind, text) == f  # type: ignore[arg-type]
    assert d.nodes(NAMES) == ("base", "antenna-1", "antenna-2", "agent")


@pytest.mark.parametrize(("kind", "text", "says"), [
    ("partition", "base,antenna-1@3+4", "at least two groups"),
    ("partition", "base|*,antenna-1@3+4", "'*' (every other node) must be a group"),
    ("partition", "base|antenna-1@3", "expected A,B,...|C,D,...@T+D"),
    ("partition", "base|antenna-1@3+0", "D must be > 0"),
    ("degrade", "*@3+4", "at least one of tc="),
    ("degrade", "*@3+4 speed=2", "KEY one of tc, jitter, loss"),
    ("degrade", "*@3+4 loss=1.5", "loss must be in [0, 1)"),
    ("degrade", "*@3+4 tc=x", "tc = 'x' is not a number"),
])
def test_bad_link_fault_text_names_the_option(kind: str, text: str, says: str) -> None:
    with pytest.raises(ValueError, match=f"--{kind} ") as err:
        parse_fault(kind, text)  # type: ignore[arg-type]
    assert says in str(err.value)


@pytest.mark.parametrize(("faults", "says"), [
    (["partition:base|mallory@3+4"], "'mallory' is not a node"),
    (["partition:base,antenna-1|antenna-1@3+4"], "antenna-1 in two groups"),
    (["partition:base|*@3+4", "partition:agent|*@5+4"], "one partition at a time"),
    (["degrade:antenna-1@3+4 tc=0.1", "degrade:antenna-1-antenna-2@6+4 loss=0.2"],
     "on the link antenna-1>antenna-2"),
    (["degrade:antenna-9-base@3+4 tc=0.1"], "link 'antenna-9-base'"),
    (["partition:base|*@95+10"], "T + D = 105 s is after the run's end"),
])
def test_impossible_link_faults_are_refused(faults: list[str], says: str) -> None:
    parsed = [parse_fault(k, t) for k, _, t in (f.partition(":") for f in faults)]  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=re.escape(says)):
        validate(parsed, NAMES, clock="virtual", duration=100.0)


def test_the_plan_refuses_what_lockstep_cannot_do_and_lowers_the_lookahead() -> None:
    sc = load_scenario("two-walls")
    with pytest.raises(OptionError, match="a partition drops messages"):
        plan_launch(sc, {"partition": ("base|*@3+4",)})
    with pytest.raises(OptionError, match="burst loss drops messages"):
        plan_launch(sc, {"burst_p": 0.1})
    with pytest.raises(OptionError, match=r"--nemesis .*--pause needs --clock realtime"):
        plan_launch(sc, {"nemesis": "kinds=pause,interval=10,target=one,seed=1"})
    with pytest.raises(OptionError, match="kinds=pause needs --clock realtime"):  # none drawn
        plan_launch(sc, {"nemesis": "kinds=pause,interval=100,target=one,seed=1"})
    ok = plan_launch(sc, {"partition": ("base|*@3+4",), "chain": "supervisor"})
    assert ok.faults[0].kind == "partition"
    plan = plan_launch(sc, {"clock": "virtual", "tc": 0.3,
                            "degrade": ("antenna-1-antenna-2@10+5 tc=0.05",)})
    assert plan.lookahead == pytest.approx(0.05)


# -- the schedule file ------------------------------------------------------------------------
def test_the_shipped_schedule_file_loads_and_equals_its_flags() -> None:
    sc = load_scenario("two-walls")
    names = [n.name for n in sc.nodes]
    path = ROOT / "deploy" / "faults" / "partition-and-kill.toml"
    got = load_fault_file(path, names, sc.duration)
    assert [f.spec() for f in got] == [
        "--partition base,antenna-1,antenna-2,antenna-3|*@30+10",
        "--degrade antenna-5-antenna-6@60+10 tc=0.2 loss=0.3",
        "--kill antenna-4@90"]
    flags = [parse_fault(k, t) for k, _, t in (f.spec()[2:].partition(" ") for f in got)]  # type: ignore[arg-type]
    assert flags == got
    plan = plan_launch(sc, {"clock": "virtual", "faults": str(path)})
    assert [f.spec() for f in plan.faults] == [f.spec() for f in got]


def test_a_bad_schedule_file_names_the_file_the_entry_and_the_field(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('''
[[faults]]
kind = "kill"
node = "antenna-4"
at = 10

[[faults]]
kind = "partition"
groups = [["base", "mallory"], ["*"]]
at = 20
duration = 5

[[faults]]
kind = "pause"
node = "antenna-2"
at = 500
duraton = 3
''')
    with pytest.raises(ScenarioError) as err:
        load_fault_file(path, NAMES, 100.0)
    text = str(err.value)
    assert str(path) in text
    assert "faults[1].groups" in text and "'mallory' is not a node" in text
    assert "faults[2].at" in text and "after the run's end" in text
    assert "faults[2].duraton" in text and "did you mean 'duration'" in text


def test_overlapping_file_entries_are_refused_naming_the_entry(tmp_path: Path) -> None:
    path = tmp_path / "overlap.toml"
    path.write_text('''
[[faults]]
kind = "partition"
groups = [["base"], ["*"]]
at = 20
duration = 10

[[faults]]
kind = "partition"
groups = [["agent"], ["*"]]
at = 25
duration = 10
''')
    sc = load_scenario("two-walls")
    with pytest.raises(OptionError, match=r"overlap.toml: faults\[1\]: .*one partition at a"):
        plan_launch(sc, {"clock": "virtual", "faults": str(path)})


def test_a_schedule_file_restarts_nodes_and_names_a_bad_restart(tmp_path: Path) -> None:
    path = tmp_path / "restart.toml"
    path.write_text('''
[[faults]]
kind = "kill"
node = "antenna-4"
at = 30

[[faults]]
kind = "restart"
node = "antenna-4"
at = 45
''')
    sc = load_scenario("two-walls")
    names = [n.name for n in sc.nodes]
    faults, restarts = load_schedule(path, names, 100.0)
    assert [f.spec() for f in faults] == ["--kill antenna-4@30"]
    assert restarts == [Restart("antenna-4", 45.0)] and "faults[1]" in restarts[0].origin
    plan = plan_launch(sc, {"clock": "realtime", "faults": str(path)})
    assert plan.restarts == (Restart("antenna-4", 45.0),)
    assert [f.spec() for f in plan.faults] == ["--kill antenna-4@30"]
    with pytest.raises(OptionError, match=r"restart.toml: faults\[1\]: --restart antenna-4@45: "
                       r"--restart needs --clock realtime"):
        plan_launch(sc, {"clock": "virtual", "faults": str(path)})
    bad = tmp_path / "bad-restart.toml"
    bad.write_text('''
[[faults]]
kind = "restart"
node = "antenna-9"
at = 45
duration = 3
''')
    with pytest.raises(ScenarioError) as err:
        load_schedule(bad, names, 100.0)
    text = str(err.value)
    assert "faults[0].node" in text and "'antenna-9' is not a node" in text
    assert "faults[0].duration" in text  # a restart has no duration


# -- the nemesis ------------------------------------------------------------------------------
def test_the_nemesis_is_reproducible_healed_in_turn_and_before_the_end() -> None:
    names = [n.name for n in load_scenario("two-walls").nodes]
    nem = parse_nemesis("kinds=kill+pause+partition,interval=15,target=one,seed=7")
    a, b = draw(nem, names, 120.0), draw(nem, names, 120.0)
    assert a == b and a
    assert draw(parse_nemesis("kinds=kill+pause+partition,interval=15,target=one,seed=8"),
                names, 120.0) != a
    validate(a, names, clock="virtual", duration=120.0)
    ends = [f.end for f in a]
    for f, g in itertools.pairwise(a):
        assert g.at >= f.end  # each healed before the next
    assert max(ends) <= 120.0 - 15.0
    assert all(f.node not in ("base", "agent") for f in a if f.kind != "partition")
    # the same schedule whatever the clock: lockstep with the supervisor takes kill+partition
    sc = load_scenario("two-walls")
    spec = "kinds=kill+partition,interval=15,target=minority,seed=3"
    lock = plan_launch(sc, {"duration": 120.0, "chain": "supervisor", "nemesis": spec})
    virt = plan_launch(sc, {"duration": 120.0, "clock": "virtual", "nemesis": spec})
    assert lock.faults == virt.faults and len(lock.faults) >= 3


def test_a_nemesis_restart_is_a_kill_healed_by_a_respawn() -> None:
    sc = load_scenario("two-walls")
    names = [n.name for n in sc.nodes]
    spec = "kinds=restart+pause,interval=12,target=one,seed=5"
    faults, restarts = draw_campaign(parse_nemesis(spec), names, 150.0)
    kills = [f for f in faults if f.kind == "kill"]
    assert kills and len(kills) == len(restarts)
    for k, r in zip(kills, restarts, strict=True):
        assert r.node == k.node and r.at > k.at  # down for a while, then back
        later = [f for f in faults if f.at > k.at]
        assert all(f.at >= r.at for f in later)  # healed before the next fault
    assert max(r.at for r in restarts) <= 150.0 - 12.0
    # the restarted antennas stay targets: with 7 antennas and no permanent kill, the draw
    # goes on to the end of the run
    assert len(kills) + len([f for f in faults if f.kind == "pause"]) >= 6
    assert draw_campaign(parse_nemesis(spec), names, 150.0) == (faults, restarts)
    plan = plan_launch(sc, {"clock": "realtime", "duration": 150.0, "nemesis": spec})
    assert plan.restarts == tuple(restarts)
    with pytest.raises(OptionError, match=r"--nemesis .*--restart needs --clock realtime"):
        plan_launch(sc, {"clock": "virtual", "duration": 150.0, "nemesis": spec})


@pytest.mark.parametrize(("text", "says"), [
    ("kinds=kill,interval=15,target=one", "seed missing"),
    ("kinds=kill+smash,interval=15,target=one,seed=1", "'smash' is not one of"),
    ("kinds=kill,interval=0,target=one,seed=1", "interval: expected a finite time > 0"),
    ("kinds=kill,interval=15,target=most,seed=1", "target: expected one of"),
    ("kinds=kill,interval=15,target=one,seed=1,every=3", "unknown key 'every'"),
])
def test_a_bad_nemesis_spec_names_the_key(text: str, says: str) -> None:
    with pytest.raises(ValueError, match="--nemesis") as err:
        parse_nemesis(text)
    assert says in str(err.value)


# -- in the runtime ---------------------------------------------------------------------------
def _events(run: Path, name: str) -> list[dict[str, Any]]:
    return list(read_node_log(run / "nodes" / f"{name}.mcap", []).events)


def test_a_partition_cutting_the_chain_breaks_the_bridge_inside_its_window_only(
        tmp_path: Path) -> None:
    """sim --clock virtual's driver, two-walls, the chain cut between antenna-3 and the rest
    for 10 s: the base logs the window at its exact times, sees the bridge (eq. 13 on the
    radio graph without the cut links) break at once and hold again after the heal."""
    sc = load_scenario("two-walls")
    opts = {"clock": "virtual", "duration": 24.0, "tc": 0.05,
            "partition": ("base,antenna-1,antenna-2,antenna-3|*@10+10",)}
    plan = plan_launch(sc, opts)
    with InMemorySwarm(plan.scenario, tmp_path, opts) as sw:
        sw.run_virtual()
    assert sw.errors == {}
    ev = [(e["t"], e["kind"]) for e in _events(tmp_path, "base")
          if e["kind"] in ("fault_injected", "fault_ended", "disconnected", "reconnected")]
    assert ev[0] == (10.0, "fault_injected")
    assert (20.0, "fault_ended") in ev
    down = [t for t, k in ev if k == "disconnected"]
    up = [t for t, k in ev if k == "reconnected"]
    assert down and 10.0 <= down[0] < 11.0
    assert len(down) == 1 or down[1] > 20.0  # broken through the window
    assert up and 20.0 <= up[0] < 21.0  # and back at the heal
    # the receivers' link model dropped the cut messages as "partitioned", in the window only
    rx = read_node_log(tmp_path / "nodes" / "antenna-4.mcap", ["rx"]).leaf("rx")
    cut = [r for r in rx if r["reason"] == "partitioned"]
    assert cut and all(10.0 <= r["t_send"] < 20.0 for r in cut)
    assert {r["src"] for r in cut} <= {"base", "antenna-1", "antenna-2", "antenna-3"}


def test_duplicates_are_dropped_by_the_receivers_filter_and_counted(tmp_path: Path) -> None:
    sc = load_scenario("two-walls")
    opts = {"clock": "virtual", "duration": 6.0, "tc": 0.05, "duplicate": 0.2,
            "chain": "supervisor"}
    with InMemorySwarm(sc, tmp_path, opts) as sw:
        sw.run_virtual()
    assert sw.errors == {}
    dups = [e for e in _events(tmp_path, "antenna-2") if e["kind"] == "malformed_message"
            and e["fields"]["reason"].startswith("duplicate seq")]
    rx = read_node_log(tmp_path / "nodes" / "antenna-2.mcap", ["rx"]).leaf("rx")
    poses = len(rx)
    assert 0.1 < len(dups) / poses < 0.3  # every pose once in rx, a fifth of them twice
    assert len({(r["src"], r["seq"]) for r in rx}) == poses  # never handed over twice
    from manet_mesh.analysis.timing import timing_report
    assert timing_report(tmp_path, warmup=0.0).to_dict()["duplicate_count"] > 0


def test_a_degrade_window_keeps_the_virtual_run_deterministic_below_the_lookahead(
        tmp_path: Path) -> None:
    """A degrade with a tc below the run's: the windows must be narrower (lookahead 0.02 s)
    and the run is the same with one key per window."""
    from manet_mesh.analysis.sameness import differences
    sc = load_scenario("two-walls")
    opts = {"clock": "virtual", "duration": 12.0, "tc": 0.3,
            "degrade": ("*@4+4 tc=0.02 loss=0.2",), "burst_p": 0.05, "reorder": 0.2}
    with InMemorySwarm(sc, tmp_path / "a", opts) as a:
        a.run_virtual()
    with InMemorySwarm(sc, tmp_path / "b", opts, lookahead=0.0) as b:
        b.run_virtual()
    assert a.errors == {} and b.errors == {}
    assert next(iter(a.procs.values())).link.min_delay() == pytest.approx(0.02)
    assert differences(tmp_path / "a", tmp_path / "b", limit=5) == []
    assert math.isfinite(a.procs["base"].link.min_delay())
