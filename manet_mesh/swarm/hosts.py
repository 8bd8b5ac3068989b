"""One run across several hosts: which nodes run here, which router they join, which run.

Why: antennas on several computers (or robots) and a base on another are one swarm only if
every process joins the same Zenoh router and the same key prefix (`manet/<run-id>/`), and
every real-time node agrees on sim t = 0.  Each host runs `manet-mesh launch` with its part
(`--nodes`), the router's endpoint (`--connect`) and the run's id (`--run-id`); the host
that runs the base leads the start: its launcher waits for every node's liveliness token,
wherever it runs, and announces t0 (startmsg.py); the other launchers take t0 from that
announcement.  Clocks: t0 is a wall time, so the hosts' clocks must agree (NTP) to well
within a control period; docs/multihost.md says what skew the protocol tolerates.

Everything is refused here, before any process starts (plan.py calls `check_hosts`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from manet_mesh.scenario import Scenario
from manet_mesh.swarm.options import OptionError, RunOptions

LEADER = "base"  # the host that runs this node announces the start
AUTO_ROUTER_NODES = 30  # --topology auto: a router above this many nodes [1]


def local_names(sc: Scenario, opts: RunOptions) -> tuple[str, ...]:
    """The nodes this host runs, in scenario order (every node without --nodes)."""
    if opts.nodes is None:
        return tuple(n.name for n in sc.nodes)
    wanted = set(split_names(opts.nodes))
    return tuple(n.name for n in sc.nodes if n.name in wanted)


def split_names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",") if n.strip()]


def check_hosts(sc: Scenario, opts: RunOptions, given: Sequence[str]) -> tuple[RunOptions,
                                                                               list[str]]:
    """The options with what they imply (--connect and --secure: the router topology;
    paths made absolute), and warnings; OptionError naming the flag otherwise."""
    from manet_mesh.swarm.bus import run_prefix
    from manet_mesh.swarm.router import tcp_address

    warnings: list[str] = []
    names = [n.name for n in sc.nodes]
    if opts.nodes is not None:
        listed = split_names(opts.nodes)
        unknown = [n for n in listed if n not in names]
        if not listed or unknown:
            what = ", ".join(map(repr, unknown)) or "no name"
            raise OptionError(f"--nodes {opts.nodes!r}: {what} is not a node of {sc.name} "
                              f"(its nodes: {', '.join(names)})")
        if len(set(listed)) != len(listed):
            raise OptionError(f"--nodes {opts.nodes!r}: a name is listed twice")
        if opts.clock != "realtime":
            raise OptionError(f"--nodes: a run across hosts needs --clock realtime (lockstep "
                              f"and virtual time count every message at one barrier), got "
                              f"--clock {opts.clock}")
        if opts.connect is None or opts.run_id is None:
            raise OptionError("--nodes runs one part of a run: give every host the same "
                              "--run-id and --connect (the router's endpoint)")
        if opts.restart or opts.nemesis:
            warnings.append("--nodes: restarts and nemesis faults of nodes on other hosts "
                            "are carried out by those hosts' launchers")
    if opts.run_id is not None:
        try:
            run_prefix(opts.run_id)
        except ValueError as exc:
            raise OptionError(f"--run-id: {exc}") from None
    if opts.connect is not None:
        try:
            tcp_address(opts.connect)
        except ValueError as exc:
            raise OptionError(f"--connect: {exc}") from None
        if opts.secure is not None and not opts.connect.startswith("tls/"):
            raise OptionError(f"--connect {opts.connect}: with --secure the router's endpoint "
                              "is tls/HOST:PORT")
        if opts.secure is None and opts.connect.startswith("tls/"):
            raise OptionError(f"--connect {opts.connect}: a tls/ endpoint needs --secure DIR")
    if opts.connect is not None or opts.secure is not None:
        if "topology" in given and opts.topology == "mesh":
            flag = "--connect" if opts.connect is not None else "--secure"
            raise OptionError(f"{flag} needs --topology router (the router carries the "
                              "access control and joins the hosts), got --topology mesh")
        opts = replace(opts, topology="router")
    if opts.topology == "auto":  # a full peer mesh degrades past ~40 processes on one host
        opts = replace(opts, topology="router" if len(names) > AUTO_ROUTER_NODES else "mesh")
    if opts.secure is not None:
        secure = Path(opts.secure).resolve()
        opts = replace(opts, secure=str(secure))
        check_certificates(secure, [*local_names(sc, opts), "launcher",
                                               *(["router"] if opts.connect is None else [])])
    return opts, warnings


def check_certificates(directory: Path, names: Sequence[str]) -> None:
    """Every certificate and key this host's processes present, or OptionError naming the
    missing files (made by `manet-mesh certs DIR --scenario S`)."""
    from manet_mesh.security.certs import CertSet

    if not directory.is_dir():
        raise OptionError(f"--secure {directory}: no such directory (make one with "
                          f"`manet-mesh certs {directory} --scenario SCENARIO`)")
    try:
        CertSet.load(directory, list(names))
    except (FileNotFoundError, ValueError) as exc:
        raise OptionError(f"--secure {directory}: {exc}") from None
