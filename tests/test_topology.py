"""How the swarm starts and meets: the router topology, the zygote, the start handshake."""

from __future__ import annotations

import json
from pathlib import Path

import msgpack
import numpy as np
import pytest

from manet_mesh.analysis.check import check_run
from manet_mesh.runlog.merge import merge_run
from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.runlog.reader import read_run
from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.launcher import run_launch
from manet_mesh.swarm.plan import plan_launch
from manet_mesh.swarm.router import tcp_address
from manet_mesh.swarm.startmsg import decode_start, encode_start, margin
from manet_mesh.swarm.zygote import ZygoteHost
from tests.procs import alive


def test_start_announcement_round_trip_and_garbage() -> None:
    assert decode_start(encode_start(1.8e9)) == 1.8e9
    assert "not msgpack" in str(decode_start(b"\xc1"))
    assert "expected a map" in str(decode_start(msgpack.packb([1, 2])))
    assert "start.v" in str(decode_start(msgpack.packb({"v": 2, "t0": 1.0})))
    assert "start.t0" in str(decode_start(msgpack.packb({"v": 1, "t0": "soon"})))
    assert "start.t0" in str(decode_start(msgpack.packb({"v": 1, "t0": -1.0})))
    assert "unexpected keys" in str(decode_start(msgpack.packb({"v": 1, "t0": 5.0, "x": 1})))
    with pytest.raises(ValueError, match="finite"):
        encode_start(float("nan"))
    assert margin(100) > margin(9) >= 1.0


def test_router_endpoint_parsing() -> None:
    assert tcp_address("tcp/127.0.0.1:7447") == ("127.0.0.1", 7447)
    assert tcp_address("tcp/[::1]:7447") == ("::1", 7447)
    with pytest.raises(ValueError, match="expected tcp/HOST:PORT"):
        tcp_address("udp/127.0.0.1")


def test_zygote_reports_a_node_that_exits_with_an_error(tmp_path: Path) -> None:
    """A forked node's stderr goes to its file and its exit status comes back; a module
    that is not a node is refused."""
    host = ZygoteHost({"OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"},
                      tmp_path / "zygote.stderr", process_group=0)
    try:
        err = tmp_path / "antenna.stderr"
        proc = host.spawn("antenna-99", "agents.antenna",
                          ["--scenario", "two-walls", "--run-id", "t", "--run-dir",
                           str(tmp_path), "--name", "antenna-99"], str(err), 0)
        assert proc.wait(timeout=60) == 1
        assert "antenna-99" in err.read_text() and "not a node" in err.read_text()
        with pytest.raises(RuntimeError, match="could not start"):
            host.spawn("evil", "os", [], str(tmp_path / "evil.stderr"), 0)
    finally:
        host.close()
        host.proc.wait(timeout=30)
    assert host.proc.returncode == 0



@pytest.mark.slow
def test_realtime_through_a_router_from_the_zygote(tmp_path: Path) -> None:
    """Real time at 4x through our router, nodes forked by the zygote, neighbour-only
    traffic: started by the handshake, every guarantee of the log holds, nothing dropped
    as garbage, and every process (router and zygote too) gone afterwards."""
    status, la = run_launch(plan_launch(load_scenario("two-walls"), {
        "clock": "realtime", "speed": 4.0, "tc": 0.05, "topology": "router",
        "duration": 40.0, "progress": "none"}), tmp_path)
    assert status == 0
    pids = json.loads((tmp_path / "pids.json").read_text())
    assert {"router", "zygote", "base", "agent"} <= set(pids)
    assert not [name for name, pid in pids.items() if alive(pid)]
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["t0_wall"] is not None and run["topology"] == "router"
    merge_run(tmp_path, extra_events=la.events)
    report = check_run(tmp_path)
    assert report.get("bridge (eq. 13)").passed, report.format()
    kinds = {e["kind"] for e in read_run(tmp_path).events}
    assert not kinds & {"late_start", "malformed_message", "router_lost", "timeout"}, kinds
    for name in pids:
        if name not in ("router", "zygote"):
            assert "Traceback" not in (tmp_path / "nodes" / f"{name}.stderr").read_text()


@pytest.mark.slow
def test_lockstep_is_the_same_forked_or_executed(tmp_path: Path) -> None:
    """The zygote changes how a node starts, not what it computes."""
    sc = load_scenario("two-walls")
    runs = {}
    for spawn in ("zygote", "exec"):
        out = tmp_path / spawn
        status, _ = run_launch(plan_launch(sc, {"clock": "lockstep", "duration": 6.0,
                                                "spawn": spawn, "progress": "none"}), out)
        assert status == 0, spawn
        runs[spawn] = out
    for n in sc.nodes:
        a, b = (np.array([s["pos"] for s in read_node_log(
            runs[k] / "nodes" / f"{n.name}.mcap", ["state"]).leaf("state")])
            for k in ("zygote", "exec"))
        assert a.shape == b.shape and np.array_equal(a, b), n.name
