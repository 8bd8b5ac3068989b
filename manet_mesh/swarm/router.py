"""`manet-mesh router`: a Zenoh router of our own, a Python session opened in router mode.

Why: a full mesh of peer sessions on one host degrades past ~40 processes (every process
keeps a link to every other, discovery and gossip grow with N^2; FIELD-NOTES), and the hub of
the mesh topology is the base's own session, so it dies with the base.  Through a router
every node holds one link, the router forwards each message only to the sessions whose
subscriptions match it (which is what makes neighbour-only traffic cheap), and the router
outlives any node.  No `zenohd` binary is needed (none installs here); the Python session
routes in Zenoh's Rust threads, so the GIL of this process is not on the data path.

The launcher starts it in the swarm's process group (`--topology router`, pids.json names
it "router"); across hosts (issue 14) one runs it by hand: `manet-mesh router --listen
tcp/0.0.0.0:7447`.  It ends on SIGTERM or SIGINT, or when its parent is gone.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Sequence
from types import FrameType
from typing import Any

PARENT_CHECK = 0.5  # how often the router looks whether its parent still lives [wall s]


def router_config(listen: Sequence[str], connect: Sequence[str] = (), *,
                  secure: str | None = None, run_id: str | None = None,
                  names: Sequence[str] = ()) -> Any:
    """`secure`: --secure's certificate directory: mutual TLS as "router", and the access
    control of run `run_id` for the nodes `names` (security/acl.py)."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if secure is not None:
        from pathlib import Path

        from manet_mesh.security.acl import acl_config, apply
        from manet_mesh.security.certs import CertSet

        if run_id is None or not names:
            raise ValueError("router_config: secure needs the run id and the node names")
        apply(conf, CertSet.load(Path(secure), ["router"]), "router", listen=bool(listen),
              connect=bool(connect), acl=acl_config(run_id, names))
    return conf


def tcp_address(endpoint: str) -> tuple[str, int]:
    """("127.0.0.1", 7447) of "tcp/127.0.0.1:7447"; ValueError naming it otherwise."""
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    if proto not in ("tcp", "tls") or not host or not port.isdigit():
        raise ValueError(f"endpoint {endpoint!r}: expected tcp/HOST:PORT or tls/HOST:PORT")
    return host.strip("[]"), int(port)


def wait_until_listening(endpoint: str, deadline: float, alive: Any = None) -> None:
    """Until a TCP connection to `endpoint` succeeds, or the (monotonic) deadline passes
    (TimeoutError naming the endpoint); `alive()` False (the router process ended) raises
    at once.  A client session fails at open when its router does not answer."""
    host, port = tcp_address(endpoint)
    while True:
        if alive is not None and not alive():
            raise RuntimeError(f"router for {endpoint} ended before it listened")
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"router {endpoint}: not listening") from None
            threading.Event().wait(0.05)  # poll period of the condition above [wall s]


def main(listen: Sequence[str], connect: Sequence[str] = (), *,
         parent_pid: int | None = None, secure: str | None = None, run_id: str | None = None,
         names: Sequence[str] = ()) -> int:
    """Route until SIGTERM/SIGINT or the parent's end; 0 on a clean end."""
    import zenoh

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    conf = router_config(listen, connect, secure=secure, run_id=run_id, names=names)
    with zenoh.open(conf) as session:
        print(f"router {session.zid()}: listening on {', '.join(listen)}", file=sys.stderr,
              flush=True)
        while not stop.wait(PARENT_CHECK):
            if parent_pid is not None and os.getppid() != parent_pid:
                break
    return 0


def add_parser(sub: Any) -> None:
    p = sub.add_parser("router", help="a Zenoh router for the swarm (--topology router, "
                                      "several hosts)")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="endpoint to listen on (repeatable; default tcp/127.0.0.1:7447)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="another router to join (repeatable)")
    p.add_argument("--parent-pid", type=int, help="exit when this process is gone")
    p.add_argument("--secure", metavar="DIR",
                   help="mutual TLS with the certificates in DIR (`manet-mesh certs`) and the "
                        "access control of one run: needs --run-id and --scenario")
    p.add_argument("--run-id", help="with --secure: the run whose keys the ACL covers")
    p.add_argument("--scenario", help="with --secure: the run's scenario (its node names)")
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    for ep in [*args.listen, *args.connect]:
        if "/" not in ep:
            raise SystemExit(f"manet-mesh router: bad endpoint {ep!r}: expected PROTO/ADDRESS")
    names: list[str] = []
    if args.secure is not None:
        if args.run_id is None or args.scenario is None:
            raise SystemExit("manet-mesh router: --secure needs --run-id and --scenario (the "
                             "access control lists each node's keys)")
        if not args.listen:
            raise SystemExit("manet-mesh router: --secure needs --listen tls/HOST:PORT")
        from manet_mesh.scenario import load_scenario
        from manet_mesh.swarm.bus import run_prefix

        try:
            run_prefix(args.run_id)
        except ValueError as exc:
            raise SystemExit(f"manet-mesh router: --run-id: {exc}") from None
        names = [n.name for n in load_scenario(args.scenario).nodes]
    elif any(ep.startswith("tls/") for ep in [*args.listen, *args.connect]):
        raise SystemExit("manet-mesh router: a tls/ endpoint needs --secure DIR")
    return main(args.listen or ["tcp/127.0.0.1:7447"], args.connect,
                parent_pid=args.parent_pid, secure=args.secure, run_id=args.run_id,
                names=names)


if __name__ == "__main__":  # the launcher runs `python -m manet_mesh.swarm.router`
    parser = argparse.ArgumentParser(prog="manet-mesh router")
    add_parser(parser.add_subparsers(dest="command", required=True))
    ns = parser.parse_args(["router", *sys.argv[1:]])
    sys.exit(ns.func(ns))
