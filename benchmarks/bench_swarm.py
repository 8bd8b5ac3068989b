"""The swarm as processes: lockstep rate, pose latency vs bare Zenoh, RSS, real-time capacity.

    python -m benchmarks.bench_swarm [--json PATH] [--sizes 7,10,20,50]
        [--rt-sizes 10x6,48x6,98:60] [--topology auto|mesh|router]
        [--traffic neighbours|everyone] [--spacing M]

With no flag it measures every figure of issue 13's done-when in one run (10.2 minutes on
the 2-core machine of 2026-12-24): lockstep rates at 7-50 antennas, real time at 12 and 50
processes in six pairs each and at 100 processes once for 60 s of sim time (`N[:D][xK]`:
size N for D sim s, K pairs), pose latency against bare Zenoh at each, CPU, RSS, the
bridge, and from launch to sim t = 0 for each size and for two-walls.

A pair is a swarm run and a bare-Zenoh run of its shape, back to back, the swarm first in
even pairs and bare Zenoh first in odd ones.  A size run K times reports the median of its
pairs' ratios with a 95 % percentile-bootstrap interval (from 6 pairs), a verdict against
the targets at 12 and 50 processes (`met` only when the whole interval is under the
target), and the worst of its missed deadlines, bridge and start; `..._run<i>` keys keep
each pair.  Why pairs and an interval: at about 0.3 ms, the p50 of either side moves by
0.1-0.2 ms from one run to the next with the host's idle state, and the median of 3 ratios
moved from 0.92x to 1.39x between two benches of the same code (docs/results.md).  Six
pairs leave most verdicts `undecided` on this machine kind; `--sizes "" --rt-sizes
10x20,48x20 --start-scenario ""` (27 minutes) decided three of the four.
`--topology auto` is the launcher's rule (a router above 30 nodes), resolved per size, for
the swarm and its bare-Zenoh baseline alike.

Every run is a real `run_launch` on loopback, in a temporary directory, bounded in steps.
- lockstep steps/s: steps logged by the agent / wall time between its first and last state
  (process start-up excluded), open field, N antennas.
- pose latency: wall time from a node's tx stamp (taken before it writes the tx record and
  puts the pose; the record's write between them costs 18 us at the median) to each receiver's
  Zenoh callback (the rx record's `arrived` stamp) for the same (src, seq) in a real-time
  run, next to bare Zenoh processes of the same shape run beside it in its pair, which stamp at
  their callback too (benchmarks/bare_zenoh.py: the same process count, topology, cells,
  message size and rate), and the ratio; also to the receiver's rx record's wall stamp
  (its loop took it: with cells, when the loop next woke for anything else or for its step,
  so about half a step), `pose_latency_loop_*`; also a bare
  pub/sub between two idle processes.  Both sides count the same window: bare Zenoh
  drops each receiver's first 20 %, the swarm the sends of its first 20 % and of its last
  second (nodes that ended close their logs beside those still sending); the swarm's
  whole run is `pose_latency_all_*`.
- JSON keys (--json): `realtime_missed_fraction_<P>`, `pose_latency_p50_ms_<P>`,
  `bare_latency_p50_ms_<P>`, `rss_mb_median_<P>` (P processes), `lockstep_<chain>_steps_per_s_<N>`
  (N antennas), ...
- RSS: VmRSS of every node process, read from /proc mid-run.
- CPU: the cores each side keeps busy over its steady window (benchmarks/cpu_sampler.py:
  utime + stime of the bench's descendants), `realtime_cpu_cores_<P>`, `bare_cpu_cores_<P>`,
  and of that the processes' main threads (a node's Python loop), `..._cpu_main_cores_<P>`;
  with `--loaded-baseline`, a third run per pair: bare Zenoh beside a synthetic load of the
  swarm's extra CPU (cpu_load.py), `realtime_loaded_ratio_p99_<P>` and the like.
- start: wall time from the call of `run_launch` to the agreed sim t = 0, when every node
  takes its first real-time step (`start_to_t0_s_<P>`; `start_to_t0_s_two_walls` from a
  short real-time run of two-walls).
- real-time capacity: fraction of missed deadlines (a step started > T/2 late) at T = 0.3 s,
  and whether the bridge held at every sample (`manet-mesh check`'s "bridge (eq. 13)",
  `realtime_bridge_held_<P>`: 1 or 0).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from benchmarks.bare_zenoh import bare_latencies, bare_start
from benchmarks.cpu_load import cpu_load
from benchmarks.cpu_sampler import CpuSampler
from benchmarks.figures import write_json
from manet_mesh.analysis.check import check_run
from manet_mesh.initial import initial_positions
from manet_mesh.runlog.merge import merge_run
from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.scenario import load_scenario
from manet_mesh.study.stats import median_ci
from manet_mesh.swarm.clocks import step_phase
from manet_mesh.swarm.hosts import AUTO_ROUTER_NODES
from manet_mesh.swarm.launcher import run_launch
from manet_mesh.swarm.options import resolve
from manet_mesh.swarm.plan import plan_launch, traffic_grid

FIELD = """name = "bench-{n}"
seed = 3
duration = {duration}
T = 0.3
gain = 0.5
linger = 0.0
[defaults]
r_max = 24.0
d_max = 16.0
d_min = 6.0
v_max = 1.5
[base]
position = [0.0, 0.0]
[antennas]
count = {n}
init = "explicit"
positions = {positions}
[agent]
kind = "robot"
start = [{agent_x}, 0.0]
route = [{{ goal = [{agent_x}, 1000.0] }}]
"""


def field_scenario(tmp: Path, n: int, duration: float, spacing: float = 9.0) -> Path:
    """N antennas in a line `spacing` m apart (the paper's random start does not chain 50),
    the robot at its far end heading away: every link is busy and the chain stretches."""
    positions = [[spacing * (i + 1), 0.0] for i in range(n)]
    path = tmp / f"bench-{n}.toml"
    path.write_text(FIELD.format(n=n, duration=duration, positions=positions,
                                 agent_x=spacing * (n + 1)))
    return path


def percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


WARMUP = 0.2  # the share of a run's sends left out of its latency, as bare_zenoh's [1]
WIND_DOWN = 1.0  # the last sends left out [wall s]


def steady_window(sent_walls: Iterable[float]) -> tuple[float, float]:
    """The wall span [s] whose sends count: after the first WARMUP of the span, and not in
    its last WIND_DOWN."""
    walls = list(sent_walls)
    if not walls:
        return (math.inf, -math.inf)
    first, last = min(walls), max(walls)
    return (first + WARMUP * (last - first), last - WIND_DOWN)


def concrete_topology(topology: str, nodes: int) -> str:
    """`auto` as the launcher resolves it for `nodes` processes (hosts.py); else itself."""
    if topology == "auto":
        return "router" if nodes > AUTO_ROUTER_NODES else "mesh"
    return topology


def parse_sizes(text: str, duration: float) -> list[tuple[int, float, int]]:
    """`--rt-sizes` items N[:DURATION][xRUNS]: "10x3,98:60" -> [(10, duration, 3),
    (98, 60.0, 1)]."""
    out: list[tuple[int, float, int]] = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        head, x, runs = item.partition("x")
        size, colon, own = head.partition(":")
        try:
            n, d = int(size), float(own) if colon else duration
            k = int(runs) if x else 1
        except ValueError:
            raise SystemExit(f"--rt-sizes: {item!r} is not N[:DURATION][xRUNS]") from None
        if n < 1 or not d > 0 or k < 1:
            raise SystemExit(f"--rt-sizes: {item!r}: N >= 1 antennas, DURATION > 0 [s], "
                             "RUNS >= 1")
        out.append((n, d, k))
    return out


# how runs of one size combine; every other figure: their median
WORST: dict[str, Callable[[list[float]], float]] = {
    "missed_pct": max, "status": max, "start_to_t0_s": max, "bridge_held": min, "steps": sum,
    "swarm_first": sum}
RATIOS = ("ratio_p50", "ratio_p99", "loaded_ratio_p50", "loaded_ratio_p99")
# issue 13's targets for the ratio to bare Zenoh, at 12 and 50 processes [1]
TARGETS = {"ratio_p50": 1.2, "ratio_p99": 2.0}
TARGET_PROCESSES = (12, 50)


def combine(runs: list[dict[str, float]]) -> dict[str, float]:
    """One size's runs as one: the worst of each pass/fail figure, the total of steps, the
    median of every other (the ratios: the median of each pair's ratio, so every ratio pairs
    a swarm run with the baseline run beside it), and for each ratio a 95 % percentile
    bootstrap interval of that median over the pairs (`<ratio>_ci_low`, `_ci_high`; NaN
    below 6 pairs, where no interval can hold the median with 95 %)."""
    out = {key: float(WORST.get(key, statistics.median)([r[key] for r in runs]))
           for key in runs[0]}
    for key in RATIOS:
        if key in runs[0]:
            _, out[f"{key}_ci_low"], out[f"{key}_ci_high"] = median_ci([r[key] for r in runs])
    return out


def verdict(st: dict[str, float], key: str) -> str:
    """`met` if the interval of the median ratio lies at or under the target, `missed` if
    above it, `undecided` if it holds the target; without an interval (fewer than 6
    pairs), the median alone says met or missed, marked `(median only)`."""
    target, low, high = TARGETS[key], st[f"{key}_ci_low"], st[f"{key}_ci_high"]
    if math.isnan(low):
        return ("met" if st[key] <= target else "missed") + " (median only)"
    return "met" if high <= target else "missed" if low > target else "undecided"


def start_to_t0(scenario: str, duration: float) -> float:
    """Wall time [s] from the call of run_launch to sim t = 0 of a short real-time run."""
    with tempfile.TemporaryDirectory() as d:
        plan = plan_launch(load_scenario(scenario), {"clock": "realtime", "duration": duration,
                                                     "progress": "none"})
        called = time.time()
        status, la = run_launch(plan, Path(d) / "run")
        if status != 0:
            raise RuntimeError(f"real-time run of {scenario} failed (status {status})")
        return la.t0_wall - called


def lockstep_rate(n: int, steps: int, chain: str, topology: str = "mesh") -> float:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        sc = load_scenario(field_scenario(tmp, n, (steps - 1) * 0.3))
        status, _ = run_launch(plan_launch(sc, {"clock": "lockstep", "chain": chain,
                                                      "progress": "none",
                                                      "topology": topology}), tmp / "run")
        log = read_node_log(tmp / "run" / "nodes" / "agent.mcap", ["state"])
        if status != 0 or log.first_wall_ns is None or log.last_wall_ns is None:
            timeouts = [str(e["detail"]) for g in (tmp / "run" / "nodes").glob("*.mcap")
                        for e in read_node_log(g, []).events if e["kind"] == "timeout"]
            raise RuntimeError(f"lockstep run of {n} antennas failed (status {status}): "
                               + "; ".join(timeouts[:3]))
        return len(log.leaf("state")) / ((log.last_wall_ns - log.first_wall_ns) / 1e9)


def swarm_stats(n: int, duration: float, chain: str, topology: str = "mesh",
                traffic: str = "neighbours", spacing: float = 9.0) -> dict[str, float]:
    """Missed deadlines, pose latency, RSS, bridge and start of one real-time run (speed 1);
    `pose_bytes` is its mean pose size [B], which its bare-Zenoh baseline publishes."""
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        sc = load_scenario(field_scenario(tmp, n, duration, spacing))
        rss: list[float] = []

        def sample_rss() -> None:
            pids_file = tmp / "run" / "pids.json"
            deadline = time.monotonic() + 60 + duration
            while time.monotonic() < deadline and not (tmp / "run" / "nodes" / "agent.mcap"
                                                      ).exists():
                time.sleep(0.2)  # polling for start-up, bounded by the deadline
            time.sleep(duration / 2 + 8)  # mid-run (after the t0 offset)
            with pids_file.open() as fh:
                for pid in json.load(fh).values():
                    try:
                        status = Path(f"/proc/{pid}/status").read_text()
                    except FileNotFoundError:
                        continue
                    kb = next(int(x.split()[1]) for x in status.splitlines()
                              if x.startswith("VmRSS"))
                    rss.append(kb / 1024)

        th = threading.Thread(target=sample_rss, daemon=True)
        th.start()
        plan = plan_launch(sc, {"clock": "realtime", "chain": chain, "topology": topology,
                                "traffic": traffic, "progress": "none"})
        called = time.time()
        with CpuSampler() as cpu:
            status, la = run_launch(plan, tmp / "run")
        th.join(timeout=5)
        # its steady window in wall time (speed 1), as the latency's
        window = (la.t0_wall + WARMUP * duration, la.t0_wall + duration - WIND_DOWN)
        busy, busy_main = cpu.cores(*window), cpu.main_cores(*window)
        merge_run(tmp / "run")  # as `launch` does, into run.mcap, which the checker reads
        bridge = next(c for c in check_run(tmp / "run").checks if c.name == "bridge (eq. 13)")
        missed = total = 0
        sizes: list[int] = []
        tx: dict[tuple[str, int], float] = {}
        rx: list[tuple[str, int, float, float | None]] = []
        for path in (tmp / "run" / "nodes").glob("*.mcap"):
            log = read_node_log(path, ["used", "tx", "rx"])
            for u in log.leaf("used"):
                total += 1
                missed += bool(u["deadline_missed"])
            for r in log.leaf("tx"):
                if r["type"] == "pose":
                    tx[(log.name, r["seq"])] = r["wall"]
                    sizes.append(int(r["bytes"]))
            rx.extend((r["src"], r["seq"], r["wall"], r.get("arrived")) for r in log.leaf("rx"))
        # to the receiver's Zenoh callback, as bare Zenoh measures; and to its loop's rx.
        # Over the window bare Zenoh measures too: without the first 20 % (bare's warm-up)
        # and without the last second, where nodes that ended close their logs beside the
        # ones still sending; the whole run's figures are reported beside (`_all`).
        lo, hi = steady_window(tx.values())
        lat_all = [(a - tx[(s, q)]) * 1e3 for s, q, _, a in rx if (s, q) in tx
                   and a is not None]
        lat = [(a - tx[(s, q)]) * 1e3 for s, q, _, a in rx if (s, q) in tx
               and a is not None and lo <= tx[(s, q)] <= hi]
        lat_loop = [(w - tx[(s, q)]) * 1e3 for s, q, w, _ in rx if (s, q) in tx
                    and lo <= tx[(s, q)] <= hi]
        return {"status": status, "missed_pct": 100.0 * missed / max(1, total),
                "steps": total, "lat_p50_ms": percentile(lat, 0.5),
                "lat_p99_ms": percentile(lat, 0.99),
                "lat_all_p50_ms": percentile(lat_all, 0.5),
                "lat_all_p99_ms": percentile(lat_all, 0.99),
                "loop_p50_ms": percentile(lat_loop, 0.5),
                "loop_p99_ms": percentile(lat_loop, 0.99),
                "pose_bytes": statistics.mean(sizes) if sizes else 150.0,
                "cpu_cores": busy, "cpu_main_cores": busy_main,
                "rss_mb_median": statistics.median(rss) if rss else math.nan,
                "start_to_t0_s": la.t0_wall - called, "bridge_held": float(bridge.passed)}


def bare_stats(n: int, duration: float, topology: str, traffic: str, spacing: float,
               size: float, load_cores: float = 0.0, prefix: str = "bare") -> dict[str, float]:
    """Bare Zenoh in the shape of `n` antennas' swarm (bare_zenoh.py): processes, topology,
    cells, positions, phases, rate and pose size [B]; beside a synthetic load of
    `load_cores` (cpu_load.py) if > 0.  Keys `<prefix>_p50_ms`, `_p99_ms`, `_cpu_cores`
    (the load included)."""
    with tempfile.TemporaryDirectory() as d:
        sc = load_scenario(field_scenario(Path(d), n, duration, spacing))
    opts = resolve({"clock": "realtime", "traffic": traffic})
    span, start = min(duration, 20.0), bare_start(len(sc.nodes))
    with CpuSampler() as cpu, cpu_load(load_cores, limit=start - time.time() + span + 30.0):
        bare = bare_latencies([tuple(p) for p in initial_positions(sc)],
                              traffic_grid(sc, opts), topology=topology, period=sc.T,
                              duration=span, start=start,
                              phases=[step_phase(m.name, sc.T, [k.name for k in sc.nodes])
                                      for m in sc.nodes],
                              size=round(size), warmup=WARMUP)
    window = (start + WARMUP * span, start + span - WIND_DOWN)
    return {f"{prefix}_p50_ms": percentile(bare, 0.5),
            f"{prefix}_p99_ms": percentile(bare, 0.99),
            f"{prefix}_cpu_cores": cpu.cores(*window),
            f"{prefix}_cpu_main_cores": cpu.main_cores(*window)}


def swarm_first(i: int) -> bool:
    """Pair i's order: the swarm first in even pairs, bare Zenoh first in odd ones, so that a
    drift of the host over the pairs (or an after-effect of either side) falls on both."""
    return i % 2 == 0


def realtime_pair(i: int, n: int, duration: float, chain: str, topology: str, traffic: str,
                  spacing: float, size: float | None, loaded: bool = False) -> dict[str, float]:
    """One swarm run and its bare-Zenoh baseline, back to back in `swarm_first(i)`'s order,
    and their ratios.  `size`: the pose size [B] a bare-first pair publishes (an earlier
    pair's); the first pair is swarm-first, so there is always one.  `loaded`: then also
    bare Zenoh beside a load of the swarm's extra CPU (its cores less the baseline's),
    `loaded_*` and `loaded_ratio_*` (the swarm's latency over that run's)."""
    def swarm() -> dict[str, float]:
        return swarm_stats(n, duration, chain, topology, traffic, spacing)

    if swarm_first(i) or size is None:
        run = swarm()
        run |= bare_stats(n, duration, topology, traffic, spacing, run["pose_bytes"])
    else:
        base = bare_stats(n, duration, topology, traffic, spacing, size)
        run = swarm() | base
    run["swarm_first"] = float(swarm_first(i) or size is None)
    run["ratio_p50"] = run["lat_p50_ms"] / run["bare_p50_ms"]
    run["ratio_p99"] = run["lat_p99_ms"] / run["bare_p99_ms"]
    if loaded:
        extra = run["cpu_cores"] - run["bare_cpu_cores"]
        run |= bare_stats(n, duration, topology, traffic, spacing, run["pose_bytes"],
                          extra if math.isfinite(extra) else 0.0, prefix="loaded")
        run["loaded_ratio_p50"] = run["lat_p50_ms"] / run["loaded_p50_ms"]
        run["loaded_ratio_p99"] = run["lat_p99_ms"] / run["loaded_p99_ms"]
    return run


BARE_SUB = """
import sys, time, zenoh, json
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"'); conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("listen/endpoints", json.dumps([sys.argv[1]]))
got = []
with zenoh.open(conf) as s:
    sub = s.declare_subscriber("bench/bare", lambda smp: got.append(time.time() - float(
        bytes(smp.payload.to_bytes())[:20].decode())))
    print("ready", flush=True)
    sys.stdin.readline()
print(json.dumps(got), flush=True)
"""


def bare_zenoh_latency(count: int = 200, rate: float = 10.0) -> tuple[float, float]:
    """One-way latency [ms] of a bare Zenoh pub/sub between two processes, 150 B at `rate`."""
    from manet_mesh.swarm.launcher import free_port
    from manet_mesh.swarm.transport import zenoh_config

    ep = f"tcp/127.0.0.1:{free_port()}"
    sub = subprocess.Popen([sys.executable, "-c", BARE_SUB, ep], stdin=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True)
    try:
        assert sub.stdout is not None and sub.stdin is not None
        sub.stdout.readline()
        import zenoh

        with zenoh.open(zenoh_config(connect=[ep])) as s:
            pub = s.declare_publisher("bench/bare")
            time.sleep(1.0)  # let the link come up before timing (not synchronisation of data)
            for _ in range(count):
                pub.put(f"{time.time():<20.6f}".encode() + b"x" * 130)
                time.sleep(1.0 / rate)  # the publication rate under test
        sub.stdin.write("\n")
        sub.stdin.flush()
        lat = [x * 1e3 for x in json.loads(sub.stdout.readline())]
    finally:
        sub.kill()
        sub.wait()
    return percentile(lat, 0.5), percentile(lat, 0.99)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="7,10,20,50")
    ap.add_argument("--rt-sizes", default="10x6,48x6,98:60",
                    help="real-time runs, antennas per run: N[:D][xK] runs size N for D sim "
                    "s, K times (each paired with its own bare-Zenoh baseline, the order "
                    "alternating; 6 pairs give a 95 %% interval)")
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--rt-duration", type=float, default=15.0)
    ap.add_argument("--chain", choices=("election", "supervisor"), default="election",
                    help="chain owner of the runs (the launcher's default: election)")
    ap.add_argument("--topology", choices=("auto", "mesh", "router"), default="auto",
                    help="Zenoh topology of the runs (auto: the launcher's rule, per size)")
    ap.add_argument("--traffic", choices=("neighbours", "everyone"), default="neighbours",
                    help="real time: neighbour-only traffic or full fan-out")
    ap.add_argument("--spacing", type=float, default=14.0,
                    help="real time: distance between neighbouring antennas of the line [m] "
                    "(14: each hears only its chain neighbours, inside the comfort zone)")
    ap.add_argument("--start-scenario", default="two-walls",
                    help="the scenario whose launch-to-t0 is measured ('' for none)")
    ap.add_argument("--loaded-baseline", action="store_true",
                    help="real time: also run each pair's bare Zenoh beside a synthetic load "
                    "of the swarm's extra CPU (benchmarks/cpu_load.py): is a ratio the "
                    "swarm's message path or the load it puts on the host? (adds a run a pair)")
    ap.add_argument("--json", metavar="PATH", help="also write the figures here")
    a = ap.parse_args()
    figures: dict[str, float | int | str] = {"chain": a.chain, "topology": a.topology,
                                             "traffic": a.traffic, "spacing_m": a.spacing}
    print(f"chain owner: {a.chain}", flush=True)
    for n in (int(x) for x in a.sizes.split(",") if x):
        try:
            rate = lockstep_rate(n, a.steps, a.chain, concrete_topology(a.topology, n + 2))
        except RuntimeError as exc:  # a failed size is a result too: report it, go on
            print(f"lockstep  {n:3d} antennas: FAILED: {exc}", flush=True)
            figures[f"lockstep_{a.chain}_steps_per_s_{n}"] = float("nan")
            continue
        print(f"lockstep  {n:3d} antennas: {rate:7.1f} steps/s", flush=True)
        figures[f"lockstep_{a.chain}_steps_per_s_{n}"] = rate  # n antennas
    p50, p99 = bare_zenoh_latency()
    print(f"bare zenoh pub/sub, 2 processes: one-way p50 {p50:.2f} ms  p99 {p99:.2f} ms",
          flush=True)
    figures["bare_zenoh_p50_ms"], figures["bare_zenoh_p99_ms"] = p50, p99
    if a.start_scenario:
        start = start_to_t0(a.start_scenario, 3.0)
        figures[f"start_to_t0_s_{a.start_scenario.replace('-', '_')}"] = start
        print(f"start      {a.start_scenario}: sim t = 0 {start:.1f} s after launch", flush=True)
    for n, duration, repeats in parse_sizes(a.rt_sizes, a.rt_duration):
        topology = concrete_topology(a.topology, n + 2)
        procs = n + 2
        runs: list[dict[str, float]] = []
        size: float | None = None
        for i in range(repeats):
            run = realtime_pair(i, n, duration, a.chain, topology, a.traffic, a.spacing, size,
                                a.loaded_baseline)
            size = size if size is not None else run["pose_bytes"]
            print_run(n, topology, duration, run)
            runs.append(run)
            for key in ("ratio_p50", "ratio_p99", "missed_pct", "lat_p50_ms", "bare_p50_ms",
                        "loaded_ratio_p50", "loaded_ratio_p99"):
                if key in run:
                    figures[f"realtime_{key}_{procs}_run{i + 1}"] = run[key]
        st = combine(runs)
        for key, value in st.items():
            figures[f"realtime_{key}_{procs}"] = value  # n + 2 processes
        figures[f"realtime_missed_fraction_{procs}"] = st["missed_pct"] / 100.0
        figures[f"pose_latency_p50_ms_{procs}"] = st["lat_p50_ms"]
        figures[f"pose_latency_p99_ms_{procs}"] = st["lat_p99_ms"]
        figures[f"pose_latency_all_p50_ms_{procs}"] = st["lat_all_p50_ms"]
        figures[f"pose_latency_all_p99_ms_{procs}"] = st["lat_all_p99_ms"]
        figures[f"pose_latency_loop_p50_ms_{procs}"] = st["loop_p50_ms"]
        figures[f"pose_latency_loop_p99_ms_{procs}"] = st["loop_p99_ms"]
        figures[f"bare_latency_p50_ms_{procs}"] = st["bare_p50_ms"]
        figures[f"bare_latency_p99_ms_{procs}"] = st["bare_p99_ms"]
        figures[f"rss_mb_median_{procs}"] = st["rss_mb_median"]
        figures[f"realtime_cpu_cores_{procs}"] = st["cpu_cores"]
        figures[f"bare_cpu_cores_{procs}"] = st["bare_cpu_cores"]
        figures[f"realtime_cpu_main_cores_{procs}"] = st["cpu_main_cores"]
        figures[f"bare_cpu_main_cores_{procs}"] = st["bare_cpu_main_cores"]
        figures[f"start_to_t0_s_{procs}"] = st["start_to_t0_s"]
        figures[f"realtime_duration_s_{procs}"] = duration
        figures[f"topology_{procs}"] = topology
        figures[f"realtime_runs_{procs}"] = repeats
        for key in TARGETS:
            if procs in TARGET_PROCESSES:
                figures[f"realtime_{key}_verdict_{procs}"] = verdict(st, key)
        if repeats > 1:
            print(f"realtime  {procs} processes, {repeats} pairs: worst missed "
                  f"{st['missed_pct']:.2f}%; bridge "
                  f"{'held in every run' if st['bridge_held'] else 'BROKEN in a run'}",
                  flush=True)
            for key in (k for k in RATIOS if k in st):
                rs = [r[key] for r in runs]
                target = (f"; target <= {TARGETS[key]:g}x: {verdict(st, key)}"
                          if procs in TARGET_PROCESSES and key in TARGETS else "")
                print(f"          {key}: median {st[key]:.2f} (95 % CI "
                      f"{st[key + '_ci_low']:.2f}-{st[key + '_ci_high']:.2f}; pairs "
                      f"{min(rs):.2f}-{max(rs):.2f}){target}", flush=True)
    write_json(a.json, figures)


def print_run(n: int, topology: str, duration: float, st: dict[str, float]) -> None:
    print(f"realtime  {n:3d} antennas ({n + 2} processes, {topology}, {duration:g} s): "
          f"sim t = 0 {st['start_to_t0_s']:.1f} s after launch; bridge "
          f"{'held' if st['bridge_held'] else 'BROKEN'}; missed deadlines "
          f"{st['missed_pct']:5.2f}% of {st['steps']:.0f} steps; pose latency p50 "
          f"{st['lat_p50_ms']:.2f} ms p99 {st['lat_p99_ms']:.2f} ms (the whole run: "
          f"{st['lat_all_p50_ms']:.2f} / {st['lat_all_p99_ms']:.2f} ms; bare Zenoh, same "
          f"shape: {st['bare_p50_ms']:.2f} / {st['bare_p99_ms']:.2f} ms; ratio "
          f"{st['ratio_p50']:.2f} / {st['ratio_p99']:.2f}); to the node loop "
          f"{st['loop_p50_ms']:.2f} / {st['loop_p99_ms']:.2f} ms; RSS median "
          f"{st['rss_mb_median']:.0f} MB; CPU {st['cpu_cores']:.2f} cores, main threads "
          f"{st['cpu_main_cores']:.2f} (bare Zenoh {st['bare_cpu_cores']:.2f}, "
          f"{st['bare_cpu_main_cores']:.2f}); status {st['status']:.0f}", flush=True)
    if "loaded_p50_ms" in st:
        print(f"          bare Zenoh beside a load of the swarm's extra CPU: "
              f"{st['loaded_p50_ms']:.2f} / {st['loaded_p99_ms']:.2f} ms, CPU "
              f"{st['loaded_cpu_cores']:.2f} cores; ratio {st['loaded_ratio_p50']:.2f} / "
              f"{st['loaded_ratio_p99']:.2f}", flush=True)


if __name__ == "__main__":
    main()
