"""The swarm across hosts and secured, end to end (issue 14's "done when").

- Three network-namespace hosts (manet_mesh/testbed): real time, two-walls, the router on h1,
  h2 cut off for 3 wall seconds and healed; the merged log reaches the goal, passes check
  (the bridge judged outside the partition window), and no namespace or process is left,
  also when the demo fails midway.  The same with --secure (mTLS, the ACL) across the hosts.
- --secure on one host, attacked from outside during the run: a client without a
  certificate cannot join; one holding antenna-3's certificate publishes a well-formed base
  Commit with a huge epoch and a far pose of antenna-4, and neither is ever delivered (no
  node logs them, not even as suspicious), and the chain epochs stay the real base's.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.testbed.demo import DemoConfig, announced_t0, run_demo, wait_for
from manet_mesh.testbed.netns import available
from tests.procs import alive

needs_netns = pytest.mark.skipif(not available(), reason="needs root and `ip netns`")


def _own_namespaces() -> list[str]:
    """Namespaces of the test beds this process made (TestBed's prefix: tb<pid>n<k>)."""
    listing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True,
                             check=True).stdout
    return [w for w in listing.split() if w.startswith(f"tb{os.getpid()}n")]


def _children_of_tests() -> list[int]:
    """PIDs whose parent is this test process (a leftover launcher, router, node)."""
    me, out = os.getpid(), []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == me and alive(int(d.name)):
                out.append(int(d.name))
    return out


def _events(out: Path, kind: str) -> list[dict[str, Any]]:
    found = []
    for f in sorted((out / "nodes").glob("*.mcap")):
        found += [e for e in read_node_log(f, []).events if e["kind"] == kind]
    return found


@pytest.mark.slow
@needs_netns
@pytest.mark.parametrize("secure", [False, True], ids=["plain", "secure"])
def test_three_namespace_hosts_with_a_partition_merge_into_one_checked_run(
        tmp_path: Path, secure: bool) -> None:
    out = tmp_path / "demo"
    status = run_demo(DemoConfig(out, secure=secure))
    check = json.loads((out / "check.json").read_text())
    failed = [c["name"] for c in check["checks"] if not c["passed"]
              and not c.get("informational")]
    assert status == 0 and not failed, failed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["route_done"], summary["goal_times"]
    bridge = next(c for c in check["checks"] if c["name"] == "bridge (eq. 13)")
    assert bridge["passed"] and "inside (netns-partition antenna-3" in bridge["detail"], bridge
    assert (out / "run.mcap").is_file()
    meta = json.loads((out / "run.json").read_text())
    assert len(meta["nodes"]) == 9 and len(meta["hosts"]) == 3
    assert _own_namespaces() == [] and _children_of_tests() == []


@pytest.mark.slow
@needs_netns
def test_a_demo_that_fails_midway_leaves_no_namespace_or_process(tmp_path: Path) -> None:
    """The router runs, every launcher refuses its scenario: no start is ever announced,
    the demo raises, and the router is gone with the namespaces."""
    cfg = DemoConfig(tmp_path / "demo", startup=5.0, scenario="no-such-scenario")
    with pytest.raises(TimeoutError, match="no start time"):
        run_demo(cfg)
    assert b"listening on" in (tmp_path / "demo" / "router.log").read_bytes()
    assert b"no-such-scenario" in (tmp_path / "demo" / "h1.log").read_bytes()
    assert _own_namespaces() == [] and _children_of_tests() == []


@pytest.mark.slow
def test_with_secure_an_outsider_cannot_join_and_a_node_cannot_speak_for_another(
        tmp_path: Path) -> None:
    import zenoh

    from manet_mesh.election.codec import encode_election
    from manet_mesh.election.messages import Commit
    from manet_mesh.security.acl import apply
    from manet_mesh.security.certs import CertSet, make_certs
    from manet_mesh.swarm.bus import Keys
    from manet_mesh.wire import Pose, encode

    certs = tmp_path / "certs"
    names = ["base", *(f"antenna-{i}" for i in range(1, 8)), "agent", "router", "launcher"]
    make_certs(certs, names)
    out = tmp_path / "run"
    launch = subprocess.Popen(
        [sys.executable, "-m", "manet_mesh.cli", "launch", "two-walls", "--clock", "realtime",
         "--speed", "4", "--duration", "30", "--secure", str(certs), "--out", str(out),
         "--no-plots"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)
    try:
        t0 = wait_for("no start", lambda: announced_t0(out / "run.json"), time.monotonic() + 120.0)
        meta = json.loads((out / "run.json").read_text())
        hub, keys = meta["zenoh_endpoints"][0], Keys(meta["run_id"])
        assert hub.startswith("tls/localhost:") and meta["secure"] is True

        def client(cert: str | None) -> Any:
            conf = zenoh.Config()
            conf.insert_json5("mode", '"client"')
            conf.insert_json5("scouting/multicast/enabled", "false")
            conf.insert_json5("connect/endpoints", json.dumps([hub]))
            if cert is not None:
                apply(conf, CertSet.load(certs, [cert]), cert, listen=False)
            else:
                conf.insert_json5("transport/link/tls/root_ca_certificate",
                                  json.dumps(str(certs / "ca.pem")))
            return zenoh.open(conf)

        with pytest.raises(zenoh.ZError):
            client(None)  # no certificate: the handshake fails
        wait_for("t = 10 s", lambda: time.time() > t0 + 10.0 / 4, time.monotonic() + 60.0)
        forged = Commit("base", None, 10**9, ("antenna-7", "antenna-6"), "antenna-6", True,
                        False, (), (10.0, 10.0, 10.0))
        with client("antenna-3") as s:
            for k in range(20):
                payload = encode_election(forged, (1 << 40) + k, 10.0)
                for key in [keys.elect("base"), *(keys.cell((i, j), "elect", "base")
                                                  for i in range(-3, 4) for j in range(-3, 8))]:
                    s.put(key, payload)
                s.put(keys.msg("antenna-4"), encode(Pose(
                    "antenna-4", 5000 + k, 10.0, 33, (900.0, 900.0), (0.0, 0.0), False, None,
                    "forged")))
        assert launch.wait(timeout=240) == 1  # the run ends; 30 s is too short for the goal
    finally:
        if launch.poll() is None:
            os.killpg(launch.pid, 15)
            launch.wait(timeout=30)
    # nothing of the forgeries reached any node: not even as malformed or suspicious
    said = [str(e["detail"]) for e in _events(out, "malformed_message")
            + _events(out, "suspicious_message")]
    assert not any("1000000000" in d or "antenna-4 moved" in d or "'forged'" in d
                   or "on the key of" in d for d in said), said
    epochs = [c["epoch"] for f in (out / "nodes").glob("*.mcap")
              for c in read_node_log(f, ["chain"]).leaf("chain")]
    assert epochs and max(epochs) < 1000
    states = read_node_log(out / "nodes" / "antenna-7.mcap", ["state"]).leaf("state")
    assert states and states[-1]["t"] > 25.0  # the run went on to its end
