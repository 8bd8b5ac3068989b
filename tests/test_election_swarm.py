"""The elected chain in a real-time swarm of real processes, with a node killed mid-chain."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest

from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.runlog.reader import read_run
from tests.deadlines import scaled, wait_for
from tests.test_swarm_faults import alive, assert_run_ended, launched, pids_of, stepping

pytestmark = pytest.mark.slow  # starts the swarm: node processes over Zenoh


def _chains(path: Path) -> list[dict[str, object]]:
    try:
        return read_node_log(path, ["chain"]).leaf("chain")
    except (ValueError, FileNotFoundError):
        return []


def test_kill_9_mid_chain_antenna_new_epoch_within_2_s(tmp_path: Path) -> None:
    args = ("--clock", "realtime", "--speed", "4", "--tc", "0.05", "--loss", "0.05",
            "--chain", "election")
    with launched(tmp_path, *args) as proc:
        wait_for(lambda: len(pids_of(tmp_path)) == 9, 60, "all node PIDs")
        base_log = tmp_path / "nodes" / "base.mcap"
        wait_for(stepping(tmp_path, "base", 60_000), 180, "the swarm to step")
        wait_for(lambda: any(len(c["order"]) == 7 for c in _chains(base_log)), 120,
                 "a complete elected chain")
        order = [c for c in _chains(base_log) if len(c["order"]) == 7][-1]["order"]
        victim = str(order[3])
        run = json.loads((tmp_path / "run.json").read_text())
        os.kill(pids_of(tmp_path)[victim], signal.SIGKILL)
        t_kill = (time.time() - run["t0_wall"]) * run["options"]["speed"]  # [sim s]
        out, _ = proc.communicate(timeout=scaled(400))
        # killing a relay may break the bridge until the chain heals, and real time on a
        # loaded machine is not a bound: this test is about the new epoch (below)
        assert_run_ended(tmp_path, proc.returncode, out.decode(errors="replace"), None)
    after = [c for c in _chains(base_log) if float(c["t"]) >= t_kill - 0.3]
    without = [c for c in after if victim not in c["order"]]
    assert without, f"no epoch without {victim} after the kill"
    around = [(round(float(e["t"]), 3), e["kind"], e["detail"])
              for e in read_node_log(base_log, []).events
              if t_kill - 1.0 <= float(e["t"]) <= float(without[0]["t"]) + 0.1]
    assert float(without[0]["t"]) - t_kill <= 2.0, (without[0], t_kill, around)
    merged = read_run(tmp_path)
    epochs = [int(c["epoch"]) for c in merged.chains]
    assert epochs == sorted(set(epochs)), epochs  # strictly increasing
    lost = [e for e in merged.events if e["kind"] == "node_lost"]
    assert [e["node"] for e in lost] == [victim]
    by_epoch = {int(c["epoch"]): list(c["order"]) for c in _chains(base_log)}
    for log in (tmp_path / "nodes").glob("*.mcap"):  # every node followed the same chains
        for c in _chains(log):
            e = int(c["epoch"])
            if e in by_epoch:
                assert list(c["order"]) == by_epoch[e], (log.name, e)
    assert not [n for n, p in pids_of(tmp_path).items() if alive(p)]
