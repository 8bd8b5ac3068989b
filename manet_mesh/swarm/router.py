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


def router_config(listen: Sequence[str], connect: Sequence[str] = ()) -> Any:
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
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
         parent_pid: int | None = None) -> int:
    """Route until SIGTERM/SIGINT or the parent's end; 0 on a clean end."""
    import zenoh

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    with zenoh.open(router_config(listen, connect)) as session:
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
    p.set_defaults(func=_cli)


def _cli(args: argparse.Namespace) -> int:
    for ep in [*args.listen, *args.connect]:
        if "/" not in ep:
            raise SystemExit(f"manet-mesh router: bad endpoint {ep!r}: expected PROTO/ADDRESS")
    return main(args.listen or ["tcp/127.0.0.1:7447"], args.connect,
                parent_pid=args.parent_pid)


if __name__ == "__main__":  # the launcher runs `python -m manet_mesh.swarm.router`
    parser = argparse.ArgumentParser(prog="manet-mesh router")
    add_parser(parser.add_subparsers(dest="command", required=True))
    ns = parser.parse_args(["router", *sys.argv[1:]])
    sys.exit(ns.func(ns))
