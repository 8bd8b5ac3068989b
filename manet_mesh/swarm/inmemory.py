"""A whole swarm of real NodeProcess objects in one Python process, over a MemoryBus.

The same node runtime as `manet-mesh launch` (process.py, clocks.py, electionport.py,
outbox.py), without Zenoh, subprocesses or wall-clock waits, so that its behaviour can be
tested in a fraction of a second per case:
- lockstep: every node runs its own lockstep loop in a thread; the barrier makes the outcome
  independent of thread scheduling, which is what the lockstep clock promises;
- virtual: the discrete-event driver (`run_virtual`): one thread, the virtual clock's own
  coordinator and node agendas (coordinator.py, virtual.py), exactly as a launched
  `--clock virtual` run uses them, so the two produce identical logs;
- realtime: one thread steps every node on a fake wall clock that jumps from one due event
  (a node's control step, an election delivery or timer) to the next, so a real-time run is
  deterministic here.  Inbound items are handled at those events, in node order.
Each node writes its own MCAP log to `run_dir/nodes/<name>.mcap`, as in a launched run.
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from manet_mesh.runlog.nodelog import NodeLogWriter
from manet_mesh.scenario import Scenario
from manet_mesh.swarm.clocks import RealtimeStepper, SelfKillError
from manet_mesh.swarm.coordinator import Coordinator
from manet_mesh.swarm.faults import Fault
from manet_mesh.swarm.grants import Grant
from manet_mesh.swarm.memory import MemoryBus
from manet_mesh.swarm.options import resolve
from manet_mesh.swarm.plan import run_faults, traffic_grid, unicast_hops
from manet_mesh.swarm.process import NodeConfig, NodeProcess
from manet_mesh.swarm.virtual import VirtualAgenda, barrier_phases, canonical, min_link_delay

T0_WALL = 1_000_000.0  # fake wall time of sim t = 0 [s since epoch]


def _raise_self_kill() -> None:
    raise SelfKillError("killed at the coordinator's key")


@dataclass
class FakeWall:
    """A wall clock that moves only when told to."""

    now: float = T0_WALL  # [s]

    def time(self) -> float:
        return self.now

    def monotonic(self) -> float:
        return self.now


@dataclass
class InMemorySwarm:
    scenario: Scenario
    run_dir: Path
    options: Mapping[str, Any] = field(default_factory=dict)  # run options, as a layer
    step_timeout: float = 5.0  # lockstep barrier: a deadlocked run fails this soon [wall s]
    lookahead: float | None = None  # virtual: window width [s]; None: the smallest delay

    def __post_init__(self) -> None:
        self.opts = resolve(self.options)
        sc = self.scenario if self.opts.seed is None else self.scenario.with_seed(self.opts.seed)
        self.scenario = sc
        self.bus = MemoryBus()
        self.wall = FakeWall() if self.opts.clock == "realtime" else None
        self.names = [n.name for n in sc.nodes]
        self.procs: dict[str, NodeProcess] = {}
        self.errors: dict[str, BaseException] = {}
        self.killed: list[str] = []
        self.killed_at: dict[str, float] = {}  # virtual time: sim time of the kill [s]
        self._logs = contextlib.ExitStack()
        (self.run_dir / "nodes").mkdir(parents=True, exist_ok=True)

    def __enter__(self) -> InMemorySwarm:
        for name in self.names:
            tr = self.bus.transport(name, grid=traffic_grid(self.scenario, self.opts),
                                    every_pose=name == "base",
                                    unicast=unicast_hops(self.opts))
            log = self._logs.enter_context(NodeLogWriter(
                self.run_dir / "nodes" / f"{name}.mcap", name=name, run_id="mem",
                incarnation=tr.incarnation, clock=self.opts.clock))
            log.scenario(self.scenario.to_record())
            cfg = NodeConfig(name=name, scenario=self.scenario, run_id="mem",
                             run_dir=self.run_dir, listen="", connect=[], options=self.opts,
                             t0_wall=T0_WALL if self.wall else 0.0, startup_timeout=5.0,
                             step_timeout=self.step_timeout)
            self.procs[name] = NodeProcess(cfg, tr, log, wall=self.wall,
                                           die=lambda n=name: self.crash(n))  # type: ignore[misc]
        return self

    def __exit__(self, *exc: object) -> None:
        self._logs.close()

    def crash(self, name: str) -> None:
        """The node vanishes from the mesh, as a SIGKILLed process would."""
        self.killed.append(name)
        self.procs[name].stop()
        self.bus.crash(name)

    # -- lockstep ---------------------------------------------------------------------------
    def run_lockstep(self, until: Callable[[NodeProcess], None] | None = None) -> None:
        """Every node's lockstep loop in its own thread, to the end of the run."""
        def one(proc: NodeProcess) -> None:
            try:
                proc.run()
            except SelfKillError:
                return  # as a SIGKILL takes it: no goodbye
            except BaseException as exc:  # reported to the test, never swallowed
                self.errors[proc.cfg.name] = exc
            proc.finish()

        threads = [threading.Thread(target=one, args=(p,), name=n, daemon=True)
                   for n, p in self.procs.items()]
        for th in threads:
            th.start()
        for th in threads:
            th.join(timeout=self.step_timeout * 10)
        alive = [th.name for th in threads if th.is_alive()]
        if alive:
            for p in self.procs.values():
                p.stop()
            raise TimeoutError(f"in-memory lockstep nodes did not finish: {alive}")

    # -- virtual time -----------------------------------------------------------------------
    def run_virtual(self, max_windows: int = 10_000_000) -> int:
        """The discrete-event run to its end; how many windows it took.  Per window: every
        node's inbox is taken first (what was sent in the window before), then each node
        runs the window, then the coordinator gets the reports, in node order."""
        assert self.opts.clock == "virtual", "run_virtual needs clock = virtual"
        faults = self._faults()
        agendas = {n: VirtualAgenda(p) for n, p in self.procs.items()}
        la = next(iter(agendas.values())).lookahead if self.lookahead is None else self.lookahead
        coord = Coordinator(self.names, faults, lookahead=la, step=self.scenario.T,
                            barriers=barrier_phases(self.names, self.scenario.T,
                                                    self.opts.phases))
        grant: Grant | None = None
        for n, p in self.procs.items():
            p.drain()  # the liveliness tokens
            p.membership_frozen = True
            grant = coord.on_done(agendas[n].ready()) or grant
        windows = 0
        while grant is not None and not grant.end:
            windows += 1
            if windows > max_windows:
                raise TimeoutError(f"in-memory virtual run exceeded {max_windows} windows")
            inboxes = {n: canonical(self.bus.keys, self._take(n)) for n in agendas}
            reports = []
            for n, ag in list(agendas.items()):
                if ag.dying or ag.finished:  # I4: told in the window before; now it goes
                    del agendas[n]
                    if ag.dying:
                        self.killed_at[n] = ag.prev_t
                        self.crash(n)
                    continue
                reports.append(ag.window(grant, inboxes[n]))
            nxt: Grant | None = None
            for d in reports:
                nxt = coord.on_done(d) or nxt
            grant = nxt
        for p in self.procs.values():
            if p.cfg.name not in self.killed:
                p.finish()
        return windows

    def run_virtual_threads(self) -> int:
        """The multi-process protocol without Zenoh: every node runs the node loop of a
        launched node (`run_virtual`) in a thread of its own, and this thread hosts the
        coordinator over the bus, as the launcher does over Zenoh.  Whatever the threads'
        scheduling, the logs must equal `run_virtual`'s (a test).  Grants published."""
        from manet_mesh.swarm.grants import decode_done, encode_grant
        from manet_mesh.swarm.virtual import run_virtual

        assert self.opts.clock == "virtual", "run_virtual_threads needs clock = virtual"
        faults = self._faults()
        coord = Coordinator(self.names, faults, lookahead=min_link_delay(
            next(iter(self.procs.values())).link), step=self.scenario.T,
            barriers=barrier_phases(self.names, self.scenario.T, self.opts.phases))

        def one(proc: NodeProcess) -> None:
            try:
                run_virtual(proc)
            except SelfKillError:
                return
            except BaseException as exc:  # reported to the test, never swallowed
                self.errors[proc.cfg.name] = exc
            proc.finish()

        for p in self.procs.values():
            p.die = lambda p=p: (self.crash(p.cfg.name), _raise_self_kill())  # type: ignore
        threads = [threading.Thread(target=one, args=(p,), name=n, daemon=True)
                   for n, p in self.procs.items()]
        for th in threads:
            th.start()
        roster = frozenset(self.names)
        grants = 0
        try:
            while not coord.ended:
                if self.errors:
                    raise RuntimeError(f"virtual node failed: {self.errors}")
                try:
                    item = self.bus.dones.get(timeout=self.step_timeout)
                except Exception:
                    raise TimeoutError("in-memory virtual run: no report in time") from None
                d = decode_done(item.payload, roster)
                assert not isinstance(d, str), d
                g = coord.on_done(d)
                if g is not None:
                    grants += 1
                    self.bus.publish_grant(encode_grant(g))
        finally:
            for th in threads:
                th.join(timeout=self.step_timeout)
        alive = [th.name for th in threads if th.is_alive()]
        if alive:
            for p in self.procs.values():
                p.stop()
            raise TimeoutError(f"in-memory virtual nodes did not finish: {alive}")
        return grants

    def lost_events(self) -> list[dict[str, Any]]:
        """What a launcher records of the nodes it saw die (merge_run's extra_events)."""
        return [{"t": self.killed_at.get(n), "node": n, "kind": "node_lost",
                 "detail": "exit status -9 (killed in this process)",
                 "fields": {"exit_status": -9}} for n in self.killed]

    def _faults(self) -> list[Fault]:
        """The run's faults (flags, --faults, --nemesis; validated by plan_launch), for the
        coordinator, which takes the kills and pauses (link faults are the link model's)."""
        sc = self.scenario
        return list(run_faults(self.opts, self.names, self.opts.duration
                               if self.opts.duration is not None else sc.duration))

    def _take(self, name: str) -> list[Any]:
        tr = self.bus.members.get(name)
        items = []
        while tr is not None and not tr.inbox.empty():
            items.append(tr.inbox.get_nowait())
        return items

    # -- real time --------------------------------------------------------------------------
    def realtime_events(self) -> Iterator[float]:
        """Step every node on the fake wall clock; yields the sim time of each event so a test
        can act between events (crash a node, inject bytes, delay a wake-up)."""
        assert self.wall is not None, "realtime_events needs clock = realtime"
        speed = self.opts.speed
        running = {n: RealtimeStepper(p) for n, p in self.procs.items()}
        for p in self.procs.values():
            p.drain()  # the liveliness tokens
        while running:
            wakes = [s.next_wake() for s in running.values()]
            for n in running:
                port = self.procs[n].election
                if port is not None:
                    wakes.append(T0_WALL + port.next_wake() / speed)
            self.wall.now = max(self.wall.now, min(wakes))
            for n in list(running):
                proc = self.procs[n]
                if proc.stopping:
                    del running[n]
                    continue
                proc.drain()
                if proc.election is not None:
                    proc.election.between(proc.wall_sim(), proc.node.pos, proc.node.known,
                                          proc.alive())
                stepper = running[n]
                if stepper.next_wake() <= self.wall.now + 1e-9:
                    proc.drain()
                    if not stepper.step():
                        proc.finish()
                        del running[n]
            yield (self.wall.now - T0_WALL) * speed

    def run_realtime(self, max_events: int = 1_000_000) -> None:
        for i, _ in enumerate(self.realtime_events()):
            if i >= max_events:
                raise TimeoutError(f"in-memory realtime run exceeded {max_events} events")

    def sim_now(self) -> float:
        return math.nan if self.wall is None else (self.wall.now - T0_WALL) * self.opts.speed
