"""What a publisher's work right after its put costs its receivers, in bare Zenoh.

    python -m benchmarks.busy_after_put [--processes 12] [--busy-ms 1.0] [--json PATH]

N plain processes, clients of one router of ours, every one subscribed to everyone
(`busy/*`, its own messages excluded), each publishing 150 B every 0.3 s at its own slot
i T / N. The odd ones then keep the CPU for `--busy-ms` in one of four ways, run one after
the other; the even ones sleep at once. It prints the one-way latency [ms] of the idle and
of the busy senders' messages, to the receivers' callbacks:
- `spin`: a Python loop (holds the GIL and a core);
- `spin-yield`: the same after one os.sched_yield();
- `hash`: sha256 of 64 KiB blocks (a core, the GIL released);
- `sleep0`: a loop of time.sleep(0) (the GIL released at every turn).
This is why a real-time node sends its pose at the end of its step (clocks.RealtimeStepper):
a node that computed after the put made its receivers wait for the core it held.
Every process is in one process group, ended on every path.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import time

from benchmarks.figures import write_json

MODES = ("spin", "spin-yield", "hash", "sleep0")

PROC = r"""
import hashlib, json, os, sys, threading, time, zenoh
a = json.loads(sys.argv[1])
c = zenoh.Config()
c.insert_json5("mode", '"client"')
c.insert_json5("scouting/multicast/enabled", "false")
c.insert_json5("connect/endpoints", json.dumps([a["hub"]]))
lat, lock = [], threading.Lock()
block = bytes(1 << 16)
def on(s):
    t = time.time()
    b = bytes(s.payload.to_bytes())
    with lock:
        lat.append((int(b[20:26]), (t - float(b[:20])) * 1e3))
with zenoh.open(c) as s:
    sub = s.declare_subscriber("busy/*", on, allowed_origin=zenoh.Locality.REMOTE)
    pub = s.declare_publisher(f"busy/{a['i']}")
    busy = a["busy"] if a["i"] % 2 else 0.0
    while time.time() < a["start"]:
        time.sleep(0.01)  # the agreed start (a benchmark's clock, not synchronisation)
    for k in range(a["count"]):
        time.sleep(max(0.0, a["start"] + a["phase"] + k * 0.3 - time.time()))  # the rate
        pub.put(f"{time.time():<20.6f}{a['i']:<6d}".encode() + b"x" * 124)
        t0 = time.perf_counter()
        if busy and a["mode"] == "spin-yield":
            os.sched_yield()
        while time.perf_counter() - t0 < busy:
            if a["mode"] == "hash":
                hashlib.sha256(block).digest()
            elif a["mode"] == "sleep0":
                time.sleep(0)
    time.sleep(0.5)  # the last messages in flight (bounded)
with lock:
    print(json.dumps(lat[len(lat) // 5:]), flush=True)
"""


def percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")


def run(n: int, busy_s: float, mode: str, count: int) -> list[tuple[int, float]]:
    from manet_mesh.swarm.launcher import free_port
    from manet_mesh.swarm.router import wait_until_listening

    hub = f"tcp/127.0.0.1:{free_port()}"
    procs: list[subprocess.Popen[str]] = [subprocess.Popen(
        [sys.executable, "-m", "manet_mesh.swarm.router", "--listen", hub],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True, process_group=0)]
    pgid = procs[0].pid
    try:
        wait_until_listening(hub, time.monotonic() + 30.0)
        start = time.time() + 3.0 + 0.05 * n  # every process imported and joined by then
        for i in range(n):
            args = {"hub": hub, "i": i, "busy": busy_s, "mode": mode, "start": start,
                    "phase": i / n * 0.3, "count": count}
            procs.append(subprocess.Popen([sys.executable, "-c", PROC, json.dumps(args)],
                                          stdout=subprocess.PIPE, text=True, process_group=pgid))
        out: list[tuple[int, float]] = []
        deadline = start + count * 0.3 + 60.0
        for p in procs[1:]:
            text, _ = p.communicate(timeout=max(1.0, deadline - time.time()))
            out += [(int(s), float(v)) for s, v in json.loads(text or "[]")]
        return out
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pgid, signal.SIGKILL)
        for p in procs:
            p.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--processes", type=int, default=12)
    ap.add_argument("--busy-ms", type=float, default=1.0)
    ap.add_argument("--count", type=int, default=50, help="messages per process")
    ap.add_argument("--json", metavar="PATH", help="also write the figures here")
    a = ap.parse_args()
    figures: dict[str, float | int | str] = {"processes": a.processes, "busy_ms": a.busy_ms}
    for mode in MODES:
        lat = run(a.processes, a.busy_ms / 1e3, mode, a.count)
        for parity, who in ((0, "idle"), (1, "busy")):
            v = [x for s, x in lat if s % 2 == parity]
            key = f"{mode.replace('-', '_')}_{who}_senders"
            figures[f"{key}_p50_ms"] = percentile(v, 0.5)
            figures[f"{key}_p99_ms"] = percentile(v, 0.99)
            print(f"{mode:10s} {who} senders: p50 {percentile(v, 0.5):.2f} ms  p99 "
                  f"{percentile(v, 0.99):.2f} ms  ({len(v)} receipts)", flush=True)
    write_json(a.json, figures)


if __name__ == "__main__":
    main()
