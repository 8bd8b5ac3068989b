"""Bare Zenoh with the swarm's shape: the baseline a swarm's pose latency is judged against.

`N` plain processes (no node runtime: a Zenoh session, a publisher, subscribers, a clock),
with the swarm's process count, topology (peer mesh through one listening hub, or clients of
our router), message size and rate, and the same neighbour-only key pattern (each publishes
under its cell and listens to the 3 x 3 block around it, on the swarm's cells and positions).
Like the nodes, a process does not hear its own messages (`Locality.REMOTE`): before, they
were a sixth of its samples at 12 processes (3,418 against 2,780, one run each) and the
baseline's p50 was 0.93 ms against 0.77 without them.
Each payload carries its send time; each process reports its one-way latencies [ms].
Every process is in one process group, ended on every path.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence

from manet_mesh.swarm.cells import CellGrid

BARE = r"""
import json, sys, threading, time, zenoh
a = json.loads(sys.argv[1])
c = zenoh.Config()
c.insert_json5("mode", json.dumps(a["mode"]))
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("listen/endpoints", json.dumps(a["listen"]))
c.insert_json5("connect/endpoints", json.dumps(a["connect"]))
lat, lock = [], threading.Lock()
def on(s):
    t = time.time()
    sent = float(bytes(s.payload.to_bytes())[:20].decode())
    with lock:
        lat.append((t - sent) * 1e3)
with zenoh.open(c) as s:
    subs = [s.declare_subscriber(k, on, allowed_origin=zenoh.Locality.REMOTE)
            for k in a["subscribe"]]
    pub = s.declare_publisher(a["publish"])
    pad = b"x" * max(0, a["size"] - 20)
    while time.time() < a["start"]:
        time.sleep(0.01)  # the agreed start (a benchmark's clock, not synchronisation)
    k = 0
    while True:
        due = a["start"] + a["phase"] + k * a["period"]
        if due > a["start"] + a["duration"]:
            break
        time.sleep(max(0.0, due - time.time()))  # publication rate under test
        pub.put(f"{time.time():<20.6f}".encode() + pad)
        k += 1
    time.sleep(0.5)  # the last messages in flight (bounded)
with lock:
    print(json.dumps(lat[int(len(lat) * a["warmup"]):]), flush=True)
"""


def bare_start(n: int) -> float:
    """A wall time [s since epoch] by which `n` processes have imported and joined."""
    return time.time() + 5.0 + 0.05 * n


def bare_latencies(positions: Sequence[tuple[float, float]], grid: CellGrid | None, *,
                   topology: str, period: float, size: int, duration: float,
                   phases: Sequence[float] | None = None,
                   warmup: float = 0.2, start: float | None = None) -> list[float]:
    """One-way latencies [ms] of every delivered message, `len(positions)` processes;
    process i publishes at start + phases[i] + k period [s] (the swarm's nodes step at
    their own phase, clocks.step_phase; all at once would measure bursts instead).
    `start`: that wall time [s since epoch] (default: time enough for every process to
    import and join, bare_start), for a caller that samples the run's CPU."""
    from manet_mesh.swarm.launcher import free_port
    from manet_mesh.swarm.router import wait_until_listening

    hub = f"tcp/127.0.0.1:{free_port()}"
    n = len(positions)
    start = bare_start(n) if start is None else start
    procs: list[subprocess.Popen[str]] = []
    pgid = 0
    try:
        if topology == "router":
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "manet_mesh.swarm.router", "--listen", hub],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True,
                process_group=0))
            pgid = procs[0].pid
            wait_until_listening(hub, time.monotonic() + 30.0)
        for i, pos in enumerate(positions):
            if grid is None:
                cell, block = (0, 0), [(0, 0)]
            else:
                cell = grid.cell_of(pos)
                block = sorted(CellGrid.block(cell))
            listen: list[str]
            connect: list[str]
            if topology == "router":
                mode, listen, connect = "client", [], [hub]
            else:
                mode = "peer"
                listen, connect = ([hub], []) if i == 0 else (["tcp/127.0.0.1:0"], [hub])
            args = {"mode": mode, "listen": listen, "connect": connect,
                    "publish": f"bare/{cell[0]}/{cell[1]}/{i}",
                    "subscribe": [f"bare/{c[0]}/{c[1]}/*" for c in block],
                    "size": size, "period": period, "duration": duration, "start": start,
                    "phase": phases[i] if phases is not None else 0.0,
                    "warmup": warmup}
            p = subprocess.Popen([sys.executable, "-c", BARE, json.dumps(args)],
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                 process_group=pgid)
            pgid = pgid or p.pid
            procs.append(p)
            if topology == "mesh" and i == 0:  # the others connect to its endpoint
                wait_until_listening(hub, time.monotonic() + 30.0)
        out: list[float] = []
        deadline = start + duration + 60.0
        for p in procs[1:] if topology == "router" else procs:
            text, _ = p.communicate(timeout=max(1.0, deadline - time.time()))
            out += json.loads(text or "[]")
        return out
    finally:
        if pgid:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pgid, signal.SIGKILL)
        for p in procs:
            p.wait()
