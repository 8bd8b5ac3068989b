"""The namespace test bed: addresses, TCP across hosts, partitions, cleanup on every path, Zenoh.

Every process here is started through the bed (or as a direct child) and waited on with a
deadline: readiness is a line on stdout ("ready"), never a sleep.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from manet_mesh.testbed import TestBed, available, leftovers, sweep
from manet_mesh.testbed import netns as tb
from tests.deadlines import scaled
from tests.procs import alive

ROOT = Path(__file__).resolve().parents[1]
needs_netns = pytest.mark.skipif(not available(), reason="needs root and a working `ip netns`")

SERVER = r"""
import socket, sys, threading
def serve(conn):
    with conn:
        for _ in range(10000):
            if not (data := conn.recv(4096)):
                break
            conn.sendall(data)
srv = socket.create_server((sys.argv[1], int(sys.argv[2])))
print("ready", flush=True)
for _ in range(10000):
    conn, _ = srv.accept()
    threading.Thread(target=serve, args=(conn,), daemon=True).start()
"""

# argv: address port timeout attempts; prints "echo hello" (exit 0) or "fail <error>" (exit 1)
CLIENT = r"""
import socket, sys, time
addr, port, timeout, attempts = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
for _ in range(attempts):
    try:
        with socket.create_connection((addr, port), timeout=timeout) as c:
            c.sendall(b"hello")
            print("echo", c.recv(5).decode(), flush=True)
            sys.exit(0)
    except OSError as e:
        err = e
        time.sleep(0.05)
print("fail", type(err).__name__, err, flush=True)
sys.exit(1)
"""

# argv: role (router|sub|pub) endpoint; the pub puts "n" on tb/seq every 50 ms (at most 60 s)
ZENOH = r"""
import json, sys, time, zenoh
role, endpoint = sys.argv[1], sys.argv[2]
conf = zenoh.Config()
conf.insert_json5("mode", '"router"' if role == "router" else '"client"')
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("listen/endpoints" if role == "router" else "connect/endpoints",
                  json.dumps([endpoint]))
with zenoh.open(conf) as s:
    if role == "sub":
        s.declare_subscriber("tb/**", lambda sm: print("got", sm.payload.to_string(), flush=True))
    print("ready", flush=True)
    if role == "pub":
        for i in range(1200):
            s.put("tb/seq", str(i))
            print("put", i, flush=True)
            time.sleep(0.05)  # the publishing rate, not a synchronisation
    else:
        sys.stdin.readline()  # until the test (or close()) ends us
"""


class Lines:
    """The stdout lines of a process, read on a thread, awaited with a deadline."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.q: queue.Queue[str | None] = queue.Queue()
        assert proc.stdout is not None
        out = proc.stdout

        def pump() -> None:
            for line in out:
                self.q.put(line.strip())
            self.q.put(None)

        threading.Thread(target=pump, daemon=True).start()

    def expect(self, prefix: str, timeout: float = 10.0) -> str:
        """The next line starting with `prefix`; AssertionError at EOF or after `timeout`."""
        deadline = time.monotonic() + scaled(timeout)
        for _ in range(100000):
            try:
                line = self.q.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            assert line is not None, f"process ended before printing {prefix!r}"
            if line.startswith(prefix):
                return line
        raise AssertionError(f"no line {prefix!r} within {timeout} s (scaled)")

    def drain(self, prefix: str) -> list[str]:
        """The lines starting with `prefix` that have arrived so far, without waiting."""
        got = []
        for _ in range(100000):
            try:
                line = self.q.get_nowait()
            except queue.Empty:
                break
            if line is not None and line.startswith(prefix):
                got.append(line)
        return got


def start(bed: TestBed, host: str, script: str, *args: str, **kw: Any) -> subprocess.Popen[str]:
    return bed.run(host, [sys.executable, "-c", script, *args], stdout=subprocess.PIPE,
                   text=True, **kw)


def serve(bed: TestBed, host: str, port: int = 5000) -> subprocess.Popen[str]:
    p = start(bed, host, SERVER, bed.address(host), str(port))
    Lines(p).expect("ready")
    return p


def connect(bed: TestBed, src: str, dst: str, timeout: float, attempts: int,
            port: int = 5000) -> tuple[int, str, float]:
    """Run the client in `src` against `dst`: (exit code, its output, seconds it took)."""
    t0 = time.monotonic()
    p = start(bed, src, CLIENT, bed.address(dst), str(port), str(timeout), str(attempts))
    out, _ = p.communicate(timeout=scaled(5 + timeout * attempts))
    return p.returncode, out.strip(), time.monotonic() - t0


def netns_names() -> list[str]:
    return subprocess.run(["ip", "netns", "list"], capture_output=True, text=True,
                          check=True).stdout.split()


def root_links() -> set[str]:
    out = subprocess.run(["ip", "-br", "link"], capture_output=True, text=True, check=True)
    return {line.split()[0] for line in out.stdout.splitlines()}


def test_bad_names_are_refused_before_anything_is_created() -> None:
    with pytest.raises(ValueError, match="bad name"):
        TestBed(["a b"])
    with pytest.raises(ValueError, match="unique"):
        TestBed(["a", "a"])
    with pytest.raises(ValueError, match="unique"):
        TestBed([])
    with pytest.raises(ValueError, match="bad name"):
        TestBed(["a"], prefix="x.y")  # "." separates prefix and host in namespace names


@needs_netns
def test_ip_failure_names_the_command_and_its_stderr() -> None:
    with pytest.raises(RuntimeError, match=r"ip link show tbnosuchdev failed .*not exist"):
        tb._ip("link", "show", "tbnosuchdev")


@pytest.mark.slow
@needs_netns
def test_hosts_get_addresses_and_tcp_crosses_the_bridge() -> None:
    with TestBed(["a", "b", "c"]) as bed:
        assert [bed.address(h) for h in "abc"] == ["10.77.0.10", "10.77.0.11", "10.77.0.12"]
        for h in "abc":
            out = subprocess.run(["ip", "-n", bed.ns(h), "-br", "addr", "show", "eth0"],
                                 capture_output=True, text=True, check=True).stdout
            assert f"{bed.address(h)}/24" in out, out
        serve(bed, "a")
        assert connect(bed, "b", "a", timeout=2.0, attempts=1)[:2] == (0, "echo hello")
        assert connect(bed, "c", "a", timeout=2.0, attempts=1)[:2] == (0, "echo hello")


@pytest.mark.slow
@needs_netns
def test_partition_stops_tcp_and_heal_restores_it() -> None:
    with TestBed(["a", "b", "c"]) as bed:
        serve(bed, "a")
        assert connect(bed, "b", "a", timeout=2.0, attempts=1)[0] == 0
        bed.partition("a")
        code, out, took = connect(bed, "b", "a", timeout=1.0, attempts=2)
        assert code == 1 and out.startswith("fail"), out
        assert took < scaled(10), took
        code, out, _ = connect(bed, "c", "b", timeout=2.0, attempts=1)  # b has no server: a
        assert "ConnectionRefused" in out, out  # refusal, i.e. the rest of the bed still talks
        bed.heal("a")
        code, out, _ = connect(bed, "b", "a", timeout=1.0, attempts=20)
        assert (code, out) == (0, "echo hello")


def _assert_all_gone(bed: TestBed, pids: list[int], links_before: set[str]) -> None:
    assert leftovers(bed.prefix) == []
    assert not [ns for ns in netns_names() if ns.startswith(bed.prefix + ".")]
    assert [p for p in pids if alive(p)] == []
    assert root_links() == links_before


# a process with a grandchild in its group and one that escapes into its own session
FAMILY = r"""
import signal, subprocess
kid = subprocess.Popen(["sleep", "600"])
stray = subprocess.Popen(["sleep", "600"], start_new_session=True)
signal.signal(signal.SIGTERM, signal.SIG_IGN)  # so close() has to SIGKILL the group
print("pids", kid.pid, stray.pid, flush=True)
signal.pause()
"""


def _populate(bed: TestBed) -> list[int]:
    family = start(bed, "b", FAMILY)
    pids = [family.pid, *map(int, Lines(family).expect("pids").split()[1:])]
    return [*pids, serve(bed, "a").pid, bed.run("c", ["sleep", "600"]).pid]


@pytest.mark.slow
@needs_netns
def test_leaving_the_block_removes_namespaces_devices_and_processes() -> None:
    links, handler = root_links(), signal.getsignal(signal.SIGTERM)
    with TestBed(["a", "b", "c"], grace=1.0) as bed:
        assert len(leftovers(bed.prefix)) == 4  # three hosts and the hub
        assert signal.getsignal(signal.SIGTERM) != handler
        pids = _populate(bed)
        assert all(map(alive, pids))
        t0 = time.monotonic()
    assert time.monotonic() - t0 < scaled(10)
    _assert_all_gone(bed, pids, links)
    assert signal.getsignal(signal.SIGTERM) == handler
    bed.close()  # idempotent


@pytest.mark.slow
@needs_netns
def test_an_exception_in_the_block_cleans_up_the_same() -> None:
    links, pids = root_links(), []
    with pytest.raises(ZeroDivisionError), TestBed(["a", "b", "c"], grace=1.0) as bed:
        pids = _populate(bed)
        print(1 / 0)
    _assert_all_gone(bed, pids, links)


HOLDER = r"""
import signal, sys
from manet_mesh.testbed import TestBed
bed = TestBed(["a", "b"], prefix=sys.argv[1]).__enter__()
print("ready", bed.run("a", ["sleep", "600"]).pid, flush=True)
signal.pause()
"""


@pytest.mark.slow
@needs_netns
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_killed_holder_cleans_up_on_sigterm_and_sweep_handles_sigkill(sig: int) -> None:
    prefix = f"tbt{os.getpid()}k{sig}"
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, prefix], cwd=ROOT,
                              stdout=subprocess.PIPE, text=True)
    try:
        sleeper = int(Lines(holder).expect("ready", timeout=20).split()[1])
        with TestBed(["a"], prefix=prefix + "0") as neighbour:  # a prefix that extends ours
            holder.send_signal(sig)
            assert holder.wait(timeout=scaled(15)) == -sig
            if sig == signal.SIGKILL:  # a crash: namespaces and the process inside remain
                assert len(leftovers(prefix)) == 3 and alive(sleeper)
                assert sorted(sweep(prefix)) == sorted(f"{prefix}.{n}" for n in ["a", "b", "hub"])
            assert leftovers(prefix) == [] and not alive(sleeper)
            assert len(leftovers(neighbour.prefix)) == 2  # sweep took only the exact prefix
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()
        sweep(prefix)


@pytest.mark.slow
@needs_netns
def test_rate_limit_throttles_a_transfer() -> None:
    SINK = r"""
import socket, sys, time
srv = socket.create_server((sys.argv[1], 5001))
print("ready", flush=True)
conn, _ = srv.accept()
n, t0 = 0, None
for _ in range(10**6):
    d = conn.recv(65536)
    if not d:
        break
    t0 = t0 or time.monotonic()
    n += len(d)
print("got", n, time.monotonic() - t0, flush=True)
"""
    SEND = "import socket,sys; socket.create_connection((sys.argv[1], 5001)).sendall(b'x'*300000)"
    with TestBed(["a", "b"]) as bed:
        bed.rate_limit("a", "2mbit")
        sink = start(bed, "a", SINK, bed.address("a"))
        lines = Lines(sink)
        lines.expect("ready")
        start(bed, "b", SEND, bed.address("a")).wait(timeout=scaled(30))
        _, n, seconds = lines.expect("got", timeout=30).split()
        # 300 kB at 2 Mbit/s (250 kB/s) less a 32 kB burst: about 1.1 s; unlimited: ~1 ms
        assert int(n) == 300000 and float(seconds) > 0.8, (n, seconds)


@pytest.mark.slow
@needs_netns
def test_zenoh_router_in_a_relays_a_put_from_b_to_c_and_survives_a_partition() -> None:
    with TestBed(["a", "b", "c"]) as bed:
        endpoint = f"tcp/{bed.address('a')}:7447"
        Lines(start(bed, "a", ZENOH, "router", endpoint, stdin=subprocess.PIPE)).expect("ready")
        sub = Lines(start(bed, "c", ZENOH, "sub", endpoint, stdin=subprocess.PIPE))
        sub.expect("ready", timeout=20)
        pub = Lines(start(bed, "b", ZENOH, "pub", endpoint))
        first = int(sub.expect("got", timeout=20).split()[1])
        # cut c off for 2 s: within the 10 s lease, so the session lives and TCP catches up
        bed.partition("c")
        puts = pub.drain("put") or [pub.expect("put")]
        cut = int(puts[-1].split()[1])  # put cut+1 may have left before the cut
        later = cut + 40  # 40 puts (2 s) while c is cut off
        pub.expect(f"put {later}")
        during = [int(line.split()[1]) for line in sub.drain("got")]
        assert all(n <= cut + 1 for n in during), (cut, during)
        bed.heal("c")
        seen = during + [int(sub.expect("got", timeout=20).split()[1])
                         for _ in range(later - first - len(during))]
        assert seen == list(range(first + 1, later + 1)), "a sample was lost or reordered"
