"""The swarm across three namespace hosts: a router, a launcher per host, a partition, a merge.

`python -m manet_mesh.testbed.demo OUT [--secure]` (deploy/multihost/netns-demo.sh) does
what a field deployment over several computers does, on one machine: host h1 runs our Zenoh
router and the base with the first antennas, h2 and h3 the other antennas and the agent;
every launcher joins the router by its address on the test bed's bridge, with one run id.
At `--at` sim seconds the link of `--partition` host goes down for `--for` wall seconds and
comes back.  Then the hosts' output directories are merged into OUT/run.mcap (collect.py)
with the partition recorded as a fault window (so `check` judges the guarantees outside it,
as for a --partition fault), summarised and checked.  Every namespace and process goes on
every exit path (TestBed.close).

With --secure: a CA and certificates for every process, their SAN naming each host's
address, made into OUT/certs; the router listens on tls/ and carries the run's ACL.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from manet_mesh.testbed.netns import TestBed

HOSTS = ("h1", "h2", "h3")
PORT = 7447  # the router's, on h1 (each namespace has its own ports)
SPLIT = {"h1": ("base", "antenna-1", "antenna-2"),  # two-walls' nine nodes
         "h2": ("antenna-3", "antenna-4", "antenna-5"),
         "h3": ("antenna-6", "antenna-7", "agent")}


@dataclass(frozen=True)
class DemoConfig:
    out: Path
    secure: bool = False
    speed: float = 4.0  # [sim s / wall s]
    partition: str = "h2"  # the host cut off
    at: float = 40.0  # [sim s] when its link goes down
    hold: float = 3.0  # [wall s] for how long
    scenario: str = "two-walls"
    startup: float = 120.0  # [wall s] until every launcher has a start time
    python: str = sys.executable


def wait_for(what: str, ok: Any, deadline: float, period: float = 0.05) -> Any:
    """`ok()`'s first truthy value, or TimeoutError naming `what` after the deadline."""
    tick = threading.Event()
    while True:
        value = ok()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"netns demo: {what}")
        tick.wait(period)  # poll period of the condition [wall s]


def announced_t0(run_json: Path) -> float | None:
    try:
        t0 = json.loads(run_json.read_text()).get("t0_wall")
    except (OSError, ValueError):
        return None
    return float(t0) if t0 is not None else None


def run_demo(cfg: DemoConfig) -> int:
    """The demo's exit status: 0 when the merged log passes check."""
    from manet_mesh.cli import finish_run
    from manet_mesh.swarm.collect import collect

    out = cfg.out
    out.mkdir(parents=True, exist_ok=True)
    run_id = f"netns-{int(time.time())}"
    with TestBed(HOSTS) as bed:
        addr = bed.address("h1")
        endpoint = f"{'tls' if cfg.secure else 'tcp'}/{addr}:{PORT}"
        secure: list[str] = []
        router_secure: list[str] = []
        if cfg.secure:
            from manet_mesh.scenario import load_scenario
            from manet_mesh.security.certs import make_certs

            names = [n.name for n in load_scenario(cfg.scenario).nodes]
            hosts = ["localhost", "127.0.0.1", *(bed.address(h) for h in HOSTS)]
            make_certs(out / "certs", [*names, "router", "launcher"], hosts, force=True)
            secure = ["--secure", str(out / "certs")]
            router_secure = [*secure, "--run-id", run_id, "--scenario", cfg.scenario]
        cli = [cfg.python, "-m", "manet_mesh.cli"]
        router_log = out / "router.log"
        with router_log.open("wb") as fh:
            bed.run("h1", [*cli, "router", "--listen", endpoint, *router_secure],
                    stdout=fh, stderr=fh)
        start = time.monotonic()
        wait_for("the router never listened", lambda: b"listening on" in
                  router_log.read_bytes(), start + min(30.0, cfg.startup))
        launchers = {}
        for host in HOSTS:
            with (out / f"{host}.log").open("wb") as fh:
                launchers[host] = bed.run(host, [
                    *cli, "launch", cfg.scenario, "--clock", "realtime", "--speed",
                    repr(cfg.speed), "--nodes", ",".join(SPLIT[host]), "--connect", endpoint,
                    "--run-id", run_id, "--out", str(out / host), "--no-plots", *secure],
                    stdout=fh, stderr=fh)
        t0 = wait_for("no start time was announced (see OUT/h*.log)",
                       lambda: announced_t0(out / "h1" / "run.json"), start + cfg.startup)
        cut = t0 + cfg.at / cfg.speed  # [wall s]
        threading.Event().wait(max(0.0, cut - time.time()))  # a scheduled fault, not a sync
        bed.partition(cfg.partition)
        t_cut = (time.time() - t0) * cfg.speed  # [sim s]
        print(f"netns demo: {cfg.partition} cut off at t={t_cut:.1f} s", file=sys.stderr)
        threading.Event().wait(cfg.hold)
        bed.heal(cfg.partition)
        t_heal = (time.time() - t0) * cfg.speed
        print(f"netns demo: {cfg.partition} back at t={t_heal:.1f} s", file=sys.stderr)
        codes = {}
        for host, proc in launchers.items():
            codes[host] = proc.wait(timeout=cfg.startup + 600.0)
        print(f"netns demo: launchers ended with {codes}", file=sys.stderr)
    events = collect(out, [out / h for h in HOSTS])
    nodes = list(SPLIT[cfg.partition])
    spec = f"netns-partition {cfg.partition} ({', '.join(nodes)})@{t_cut:.1f}"
    for kind, t in (("fault_injected", t_cut), ("fault_ended", t_heal)):
        events.append({"t": t, "node": nodes[0], "kind": kind,
                       "detail": f"host {cfg.partition}: link " +
                                 ("down" if kind == "fault_injected" else "up"),
                       "fields": {"fault": spec, "signal": "link", "nodes": nodes}})
    status = finish_run(out, events, plots=True)
    bad = {h: c for h, c in codes.items() if c != 0}
    if bad:
        print(f"netns demo: launchers failed: {bad}", file=sys.stderr)
        return 3
    return status


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="netns-demo.sh", description=__doc__.split("\n")[0])
    p.add_argument("out", type=Path, help="output directory (OUT/run.mcap at the end)")
    p.add_argument("--secure", action="store_true", help="mTLS and the access control")
    p.add_argument("--speed", type=float, default=4.0, help="sim s per wall s (default 4)")
    p.add_argument("--partition", choices=HOSTS, default="h2", help="host cut off (h2)")
    p.add_argument("--at", type=float, default=40.0, help="sim s of the cut (default 40)")
    p.add_argument("--for", dest="hold", type=float, default=3.0,
                   help="wall s the link stays down (default 3)")
    a = p.parse_args(argv)
    return run_demo(DemoConfig(a.out, a.secure, a.speed, a.partition, a.at, a.hold))


if __name__ == "__main__":
    sys.exit(main())
