"""`manet-mesh launch`: the swarm as separate OS processes, and everything around them.

Processes you start, you stop: the nodes run in one process group of their own (the first
child leads it), their PIDs are written to OUT/pids.json as soon as they run, and every exit
path of the launcher (normal end, a failure, Ctrl-C, SIGTERM) ends the group: SIGTERM, then
SIGKILL after a grace period.  If the launcher itself is SIGKILLed, each node notices that its
parent is gone (PR_SET_PDEATHSIG and a parent-PID check) and exits.  A node that dies during
the run is reported (a `node_lost` event with its exit status) and the run goes on.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

from manet_mesh.swarm.faults import Action, FaultSchedule
from manet_mesh.swarm.hosts import LEADER, local_names
from manet_mesh.swarm.options import flag_value, node_argv, to_json
from manet_mesh.swarm.plan import LaunchPlan
from manet_mesh.swarm.resources import RESOURCES_CSV, ResourceSampler
from manet_mesh.swarm.restart import Restart, RestartSchedule

GRACE = 5.0  # SIGTERM -> SIGKILL [wall s]
CONNECT_WAIT = 30.0  # --connect: how long another host's router may take to answer [wall s]
HELPERS = ("router", "zygote")  # pids.json names of processes that are not nodes


@dataclass
class Child:
    name: str
    proc: Any  # subprocess.Popen, or a node forked by the zygote (zygote.ForkedProc)
    lost_reported: bool = False


def free_port() -> int:
    """A free loopback TCP port below 32768 (ephemeral ports start above and collide)."""
    rng = random.Random()
    for _ in range(200):
        port = rng.randrange(20000, 32000)
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise RuntimeError("no free loopback port in 20000-32000")


def module_of(name: str) -> str:
    return {"base": "agents.base_station", "agent": "agents.agent"}.get(name, "agents.antenna")


class Launcher:
    def __init__(self, plan: LaunchPlan, out: Path, *, startup_timeout: float = 120.0) -> None:
        self.plan, self.sc, self.out, self.opts = plan, plan.scenario, out, plan.options
        self.startup_timeout = startup_timeout  # [wall s]
        self.run_id = self.opts.run_id or f"{self.sc.name}-{uuid.uuid4().hex[:8]}"
        # this host's part of the swarm (--nodes; all of it by default), and the host that
        # runs the base announces the start (hosts.py)
        self.local = local_names(self.sc, self.opts)
        self.leads_start = LEADER in self.local
        if self.opts.connect is not None:  # another host's router (hosts.py)
            self.port = 0
            self.hub = self.opts.connect
        else:  # TLS certificates name localhost (security/certs.py)
            self.port = free_port()
            self.hub = (f"tls/localhost:{self.port}" if self.opts.secure is not None
                        else f"tcp/127.0.0.1:{self.port}")
        self.children: list[Child] = []
        self.pgid: int | None = None
        self.events: list[dict[str, Any]] = []
        self.interrupted = False
        self.t0_wall = 0.0  # realtime: wall time of sim t = 0 [s]; nan until announced
        self.started_wall = time.time()  # [s]
        self._start_payload: bytes | None = None
        self._announced = -math.inf  # when the start was last announced [wall s]
        self.killed_at: dict[str, float] = {}  # by a scheduled --kill, at sim t [s]
        self.restarts: dict[str, int] = {}  # --restart: starts so far after the first
        self.extra_groups: set[int] = set()  # process groups of restarts that needed one
        self.sampler: ResourceSampler | None = None  # /proc of the children, once a wall s
        self.router: Child | None = None  # --topology router: our Zenoh router process
        self.zygote: Any = None  # --spawn zygote: the fork server (zygote.ZygoteHost)
        self.zygote_child: Child | None = None

    def _argv(self, name: str, t0: float, parent: int | None = None) -> list[str]:
        """A node's command line; `parent`: the PID it must die with (default: this one)."""
        argv = [sys.executable, "-m", module_of(name), "--scenario", self.sc.source,
                "--run-id", self.run_id, "--run-dir", str(self.out),
                *(["--await-start"] if math.isnan(t0) else ["--t0", repr(t0)]),
                "--parent-pid", str(parent or os.getpid()),
                "--startup-timeout", repr(self.startup_timeout), *node_argv(self.opts)]
        if name == "base" and self.opts.topology != "router":
            argv += ["--listen", self.hub]
        else:  # with a router every node is its client
            argv += ["--connect", self.hub]
        if name.startswith("antenna-"):
            argv += ["--name", name]
        if self.opts.clock == "lockstep":  # the node kills itself on the step (kill_step)
            for f in self.plan.faults:
                if f.kind == "kill" and f.node == name:
                    self.killed_at[name] = math.ceil(f.at / self.sc.T - 1e-9) * self.sc.T
        return argv

    def start(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        # Realtime: sim t = 0 is announced once every node is ready (announce_start); until
        # then run.json says t0_wall null.  Lockstep and virtual time do not read it.
        self.t0_wall = math.nan if self.opts.clock == "realtime" else time.time()
        self._write_run_json()
        if self.opts.nemesis is not None:  # the drawn schedule, also in run.json "faults"
            for f in self.plan.faults:
                print(f"launch: fault {f.spec()}", file=sys.stderr)
        # One BLAS thread: the nodes' algebra is 2 x 2 (more threads cost memory and CPU),
        # and the zygote must not hold threads when it forks.
        env = dict(os.environ, PYTHONUNBUFFERED="1", OPENBLAS_NUM_THREADS="1",
                   OMP_NUM_THREADS="1")
        (self.out / "nodes").mkdir(parents=True, exist_ok=True)
        if self.opts.topology == "router" and self.opts.connect is None:
            self._start_router(env)
        elif self.opts.connect is not None:  # another host's router: it must answer first
            from manet_mesh.swarm.router import wait_until_listening

            try:
                wait_until_listening(self.hub, time.monotonic() + min(self.startup_timeout,
                                                                      CONNECT_WAIT))
            except TimeoutError:
                raise RuntimeError(
                    f"the router {self.hub} (--connect) does not answer within "
                    f"{CONNECT_WAIT:g} s: start `manet-mesh router --listen ...` on its host "
                    "first") from None
        if self.opts.spawn == "zygote":
            self._start_zygote(env)
        for spec in self.sc.nodes:
            if spec.name not in self.local:
                continue  # another host runs it
            stderr = self.out / "nodes" / f"{spec.name}.stderr"
            if self.zygote is not None:
                argv = self._argv(spec.name, self.t0_wall, parent=self.zygote.pid)
                proc: Any = self.zygote.spawn(spec.name, module_of(spec.name), argv[3:],
                                              str(stderr), self.pgid or 0)
            else:
                with stderr.open("wb") as err:
                    proc = subprocess.Popen(
                        self._argv(spec.name, self.t0_wall), stdin=subprocess.DEVNULL,
                        stdout=err, stderr=subprocess.STDOUT, env=env,
                        process_group=0 if self.pgid is None else self.pgid)
            if self.pgid is None:
                self.pgid = proc.pid
            self.children.append(Child(spec.name, proc))
            self._write_pids()
        if self.zygote is not None:
            self.zygote.close()  # no more forks (a restart execs its node afresh)
        realtime = self.opts.clock == "realtime"
        self.sampler = ResourceSampler(
            self.out / RESOURCES_CSV,
            sim_time=(lambda wall: (wall - self.t0_wall) * self.opts.speed) if realtime
            else None)
        self.sample()

    def _write_run_json(self) -> None:
        t0 = None if math.isnan(self.t0_wall) else self.t0_wall
        tmp = self.out / "run.json.tmp"
        with tmp.open("w") as fh:
            json.dump({"run_id": self.run_id, "key_prefix": f"manet/{self.run_id}",
                       "zenoh_endpoints": [self.hub], "scenario": self.sc.name,
                       "scenario_source": self.sc.source, "seed": self.sc.seed,
                       "options": to_json(self.opts), "t0_wall": t0,
                       "topology": self.opts.topology, "nodes": list(self.local),
                       "secure": self.opts.secure is not None,
                       "faults": [f.spec() for f in self.plan.faults]}, fh, indent=2)
        tmp.replace(self.out / "run.json")  # a reader never sees half a file

    def announce_start(self, mon: Any) -> None:
        """Real time: once the monitor sees every node's liveliness token (each declares it
        when ready), fix t0 a short margin ahead, record it, and announce it (startmsg.py);
        `keep_announcing` repeats it until t0.  TimeoutError after the startup timeout."""
        from manet_mesh.swarm.startmsg import encode_start, margin

        names = {n.name for n in self.sc.nodes}
        deadline = time.monotonic() + self.startup_timeout
        while not names <= mon.live:
            if time.monotonic() > deadline:
                raise TimeoutError(f"launch: nodes never came alive: {sorted(names - mon.live)}")
            if not self.poll():
                raise RuntimeError("launch: every node ended before the start")
            mon.update(timeout=0.05)
            self.sample()
        self.t0_wall = time.time() + margin(len(names))
        self._write_run_json()
        self._start_payload = encode_start(self.t0_wall)
        self.keep_announcing(mon)
        print(f"launch: every node ready {time.time() - self.started_wall:.1f} s after launch; "
              f"sim t = 0 in {self.t0_wall - time.time():.1f} s", file=sys.stderr)

    def await_start(self, mon: Any) -> None:
        """Real time on a host without the base: sim t = 0 is what the base's host announces
        (the monitor hears it as the nodes do); TimeoutError after the startup timeout."""
        deadline = time.monotonic() + self.startup_timeout
        while mon.t0 is None:
            if time.monotonic() > deadline:
                raise TimeoutError("launch: no start announced by the host that runs the base "
                                   f"within {self.startup_timeout:g} s (is it running, with "
                                   f"--run-id {self.run_id}?)")
            if not self.poll():
                raise RuntimeError("launch: every node ended before the start")
            mon.update(timeout=0.05)
            self.sample()
        self.t0_wall = float(mon.t0)
        self._write_run_json()
        print(f"launch: start announced {time.time() - self.started_wall:.1f} s after launch; "
              f"sim t = 0 in {self.t0_wall - time.time():.1f} s", file=sys.stderr)

    def keep_announcing(self, mon: Any) -> None:
        """Send the start announcement again (every REPEAT s) until t0 has passed."""
        from manet_mesh.swarm.startmsg import REPEAT

        now = time.time()
        if self._start_payload is None or now > self.t0_wall + REPEAT:
            return
        if now - self._announced >= REPEAT:
            mon.tr.publish_start(self._start_payload)
            self._announced = now

    def _start_zygote(self, env: dict[str, str]) -> None:
        """The fork server (zygote.py) in the swarm's process group: it imports the node
        stack once and forks every node from it."""
        from manet_mesh.swarm.zygote import ZygoteHost

        self.zygote = ZygoteHost(env, self.out / "zygote.stderr",
                                 process_group=self.pgid or 0, timeout=self.startup_timeout)
        if self.pgid is None:
            self.pgid = self.zygote.pid
        self.zygote_child = Child("zygote", self.zygote.proc)
        self._write_pids()

    def _start_router(self, env: dict[str, str]) -> None:
        """The router leads the process group; the nodes start once it listens (a client
        session fails at open when its router does not answer)."""
        from manet_mesh.swarm.router import wait_until_listening

        argv = [sys.executable, "-m", "manet_mesh.swarm.router", "--listen", self.hub,
                "--parent-pid", str(os.getpid())]
        if self.opts.secure is not None:  # mutual TLS and the run's access control
            argv += ["--secure", self.opts.secure, "--run-id", self.run_id,
                     "--scenario", self.sc.source]
        with (self.out / "router.stderr").open("wb") as err:
            proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=err,
                                    stderr=subprocess.STDOUT, env=env, process_group=0)
        self.pgid = proc.pid
        self.router = Child("router", proc)
        self._write_pids()
        wait_until_listening(self.hub, time.monotonic() + self.startup_timeout,
                             alive=lambda: proc.poll() is None)

    def _ours(self) -> list[tuple[str, int]]:
        """The children not yet reaped (a PID stays ours until then), and this process."""
        return [("launcher", os.getpid())] + [
            (c.name, c.proc.pid) for c in self._all() if c.proc.returncode is None]

    def _all(self) -> list[Child]:
        """Every child: the router (if any), then the nodes' processes."""
        helpers = [c for c in (self.router, self.zygote_child) if c is not None]
        return helpers + self.children

    def sample(self) -> None:
        """CPU and RSS of every node process into OUT/resources.csv, about once a wall
        second (swarm/resources.py); call it from any loop that waits on the run."""
        if self.sampler is not None:
            self.sampler.maybe_sample(self._ours)

    def _write_pids(self) -> None:
        """name -> pid of its current process (a restarted node's latest)."""
        with (self.out / "pids.json").open("w") as fh:
            json.dump({c.name: c.proc.pid for c in self._all()}, fh, indent=2)

    def poll(self) -> bool:
        """Report newly dead nodes; True while any node still runs."""
        running = False
        r = self.router
        if r is not None and r.proc.poll() is not None and not r.lost_reported:
            r.lost_reported = True  # the nodes lose each other: the run will show it
            self.events.append({"t": None, "node": "router", "kind": "router_lost",
                                "detail": f"exit status {r.proc.returncode}",
                                "fields": {"exit_status": r.proc.returncode}})
            print(f"launch: the router (pid {r.proc.pid}) ended with status "
                  f"{r.proc.returncode}", file=sys.stderr)
        for c in self.children:
            rc = c.proc.poll()
            if rc is None:
                running = True
            elif not c.lost_reported:
                c.lost_reported = True
                if rc != 0:  # t None: the merge puts it at the node's last logged state
                    self.events.append({"t": self.killed_at.get(c.name), "node": c.name,
                                        "kind": "node_lost", "detail": f"exit status {rc}",
                                        "fields": {"exit_status": rc}})
                    print(f"launch: {c.name} (pid {c.proc.pid}) ended with status {rc}",
                          file=sys.stderr)
        return running

    def inject(self, action: Action, t: float) -> None:
        """Send a scheduled fault's signal to its node, by PID, and record it at sim `t`."""
        child = self.current(action.node)
        detail = action.detail
        sent = child.proc.poll() is None
        if not sent:
            detail += f"; not sent: the process had already ended ({child.proc.returncode})"
        else:
            with contextlib.suppress(ProcessLookupError):
                os.kill(child.proc.pid, action.signal)
            if action.signal == signal.SIGKILL:
                self.killed_at[action.node] = t
        self.events.append({"t": t, "node": action.node, "kind": action.kind, "detail": detail,
                            "fields": {"fault": action.fault, "signal": action.signal_name,
                                       "sent": sent}})
        print(f"launch: t={t:.1f} s {action.node}: {detail}", file=sys.stderr)

    def current(self, name: str) -> Child:
        """The latest process of node `name` (a restarted node has several)."""
        return next(c for c in reversed(self.children) if c.name == name)

    def last_position(self, name: str) -> tuple[float, float] | None:
        """Where node `name` was at its last logged state [m], from its latest node log (a
        log cut by SIGKILL is read up to the cut); None if it logged none."""
        from manet_mesh.runlog.nodelog import node_log_path, read_node_log

        k = self.restarts.get(name, 0)
        path = node_log_path(self.out, name, f".r{k}" if k else "")
        try:
            states = read_node_log(path, ["state"]).leaf("state")
        except (OSError, ValueError):
            return None
        if not states:
            return None
        pos = states[-1]["pos"]
        return float(pos[0]), float(pos[1])

    def restart(self, r: Restart, t: float) -> None:
        """`--restart NAME@T`: SIGKILL the node if it still runs, then start it again where it
        was, as its next start (nodes/<name>.r<k>.mcap), in the swarm's process group."""
        child = self.current(r.node)
        # the fault this restart heals: the node's latest kill (else the restart's own kill)
        kills = [f for f in self.plan.faults if f.kind == "kill" and f.node == r.node
                 and f.at <= r.at]
        healed = max(kills, key=lambda f: f.at).spec() if kills else r.spec()
        if child.proc.poll() is None:
            healed = r.spec()
            with contextlib.suppress(ProcessLookupError):
                os.kill(child.proc.pid, signal.SIGKILL)
            child.proc.wait()
            self.killed_at[r.node] = t
            self.events.append({"t": t, "node": r.node, "kind": "fault_injected",
                                "detail": f"SIGKILL before the restart ({r.spec()})",
                                "fields": {"fault": r.spec(), "signal": "SIGKILL",
                                           "sent": True}})
        self.poll()  # report the old process's end before its successor starts
        pos = self.last_position(r.node)
        k = self.restarts.get(r.node, 0) + 1
        self.restarts[r.node] = k
        argv = [*self._argv(r.node, self.t0_wall), "--start-number", str(k)]
        if pos is not None:
            argv += flag_value("--start-pos", f"{pos[0]!r},{pos[1]!r}")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with (self.out / "nodes" / f"{r.node}.r{k}.stderr").open("wb") as err:
            try:
                proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=err,
                                        stderr=subprocess.STDOUT, env=env,
                                        process_group=self.pgid)
            except PermissionError:  # every member of the group is gone: a group of its own
                proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=err,
                                        stderr=subprocess.STDOUT, env=env, process_group=0)
                self.extra_groups.add(proc.pid)
        self.children.append(Child(r.node, proc))
        self._write_pids()
        self.events.append({"t": t, "node": r.node, "kind": "fault_ended",
                            "detail": f"started again as pid {proc.pid} ({r.spec()})",
                            "fields": {"fault": healed, "signal": "respawn", "sent": True}})
        self.events.append({"t": t, "node": r.node, "kind": "node_restarted",
                            "detail": f"start {k} at {pos}", "fields": {
                                "fault": r.spec(), "restart": k, "pid": proc.pid}})
        print(f"launch: t={t:.1f} s {r.node}: restarted as pid {proc.pid} ({r.spec()})",
              file=sys.stderr)

    def stop(self) -> None:
        """End the whole group: SIGTERM, then SIGKILL what is left after GRACE seconds (a
        paused node is resumed first, so that it can end cleanly too).  With a router the
        nodes are asked first, by PID, and the router only once they are gone: their last
        messages (Bye, the final log flush's peers) travel through it."""
        if self.sampler is not None:
            self.sampler.close()
        if self.pgid is None:
            return
        groups = [self.pgid, *sorted(self.extra_groups)]
        deadline = time.monotonic() + GRACE
        if self.router is not None:
            for c in self.children:
                if c.proc.poll() is None:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(c.proc.pid, signal.SIGCONT)
                        os.kill(c.proc.pid, signal.SIGTERM)
            self._wait(self.children, deadline)
        for g in groups:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(g, signal.SIGCONT)
                os.killpg(g, signal.SIGTERM)
        self._wait(self._all(), max(deadline, time.monotonic() + 1.0))
        for g in groups:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(g, signal.SIGKILL)
        for c in self._all():
            c.proc.wait()
        if self.router is not None:
            self.router.lost_reported = True  # stopped by us: not a loss
        if self.zygote is not None:  # its reader has seen every report by now
            self.zygote.wait_until(lambda: self.zygote.gone, GRACE)
        self.poll()

    @staticmethod
    def _wait(children: list[Child], deadline: float) -> None:
        for c in children:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))


def run_launch(plan: LaunchPlan, out: Path, *, startup_timeout: float = 120.0
               ) -> tuple[int, Launcher]:
    """Start the swarm, watch it to the end, stop it on every path.  Returns (status,
    launcher): 0 the run ended, 1 a node exited with an error, 130 interrupted."""
    from manet_mesh.swarm.monitor import Monitor

    opts, scenario = plan.options, plan.scenario
    la = Launcher(plan, out, startup_timeout=startup_timeout)
    previous = signal.getsignal(signal.SIGTERM)

    def on_term(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    status = 0
    try:
        la.start()
        # real time: the launcher signals at the wall time of T; lockstep kills are the
        # nodes' own (NodeConfig.kill_at; validate() refuses a lockstep pause)
        here = set(la.local)  # another host's launcher carries out its nodes' faults
        faults = FaultSchedule(plan.faults if opts.clock == "realtime" else (), nodes=here)
        restarts = RestartSchedule(tuple(r for r in plan.restarts if r.node in here))
        if opts.clock == "virtual":
            _watch_virtual(la, plan)
            return _status(la, status)
        with Monitor(la.run_id, la.hub, scenario, progress=opts.progress,
                     topology=opts.topology, secure=opts.secure) as mon:
            if opts.clock == "realtime" and la.leads_start:
                la.announce_start(mon)
            elif opts.clock == "realtime":
                la.await_start(mon)
            while la.poll() or restarts.pending:
                la.keep_announcing(mon)
                busy = faults.pending or restarts.pending or time.time() < la.t0_wall + 1.0
                mon.update(timeout=0.02 if busy else 0.5)  # [wall s]
                la.sample()
                if busy:
                    t = (time.time() - la.t0_wall) * opts.speed  # [sim s]
                    for action in faults.due(t):
                        la.inject(action, t)
                    for r in restarts.due(t):
                        la.restart(r, t)
            for t, action in faults.left_over():
                la.events.append({"t": t, "node": action.node, "kind": "fault_not_injected",
                                  "detail": f"{action.detail}: the run ended first",
                                  "fields": {"fault": action.fault,
                                             "signal": action.signal_name}})
            mon.finish()
    except KeyboardInterrupt:
        la.interrupted = True
        status = 130
        print("launch: interrupted, stopping every node", file=sys.stderr)
    finally:
        la.stop()
        signal.signal(signal.SIGTERM, previous)
    return _status(la, status)


def _status(la: Launcher, status: int) -> tuple[int, Launcher]:
    # A node killed by a signal is an injected fault the run survives (node_lost says so);
    # a node that exited with an error status is a failure of the run.
    if status == 0 and any((c.proc.returncode or 0) > 0 for c in la.children):
        status = 1
    return status, la


def _watch_virtual(la: Launcher, plan: LaunchPlan) -> None:
    """Host the virtual clock's coordinator until every node has ended (faults land at the
    coordinator's keys: nothing is signalled from here)."""
    from manet_mesh.swarm.monitor import Monitor
    from manet_mesh.swarm.virtual import barrier_phases
    from manet_mesh.swarm.vthost import CoordinatorHost

    names = [n.name for n in la.sc.nodes]
    # the lookahead is the smallest delay of any radio message: the run's T_c, or less in a
    # degrade window (LinkModel.min_delay)
    with (CoordinatorHost(la.run_id, la.hub, names, plan.faults, lookahead=plan.lookahead,
                          step=la.sc.T, barriers=barrier_phases(names, la.sc.T, la.opts.phases),
                          topology=la.opts.topology, secure=la.opts.secure) as host,
          Monitor(la.run_id, la.hub, la.sc, progress=la.opts.progress,
                  topology=la.opts.topology, secure=la.opts.secure) as mon):
        shown = time.monotonic()
        try:
            while la.poll():
                host.pump(0.05)  # [wall s]
                la.sample()
                la.killed_at.update(host.killed_at)  # before poll reports the death
                for c in la.children:
                    if c.proc.returncode is not None:
                        host.exited(c.name)
                if time.monotonic() - shown > 0.5:
                    mon.update(timeout=0.0)
                    shown = time.monotonic()
        finally:
            host.end()
        mon.finish()
        line = host.speed_line()
        if line is not None:
            print(f"launch: {line}", file=sys.stderr)
