"""The wake ledger (swarm/wakes.py) attributes a node loop's CPU to what woke it: driven
here on a fake CPU clock through a fake node's inbox and step methods."""

from __future__ import annotations

import json
import queue
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from manet_mesh.swarm.bus import Inbound
from manet_mesh.swarm.wakes import PARTS, WAKES_ENV, WakeLedger, from_env


class FakeCpu:
    def __init__(self) -> None:
        self.ns = 0

    def __call__(self) -> int:
        return self.ns


def fake_node(cpu: FakeCpu) -> Any:
    def burn(ns: int) -> Any:
        def method(*args: Any) -> None:
            cpu.ns += ns
        return method

    proc = SimpleNamespace(tr=SimpleNamespace(inbox=queue.Queue()),
                           log=SimpleNamespace(maybe_flush=burn(7)))
    for name in PARTS:
        setattr(proc, name, burn(100 if name == "control" else 10))
    return proc


def test_each_wake_is_charged_to_its_cause_and_the_step_to_its_parts(tmp_path: Path) -> None:
    cpu = FakeCpu()
    proc = fake_node(cpu)
    ledger = WakeLedger(clock=cpu).install(proc)
    inbox = proc.tr.inbox
    with pytest.raises(queue.Empty):  # the wait times out: the step is due
        inbox.get(timeout=0)
    cpu.ns += 5  # the loop's own work of that wake
    proc.election_tick(0.0)
    proc.control(0, 0.0, False)
    proc.log.maybe_flush(0.0)
    proc.publish_pose(None)
    inbox.put(Inbound("elect", "k", b""))
    assert inbox.get(timeout=1).kind == "elect"  # ends the step's wake, starts another
    cpu.ns += 30
    inbox.put(Inbound("msg", "k", b""))
    inbox.get_nowait()  # a drain, within the same wake: not a wake
    with pytest.raises(queue.Empty):  # a timer: no step follows
        inbox.get(timeout=0)
    cpu.ns += 3
    ledger.write(tmp_path / "antenna-1.json")
    data = json.loads((tmp_path / "antenna-1.json").read_text())
    assert data["wakes"] == {"step": [1, 5 + 10 + 100 + 7 + 10], "elect": [1, 30],
                             "timeout": [1, 3]}
    assert data["parts"] == {"election_tick": [1, 10], "control": [1, 100],
                             "maybe_flush": [1, 7], "publish_pose": [1, 10]}


def test_off_unless_the_environment_names_a_directory(monkeypatch: pytest.MonkeyPatch,
                                                      tmp_path: Path) -> None:
    monkeypatch.delenv(WAKES_ENV, raising=False)
    assert from_env("antenna-1") is None
    monkeypatch.setenv(WAKES_ENV, str(tmp_path))
    found = from_env("antenna-1")
    assert found is not None and found[1] == tmp_path / "antenna-1.json"
