"""The real-time step: when each node steps (clocks.step_phase) and what its step sends when
(RealtimeStepper.step: the pose of t is taken first and sent last)."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.clocks import RealtimeStepper, step_phase
from manet_mesh.swarm.options import resolve

names_st = st.lists(st.text("abcdefghij-0123456789", min_size=1, max_size=12), min_size=1,
                    max_size=120, unique=True)


@settings(max_examples=200, deadline=None)
@given(names=names_st, T=st.floats(0.01, 5.0), data=st.data())
def test_phases_are_n_even_slots_whatever_the_order_of_the_names(names: list[str], T: float,
                                                                  data: Any) -> None:
    shuffled = data.draw(st.permutations(names))
    phases = [step_phase(n, T, names) for n in names]
    assert phases == [step_phase(n, T, shuffled) for n in names]  # every node agrees
    assert all(0.0 <= p < T for p in phases)
    slots = sorted(round(p / T * len(names)) for p in phases)
    assert slots == list(range(len(names)))  # distinct, T/N apart
    assert all(math.isclose(p, round(p / T * len(names)) * T / len(names)) for p in phases)


def test_chain_neighbours_are_not_in_phase_order() -> None:
    """Phases by index would make every antenna's base-side neighbour step just before it;
    the hash order does not (a scenario's line of 50)."""
    names = ["base", *(f"antenna-{i}" for i in range(1, 49)), "agent"]
    phases = [step_phase(n, 0.3, names) for n in names]
    before = sum(phases[i] < phases[i + 1] for i in range(len(names) - 1))
    assert 10 < before < len(names) - 11


def test_a_name_outside_the_run_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="'antenna-9' is not one of the run's nodes"):
        step_phase("antenna-9", 0.3, ["base", "antenna-1", "agent"])


class _Proc:
    """What RealtimeStepper.step calls, recorded in order."""

    def __init__(self) -> None:
        sc = load_scenario("two-walls")
        self.calls: list[tuple[str, Any]] = []
        self.cfg = SimpleNamespace(name="antenna-2", scenario=sc, t0_wall=100.0, restart=0)
        self.opts = resolve({"clock": "realtime"})
        self.duration = 10.0
        self.is_base = False
        self.latest: dict[str, Any] = {}
        self.node = SimpleNamespace(done_at=None, pos=(1.0, 2.0))
        self.now = 100.0
        self.wall = SimpleNamespace(time=lambda: self.now, monotonic=lambda: self.now)
        self.log = SimpleNamespace(maybe_flush=lambda now: self.calls.append(("flush", None)))

    def begin_step(self, t: float) -> None:
        self.calls.append(("begin", t))

    def release(self, t: float) -> None:
        self.calls.append(("release", t))

    def pose_of(self, step: int, t: float) -> Any:
        pose = ("pose", step, t, self.node.pos)
        self.calls.append(("pose_of", pose))
        return pose

    def publish_pose(self, pose: Any) -> None:
        self.calls.append(("publish", pose))

    def election_tick(self, t: float) -> None:
        self.calls.append(("election", t))

    def control(self, step: int, t: float, missed: bool) -> None:
        self.node.pos = (9.0, 9.0)  # the controller moves the node
        self.calls.append(("control", step))


def test_the_pose_of_t_is_taken_before_the_control_and_sent_after_everything() -> None:
    proc = _Proc()
    stepper = RealtimeStepper(proc)  # type: ignore[arg-type]
    proc.now = stepper.next_wake()
    assert stepper.step()
    kinds = [k for k, _ in proc.calls]
    assert kinds == ["begin", "release", "pose_of", "election", "control", "flush", "publish"]
    sent = proc.calls[-1][1]
    assert sent == proc.calls[2][1] and sent[3] == (1.0, 2.0)  # the state at t, not after
