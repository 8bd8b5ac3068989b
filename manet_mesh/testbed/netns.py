"""Hosts as network namespaces on one bridge: real TCP links that a test can cut and throttle.

Layout: namespace `PREFIX.hub` holds bridge `br0`; each host gets namespace `PREFIX.HOST` and a
veth pair created directly inside the namespaces (`eth0` in the host, `pN` in the hub, a port of
`br0`). No device ever exists in the root namespace, so device names cannot collide between
beds; namespace names carry a per-process prefix (pid + counter), so two runs cannot either.
A crashed run leaves namespaces behind: `leftovers(prefix)` lists them, `sweep(prefix)` removes
them (pass a fixed `prefix=` to make a run's leftovers findable by name).
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import ipaddress
import itertools
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from types import FrameType
from typing import Any

_NAME = re.compile(r"[A-Za-z0-9_-]{1,40}")
_counter = itertools.count()

# In the first host: a refused connect (an RST back) proves a peer reachable, no listener needed
_PROBE = """
import socket, sys, time
deadline = time.monotonic() + float(sys.argv[1])
for addr in sys.argv[2:]:
    for _ in range(10000):
        try:
            socket.create_connection((addr, 9), timeout=0.5).close()
        except ConnectionRefusedError:
            break
        except OSError as e:
            if time.monotonic() > deadline:
                sys.exit(f"{addr} unreachable: {e}")
            time.sleep(0.05)
"""


def _run(cmd: list[str], check: bool = True) -> str:
    """Stdout of `cmd`; RuntimeError naming the command and its stderr when it fails."""
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=30, check=False)
    if check and res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed (exit {res.returncode}): "
                           f"{res.stderr.strip()}")
    return res.stdout


def _ip(*args: str, check: bool = True) -> str:
    return _run(["ip", *args], check)


def _namespaces() -> list[str]:
    return [line.split()[0] for line in _ip("netns", "list").splitlines() if line.strip()]


def leftovers(prefix: str) -> list[str]:
    """Namespaces of the bed with exactly this prefix (`PREFIX.something`), e.g. from a crash."""
    return [ns for ns in _namespaces() if ns.split(".", 1)[0] == prefix and "." in ns]


def sweep(prefix: str) -> list[str]:
    """Remove the namespaces `leftovers(prefix)` lists, killing what still runs inside them."""
    found = leftovers(prefix)
    for ns in found:
        _empty(ns)
        _ip("netns", "delete", ns)
    return found


def _empty(ns: str, timeout: float = 5.0) -> None:
    """SIGKILL by pid what runs in `ns`, until none does: else the namespace outlives its name."""
    deadline = time.monotonic() + timeout
    for _ in range(10000):
        pids = _ip("netns", "pids", ns, check=False).split()
        if not pids or time.monotonic() > deadline:
            return
        for pid in pids:
            _kill(int(pid), signal.SIGKILL, group=False)
        time.sleep(0.01)


@functools.cache
def available() -> bool:
    """True when this process can create namespaces (root and a working `ip netns`)."""
    if os.geteuid() != 0:
        return False
    try:
        _ip("netns", "add", probe := f"tbprobe{os.getpid()}")
        _ip("netns", "delete", probe)
        return True
    except (RuntimeError, OSError, subprocess.TimeoutExpired):
        return False


def _kill(pid: int, sig: int, *, group: bool) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        (os.killpg if group else os.kill)(pid, sig)


def _group_alive(pgid: int) -> bool:
    """Some non-zombie process is in group `pgid` (kill(0) would count unreaped zombies)."""
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                state, _, pgrp = fh.read().rsplit(")", 1)[1].split()[:3]
        except (OSError, ValueError):
            continue
        if state != "Z" and int(pgrp) == pgid:
            return True
    return False


class TestBed:
    """One namespace per host plus a hub with a bridge; a context manager that always cleans up:
    from `__exit__`, and from an atexit hook and a SIGTERM handler installed while it is open,
    so a test killed by a CI timeout still removes its namespaces and process groups."""

    __test__ = False  # not a pytest test class despite the name

    def __init__(self, hosts: Sequence[str], *, prefix: str | None = None,
                 subnet: str = "10.77.0.0/24", grace: float = 5.0) -> None:
        self.prefix = prefix or f"tb{os.getpid()}n{next(_counter)}"
        self.hosts = list(hosts)
        for name in [self.prefix, *self.hosts]:
            if not _NAME.fullmatch(name):
                raise ValueError(f"bad name {name!r}: use 1-40 of [A-Za-z0-9_-]")
        if not self.hosts or len(set(self.hosts)) != len(self.hosts) or "hub" in self.hosts:
            raise ValueError(f"need 1+ host names, unique and not 'hub': {self.hosts}")
        net = ipaddress.ip_network(subnet)
        if 10 + len(self.hosts) >= net.num_addresses - 1:
            raise ValueError(f"subnet {subnet} too small for {len(self.hosts)} hosts")
        self._addr = {h: str(net[10 + i]) for i, h in enumerate(self.hosts)}
        self._plen, self.grace = net.prefixlen, grace
        self._hub = f"{self.prefix}.hub"
        self._ns: list[str] = []  # created and not yet deleted, in creation order
        self._procs: list[subprocess.Popen[Any]] = []
        self._prev_term: Any = None
        self._term_hooked = False
        self._open = False

    def ns(self, host: str) -> str:
        """The namespace name of `host` (for `ip -n`, `tc -n`)."""
        if host not in self._addr:
            raise KeyError(f"no host {host!r} in this bed: {self.hosts}")
        return f"{self.prefix}.{host}"

    def address(self, host: str) -> str:
        """The IPv4 address of `host` on the bridge subnet."""
        self.ns(host)  # KeyError naming the hosts
        return self._addr[host]

    def _port(self, host: str) -> str:  # the hub-side end of `host`'s veth pair
        return f"p{self.hosts.index(host)}"

    def __enter__(self) -> TestBed:
        if leftovers(self.prefix):
            raise RuntimeError(f"namespaces with prefix {self.prefix!r} exist: "
                               f"{leftovers(self.prefix)} (sweep them first)")
        self._install_hooks()
        try:
            self._build()
        except BaseException:
            self.close()
            raise
        return self

    def _build(self) -> None:
        for ns in [self._hub, *map(self.ns, self.hosts)]:
            _ip("netns", "add", ns)
            self._ns.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        _ip("-n", self._hub, "link", "add", "br0", "type", "bridge")
        _ip("-n", self._hub, "link", "set", "br0", "up")
        for host in self.hosts:
            ns, port = self.ns(host), self._port(host)
            _ip("link", "add", "eth0", "netns", ns, "type", "veth",
                "peer", "name", port, "netns", self._hub)
            _ip("-n", self._hub, "link", "set", port, "master", "br0", "up")
            _ip("-n", ns, "addr", "add", f"{self._addr[host]}/{self._plen}", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
        self._open = True
        self.check(self.hosts[0], self.hosts[1:])

    def check(self, src: str, dsts: Sequence[str], timeout: float = 10.0) -> None:
        """RuntimeError unless `src` reaches every host in `dsts` by TCP within `timeout`."""
        p = self.run(src, [sys.executable, "-I", "-S", "-c", _PROBE, str(timeout),
                           *map(self.address, dsts)], stderr=subprocess.PIPE, text=True)
        _, err = p.communicate(timeout=timeout + 5)  # the probe keeps its own deadline
        if p.returncode != 0:
            raise RuntimeError(f"connectivity check from {src} failed: {err.strip()}")

    def run(self, host: str, argv: Sequence[str], **popen_kwargs: Any) -> subprocess.Popen[Any]:
        """Start `argv` inside `host` in its own process group; close() stops the group."""
        if not self._open:
            raise RuntimeError("TestBed.run() on a bed that is not open")
        popen_kwargs["start_new_session"] = True
        p = subprocess.Popen(["ip", "netns", "exec", self.ns(host), *argv], **popen_kwargs)
        self._procs.append(p)
        return p

    def partition(self, host: str) -> None:
        """Cut `host` off like a lost radio link: its bridge port goes down, its eth0 loses
        carrier, every frame is dropped (connects time out; it keeps address and routes)."""
        self._set_link(host, "down")

    def heal(self, host: str) -> None:  # TCP connections then resume by retransmission
        self._set_link(host, "up")

    def _set_link(self, host: str, state: str, timeout: float = 5.0) -> None:
        """Set the hub port `state` and wait (bounded) until both ends report it: the kernel
        applies carrier changes asynchronously (linkwatch), so return only once they hold."""
        _ip("-n", self._hub, "link", "set", self._port(host), state)
        want = state.upper()
        deadline = time.monotonic() + timeout
        for ns, dev in [(self._hub, self._port(host)), (self.ns(host), "eth0")]:
            for _ in range(10000):
                got = json.loads(_ip("-j", "-n", ns, "link", "show", dev))[0].get("operstate")
                if got == want:
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{ns} {dev} still {got} {timeout} s after link {state}")
                time.sleep(0.01)

    def rate_limit(self, host: str, rate: str | None = "1mbit", *, burst: str = "32kb",
                   latency: str = "100ms") -> None:
        """Token-bucket limit both directions of `host`'s link (tc units; None removes it)."""
        tbf = ["del"] if rate is None else ["replace", "tbf", "rate", rate, "burst", burst,
                                              "latency", latency]
        for ns, dev in [(self.ns(host), "eth0"), (self._hub, self._port(host))]:
            # `del` fails when no limit is set: fine, that is the state asked for
            _run(["tc", "-n", ns, "qdisc", tbf[0], "dev", dev, "root", *tbf[1:]], rate is not None)

    def close(self, grace: float | None = None) -> None:
        """SIGTERM every started process group (SIGKILL after `grace` s), then delete every
        namespace, which destroys the veth pairs and the bridge. Idempotent, and safe to
        re-enter from the SIGTERM handler: each step re-checks what is still there."""
        self._open = False
        try:
            self._stop(self.grace if grace is None else grace)
        finally:
            try:
                for ns in list(self._ns):
                    _empty(ns)  # processes that left their group (setsid) or came otherwise
                    _ip("netns", "delete", ns, check=ns in _namespaces())  # gone if re-entered
                    self._ns.remove(ns)
            finally:
                self._remove_hooks()

    def _stop(self, grace: float) -> None:
        procs = list(self._procs)
        for sig, budget in [(signal.SIGTERM, grace), (signal.SIGKILL, 5.0)]:
            left = [p for p in procs if p.poll() is None or _group_alive(p.pid)]
            for p in left:
                _kill(p.pid, sig, group=True)
            deadline = time.monotonic() + budget
            for _ in range(int(budget / 0.02) + 1):
                left = [p for p in left if p.poll() is None or _group_alive(p.pid)]
                if not left or time.monotonic() > deadline:
                    break
                time.sleep(0.02)
        for p in procs:
            p.wait(timeout=5)
            if p in self._procs:  # a re-entered close() may have removed it already
                self._procs.remove(p)

    def _install_hooks(self) -> None:
        atexit.register(self.close)
        if threading.current_thread() is threading.main_thread():
            self._prev_term = signal.signal(signal.SIGTERM, self._on_sigterm)
            self._term_hooked = True

    def _remove_hooks(self) -> None:
        atexit.unregister(self.close)
        if self._term_hooked and signal.getsignal(signal.SIGTERM) == self._on_sigterm:
            signal.signal(signal.SIGTERM, self._prev_term)
            self._term_hooked = False

    def _on_sigterm(self, signum: int, frame: FrameType | None) -> None:
        """Tear down, then let the handler that was there before act (default: die by it)."""
        prev = self._prev_term
        self.close(grace=1.0)
        if callable(prev):
            prev(signum, frame)
        elif prev in (signal.SIG_DFL, None):
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)

    def __exit__(self, *exc_info: object) -> None:
        self.close()
