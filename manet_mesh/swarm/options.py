"""The one registry of run options: every option of a swarm run is declared here, once.

A declaration is a field of `RunOptions` with its `Spec` (type from the annotation; default,
unit, help, bounds, choices, the clocks it applies to, and who reads it).  Everything else is
derived from it, so adding an option is one declaration plus its use:
- the command-line flags of `manet-mesh launch` and of the node processes (`add_flags`), with
  defaults and units in `--help`;
- the `[launch]` table of `--config` files (`options_from_table`), validated by the same specs;
- the node processes' argv (`node_argv`) and the run's `run.json` (`to_json`).

Precedence is built-in default < config file < command line, decided by whether a flag was
*given* (flags default to argparse.SUPPRESS, so an absent attribute means "not given"), never
by comparing a value with its default.  Light module: no Zenoh import, so `sim` starts fast.
"""

from __future__ import annotations

import argparse
import math
import typing
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields, replace
from typing import Any, Literal

from manet_mesh.network.link import LinkParams
from manet_mesh.tomlfields import unknown_key_message

Clock = Literal["lockstep", "realtime", "virtual"]
ChainOwner = Literal["election", "supervisor"]
Progress = Literal["auto", "bar", "lines", "none"]
Scope = Literal["launch", "node"]
CLOCKS: tuple[str, ...] = typing.get_args(Clock)


@dataclass(frozen=True)
class Spec:
    """How one run option is given, checked and explained."""

    help: str
    unit: str = ""  # shown in --help, e.g. "s" or "sim s per wall s"
    choices: tuple[str, ...] = ()
    lo: float | None = None  # smallest allowed value (inclusive unless lo_open)
    lo_open: bool = False
    hi: float | None = None  # largest allowed value (exclusive when hi_open)
    hi_open: bool = False
    clocks: tuple[str, ...] = CLOCKS  # the clocks it has an effect under
    scope: tuple[Scope, ...] = ("launch", "node")  # who reads it: the launcher, the nodes
    metavar: str | None = None


def opt(default: Any, spec: Spec) -> Any:
    """A RunOptions field: its default and its Spec (kept in the field's metadata)."""
    if isinstance(default, list):
        raise TypeError("repeatable options default to a tuple")
    return field(default=default, metadata={"spec": spec})


@dataclass(frozen=True)
class RunOptions:
    """Every option of a swarm run, with its declaration.  Build with `resolve`."""

    clock: Clock = opt("lockstep", Spec(
        "lockstep: deterministic, faster than real time, a message is heard at the step it "
        "was sent in; virtual: deterministic, sim time advances by events and every message "
        "costs its modelled delay (docs/virtual-time.md); realtime: every node steps on the "
        "wall clock", choices=CLOCKS))
    speed: float = opt(1.0, Spec("sim seconds per wall second", unit="1", lo=0.0,
                                 lo_open=True, clocks=("realtime",)))
    tc: float = opt(0.0, Spec("link latency T_c", unit="s", lo=0.0))
    jitter: float = opt(0.0, Spec("scale of the extra link delay (see --jitter-kind)",
                                  unit="s", lo=0.0))
    jitter_kind: Literal["constant", "uniform", "normal"] = opt("uniform", Spec(
        "extra delay: exactly +jitter, U[0, jitter], or |N(0, jitter)|",
        choices=("constant", "uniform", "normal")))
    loss: float = opt(0.0, Spec("per-message drop probability", unit="1", lo=0.0, hi=1.0,
                                hi_open=True))
    los: bool = opt(False, Spec("walls cut the radio range to --los-factor x r_max (line of "
                                "sight)"))
    los_factor: float = opt(0.5, Spec("r_max multiplier when a wall cuts the line (with --los)",
                                      unit="1", lo=0.0, hi=1.0))
    phases: Literal["aligned", "spread"] = opt("aligned", Spec(
        "when nodes step: all at kT (as lockstep; with T_c = 0 and the supervisor the run "
        "equals lockstep), or each at its own offset in [0, T) as in real time",
        choices=("aligned", "spread"), clocks=("virtual",)))
    duration: float | None = opt(None, Spec("run length, instead of the scenario's",
                                            unit="sim s", lo=0.0, lo_open=True))
    seed: int | None = opt(None, Spec("initialisation seed, instead of the scenario's",
                                      lo=0.0))
    chain: ChainOwner = opt("election", Spec(
        "who owns the virtual chain: the distributed election, or the paper's central "
        "supervisor at the base (for comparison)", choices=("election", "supervisor")))
    kill: tuple[str, ...] = opt((), Spec(
        "SIGKILL node NAME at sim time T (repeatable)", unit="sim s", metavar="NAME@T"))
    skew: tuple[str, ...] = opt((), Spec(
        "node NAME's wall clock runs S seconds off the others' (real time; repeatable)",
        unit="wall s", metavar="NAME=+S", clocks=("realtime",)))
    restart: tuple[str, ...] = opt((), Spec(
        "start node NAME again at sim time T as a new process, where it was (SIGKILL first if "
        "it still runs; the base keeps its epoch) (repeatable)", unit="sim s",
        metavar="NAME@T", clocks=("realtime",), scope=("launch",)))
    pause: tuple[str, ...] = opt((), Spec(
        "SIGSTOP node NAME at sim time T, SIGCONT D sim seconds later (repeatable)",
        unit="sim s", metavar="NAME@T+D", clocks=("realtime", "virtual"), scope=("launch",)))
    partition: tuple[str, ...] = opt((), Spec(
        "drop every message between the groups sent in [T, T+D): names split by ',', groups "
        "by '|', '*' = every other node (repeatable; docs/faults.md)", unit="sim s",
        metavar="A,B|C,D@T+D"))
    degrade: tuple[str, ...] = opt((), Spec(
        "worse radio on LINKS ('*', A-B, A>B or NAME, split by ',') for messages sent in "
        "[T, T+D): the given tc [s], jitter [s], loss replace the link's (repeatable; quote "
        "it)", unit="sim s", metavar="'LINKS@T+D tc=S jitter=S loss=P'"))
    faults: str | None = opt(None, Spec(
        "a schedule file of faults (TOML, docs/faults.md), added to the fault flags",
        metavar="FILE.toml"))
    nemesis: str | None = opt(None, Spec(
        "random faults, seeded: kinds=kill+pause+partition,interval=S,target=one|minority|"
        "majority,seed=N[,duration=S,start=S] (docs/faults.md)", metavar="SPEC"))
    burst_p: float = opt(0.0, Spec(
        "Gilbert-Elliott burst loss: P(good -> bad) per message and directed link (0: off)",
        unit="1", lo=0.0, hi=1.0))
    burst_r: float = opt(0.25, Spec("burst loss: P(bad -> good) per message", unit="1",
                                    lo=0.0, lo_open=True, hi=1.0))
    burst_loss: float = opt(1.0, Spec("burst loss: drop probability in the bad state",
                                      unit="1", lo=0.0, hi=1.0))
    burst_loss_good: float = opt(0.0, Spec("burst loss: drop probability in the good state",
                                           unit="1", lo=0.0, hi=1.0))
    reorder: float = opt(0.0, Spec(
        "share of delivered messages held back by an extra U[0, --reorder-delay] so that "
        "later ones overtake them", unit="1", lo=0.0, hi=1.0))
    reorder_delay: float = opt(0.5, Spec("largest extra delay of a reordered message",
                                         unit="s", lo=0.0))
    duplicate: float = opt(0.0, Spec(
        "share of messages that reach the receiver twice (its sequence filter drops the copy)",
        unit="1", lo=0.0, hi=1.0, hi_open=True))
    topology: Literal["auto", "mesh", "router"] = opt("auto", Spec(
        "how the node processes' Zenoh sessions meet: mesh, peers linked directly to each "
        "other (the base listens, gossip completes the mesh); router, every node a client of "
        "a router process of our own (`manet-mesh router`), one link each (for large swarms, "
        "docs/swarm.md); auto, mesh up to 30 nodes and router above",
        choices=("auto", "mesh", "router")))
    traffic: Literal["neighbours", "everyone"] = opt("neighbours", Spec(
        "real time: a node is sent only what it could hear (poses and election broadcasts "
        "under spatial cell keys, unicast election messages under the addressee's key), or "
        "every message (lockstep and virtual time always send everything: their barriers "
        "count every message)", choices=("neighbours", "everyone"), clocks=("realtime",)))
    spawn: Literal["zygote", "exec"] = opt("zygote", Spec(
        "how node processes start: forked from one process that imported the node stack "
        "once (zygote: ~0.75 s of CPU less per node), or each its own Python (exec)",
        choices=("zygote", "exec"), scope=("launch",)))
    nodes: str | None = opt(None, Spec(
        "run only these nodes on this host (names split by ','), one part of a run across "
        "several hosts: with --connect and the same --run-id on every host (docs/multihost.md)",
        metavar="NAME,NAME...", clocks=("realtime",), scope=("launch",)))
    connect: str | None = opt(None, Spec(
        "join the Zenoh router at ENDPOINT (`manet-mesh router --listen ...` on some host) "
        "instead of starting one; implies --topology router", metavar="ENDPOINT",
        scope=("launch",)))
    run_id: str | None = opt(None, Spec(
        "the run's id, its key prefix manet/<ID>/: the same on every host of one run "
        "(default: the scenario's name and 8 random hex digits)", metavar="ID",
        scope=("launch",)))
    secure: str | None = opt(None, Spec(
        "mutual TLS and access control with the certificates in DIR (`manet-mesh certs "
        "DIR`): every session presents its own certificate and the router lets each name "
        "put only on its own keys (docs/security.md); implies --topology router",
        metavar="DIR"))
    progress: Progress = opt("auto", Spec(
        "live progress: a bar, one line every few seconds, or none; auto = bar on a "
        "terminal, lines otherwise", choices=("auto", "bar", "lines", "none"),
        scope=("launch",)))

    def link(self) -> LinkParams:
        return LinkParams(tc=self.tc, jitter=self.jitter, jitter_kind=self.jitter_kind,
                          loss=self.loss, los=self.los, los_factor=self.los_factor,
                          burst_p=self.burst_p, burst_r=self.burst_r,
                          burst_loss=self.burst_loss, burst_loss_good=self.burst_loss_good,
                          reorder=self.reorder, reorder_delay=self.reorder_delay,
                          duplicate=self.duplicate)


class OptionError(ValueError):
    """A run option with a wrong value; the message names where it came from and the option."""


@dataclass(frozen=True)
class Declared:
    name: str
    type: Any  # the annotation, resolved
    default: Any
    spec: Spec

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def repeatable(self) -> bool:
        return typing.get_origin(self.type) is tuple

    @property
    def base_type(self) -> type:
        """int, float, str or bool: what one value of the option is."""
        args = [a for a in typing.get_args(self.type) if a is not type(None)]
        if self.repeatable or typing.get_origin(self.type) is Literal:
            return str
        t = args[0] if args else self.type
        return t if isinstance(t, type) else str

    @property
    def optional(self) -> bool:
        return type(None) in typing.get_args(self.type)


def declared() -> tuple[Declared, ...]:
    """Every option, in declaration order."""
    hints = typing.get_type_hints(RunOptions)
    out = []
    for f in fields(RunOptions):
        assert f.default is not MISSING
        out.append(Declared(f.name, hints[f.name], f.default, f.metadata["spec"]))
    return tuple(out)


def check_value(d: Declared, value: Any, where: str) -> Any:
    """The value converted to the option's type, or OptionError naming `where` and why."""
    name = f"{where}{d.name}" if where.endswith(".") else f"{where} {d.flag}"
    if d.repeatable:
        if isinstance(value, str) or not isinstance(value, Sequence) or not all(
                isinstance(v, str) for v in value):
            raise OptionError(f"{name}: expected a list of strings {d.spec.metavar or ''}, "
                              f"got {value!r}")
        return tuple(value)
    if value is None:
        if d.optional:
            return None
        raise OptionError(f"{name}: a value is required")
    t = d.base_type
    if t is bool:
        if not isinstance(value, bool):
            raise OptionError(f"{name}: expected true or false, got {value!r}")
        return value
    if t in (int, float):
        ok = isinstance(value, int) if t is int else isinstance(value, int | float)
        if isinstance(value, bool) or not ok or not math.isfinite(value):
            raise OptionError(f"{name}: expected a finite {'integer' if t is int else 'number'}"
                              f", got {value!r}")
        sp = d.spec
        if sp.lo is not None and (value <= sp.lo if sp.lo_open else value < sp.lo):
            raise OptionError(f"{name}: expected {'>' if sp.lo_open else '>='} {sp.lo:g}"
                              f"{_unit(sp)}, got {value!r}")
        if sp.hi is not None and (value >= sp.hi if sp.hi_open else value > sp.hi):
            raise OptionError(f"{name}: expected {'<' if sp.hi_open else '<='} {sp.hi:g}"
                              f"{_unit(sp)}, got {value!r}")
        return t(value)
    if not isinstance(value, str):
        raise OptionError(f"{name}: expected a string, got {value!r}")
    if d.spec.choices and value not in d.spec.choices:
        raise OptionError(f"{name}: expected one of {', '.join(d.spec.choices)}, got {value!r}")
    return value


def _unit(sp: Spec) -> str:
    return f" {sp.unit}" if sp.unit and sp.unit != "1" else ""


def resolve(*layers: Mapping[str, Any]) -> RunOptions:
    """Defaults, then each layer in order (a config file, then the command line): a later
    layer wins for every option it holds.  Values must already be checked (check_value)."""
    merged: dict[str, Any] = {}
    for layer in layers:
        merged.update(layer)
    return replace(RunOptions(), **merged)


# -- command line ---------------------------------------------------------------------------
def _cli_value(d: Declared) -> Any:
    """An argparse `type=` that checks through the spec (errors name the flag)."""
    def parse(text: str) -> Any:
        t = d.base_type
        try:
            value: Any = t(text) if t in (int, float) else text
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if t is int else 'a number'}, got {text!r}") from None
        try:
            if d.repeatable:
                return text
            return check_value(d, value, "")
        except OptionError as exc:
            raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[1]) from None
    parse.__name__ = d.name
    return parse


def help_text(d: Declared) -> str:
    sp = d.spec
    bits = [sp.help]
    if sp.unit and sp.unit != "1":
        bits.append(f"[{sp.unit}]")
    if sp.lo is not None and sp.hi is not None:
        bits.append(f"(in {'(' if sp.lo_open else '['}{sp.lo:g}, {sp.hi:g}"
                    f"{')' if sp.hi_open else ']'})")
    elif sp.lo is not None:
        bits.append(f"({'>' if sp.lo_open else '>='} {sp.lo:g})")
    if isinstance(d.default, bool):
        bits.append(f"(default: {'on' if d.default else 'off'})")
    elif d.default not in (None, ()):
        bits.append(f"(default: {d.default:g})" if isinstance(d.default, float)
                    else f"(default: {d.default})")
    if sp.clocks != CLOCKS:
        bits.append(f"({'/'.join(sp.clocks)} only)")
    return " ".join(bits)


def add_flags(p: argparse.ArgumentParser, scope: Scope) -> None:
    """One flag per option read by `scope`; a flag not given leaves no attribute."""
    group = p.add_argument_group("run options (also settable in a --config file)")
    for d in declared():
        if scope not in d.spec.scope:
            continue
        kw: dict[str, Any] = {"default": argparse.SUPPRESS, "help": help_text(d),
                              "dest": d.name}
        if d.base_type is bool:
            group.add_argument(d.flag, action=argparse.BooleanOptionalAction, **kw)
            continue
        kw["type"] = _cli_value(d)
        if d.spec.choices:
            kw["metavar"] = "{" + ",".join(d.spec.choices) + "}"
        elif d.spec.metavar:
            kw["metavar"] = d.spec.metavar
        group.add_argument(d.flag, action="append" if d.repeatable else "store", **kw)


def given(args: argparse.Namespace) -> dict[str, Any]:
    """The run options that were given on the command line (and only those)."""
    out: dict[str, Any] = {}
    for d in declared():
        if hasattr(args, d.name):
            v = getattr(args, d.name)
            out[d.name] = tuple(v) if d.repeatable else v
    return out


def flags(values: Mapping[str, Any]) -> list[str]:
    """The command-line flags that give these option values (registry spelling, in
    declaration order): what a launcher gives its nodes and a study its runs."""
    argv: list[str] = []
    for d in declared():
        if d.name not in values:
            continue
        v = values[d.name]
        if d.repeatable:
            for item in v:
                argv += flag_value(d.flag, item)
        elif d.base_type is bool:
            argv.append(d.flag if v else "--no-" + d.flag[2:])
        elif v is not None:
            argv += flag_value(d.flag, repr(v) if isinstance(v, float) else str(v))
    return argv


def flag_value(flag: str, value: str) -> list[str]:
    """`flag value` as argv items; `flag=value` when the value starts with '-', which
    argparse would otherwise take for an option (`--start-pos -3.5,12.1` was refused and
    the restarted node exited with status 2)."""
    return [f"{flag}={value}"] if value.startswith("-") else [flag, value]


def node_argv(opts: RunOptions) -> list[str]:
    """The flags that give a node process the same options (every node-scope option, so a
    node never depends on its own defaults matching the launcher's)."""
    return flags({d.name: getattr(opts, d.name) for d in declared()
                  if "node" in d.spec.scope})


def to_json(opts: RunOptions) -> dict[str, Any]:
    """The options as run.json records them (every option, lists for repeatables)."""
    return {d.name: list(getattr(opts, d.name)) if d.repeatable else getattr(opts, d.name)
            for d in declared()}


# -- config files ---------------------------------------------------------------------------
def options_from_table(table: Mapping[str, Any]) -> tuple[dict[str, Any], list[tuple[str, str]]]:
    """A config file's [launch] table checked against the registry: (options, problems),
    every problem as (field, what is wrong), all of them, not only the first."""
    by_name = {d.name: d for d in declared()}
    out: dict[str, Any] = {}
    problems: list[tuple[str, str]] = []
    for key, value in table.items():
        d = by_name.get(key)
        if d is None:
            problems.append((f"launch.{key}", unknown_key_message(key, by_name, noun="option")))
            continue
        try:
            out[key] = check_value(d, value, "launch.")
        except OptionError as exc:
            problems.append((f"launch.{key}", str(exc).split(": ", 1)[1]))
    return out, problems


def not_applying(opts: RunOptions, names: Sequence[str]) -> list[str]:
    """The options among `names` that have no effect under opts.clock, with a reason."""
    by_name = {d.name: d for d in declared()}
    out = []
    for n in names:
        d = by_name[n]
        if opts.clock not in d.spec.clocks and getattr(opts, n) != d.default:
            out.append(f"{d.flag} applies to --clock {'/'.join(d.spec.clocks)} only")
    return out
