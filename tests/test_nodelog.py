"""Per-node logs: round trip, the v1 codec and schemas, flushing, and loss on SIGKILL."""

from __future__ import annotations

import json
import math
import mmap
import os
import selectors
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from manet_mesh.runlog import RunLogWriter, read_run, run_file
from manet_mesh.runlog.nodelog import NodeLogWriter, _rx_json, node_log_path, read_node_log
from manet_mesh.runlog.schemas import validate
from manet_mesh.runlog.writer import encode


def scenario() -> dict[str, Any]:
    def node(name: str, kind: str, v_max: float) -> dict[str, Any]:
        return {"name": name, "kind": kind, "r_max": 24.0, "d_max": 16.0, "d_min": 6.0,
                "v_max": v_max}

    return {
        "name": "trio", "seed": 3, "T": 0.3,
        "nodes": [node("base", "base", 0.0), node("antenna-1", "antenna", 1.5),
                  node("agent", "agent", 1.0)],
        "obstacles": [],
        "agent": {"kind": "robot", "goals": [{"pos": [26.0, 0.0], "kind": "goal"}],
                  "clearance": 10.0, "goal_tolerance": 1.0},
    }


def write_all_topics(path: Path) -> NodeLogWriter:
    with NodeLogWriter(path, name="antenna-1", run_id="r1", incarnation="a1b2",
                       clock="lockstep") as w:
        w.scenario(scenario())
        for k in range(5):
            t = k * 0.3
            w.state(t, k, "antenna-1", "antenna", (12.0 + k, 0.5), (1.0, 0.0), ["keep-prev"])
            w.tx(t, "pose", k, 120)
            w.rx(t, "base", "pose", k, t - 0.01, True, "in range", 0.004)
            w.rx(t, "agent", "pose", k, t - 0.02, False, "out of range", None)
            w.used(t, k, {"base": 0.01, "agent": 0.31}, ["avoid", "keep-prev"], 412.5, k == 3)
            w.maybe_flush(float(k))
        w.chain(0.6, 2, ["antenna-1"], "antenna-1")
        w.event(0.9, "antenna-1", "malformed_message", "from ?: bad msgpack", reason="bad msgpack")
    return w


def test_round_trip_and_embedded_schemas(tmp_path: Path) -> None:
    before = time.time_ns()
    w = write_all_topics(tmp_path)
    assert w.path == tmp_path / "nodes" / "antenna-1.mcap" == node_log_path(tmp_path, "antenna-1")
    log = read_node_log(w.path)
    assert not log.truncated and log.name == "antenna-1" and log.scenario == scenario()
    assert log.metadata == {"name": "antenna-1", "run_id": "r1", "incarnation": "a1b2",
                            "clock": "lockstep", "node_log_version": "1"}
    assert [r["pos"] for r in log.leaf("state")] == [[12.0 + k, 0.5] for k in range(5)]
    tx, rx = log.leaf("tx")[2], log.leaf("rx")[1]
    assert tx.pop("wall") > 1e9 and rx.pop("wall") > 1e9  # wall clock stamps [s]
    assert tx == {"t": 0.6, "type": "pose", "seq": 2, "bytes": 120}
    assert rx == {"t": 0.0, "src": "agent", "type": "pose", "seq": 0,
                  "t_send": -0.02, "delivered": False, "reason": "out of range", "delay": None,
                  "arrived": None}
    used = log.leaf("used")[3]
    assert used["neighbours"] == [{"name": "base", "age": 0.01}, {"name": "agent", "age": 0.31}]
    assert used["deadline_missed"] is True and used["compute_us"] == 412.5
    assert log.leaf("chain") == [{"t": 0.6, "epoch": 2, "order": ["antenna-1"],
                                  "agent_link": "antenna-1"}]
    assert log.events == [{"t": 0.9, "node": "antenna-1", "kind": "malformed_message",
                           "detail": "from ?: bad msgpack", "fields": {"reason": "bad msgpack"}}]
    assert log.messages == w.records == 1 + 5 * 5 + 2
    with w.path.open("rb") as f:
        reader = make_reader(f)
        count = 0
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            record = json.loads(message.data)
            validate(record, json.loads(schema.data), channel.topic)
            assert message.log_time == round(record.get("t", 0.0) * 1e9)  # sim time
            assert before <= message.publish_time <= time.time_ns()  # wall time
            count += 1
        assert count == log.messages
    # The node log is also a one-node run log v1.
    run = read_run(w.path)
    assert run.names == ("base", "antenna-1", "agent") and run.pos.shape == (5, 3, 2)
    assert np.isnan(run.pos[:, 0]).all() and run.pos[4, 1].tolist() == [16.0, 0.5]


def test_state_record_is_the_run_log_record(tmp_path: Path) -> None:
    args = (0.6, 2, "agent", "agent", (1.25, -3.0), (0.5, 0.0), ["reach-goal"])
    with RunLogWriter(tmp_path / "run") as rw:
        rw.scenario(scenario())
        rw.state(*args)
    with NodeLogWriter(tmp_path / "agent.mcap", name="agent", run_id="r", incarnation=0,
                       clock="realtime") as nw:
        nw.scenario(scenario())
        nw.state(*args)

    def state_bytes(path: Path) -> list[bytes]:
        with path.open("rb") as f:
            msgs = make_reader(f).iter_messages(topics=["/nodes/agent/state"])
            return [m.data for _, _, m in msgs]

    assert state_bytes(run_file(tmp_path / "run")) == state_bytes(tmp_path / "agent.mcap")


def test_bad_records_raise_naming_the_topic(tmp_path: Path) -> None:
    with NodeLogWriter(tmp_path, name="agent", run_id="r", incarnation=0, clock="x") as w:
        with NodeLogWriter(tmp_path / "x.mcap", name="antenna-9", run_id="r", incarnation=0,
                           clock="x") as other, pytest.raises(ValueError, match="not a node of"):
            other.scenario(scenario())
        w.scenario(scenario())
        with pytest.raises(ValueError, match="state of 'base' in the log of 'agent'"):
            w.state(0.0, 0, "base", "base", (0.0, 0.0), (0.0, 0.0))
        with pytest.raises(ValueError, match="kind 'antenna', but agent is 'agent'"):
            w.state(0.0, 0, "agent", "antenna", (0.0, 0.0), (0.0, 0.0))
        with pytest.raises(ValueError, match="/nodes/agent/rx"):
            w.rx(0.0, "base", "pose", 1, 0.0, True, "in range", math.nan)
        with pytest.raises(ValueError, match="/nodes/agent/used"):
            w.used(-1.0, 0, {}, [], 1.0, False)
        with pytest.raises(ValueError, match="node log /events: event malformed_message: requ"):
            w.event(0.0, "agent", "malformed_message", "no reason")
        with pytest.raises(ValueError, match="node log /events: event kind 'peer_gone'"):
            w.event(0.0, "agent", "peer_gone", peer="base")
        with pytest.raises(ValueError, match="scenario\\(\\) called twice"):
            w.scenario(scenario())
    with pytest.raises(ValueError, match="already closed"):
        w.tx(1.0, "pose", 1, 10)
    assert read_node_log(w.path).messages == 1  # nothing half-written by the failed calls


def test_maybe_flush_bounds_the_unflushed_time(tmp_path: Path) -> None:
    """Steps of 0.3 s and a 1 s period: flushed every 3 steps (0.9 s), never after 1.2 s."""
    live = tmp_path / "n.mcap"
    with NodeLogWriter(live, name="base", run_id="r", incarnation=0, clock="realtime") as w:
        w.scenario(scenario())
        flushes = []
        for k in range(20):
            w.state(k * 0.3, k, "base", "base", (0.0, 0.0), (0.0, 0.0))
            if w.maybe_flush(100.0 + k * 0.3):
                flushes.append(k)
                on_disk = tmp_path / f"at{k}.mcap"
                on_disk.write_bytes(live.read_bytes())  # what a SIGKILL now would leave
                log = read_node_log(on_disk)
                assert log.truncated and len(log.leaf("state")) == k + 1 == w.flushed - 1
        assert flushes[0] == 0 and np.diff(flushes).max() * 0.3 <= 1.0 + 1e-9
        assert not w.maybe_flush(100.0 + 19 * 0.3 + 0.1)  # not due yet
    assert read_node_log(live).messages == 21


CHILD = r"""
import json, mmap, struct, sys, time
from manet_mesh.runlog.nodelog import NodeLogWriter
path, counter, scenario = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
pause = float(sys.argv[4])
with open(counter, "r+b") as f:
    mm = mmap.mmap(f.fileno(), 16)
w = NodeLogWriter(path, name="antenna-1", run_id="kill", incarnation=0, clock="realtime")
w.scenario(scenario)
end = time.monotonic() + 60.0  # the test kills it long before
k = 0
while time.monotonic() < end:
    t = k * 0.001
    w.state(t, k, "antenna-1", "antenna", (12.0, 0.001 * k), (0.0, 1.0), ["keep-prev"])
    w.rx(t, "base", "pose", k, t, True, "in range", 0.0004)
    struct.pack_into("<qq", mm, 0, w.records, time.time_ns())
    if w.maybe_flush(time.monotonic()):
        print("flushed", w.flushed, time.time_ns(), flush=True)
    k += 1
    time.sleep(pause)  # pacing of the writer, like a node's step
"""


@pytest.mark.slow  # starts a writer process and SIGKILLs it
@pytest.mark.parametrize(("phase", "pause"), [(0.0, 0.0005), (0.9, 0.0005), (0.9, 0.02)])
def test_sigkill_loses_at_most_one_flush_period(tmp_path: Path, phase: float, pause: float) -> None:
    """Kill a writing child `phase` flush periods after a flush and count what survives.

    Fast (~3000 records/s): 16 KiB chunks fill and reach the OS long before the period, so
    little is lost.  Slow (~100 records/s, a node's rate): only maybe_flush bounds the loss.
    """
    path, counter = tmp_path / "nodes" / "antenna-1.mcap", tmp_path / "counter"
    counter.write_bytes(bytes(16))
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), str(counter), json.dumps(scenario()), str(pause)],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout is not None
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + 60.0
        reports: list[list[str]] = []
        while len(reports) < 2:  # the first flush comes at once; wait for a periodic one
            assert time.monotonic() < deadline, f"no flush report; got {reports}"
            if sel.select(timeout=deadline - time.monotonic()):
                line = proc.stdout.readline()
                assert line, f"child exited early with {proc.poll()}"
                reports.append(line.split())
        flushed, flush_wall = int(reports[-1][1]), int(reports[-1][2])
        # The final count is read through the shared mapping the child wrote, not read():
        # once (in CI) read() after the SIGKILL returned the file's initial zeros.
        with counter.open("rb") as f, mmap.mmap(f.fileno(), 16, access=mmap.ACCESS_READ) as mm:
            target = flush_wall + round(phase * 1e9)
            while struct.unpack_from("<qq", mm, 0)[1] < target:  # the child wrote on till then
                assert time.monotonic() < deadline, "child stopped writing"
                time.sleep(0.001)
            os.kill(proc.pid, signal.SIGKILL)
            assert proc.wait(timeout=30) == -signal.SIGKILL
            written, last_written_ns = struct.unpack_from("<qq", mm, 0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    log = read_node_log(path)
    assert log.truncated and log.scenario == scenario() and log.last_wall_ns is not None
    lost, lost_ms = written - log.messages, (last_written_ns - log.last_wall_ns) / 1e6
    print(f"SIGKILL at phase {phase}, pause {pause}: wrote {written}, recovered {log.messages} "
          f"(>= {flushed} reported flushed), lost {lost} records = {lost_ms:.0f} ms")
    assert log.messages >= flushed
    assert 0 <= lost_ms <= 1000.0 + 250.0  # flush_period, plus one loop gap on a loaded box
    states = log.leaf("state")
    assert [s["step"] for s in states] == list(range(len(states)))  # a clean prefix


@settings(max_examples=300, deadline=None)
@given(t=st.floats(0, 1e6), t_send=st.floats(0, 1e6), seq=st.integers(0, 2**62),
       delivered=st.booleans(), delay=st.none() | st.floats(0, 100),
       src=st.sampled_from(["base", "antenna-12", "agent", 'a"b', "é"]),
       reason=st.sampled_from(["in range", "out of range", "lost"]),
       arrived=st.none() | st.floats(1.6e9, 1.8e9))
def test_the_rx_fast_path_writes_the_encoders_bytes(t: float, t_send: float, seq: int,
                                                    delivered: bool, delay: float | None,
                                                    src: str, reason: str,
                                                    arrived: float | None) -> None:
    record = {"t": t, "src": src, "type": "pose", "seq": seq, "t_send": t_send,
              "delivered": delivered, "reason": reason, "delay": delay, "wall": 1.7e9 + t,
              "arrived": arrived}
    fast = _rx_json(record)
    if src in ('a"b', "é"):
        assert fast is None  # the general encoder escapes those
    else:
        assert fast == encode("rx", record)
