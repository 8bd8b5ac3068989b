"""`manet-mesh merge OUT DIR...`: the parts of one run from several hosts -> one run log v1.

Why: across hosts (hosts.py) each launcher writes only its own nodes' logs, under its own
output directory, and no single host sees the whole swarm.  Copied to one place (scp,
rsync, a shared disk), the directories are collected here: every node log goes into
OUT/nodes (a node's restarts keep their own files), the launchers' events (faults, lost
nodes: OUT/launcher-events.json) are joined, and run.json is the one of the host that led
the start (it ran the base), with every node listed.  Then the run is merged, summarised
and checked exactly as after a one-host `launch`.

What must agree is checked, naming the directories: one run id, one scenario, each node's
logs from one host only.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

EVENTS_FILE = "launcher-events.json"  # what only a launcher knows (launcher.py events)


def write_events(out: Path, events: Sequence[dict[str, Any]]) -> None:
    """A launcher's events, for `merge` on another host (JSON, atomic)."""
    tmp = out / (EVENTS_FILE + ".tmp")
    tmp.write_text(json.dumps(list(events), indent=1))
    tmp.replace(out / EVENTS_FILE)


def collect(out: Path, dirs: Sequence[Path]) -> list[dict[str, Any]]:
    """Copy the parts into `out` (which may be one of them); the launchers' events."""
    runs: dict[Path, dict[str, Any]] = {}
    for d in dirs:
        meta = d / "run.json"
        if not meta.is_file():
            raise ValueError(f"merge: {d}: no run.json (is it a launch output directory?)")
        runs[d] = json.loads(meta.read_text())
    ids = {str(r.get("run_id")) for r in runs.values()}
    if len(ids) != 1:
        by = ", ".join(f"{d}: {r.get('run_id')}" for d, r in runs.items())
        raise ValueError(f"merge: the directories are parts of different runs ({by})")
    scenarios = {str(r.get("scenario")) for r in runs.values()}
    if len(scenarios) != 1:
        raise ValueError(f"merge: the directories ran different scenarios ({sorted(scenarios)})")
    (out / "nodes").mkdir(parents=True, exist_ok=True)
    owner: dict[str, Path] = {}  # node -> the directory its logs came from
    for d in dirs:
        for f in sorted((d / "nodes").glob("*.mcap")):
            node = f.name.split(".")[0]
            if owner.setdefault(node, d) != d:
                raise ValueError(f"merge: node {node} has logs in {owner[node]} and in {d}: "
                                 "one host runs each node")
            target = out / "nodes" / f.name
            if f.resolve() != target.resolve():
                shutil.copy2(f, target)
    leader = next((r for r in runs.values() if "base" in (r.get("nodes") or [])),
                  next(iter(runs.values())))
    merged = dict(leader, nodes=sorted(owner), hosts=[str(d) for d in dirs])
    (out / "run.json").write_text(json.dumps(merged, indent=2))
    _join_resources(out, dirs)
    events: list[dict[str, Any]] = []
    for d in dirs:
        f = d / EVENTS_FILE
        if f.is_file():
            events += json.loads(f.read_text())
    return events


def _join_resources(out: Path, dirs: Sequence[Path]) -> None:
    """Every host's CPU and RSS samples in one OUT/resources.csv (one header; the node
    column tells the processes apart, a host's launcher and helpers appear once per host)."""
    from manet_mesh.swarm.resources import RESOURCES_CSV

    parts = [(d / RESOURCES_CSV).read_text().splitlines() for d in dirs
             if (d / RESOURCES_CSV).is_file()]
    if not parts:
        return
    header = parts[0][0]
    rows = [r for lines in parts for r in lines[1:] if r and lines[0] == header]
    rows.sort(key=lambda r: float(r.split(",", 1)[0]))  # by wall time
    (out / RESOURCES_CSV).write_text("\n".join([header, *rows]) + "\n")
