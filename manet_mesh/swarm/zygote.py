"""A fork server for node processes: import the node stack once, fork a node per request.

Why: a node process spends ~0.75 s of CPU importing numpy, zenoh, mcap and this package
before it does anything; 100 of them on 2 cores take ~40 s just to start, and their start-up
storm starves the nodes already running.  The zygote imports everything once; each fork
starts in milliseconds and shares the imported pages copy-on-write (the same idea as
multiprocessing's forkserver with preload).  Nothing is forked after a Zenoh session or any
thread of ours exists (the zygote opens none; OpenBLAS is held to one thread, which the
nodes' 2 x 2 algebra needs anyway), so each child starts clean.

Protocol (JSON lines; the launcher's `ZygoteHost` speaks it):
- stdin, one per node: {"name": str, "module": "agents.antenna", "argv": [str], "stderr":
  path, "pgid": int (the process group to join, 0 = a new one led by the child)};
- stdout: {"ready": pid} once imported; {"spawned": name, "pid": int} per fork (or
  {"failed": name, "error": str}); {"exit": pid, "status": int} when a child ends (status as
  subprocess's returncode: the exit code, or -N after signal N).
The zygote stops taking requests when stdin closes or on SIGTERM, which it passes on to its
children (the launcher's stop sends it to the whole group anyway; when the launcher dies,
PR_SET_PDEATHSIG sends it to the zygote, and this is how it reaches the nodes), and exits
once every child has been reaped and reported.
"""

from __future__ import annotations

import contextlib
import json
import os
import runpy
import select
import signal
import sys
from typing import Any, TextIO

MODULES = ("agents.antenna", "agents.agent", "agents.base_station")


def preload() -> None:
    """Everything a node imports before its first step (not its session: no threads)."""
    import zenoh  # noqa: F401  (the module only: no runtime before a session opens)

    import manet_mesh.swarm.nodecli
    import manet_mesh.swarm.process
    import manet_mesh.swarm.transport
    import manet_mesh.swarm.virtual  # noqa: F401


def _child(req: dict[str, Any]) -> None:
    """In the forked child: become the node process asked for; never returns."""
    code = 1
    try:
        for sig in (signal.SIGCHLD, signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, signal.SIG_DFL)
        with contextlib.suppress(PermissionError, ProcessLookupError):
            os.setpgid(0, int(req["pgid"]))
        fd = os.open(req["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.close(null)
        sys.stdin = open(0, closefd=False)  # noqa: SIM115 (the process's own fds)
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
        sys.argv = [req["module"], *req["argv"]]
        runpy.run_module(req["module"], run_name="__main__", alter_sys=True)
        code = 0
    except SystemExit as exc:  # as the interpreter would: a message goes to stderr, code 1
        if exc.code is None or isinstance(exc.code, int):
            code = exc.code or 0
        else:
            print(exc.code, file=sys.stderr)
            code = 1
    except BaseException:  # the node's own crash: its traceback goes to its stderr file
        import traceback

        traceback.print_exc()
        code = 1
    finally:
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code)


def _status(raw: int) -> int:
    return -os.WTERMSIG(raw) if os.WIFSIGNALED(raw) else os.WEXITSTATUS(raw)


def serve(inp: TextIO, out: TextIO) -> int:
    children: set[int] = set()

    def say(msg: dict[str, Any]) -> None:
        out.write(json.dumps(msg) + "\n")
        out.flush()

    def reap() -> None:
        while children:
            try:
                pid, raw = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                children.clear()
                return
            if pid == 0:
                return
            children.discard(pid)
            say({"exit": pid, "status": _status(raw)})

    open_input = True

    def on_term(signum: int, frame: Any) -> None:
        nonlocal open_input  # stop taking requests; end once every child has been reaped
        open_input = False
        for pid in list(children):  # its own children, by PID: they end cleanly too (the
            with contextlib.suppress(ProcessLookupError):  # launcher's death reaches them
                os.kill(pid, signal.SIGTERM)  # only this way: PDEATHSIG is the zygote's)

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    say({"ready": os.getpid()})
    while open_input or children:
        try:
            ready, _, _ = select.select([inp] if open_input else [], [], [], 0.05)
        except InterruptedError:  # a signal: look at the children and the flag again
            continue
        reap()
        if not ready:
            continue
        line = inp.readline()
        if not line:
            open_input = False
            continue
        req = json.loads(line)
        if req.get("module") not in MODULES:
            say({"failed": req.get("name"), "error": f"module {req.get('module')!r}"})
            continue
        pid = os.fork()
        if pid == 0:
            _child(req)
        with contextlib.suppress(PermissionError, ProcessLookupError):
            os.setpgid(pid, int(req["pgid"]) or pid)  # both sides: no race with its exec
        children.add(pid)
        say({"spawned": req["name"], "pid": pid})
    return 0


def main() -> int:
    from manet_mesh.swarm.process import _die_with_parent

    _die_with_parent()
    preload()
    return serve(sys.stdin, sys.stdout)


if __name__ == "__main__":
    sys.exit(main())


# -- the launcher's side ---------------------------------------------------------------------
class ForkedProc:
    """A node forked by the zygote, with the part of subprocess.Popen the launcher uses."""

    def __init__(self, host: ZygoteHost, name: str, pid: int) -> None:
        self.host, self.name, self.pid = host, name, pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        import subprocess

        if not self.host.wait_until(lambda: self.returncode is not None, timeout):
            raise subprocess.TimeoutExpired(f"{self.name} (pid {self.pid})", timeout or 0.0)
        assert self.returncode is not None
        return self.returncode


class ZygoteHost:
    """Start the zygote and talk to it: `spawn` a node, learn of its end.

    The zygote reports each child's end; if the zygote itself is gone (SIGKILL of the
    group), the children it did not report went with it (PR_SET_PDEATHSIG, and the same
    SIGKILL), and they are marked -9: the launcher never waits for a report that cannot come.
    """

    def __init__(self, env: dict[str, str], stderr_path: Any, *, process_group: int,
                 timeout: float = 60.0) -> None:
        import subprocess
        import threading

        self._cond = threading.Condition()
        self._spawned: dict[str, int | str] = {}
        self._procs: dict[int, ForkedProc] = {}
        self._early: dict[int, int] = {}  # exits reported before spawn() saw the pid
        self.gone = False
        with open(stderr_path, "wb") as err:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "manet_mesh.swarm.zygote"], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, stderr=err, env=env, text=True,
                process_group=process_group)
        self.pid = self.proc.pid
        self._ready: int | None = None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        if not self.wait_until(lambda: self._ready is not None or self.gone, timeout) \
                or self._ready is None:
            raise RuntimeError(f"zygote (pid {self.pid}) did not start; see {stderr_path}")

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            msg = json.loads(line)
            with self._cond:
                if "ready" in msg:
                    self._ready = int(msg["ready"])
                elif "spawned" in msg:
                    self._spawned[str(msg["spawned"])] = int(msg["pid"])
                elif "failed" in msg:
                    self._spawned[str(msg["failed"])] = str(msg["error"])
                elif "exit" in msg:
                    pid, status = int(msg["exit"]), int(msg["status"])
                    if pid in self._procs:
                        self._procs[pid].returncode = status
                    else:
                        self._early[pid] = status
                self._cond.notify_all()
        self.proc.wait()
        with self._cond:
            self.gone = True
            for p in self._procs.values():
                if p.returncode is None:
                    p.returncode = -signal.SIGKILL
            self._cond.notify_all()

    def wait_until(self, cond: Any, timeout: float | None) -> bool:
        with self._cond:
            return bool(self._cond.wait_for(cond, timeout))

    def spawn(self, name: str, module: str, argv: list[str], stderr: str, pgid: int,
              timeout: float = 30.0) -> ForkedProc:
        assert self.proc.stdin is not None
        req = {"name": name, "module": module, "argv": argv, "stderr": stderr, "pgid": pgid}
        with self._cond:
            self._spawned.pop(name, None)
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        if not self.wait_until(lambda: name in self._spawned or self.gone, timeout):
            raise RuntimeError(f"zygote: no answer for {name} within {timeout} s")
        with self._cond:
            got = self._spawned.get(name)
            if not isinstance(got, int):
                raise RuntimeError(f"zygote could not start {name}: {got or 'it ended'}")
            proc = ForkedProc(self, name, got)
            self._procs[got] = proc
            if got in self._early:
                proc.returncode = self._early.pop(got)
        return proc

    def close(self) -> None:
        """No more requests: the zygote ends once its children have."""
        with contextlib.suppress(OSError, ValueError):
            assert self.proc.stdin is not None
            self.proc.stdin.close()
