"""Are two runs the same run?  Their node logs compared record by record.

Deterministic clocks promise identical logs for identical inputs (docs/virtual-time.md):
the same scenario, options and seed give the same states, chains, events, sends and
receipts, whichever driver ran them and however loaded the machine was.  What a record
*measures* of the machine is left out: `used.compute_us` (the controller's CPU time), the
`wall` stamps of tx and rx records and
the MCAP publish times (wall clock).  `manet-mesh diff A B` prints the first differences.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from manet_mesh.runlog.nodelog import NODES_DIR, read_node_log

# host measurements, not outcomes
MEASURED = {"used": ("compute_us",), "tx": ("wall",), "rx": ("wall", "arrived")}
LEAVES = ("state", "chain", "tx", "rx", "used")


def node_records(run_dir: Path | str, leaves: Iterable[str] = LEAVES,
                 skip_events: Iterable[str] = ()) -> dict[str, dict[str, list[Any]]]:
    """name -> leaf -> records (and "events", but those of kinds `skip_events`), host
    measurements removed."""
    skip = set(skip_events)
    out: dict[str, dict[str, list[Any]]] = {}
    wanted = tuple(leaves)
    for path in sorted((Path(run_dir) / NODES_DIR).glob("*.mcap")):
        log = read_node_log(path, wanted)
        recs: dict[str, list[Any]] = {}
        for leaf in wanted:
            drop = MEASURED.get(leaf, ())
            recs[leaf] = [{k: v for k, v in r.items() if k not in drop} for r in log.leaf(leaf)]
        recs["events"] = [e for e in log.events if e["kind"] not in skip]
        out.setdefault(log.name, {}).update(recs)
    return out


def differences(a: Path | str, b: Path | str, leaves: Iterable[str] = LEAVES,
                limit: int = 10, skip_events: Iterable[str] = ()) -> list[str]:
    """The first `limit` differences between the node logs of runs a and b ([] if none)."""
    ra, rb = node_records(a, leaves, skip_events), node_records(b, leaves, skip_events)
    out: list[str] = []
    for name in sorted(set(ra) | set(rb)):
        if name not in ra or name not in rb:
            out.append(f"{name}: only in {'b' if name not in ra else 'a'}")
            continue
        for leaf in sorted(set(ra[name]) | set(rb[name])):
            xa, xb = ra[name].get(leaf, []), rb[name].get(leaf, [])
            for i, (u, v) in enumerate(zip(xa, xb, strict=False)):
                if u != v:
                    out.append(f"{name}/{leaf}[{i}]: {u} != {v}")
                    break
            else:
                if len(xa) != len(xb):
                    out.append(f"{name}/{leaf}: {len(xa)} records against {len(xb)}")
            if len(out) >= limit:
                return out
    return out
