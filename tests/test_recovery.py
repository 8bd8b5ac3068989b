"""Fault windows, recovery metrics and check inside/outside windows (analysis/recovery.py).

Synthetic logs with known answers (written with RunLogWriter: a line of 3 antennas 12 m
apart, r_max 24 m), then one real in-process virtual-time run with a kill.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from manet_mesh.analysis.check import check_run
from manet_mesh.analysis.recovery import (
    LEASE_S,
    ROUND_PERIOD_S,
    fault_timeline,
    grace_s,
    recovery,
    recovery_report,
)
from manet_mesh.runlog import RunLogWriter, read_run
from manet_mesh.runlog.reader import RunData

T = 0.3  # [s]
NAMES = ["base", "antenna-1", "antenna-2", "antenna-3", "agent"]
KINDS = ["base", "antenna", "antenna", "antenna", "agent"]
ALL = ["antenna-1", "antenna-2", "antenna-3"]
WITHOUT_2 = ["antenna-1", "antenna-3"]
GRACE = LEASE_S + ROUND_PERIOD_S + 2.0  # no run.json: T_c = 0, the round timeout's floor


def scenario() -> dict[str, Any]:
    return {
        "name": "recovery", "seed": 1, "T": T,
        "nodes": [{"name": n, "kind": k, "r_max": 24.0, "d_max": 16.0, "d_min": 6.0,
                   "v_max": {"base": 0.0, "antenna": 1.5, "agent": 1.0}[k]}
                  for n, k in zip(NAMES, KINDS, strict=True)],
        "obstacles": [],
        "agent": {"kind": "robot", "goals": [], "clearance": 10.0, "goal_tolerance": 1.0},
    }


def positions(steps: int) -> np.ndarray:
    pos = np.zeros((steps, 5, 2))
    pos[:, 1:4, 0] = [12.0, 24.0, 36.0]
    pos[:, 4, 0] = 44.0
    return pos


Event = tuple[float, str, str, dict[str, Any]]  # t, node, kind, fields


def write(out: Path, pos: np.ndarray, events: list[Event] | None = None,
          chains: list[tuple[float, list[str], str | None]] | None = None,
          options: dict[str, Any] | None = None) -> RunData:
    chains = chains if chains is not None else [(0.0, ALL, "antenna-3")]
    with RunLogWriter(out) as w:
        w.scenario(scenario())
        pending = sorted(events or [], key=lambda e: e[0])
        links = list(chains)
        for k in range(pos.shape[0]):
            t = k * T
            while links and links[0][0] <= t + 1e-9:
                ct, order, link = links.pop(0)
                w.chain(ct, len(chains) - len(links) - 1, order, link)
            while pending and pending[0][0] <= t + 1e-9:
                et, node, kind, fields = pending.pop(0)
                w.event(et, node, kind, "", **fields)
            for i, (name, kind) in enumerate(zip(NAMES, KINDS, strict=True)):
                if np.isfinite(pos[k, i]).all():
                    w.state(t, k, name, kind, (pos[k, i, 0], pos[k, i, 1]), (0.0, 0.0))
    if options is not None:
        (out / "run.json").write_text(json.dumps({"options": options}))
    return read_run(out)


def kill(at: float, node: str = "antenna-2") -> Event:
    return (at, node, "fault_injected", {"fault": f"--kill {node}@{at:g}", "signal": "SIGKILL"})


def lost(at: float, observer: str, peer: str = "antenna-2") -> Event:
    return (at, observer, "peer_lost", {"peer": peer, "incarnation": "1"})


def test_a_kill_detected_re_elected_and_its_bridge_outage(tmp_path: Path) -> None:
    pos = positions(40)
    pos[10:, 2] = np.nan  # antenna-2 killed at step 10 (t = 3 s): no more states
    pos[10:20, 3, 0] = 37.0  # antenna-3 a metre too far from antenna-1: bridge broken
    run = write(tmp_path, pos, [kill(3.0), lost(3.3, "base"), lost(3.6, "antenna-1"),
                                (3.0, "antenna-2", "node_lost", {"exit_status": -9})],
                chains=[(0.0, ALL, "antenna-3"), (4.5, WITHOUT_2, "antenna-3")])
    [w] = fault_timeline(run).windows
    assert (w.kind, w.targets, w.start, w.end, w.ended) == ("kill", ("antenna-2",), 3.0,
                                                             pytest.approx(39 * T), False)
    [r] = recovery(run)
    assert r["detect_s"] == pytest.approx(0.3) and r["detected_by"] == "base peer_lost"
    assert r["recover_s"] == pytest.approx(1.5) and r["recover_epoch"] == 1
    assert r["rejoin_s"] is None  # never restarted
    assert r["bridge_down_s"] == pytest.approx(10 * T)  # steps 10..19
    assert r["bridge_back_s"] == pytest.approx(20 * T - 3.0)
    summary = recovery_report(run)["summary"]
    assert summary["faults"] == 1 and summary["faults_detected"] == 1
    assert summary["detect_s_median"] == pytest.approx(0.3)
    assert summary["recover_s_max"] == pytest.approx(1.5)
    assert summary["bridge_down_s"] == pytest.approx(3.0)
    assert summary["bridge_down_inside_s"] == pytest.approx(3.0)
    assert summary["bridge_down_outside_s"] == 0.0
    # check: the break is inside the window, so not a failure, and said so
    report = check_run(run)
    bridge = report.get("bridge (eq. 13)")
    assert bridge.passed, bridge.detail
    assert bridge.detail.startswith("outside fault windows: held at all 10 samples")
    assert "inside (kill antenna-2 @3 s): broken 3.0 s (10 samples)" in bridge.detail
    info = report.get("bridge (eq. 13), inside fault windows")
    assert info.informational and not info.passed
    assert report.recovery["faults"][0]["recover_s"] == pytest.approx(1.5)
    assert "fault kill antenna-2 @3 s: detected 0.3 s (base peer_lost)" in report.format()
    json.dumps(report.to_dict())  # check.json


def test_a_loss_stamped_one_step_before_the_kill_detects_it(tmp_path: Path) -> None:
    """Lockstep: the base logs the loss at its latest step, one T before the kill's step."""
    events = [kill(3.0), lost(3.0 - T, "base"), lost(1.0, "antenna-1"), lost(3.6, "agent")]
    [r] = recovery(write(tmp_path, positions(20), events))
    assert r["detect_s"] == 0.0 and r["detected_by"] == "base peer_lost"
    [r] = recovery(write(tmp_path / "late", positions(20), [kill(3.0), lost(1.0, "base")]))
    assert r["detect_s"] is None  # a loss long before the fault is not its detection


def test_labels_say_what_the_fault_text_says(tmp_path: Path) -> None:
    spec = "--partition base,antenna-1|*@3+3"
    run = write(tmp_path, positions(30), [
        (3.0, "base", "fault_injected", {"fault": spec, "signal": "none"}),
        (6.0, "base", "fault_ended", {"fault": spec, "signal": "none"}), kill(7.5, "antenna-3")])
    assert [w.label() for w in fault_timeline(run).windows] == [
        "partition base,antenna-1|* @3-6 s", "kill antenna-3 @7.5 s"]


def test_a_pause_is_detected_after_the_lease_and_rejoins_after_its_end(tmp_path: Path) -> None:
    spec = "--pause antenna-2@3+3"
    events = [(3.0, "antenna-2", "fault_injected", {"fault": spec, "signal": "SIGSTOP"}),
              lost(5.0, "antenna-1"),
              (5.0, "base", "round_aborted", {"epoch": 1, "reason": "member lost antenna-2"}),
              (6.0, "antenna-2", "fault_ended", {"fault": spec, "signal": "SIGCONT"})]
    run = write(tmp_path, positions(40), events,
                chains=[(0.0, ALL, "antenna-3"), (5.4, WITHOUT_2, "antenna-3"),
                        (7.2, ALL, "antenna-3")])
    [r] = recovery(run)
    assert (r["kind"], r["start_s"], r["end_s"], r["ended"]) == ("pause", 3.0, 6.0, True)
    assert r["detect_s"] == pytest.approx(2.0)
    assert r["recover_s"] == pytest.approx(2.4) and r["recover_epoch"] == 1
    assert r["rejoin_s"] == pytest.approx(1.2) and r["rejoin_epoch"] == 2
    assert r["bridge_down_s"] == 0.0 and r["bridge_back_s"] == 0.0
    assert r["judged_from_s"] == pytest.approx(6.0 + GRACE)


def test_a_new_fault_kind_works_from_its_two_events(tmp_path: Path) -> None:
    """A partition (a kind this version does not inject): window from fault_injected to
    fault_ended, detected by an aborted round, recovered when the chain in force holds the
    bridge again after its end."""
    spec = "--partition base,antenna-1|*@3+3"
    pos = positions(40)
    pos[12:22, 4, 0] = 61.0  # the agent 25 m from antenna-3 from t = 3.6 s to 6.3 s
    events = [(3.0, "base", "fault_injected", {"fault": spec, "signal": "none"}),
              (4.2, "base", "round_aborted", {"reason": "hop abandoned"}),
              (6.0, "base", "fault_ended", {"fault": spec, "signal": "none"})]
    run = write(tmp_path, pos, events)
    [w] = fault_timeline(run).windows
    assert w.kind == "partition" and set(w.targets) == set(NAMES) and not w.removes
    [r] = recovery(run)
    assert r["detect_s"] == pytest.approx(1.2) and r["detected_by"] == "base round_aborted"
    assert r["recover_s"] == pytest.approx(22 * T - 3.0)  # first holding sample after 6 s
    assert r["recover_rule"] == "chain in force holds the bridge after the end"
    assert r["bridge_down_s"] == pytest.approx(10 * T)
    assert r["bridge_back_s"] == pytest.approx(22 * T - 3.0)


def test_a_restart_ends_the_kill_and_the_node_rejoins(tmp_path: Path) -> None:
    pos = positions(40)
    pos[10:20, 2] = np.nan
    events = [kill(3.0), lost(3.0, "base"),
              (6.0, "antenna-2", "fault_injected",
               {"fault": "--restart antenna-2@6", "signal": "spawn"})]
    run = write(tmp_path, pos, events,
                chains=[(0.0, ALL, "antenna-3"), (4.5, WITHOUT_2, "antenna-3"),
                        (8.1, ALL, "antenna-3")])
    killed, restart = recovery(run)
    assert (killed["end_s"], killed["ended"]) == (6.0, True)
    assert killed["healed_by"] == "--restart antenna-2@6"
    assert killed["recover_s"] == pytest.approx(1.5)
    assert killed["rejoin_s"] == pytest.approx(2.1) and killed["rejoin_epoch"] == 2
    assert restart["kind"] == "restart" and restart["start_s"] == restart["end_s"] == 6.0


def test_launch_restart_events_end_the_kill(tmp_path: Path) -> None:
    """`launch --restart` of a killed node logs a fault_ended naming the kill (signal
    respawn) and a node_restarted; either alone ends the kill's window."""
    pos = positions(40)
    pos[10:20, 2] = np.nan
    chains = [(0.0, ALL, "antenna-3"), (4.5, WITHOUT_2, "antenna-3"), (8.1, ALL, "antenna-3")]
    restarted = (6.0, "antenna-2", "node_restarted",
                 {"fault": "--restart antenna-2@6", "restart": 1, "pid": 4242})
    ended = (6.0, "antenna-2", "fault_ended",
             {"fault": "--kill antenna-2@3", "signal": "respawn", "sent": True})
    for name, extra in (("both", [ended, restarted]), ("restarted", [restarted])):
        run = write(tmp_path / name, pos, [kill(3.0), lost(3.0, "base"), *extra], chains=chains)
        [r] = recovery(run)
        assert (r["kind"], r["end_s"], r["ended"]) == ("kill", 6.0, True), name
        assert r["rejoin_s"] == pytest.approx(2.1), name


def test_a_link_fault_names_its_nodes(tmp_path: Path) -> None:
    from manet_mesh.events import SPECS, EventKind

    if SPECS[EventKind.FAULT_INJECTED].field_spec("nodes") is None:
        pytest.skip("this version's fault_injected has no `nodes` field")
    spec = "--degrade antenna-1,antenna-2@3+2 loss=0.5"
    nodes = {"fault": spec, "nodes": ["antenna-1", "antenna-2"]}
    run = write(tmp_path, positions(30), [(3.0, "base", "fault_injected", nodes),
                                          (5.0, "base", "fault_ended", nodes)])
    [w] = fault_timeline(run).windows
    assert (w.kind, w.targets, w.end, w.removes) == ("degrade", ("antenna-1", "antenna-2"),
                                                     5.0, False)


def test_losses_faults_not_sent_and_faults_only_in_run_json(tmp_path: Path) -> None:
    pos = positions(40)
    pos[13:, 3] = np.nan
    events = [(3.9, "antenna-3", "node_lost", {"exit_status": -9}),  # by hand: no fault
              (2.0, "antenna-1", "fault_injected",
               {"fault": "--kill antenna-1@2", "signal": "SIGKILL", "sent": False}),
              (8.0, "antenna-1", "fault_not_injected",
               {"fault": "--kill antenna-1@8", "signal": "SIGKILL"})]
    run = write(tmp_path, pos, events, options={"clock": "virtual", "tc": 0.1, "jitter": 0.0,
                                                "pause": ["antenna-2@6+1.5"], "kill": []})
    tl = fault_timeline(run)
    assert tl.not_injected == 2
    assert tl.grace_s == pytest.approx(LEASE_S + ROUND_PERIOD_S + 3.0 * 10 * 0.1)
    assert grace_s(run) == tl.grace_s
    # the lease is wall time: x speed in real time, in sim time
    assert grace_s(run, {"clock": "realtime", "speed": 4.0}) == pytest.approx(
        4 * LEASE_S + ROUND_PERIOD_S + 2.0)
    assert grace_s(run, {"clock": "lockstep", "speed": 4.0}) == pytest.approx(
        LEASE_S + 0.3 + 2.0)
    lost_w, pause_w = tl.windows
    assert (lost_w.kind, lost_w.scheduled, lost_w.start) == ("lost", False, 3.9)
    assert (pause_w.kind, pause_w.source, pause_w.start, pause_w.end) == (
        "pause", "run.json", 6.0, 7.5)
    assert recovery_report(run)["summary"]["faults_not_injected"] == 2


def test_check_fails_a_break_after_the_grace_and_not_one_inside_it(tmp_path: Path) -> None:
    spec = "--pause antenna-2@3+1"
    events = [(3.0, "antenna-2", "fault_injected", {"fault": spec, "signal": "SIGSTOP"}),
              (4.0, "antenna-2", "fault_ended", {"fault": spec, "signal": "SIGCONT"})]

    def with_break(k0: int, out: Path) -> Any:
        pos = positions(60)
        pos[k0:k0 + 3, 4, 0] = 61.0  # the agent out of range for 3 samples
        return check_run(write(out, pos, events)).get("bridge (eq. 13)")

    first_judged = int(np.ceil((4.0 + GRACE) / T + 1e-9))
    inside = with_break(first_judged - 3, tmp_path / "inside")
    assert inside.passed, inside.detail
    after = with_break(first_judged, tmp_path / "after")
    assert not after.passed
    assert after.detail.startswith("outside fault windows: broken at 3 of")
    assert after.t_worst == pytest.approx(first_judged * T)


def test_without_faults_check_and_recovery_are_as_before(tmp_path: Path) -> None:
    run = write(tmp_path, positions(30))
    report = check_run(run)
    assert report.get("bridge (eq. 13)").detail == "held at all 30 samples"
    assert not [c for c in report.checks if "inside fault windows" in c.name]
    assert report.recovery["faults"] == []
    summary = report.recovery["summary"]
    assert summary["faults"] == 0 and summary["detect_s_median"] is None
    assert summary["bridge_down_s"] == 0.0 and summary["fault_time_s"] == 0.0


# -- a real run -------------------------------------------------------------------------------
def test_a_virtual_kill_of_antenna_4_has_finite_detect_and_recover(tmp_path: Path) -> None:
    from manet_mesh.runlog.merge import merge_run
    from manet_mesh.runner import post_process
    from manet_mesh.scenario import load_scenario
    from manet_mesh.swarm.inmemory import InMemorySwarm

    sc = load_scenario("two-walls")
    with InMemorySwarm(sc, tmp_path, {"clock": "virtual", "chain": "election", "tc": 0.1,
                                      "duration": 36.0, "kill": ("antenna-4@30",)}) as sw:
        sw.run_virtual()
    assert sw.errors == {}
    merge_run(tmp_path, extra_events=sw.lost_events())
    summary = post_process(tmp_path, plots=False)
    [row] = summary["fault_recovery"]
    assert row["fault"] == "--kill antenna-4@30" and row["start_s"] == 30.0
    assert row["detect_s"] == 0.0  # the others hear of a virtual kill at its own key
    assert 0.0 < row["recover_s"] < 5.0 and row["recover_rule"].startswith("first chain")
    check = json.loads((tmp_path / "check.json").read_text())
    assert check["recovery"]["summary"]["recover_s_median"] == row["recover_s"]
    assert set(check["outcomes"]) == {"success", "goal_time_s", "bridge_fraction",
                                      "min_body_distance_m", "epochs", "slack_wait_s"}

