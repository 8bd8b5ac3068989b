"""What a node process needs of its transport, without Zenoh: items, keys, and the interface.

The Zenoh transport (transport.py) and the in-memory one for tests (memory.py) both provide
`NodeTransport`, so the node runtime (process.py) runs unchanged over either.

Keys (every one under `manet/<run-id>/`, so two runs on one machine never mix):
  msg/<name>                 wire messages (msgpack, manet_mesh.wire) sent by node <name>
  elect/<name>               chain-election messages (manet_mesh.election.codec)
  cell/<i>/<j>/pose/<name>   neighbour-only traffic (cells.py): a pose sent from cell (i, j)
  cell/<i>/<j>/elect/<name>  ... and a broadcast election message
  to/<dst>/elect/<name>      ... a unicast election message, under its addressee
  all/pose/<name>            ... a pose every node hears (the agent's)
  alive/<name>/<incarnation> liveliness token of a running node process
  start                      real time: the launcher's announcement of sim t = 0 (startmsg.py)
  vt/grant                   virtual time: the coordinator's grants (manet_mesh.swarm.grants)
  vt/done/<name>             virtual time: node <name>'s reports to the coordinator
"""

from __future__ import annotations

import hashlib
import queue
from collections import deque
from collections.abc import Callable
from typing import Literal, NamedTuple, Protocol, TypeVar

T = TypeVar("T")
MEMO_KEYS = 4096  # keys remembered per cache [1]


class Inbound(NamedTuple):
    """One item handed from the transport's receive side to the node loop (a NamedTuple:
    one is made per received message, in Zenoh's callback)."""

    kind: Literal["msg", "elect", "alive", "gone", "grant", "done", "start"]
    key: str
    payload: bytes  # empty for liveliness items
    # when Zenoh's callback handed it over [wall s since epoch]; None off Zenoh (in memory).
    # Apart from the loop's `rx` stamp, so that the middleware's delivery and the node
    # loop's pick-up are measured apart (bare Zenoh stamps at its callback too).
    arrived: float | None = None


class ElectionFirst(queue.Queue[Inbound]):
    """The node loop's inbox: election items are taken before everything else, each kind in
    arrival order (queue.Queue's documented extension points, as PriorityQueue uses).

    Why: a round is 3n + 1 hops in a row, and a hop should not wait in the receiver's inbox
    behind the poses of a step (lockstep: every node sends its next pose during the round,
    N (N - 1) of them).  Measured, the lockstep rate and 100 processes in real time show no
    difference beyond the run-to-run spread (results.md, "Scale"): the first hops of a
    walk wait for their receivers' ticks, not in the queue.  Reordering across kinds
    changes nothing a node decides:
    poses and election messages arrive on different subscriptions, which Zenoh does not
    order against each other either, and each path has its own sequence filter.
    """

    def _init(self, maxsize: int) -> None:
        self.election: deque[Inbound] = deque()
        self.queue: deque[Inbound] = deque()

    def _qsize(self) -> int:
        return len(self.election) + len(self.queue)

    def _put(self, item: Inbound) -> None:
        (self.election if item.kind == "elect" else self.queue).append(item)

    def _get(self) -> Inbound:
        return self.election.popleft() if self.election else self.queue.popleft()


def stable_incarnation(name: str, restart: int = 0) -> str:
    """A node's incarnation id where runs must be reproducible (virtual time, the in-memory
    bus): 12 hex digits like a launched node's random one, so messages have the same size."""
    return hashlib.blake2b(f"{name}#{restart}".encode(), digest_size=6).hexdigest()


def run_prefix(run_id: str) -> str:
    if not run_id or "/" in run_id or "*" in run_id or "$" in run_id:
        raise ValueError(f"run id {run_id!r}: expected a non-empty key chunk without / * $")
    return f"manet/{run_id}"


def _memo(cache: dict[str, T], key: str, compute: Callable[[str], T]) -> T:
    """`compute(key)`, remembered: a node sees a few keys per peer, at every message; keys
    from outside the run must not grow the cache forever (at most MEMO_KEYS)."""
    try:
        return cache[key]
    except KeyError:
        pass
    value = compute(key)
    if len(cache) < MEMO_KEYS:
        cache[key] = value
    return value


class Keys:
    """The key space of one run."""

    def __init__(self, run_id: str) -> None:
        self.prefix = run_prefix(run_id)
        self._senders: dict[str, str | None] = {}  # a key per node and channel: small
        self._paths: dict[str, str] = {}

    def msg(self, name: str) -> str:
        return f"{self.prefix}/msg/{name}"

    def elect(self, name: str) -> str:
        return f"{self.prefix}/elect/{name}"

    def alive(self, name: str, incarnation: str) -> str:
        return f"{self.prefix}/alive/{name}/{incarnation}"

    def cell(self, cell: tuple[int, int], channel: str, name: str) -> str:
        return f"{self.prefix}/cell/{cell[0]}/{cell[1]}/{channel}/{name}"

    def to(self, dst: str, name: str) -> str:
        return f"{self.prefix}/to/{dst}/elect/{name}"

    def everyone(self, channel: str, name: str) -> str:
        return f"{self.prefix}/all/{channel}/{name}"

    def grant(self) -> str:
        return f"{self.prefix}/vt/grant"

    def start(self) -> str:
        return f"{self.prefix}/start"

    def done(self, name: str) -> str:
        return f"{self.prefix}/vt/done/{name}"

    def sender_of(self, key: str) -> str | None:
        """Node name from a msg or elect key, None when the key is not one of this run."""
        return _memo(self._senders, key, self._sender_of)

    def _sender_of(self, key: str) -> str | None:
        for head in (f"{self.prefix}/msg/", f"{self.prefix}/elect/"):
            if key.startswith(head):
                return key[len(head):]
        rest = key[len(self.prefix) + 1:] if key.startswith(self.prefix + "/") else ""
        parts = rest.split("/")
        shapes = {"cell": (5, ("pose", "elect")), "to": (4, ("elect",)), "all": (3, ("pose",))}
        shape = shapes.get(parts[0])
        if shape is not None and len(parts) == shape[0] and parts[-2] in shape[1]:
            return parts[-1]
        return None

    def path_of(self, key: str) -> str:
        """The subscription path of `key` (see _path_of)."""
        return _memo(self._paths, key, self._path_of)

    def _path_of(self, key: str) -> str:
        """Which of a node's subscriptions carries `key`: "msg", "elect", "cell/pose",
        "cell/elect", "to" or "all/pose".  Zenoh keeps each subscriber's samples in order but
        not the samples of two subscribers of one session (measured: 20,000 puts alternating
        between two keys arrive with ~1,000 inversions through two subscribers, none through
        one wildcard subscriber, peer mesh and router alike), so each path gets its own
        sequence filter; a sender's messages on one path arrive in the order sent."""
        parts = key[len(self.prefix) + 1:].split("/")
        head = parts[0]
        if head == "cell" and len(parts) == 5:
            return f"cell/{parts[3]}"
        if head == "all" and len(parts) == 3:
            return f"all/{parts[1]}"
        return head

    def channel_of(self, key: str) -> str:
        """"elect" for an election key, "msg" for every other (a pose under a cell too)."""
        rest = key[len(self.prefix) + 1:]
        return "elect" if rest.startswith("elect/") or "/elect/" in rest else "msg"

    def member_of(self, key: str) -> tuple[str, str] | None:
        """(name, incarnation) from a liveliness key of this run."""
        head = f"{self.prefix}/alive/"
        if not key.startswith(head):
            return None
        parts = key[len(head):].split("/")
        return (parts[0], parts[1]) if len(parts) == 2 else None


def subscriptions(keys: Keys, name: str, *, scoped: bool, every_pose: bool,
                  observer: bool = False, unicast: bool = False) -> list[str]:
    """The key expressions a node's transport listens to whatever its cell (cells.py): the
    old per-sender keys (lockstep, virtual time, outside clients), the agent's poses, the
    base's every pose, its own unicast election messages (with cells, or `unicast`: the
    lockstep clock sends every broadcast to everyone but a hop only to its addressee).  An
    observer (the launcher's monitor) hears the broadcasts (commits) and the agent's poses,
    and every pose only with `every_pose`."""
    p = keys.prefix
    subs = [f"{p}/msg/*", f"{p}/elect/*"]
    if scoped or every_pose or observer:
        subs.append(f"{p}/all/*/*")
    if every_pose:
        subs.append(f"{p}/cell/*/*/pose/*")
    if scoped or unicast:
        subs.append(f"{p}/to/{name}/elect/*")
    if observer:
        subs.append(f"{p}/cell/*/*/elect/*")
        if not every_pose:
            subs.append(f"{p}/cell/*/*/pose/agent")
    return subs


def cell_subscription(keys: Keys, cell: tuple[int, int], *, every_pose: bool) -> str:
    """The key expression for one cell a node listens to (only its election broadcasts when
    the node hears every cell's poses already)."""
    return keys.cell(cell, "elect" if every_pose else "*", "*")


def matches(expr: str, key: str) -> bool:
    """Whether key expression `expr` (whose wildcards are whole `*` chunks) matches `key`:
    what Zenoh decides for the expressions above (the in-memory bus uses it)."""
    e, k = expr.split("/"), key.split("/")
    return len(e) == len(k) and all(a == "*" or a == b for a, b in zip(e, k, strict=True))


class NodeTransport(Protocol):
    """A node's side of the network: publish its own messages, receive through `inbox`."""

    keys: Keys
    name: str
    incarnation: str
    inbox: queue.Queue[Inbound]
    # Real time with cells: the poses, kept without waking the loop (Transport._on_sample);
    # the loop takes them before anything else it wakes for, and before every step.
    quiet_poses: deque[Inbound]
    dropped: int  # inbound items lost because the loop fell behind [1]

    def publish(self, payload: bytes) -> None: ...  # a chain or a bye: to every node

    def publish_pose(self, payload: bytes, everyone: bool = False) -> None:
        """To the nodes that could hear it; `everyone`: to every node whatever the cells."""

    def publish_election(self, payload: bytes, to: str | None = None) -> None: ...

    def move(self, pos: tuple[float, float]) -> None: ...  # the node is now at pos [m]

    def publish_done(self, payload: bytes) -> None: ...  # virtual time: to the coordinator

    def query_alive(self) -> None: ...
