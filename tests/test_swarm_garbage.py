"""An outside Zenoh client publishes garbage on a live run's keys: nobody crashes, every
reject is counted in the logs, and the mission completes."""

from __future__ import annotations

import json
import math
import random
import sys
import time
from pathlib import Path

import pytest
import zenoh

from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.runlog.reader import read_run
from manet_mesh.swarm.transport import zenoh_config
from manet_mesh.wire import Pose, encode
from tests.deadlines import scaled, wait_for
from tests.test_swarm_faults import assert_run_ended, launched, pids_of, stepping

pytestmark = pytest.mark.slow  # starts the swarm: node processes over Zenoh


def garbage(rng: random.Random, step: int) -> list[tuple[str, bytes]]:
    """(sender key suffix, payload) of every kind of bad input, a few of each."""
    good = Pose("antenna-2", 10**6, 1.0, step, (1.0, 2.0), (0.0, 0.0), False, None, "forged")
    raw = encode(good)
    nan_pose = raw.replace(b"\xcb?\xf0\x00\x00\x00\x00\x00\x00", b"\xcb\x7f\xf8" + b"\x00" * 6)
    return [
        ("antenna-2", rng.randbytes(rng.randrange(1, 200))),  # random bytes
        ("antenna-2", b"\x81\xa1v\xa3one"),  # wrong type for v
        ("antenna-2", nan_pose),  # NaN position
        ("antenna-3", raw),  # spoofed src: antenna-2's message on antenna-3's key
        ("antenna-2", raw),  # right key, forged incarnation
        ("antenna-2", b"\x00" * 100_000),  # oversized
        ("antenna-2", encode(Pose("antenna-2", 0, 0.0, 0, (0.0, 0.0), (0.0, 0.0), False,
                                  None, "stale"))),  # stale seq
        ("ghost", encode(Pose("antenna-2", 5, 1.0, 1, (0.0, 0.0), (0.0, 0.0), False, None,
                              "x"))),  # unknown sender key
    ]


def test_garbage_on_the_run_keys_is_survived(tmp_path: Path) -> None:
    with launched(tmp_path, "--clock", "lockstep") as proc:
        wait_for(lambda: (tmp_path / "run.json").exists() and len(pids_of(tmp_path)) == 9,
                 60, "the run to start")
        run = json.loads((tmp_path / "run.json").read_text())
        prefix, hub = run["key_prefix"], run["zenoh_endpoints"][0]
        wait_for(stepping(tmp_path, size=5_000), 120, "the swarm to step")
        rng = random.Random(7)
        sent = 0
        conf = zenoh_config(connect=[hub])
        with zenoh.open(conf) as session:
            deadline = time.monotonic() + 5.0
            for burst in range(40):  # bounded: 40 bursts x 8 messages, at most ~5 s
                for who, payload in garbage(rng, burst):
                    session.put(f"{prefix}/msg/{who}", payload)
                    sent += 1
                if time.monotonic() > deadline:
                    break
                time.sleep(0.05)  # pacing of the load, not synchronisation
        out, _ = proc.communicate(timeout=scaled(300))
        assert_run_ended(tmp_path, proc.returncode, out.decode(errors="replace"))
    assert sent >= 80
    merged = read_run(tmp_path)
    goals = [e for e in merged.events if e["kind"] == "goal_reached"]
    assert goals, "mission did not complete"
    assert not [e for e in merged.events if e["kind"] == "node_lost"]
    rejects = 0
    reasons: set[str] = set()
    for log in (tmp_path / "nodes").glob("*.mcap"):
        for ev in read_node_log(log).events:
            if ev["kind"] == "malformed_message":
                rejects += 1
                reasons.add(ev["detail"].split(":", 1)[1].strip().split(" ")[0])
    assert rejects >= sent  # every node saw them; each reject logged (up to its cap)
    assert len(reasons) >= 4, reasons
    assert math.isfinite(merged.pos[-1, -1, 0])


if __name__ == "__main__":
    sys.exit(0)
