"""Everything about a swarm run that can be refused is refused here, before any process starts.

`plan_launch` takes the scenario and the layered run options (config file, then command
line) and returns the run as it will happen, or raises naming what is wrong: an impossible
start, a lockstep election on a radio it cannot time, a fault that cannot be carried out.
Warnings (T_c >= T, an option that has no effect under the chosen clock) are returned, not
printed: the caller decides where they go.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from manet_mesh.initial import initial_positions
from manet_mesh.scenario import Scenario
from manet_mesh.swarm.faults import Fault, parse_fault, validate
from manet_mesh.swarm.options import OptionError, RunOptions, not_applying, resolve
from manet_mesh.swarm.restart import Restart, parse_restart, validate_restarts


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
    if opts.chain == "election" and opts.clock == "lockstep" and (link.loss > 0 or slow):
        raise OptionError(
            "--chain election with --clock lockstep runs each round within one step: it "
            "needs --loss 0 and T_c + jitter < T; use --clock realtime for a lossy or slow "
            "radio, or --chain supervisor")
    initial_positions(sc)  # an impossible start raises InitialisationError
    duration = opts.duration if opts.duration is not None else sc.duration
    try:
        faults = tuple([parse_fault("kill", k) for k in opts.kill]
                       + [parse_fault("pause", k) for k in opts.pause])
        validate(faults, [n.name for n in sc.nodes], clock=opts.clock, duration=duration)
    except ValueError as exc:
        raise OptionError(str(exc)) from None
    try:
        restarts = tuple(parse_restart(r) for r in opts.restart)
        validate_restarts(restarts, faults, [n.name for n in sc.nodes], clock=opts.clock,
                          duration=duration)
    except ValueError as exc:
        raise OptionError(str(exc)) from None
    return LaunchPlan(sc, opts, faults, tuple(warnings), restarts)
