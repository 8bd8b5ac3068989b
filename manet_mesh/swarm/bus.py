"""What a node process needs of its transport, without Zenoh: items, keys, and the interface.

The Zenoh transport (transport.py) and the in-memory one for tests (memory.py) both provide
`NodeTransport`, so the node runtime (process.py) runs unchanged over either.

Keys (every one under `manet/<run-id>/`, so two runs on one machine never mix):
  msg/<name>                 wire messages (msgpack, manet_mesh.wire) sent by node <name>
  elect/<name>               chain-election messages (manet_mesh.election.codec)
  alive/<name>/<incarnation> liveliness token of a running node process
  vt/grant                   virtual time: the coordinator's grants (manet_mesh.swarm.grants)
  vt/done/<name>             virtual time: node <name>'s reports to the coordinator
"""

from __future__ import annotations

import hashlib
import queue
from dataclasses import dataclass
from typing import Literal, Protocol


@dataclass(frozen=True)
class Inbound:
    """One item handed from the transport's receive side to the node loop."""

    kind: Literal["msg", "elect", "alive", "gone", "grant", "done"]
    key: str
    payload: bytes  # empty for liveliness items


def stable_incarnation(name: str, restart: int = 0) -> str:
    """A node's incarnation id where runs must be reproducible (virtual time, the in-memory
    bus): 12 hex digits like a launched node's random one, so messages have the same size."""
    return hashlib.blake2b(f"{name}#{restart}".encode(), digest_size=6).hexdigest()


def run_prefix(run_id: str) -> str:
    if not run_id or "/" in run_id or "*" in run_id or "$" in run_id:
        raise ValueError(f"run id {run_id!r}: expected a non-empty key chunk without / * $")
    return f"manet/{run_id}"


class Keys:
    """The key space of one run."""

    def __init__(self, run_id: str) -> None:
        self.prefix = run_prefix(run_id)
        self._senders: dict[str, str | None] = {}  # a key per node and channel: small

    def msg(self, name: str) -> str:
        return f"{self.prefix}/msg/{name}"

    def elect(self, name: str) -> str:
        return f"{self.prefix}/elect/{name}"

    def alive(self, name: str, incarnation: str) -> str:
        return f"{self.prefix}/alive/{name}/{incarnation}"

    def grant(self) -> str:
        return f"{self.prefix}/vt/grant"

    def done(self, name: str) -> str:
        return f"{self.prefix}/vt/done/{name}"

    def sender_of(self, key: str) -> str | None:
        """Node name from a msg or elect key, None when the key is not one of this run."""
        try:
            return self._senders[key]
        except KeyError:
            pass
        name = self._sender_of(key)
        if len(self._senders) < 4096:  # keys from outside the run must not grow it forever
            self._senders[key] = name
        return name

    def _sender_of(self, key: str) -> str | None:
        for head in (f"{self.prefix}/msg/", f"{self.prefix}/elect/"):
            if key.startswith(head):
                return key[len(head):]
        return None

    def member_of(self, key: str) -> tuple[str, str] | None:
        """(name, incarnation) from a liveliness key of this run."""
        head = f"{self.prefix}/alive/"
        if not key.startswith(head):
            return None
        parts = key[len(head):].split("/")
        return (parts[0], parts[1]) if len(parts) == 2 else None


class NodeTransport(Protocol):
    """A node's side of the network: publish its own messages, receive through `inbox`."""

    keys: Keys
    name: str
    incarnation: str
    inbox: queue.Queue[Inbound]
    dropped: int  # inbound items lost because the loop fell behind [1]

    def publish(self, payload: bytes) -> None: ...

    def publish_election(self, payload: bytes) -> None: ...

    def publish_done(self, payload: bytes) -> None: ...  # virtual time: to the coordinator

    def query_alive(self) -> None: ...
