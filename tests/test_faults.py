"""Scheduled faults (`launch --kill/--pause`): parsing, refusal before start, the schedule."""

from __future__ import annotations

import re
import signal

import pytest

from manet_mesh.swarm.faults import Fault, FaultSchedule, parse_fault, validate

NAMES = ("base", "antenna-1", "antenna-2", "agent")


def test_parse_kill_and_pause() -> None:
    assert parse_fault("kill", "antenna-2@30") == Fault("kill", "antenna-2", 30.0)
    assert parse_fault("pause", "antenna-1@2.5+4") == Fault("pause", "antenna-1", 2.5, 4.0)
    assert parse_fault("pause", "antenna-1@2.5+4").spec() == "--pause antenna-1@2.5+4"


@pytest.mark.parametrize(("kind", "text", "says"), [
    ("kill", "antenna-2", "expected NAME@T"),
    ("kill", "@30", "expected NAME@T"),
    ("kill", "antenna-2@soon", "T = 'soon' is not a number"),
    ("kill", "antenna-2@-1", "T must be a finite time >= 0"),
    ("kill", "antenna-2@nan", "T must be a finite time >= 0"),
    ("kill", "antenna-2@3+4", "a kill has no duration"),
    ("pause", "antenna-2@3", "expected NAME@T+D"),
    ("pause", "antenna-2@3+0", "D must be > 0"),
    ("pause", "antenna-2@3+x", "D = 'x' is not a number"),
])
def test_bad_fault_text_names_the_option(kind: str, text: str, says: str) -> None:
    with pytest.raises(ValueError, match=re.escape(f"--{kind} '{text}'")) as err:
        parse_fault(kind, text)  # type: ignore[arg-type]
    assert says in str(err.value)


@pytest.mark.parametrize(("faults", "clock", "says"), [
    ([Fault("kill", "antenna-9", 3.0)], "realtime", "'antenna-9' is not a node"),
    ([Fault("kill", "antenna-1", 300.0)], "realtime", "after the run's end"),
    ([Fault("pause", "antenna-1", 3.0, 2.0)], "lockstep", "needs --clock realtime"),
    ([Fault("kill", "antenna-1", 3.0), Fault("kill", "antenna-1", 5.0)], "realtime",
     "already killed at 3 s"),
    ([Fault("pause", "antenna-1", 3.0, 5.0), Fault("kill", "antenna-1", 6.0)], "realtime",
     "killed at 6 s, before the pause ends"),
    ([Fault("pause", "antenna-1", 3.0, 5.0), Fault("pause", "antenna-1", 7.0, 1.0)], "realtime",
     "overlaps --pause antenna-1@3+5"),
])
def test_impossible_schedules_are_refused(faults: list[Fault], clock: str, says: str) -> None:
    with pytest.raises(ValueError, match=re.escape(says)):
        validate(faults, NAMES, clock=clock, duration=100.0)


def test_a_possible_schedule_is_accepted() -> None:
    validate([Fault("pause", "antenna-1", 3.0, 5.0), Fault("pause", "antenna-1", 8.0, 1.0),
              Fault("kill", "antenna-1", 9.5), Fault("kill", "base", 50.0)], NAMES,
             clock="realtime", duration=100.0)
    validate([Fault("kill", "antenna-2", 1.0)], NAMES, clock="lockstep", duration=100.0)


def test_the_schedule_gives_each_action_once_in_time_order() -> None:
    s = FaultSchedule([Fault("kill", "antenna-2", 10.0), Fault("pause", "antenna-1", 2.0, 3.0)])
    assert s.pending == 3 and s.due(1.9) == []
    got = s.due(2.0)
    assert [(a.node, a.signal, a.kind) for a in got] == [
        ("antenna-1", signal.SIGSTOP, "fault_injected")]
    assert got[0].detail == "SIGSTOP for 3 s (--pause antenna-1@2+3)"
    assert s.due(2.5) == []
    assert [(a.node, a.signal) for a in s.due(20.0)] == [
        ("antenna-1", signal.SIGCONT), ("antenna-2", signal.SIGKILL)]
    assert s.pending == 0 and s.due(30.0) == []


def test_what_the_run_never_reached_is_left_over() -> None:
    s = FaultSchedule([Fault("pause", "antenna-1", 2.0, 3.0), Fault("kill", "antenna-2", 9.0)])
    s.due(4.0)
    assert [(t, a.node, a.signal) for t, a in s.left_over()] == [
        (5.0, "antenna-1", signal.SIGCONT), (9.0, "antenna-2", signal.SIGKILL)]
