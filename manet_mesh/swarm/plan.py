"""Everything about a swarm run that can be refused is refused here, before any process starts.

`plan_launch` takes the scenario and the layered run options (config file, then command
line) and returns the run as it will happen, or raises naming what is wrong: an impossible
start, a lockstep election on a radio it cannot time, a fault that cannot be carried out.
Warnings (T_c >= T, an option that has no effect under the chosen clock) are returned, not
printed: the caller decides where they go.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from manet_mesh.initial import initial_positions
from manet_mesh.network.link import LinkModel
from manet_mesh.scenario import Scenario, ScenarioError
from manet_mesh.swarm.cells import CellGrid, grid_for
from manet_mesh.swarm.faults import Fault, link_windows, parse_fault, validate
from manet_mesh.swarm.hosts import check_hosts
from manet_mesh.swarm.options import OptionError, RunOptions, not_applying, resolve
from manet_mesh.swarm.restart import Restart, parse_restart, validate_restarts
from manet_mesh.swarm.skew import validate_skews


@dataclass(frozen=True)
class LaunchPlan:
    scenario: Scenario  # with the seed override applied
    options: RunOptions
    faults: tuple[Fault, ...]
    warnings: tuple[str, ...]
    restarts: tuple[Restart, ...] = ()  # real time: the launcher respawns these

    @property
    def duration(self) -> float:  # [sim s]
        o = self.options
        return o.duration if o.duration is not None else self.scenario.duration

    @property
    def lookahead(self) -> float:
        """[s] the virtual clock's lookahead: the smallest delay any radio message of this
        run can have, degrade windows included."""
        return link_model(self.scenario, self.options, self.faults).min_delay()


def run_faults(opts: RunOptions, names: Sequence[str], duration: float) -> tuple[Fault, ...]:
    """Every fault of the run, in one list: the flags, then the --faults file's entries, then
    the --nemesis draw (each node computes the same list from the same options).  Parsing
    errors raise ValueError (ScenarioError for the file), naming the flag or the entry."""
    from manet_mesh.swarm.faultfile import load_fault_file
    from manet_mesh.swarm.nemesis import draw, parse_nemesis

    faults = [parse_fault("kill", k) for k in opts.kill]
    faults += [parse_fault("pause", p) for p in opts.pause]
    faults += [parse_fault("partition", p) for p in opts.partition]
    faults += [parse_fault("degrade", d) for d in opts.degrade]
    if opts.faults is not None:
        faults += load_fault_file(opts.faults, names, duration)
    if opts.nemesis is not None:
        faults += draw(parse_nemesis(opts.nemesis), names, duration)
    return tuple(faults)


def run_restarts(opts: RunOptions, names: Sequence[str], duration: float
                 ) -> tuple[Restart, ...]:
    """Every restart of the run: the flags, the --faults file's, the --nemesis draw's (the
    launcher carries them out; the nodes never see them)."""
    from manet_mesh.swarm.faultfile import load_schedule
    from manet_mesh.swarm.nemesis import draw_campaign, parse_nemesis

    restarts = [parse_restart(r) for r in opts.restart]
    if opts.faults is not None:
        restarts += load_schedule(opts.faults, names, duration)[1]
    if opts.nemesis is not None:
        restarts += draw_campaign(parse_nemesis(opts.nemesis), names, duration)[1]
    return tuple(restarts)


def link_model(sc: Scenario, opts: RunOptions, faults: Sequence[Fault]) -> LinkModel:
    """The run's radio: its options, the scenario's ranges and walls, the link faults."""
    names = [n.name for n in sc.nodes]
    partitions, degrades = link_windows(faults, names)
    return LinkModel(opts.link(), sc.seed, {n.name: n.r_max for n in sc.nodes}, sc.obstacles,
                     partitions=partitions, degrades=degrades)


def traffic_grid(sc: Scenario, opts: RunOptions) -> CellGrid | None:
    """The cells of neighbour-only traffic (cells.py), None when every message goes to
    every process: lockstep and virtual time (their barriers count every message), or
    `--traffic everyone`, or a radio of unbounded range."""
    if opts.clock != "realtime" or opts.traffic != "neighbours":
        return None
    return grid_for([n.r_max for n in sc.nodes], [n.v_max for n in sc.nodes])


def unicast_hops(opts: RunOptions) -> bool:
    """Whether a unicast election message goes only to its addressee without cells:
    lockstep (its barrier counts poses, and a hop to another node is dropped unread by
    every other receiver anyway); virtual time keeps every message to everyone, because its
    windows are ordered by everything each node received."""
    return opts.clock == "lockstep"


def check_clock(faults: Sequence[Fault], opts: RunOptions, T: float) -> None:
    """Refuse the link faults and link options a clock cannot carry out (OptionError)."""
    if opts.clock == "lockstep" and opts.nemesis is not None:
        from manet_mesh.swarm.nemesis import parse_nemesis

        kinds = parse_nemesis(opts.nemesis).kinds
        if "pause" in kinds:
            raise OptionError(f"--nemesis {opts.nemesis}: kinds=pause needs --clock realtime "
                              "or virtual (in lockstep every node waits for the paused one)")
        if "partition" in kinds and opts.chain == "election":
            raise OptionError(f"--nemesis {opts.nemesis}: kinds=partition needs --clock "
                              "virtual or realtime, or --chain supervisor, in lockstep (a "
                              "lockstep election round needs every message)")
    if opts.clock != "lockstep" or opts.chain != "election":
        return
    why = ("a lockstep election runs each round within one step, so every message it sends "
           "must arrive within the step; use --clock virtual or realtime, or --chain "
           "supervisor")
    if opts.burst_p > 0:
        raise OptionError(f"--burst-p {opts.burst_p:g} with --clock lockstep --chain "
                          f"election: burst loss drops messages; {why}")
    for f in faults:
        if f.kind == "partition":
            raise OptionError(f"{f.label()}: a partition drops messages; {why}")
        if f.kind == "degrade":
            lk = opts.link()
            tc = lk.tc if f.tc is None else f.tc
            jitter = lk.jitter if f.jitter is None else f.jitter
            if (f.loss or 0.0) > 0 or tc + jitter >= T:
                raise OptionError(f"{f.label()}: needs loss 0 and tc + jitter < T = {T:g} s "
                                  f"in lockstep with the election; {why}")


SLOW_ROUNDS = 2.0  # warn when a round takes longer than this many round periods [1]


def election_too_slow(sc: Scenario, opts: RunOptions) -> str | None:
    """A warning when one election round takes more than SLOW_ROUNDS round periods: a round
    walks the chain in about 3n + 1 hops of T_c + jitter each (docs/election.md), so the
    chains it commits lag the geometry by that much (the default real-time configuration,
    T_c 50 ms, gives 1.1 s for 7 antennas against a 1 s period and runs well: measured in
    docs/results.md; T_c 0.25 s gives 5.5 s, and the chain went empty)."""
    if opts.chain != "election" or opts.clock == "lockstep":
        return None  # lockstep runs each round within its step (refused above when it cannot)
    from manet_mesh.swarm.electionport import election_params

    names = [n.name for n in sc.nodes]
    period = election_params(names, sc, opts).period  # [sim s]
    hops = 3 * sc.n_antennas + 1
    round_s = hops * (opts.tc + opts.jitter)  # [sim s]
    if round_s <= SLOW_ROUNDS * period:  # a little over one period is normal: T_c 50 ms
        return None                      # gives 1.1 s for 7 antennas, and works
    return (f"--tc {opts.tc:g} (+ jitter {opts.jitter:g}): an election round of "
            f"{sc.n_antennas} antennas takes at least {hops} hops = {round_s:.2f} s, longer "
            f"than {SLOW_ROUNDS:g} round periods of {period:g} s: every chain is committed on "
            "positions at least that old, and chains will lag the geometry "
            "(docs/election.md)")


def plan_launch(scenario: Scenario, *layers: Mapping[str, Any]) -> LaunchPlan:
    """The run of `scenario` under the options (default < layers in order), or OptionError."""
    opts = resolve(*layers)
    sc = scenario if opts.seed is None else scenario.with_seed(opts.seed)
    link = opts.link()
    warnings: list[str] = []
    slow = link.warn_if_tc_exceeds(sc.T)
    if slow is not None and opts.clock != "virtual":  # virtual time models any delay
        warnings.append(slow)
    given = [k for layer in layers for k in layer]
    warnings += not_applying(opts, sorted(set(given)))
    slow_round = election_too_slow(sc, opts)
    if slow_round is not None:
        warnings.append(slow_round)
    if opts.faults is not None:  # the nodes read it too, maybe from another directory
        opts = replace(opts, faults=str(Path(opts.faults).resolve()))
    opts, host_warnings = check_hosts(sc, opts, given)
    warnings += host_warnings
    if opts.chain == "election" and opts.clock == "lockstep" and (link.loss > 0 or slow):
        raise OptionError(
            "--chain election with --clock lockstep runs each round within one step: it "
            "needs --loss 0 and T_c + jitter < T; use --clock realtime for a lossy or slow "
            "radio, or --chain supervisor")
    initial_positions(sc)  # an impossible start raises InitialisationError
    duration = opts.duration if opts.duration is not None else sc.duration
    try:
        faults = run_faults(opts, [n.name for n in sc.nodes], duration)
        restarts = run_restarts(opts, [n.name for n in sc.nodes], duration)
        validate(faults, [n.name for n in sc.nodes], clock=opts.clock, duration=duration,
                 revived=[(r.node, r.at) for r in restarts])
    except ScenarioError:
        raise  # a bad --faults file: named by file and entry, like a scenario
    except ValueError as exc:
        raise OptionError(str(exc)) from None
    check_clock(faults, opts, sc.T)
    try:
        validate_skews(opts.skew, [n.name for n in sc.nodes], clock=opts.clock)
        validate_restarts(restarts, faults, [n.name for n in sc.nodes], clock=opts.clock,
                          duration=duration)
    except ValueError as exc:
        raise OptionError(str(exc)) from None
    return LaunchPlan(sc, opts, faults, tuple(warnings), restarts)
