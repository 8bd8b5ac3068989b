"""The virtual clock (docs/virtual-time.md): latency costs sim time, and runs are identical.

In-memory cases drive real NodeProcess objects through the discrete-event driver
(InMemorySwarm.run_virtual) and through the multi-process protocol on threads
(run_virtual_threads: every node in the node loop of a launched process, the coordinator
over the bus): the two must give identical logs whatever the threads' scheduling.
The launched cases (slow) run real processes over Zenoh, once beside CPU-bound processes.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from manet_mesh.analysis.sameness import differences
from manet_mesh.cli import main
from manet_mesh.runlog.nodelog import read_node_log
from manet_mesh.scenario import Scenario, load_scenario
from manet_mesh.sim import simulate
from manet_mesh.swarm.inmemory import InMemorySwarm
from manet_mesh.swarm.options import OptionError
from manet_mesh.swarm.plan import plan_launch

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def two_walls() -> Scenario:
    return load_scenario("two-walls")


def _run(sc: Scenario, out: Path, threads: bool = False, **opts: Any) -> InMemorySwarm:
    with InMemorySwarm(sc, out, {"clock": "virtual", **opts}) as sw:
        if threads:
            sw.run_virtual_threads()
        else:
            sw.run_virtual()
    assert sw.errors == {}
    return sw


def _log(run: Path, name: str, leaves: list[str]) -> Any:
    return read_node_log(run / "nodes" / f"{name}.mcap", leaves)


def _events(run: Path, name: str, kind: str) -> list[dict[str, Any]]:
    return [e for e in _log(run, name, []).events if e["kind"] == kind]


# -- equivalences ---------------------------------------------------------------------------
def test_zero_latency_with_the_supervisor_is_the_lockstep_step(two_walls: Scenario,
                                                               tmp_path: Path) -> None:
    """T_c = 0, supervisor: the virtual step's three phases are lockstep's step, bit for
    bit, and so `sim`'s (the chain of step k applies at k, from the poses of step k-1)."""
    sw = _run(two_walls, tmp_path / "v", chain="supervisor", duration=9.0)
    with InMemorySwarm(two_walls, tmp_path / "l", {"clock": "lockstep", "chain": "supervisor",
                                                   "duration": 9.0}) as ls:
        ls.run_lockstep()
    # and the same events, but that a node still running hears the base's Bye at the base's
    # last step (lockstep nodes leave that step together, before it arrives)
    assert differences(tmp_path / "v", tmp_path / "l", leaves=("state", "chain"),
                       skip_events=("peer_bye",)) == []
    ref = simulate(replace(two_walls, duration=9.0))
    for i, name in enumerate(sw.names):
        pos = np.array([s["pos"] for s in _log(tmp_path / "v", name, ["state"]).leaf("state")])
        assert np.array_equal(pos, ref.pos[:len(pos), i]), name
        assert len(pos) == 31


def test_a_neighbour_pose_is_used_no_sooner_than_its_delay(two_walls: Scenario,
                                                           tmp_path: Path) -> None:
    """Latency costs sim time: with T_c = 0.4 s (> T) every pose a controller used was at
    least 0.4 s old, and with T_c = 0 the same step's (age 0); lockstep would hear both at
    the step they were sent in."""
    for tc in (0.0, 0.4):
        out = tmp_path / f"tc{tc}"
        _run(two_walls, out, chain="supervisor", tc=tc, duration=6.0)
        ages = [n["age"] for name in ("antenna-3", "agent")
                for u in _log(out, name, ["used"]).leaf("used") for n in u["neighbours"]]
        assert ages, tc
        assert min(ages) >= tc - 1e-9, (tc, min(ages))
        # the freshest pose of a neighbour in range: this step's at T_c = 0; at 0.4 s, sent
        # two steps (0.6 s) before, heard at the step after its arrival
        assert float(np.median(ages)) == pytest.approx(0.0 if tc == 0.0 else 2 * two_walls.T)


def test_latency_changes_the_run(two_walls: Scenario, tmp_path: Path) -> None:
    """Where lockstep gives the same run for any T_c < T, the virtual clock does not."""
    _run(two_walls, tmp_path / "a", chain="election", tc=0.0, duration=8.0)
    _run(two_walls, tmp_path / "b", chain="election", tc=0.1, duration=8.0)
    assert differences(tmp_path / "a", tmp_path / "b", leaves=("state",)) != []


# -- determinism ----------------------------------------------------------------------------
@pytest.mark.parametrize("opts", [
    {"chain": "election", "tc": 0.1, "duration": 25.0},
    {"chain": "election", "tc": 0.4, "loss": 0.05, "jitter": 0.05, "duration": 25.0,
     "kill": ("antenna-4@12",)},
    {"chain": "supervisor", "tc": 0.2, "loss": 0.1, "duration": 15.0},
    {"chain": "election", "tc": 0.1, "jitter": 0.1, "duration": 20.0, "phases": "spread",
     "pause": ("antenna-3@8+4",)},
])
def test_one_process_and_the_node_loops_on_threads_give_identical_logs(
        two_walls: Scenario, tmp_path: Path, opts: dict[str, Any]) -> None:
    """The discrete-event driver and the launched nodes' protocol (threads scheduled as the
    OS likes, a faster node's messages of the next window arriving early) agree on every
    state, chain, event, send and receipt."""
    _run(two_walls, tmp_path / "des", **opts)
    _run(two_walls, tmp_path / "threads", threads=True, **opts)
    assert differences(tmp_path / "des", tmp_path / "threads", limit=5) == []


@pytest.mark.parametrize("opts", [
    {"chain": "election", "tc": 0.1, "loss": 0.05, "duration": 25.0, "kill": ("antenna-4@12",)},
    {"chain": "election", "tc": 0.4, "jitter": 0.2, "duration": 20.0,
     "pause": ("antenna-2@8+5",)},
    {"chain": "election", "tc": 0.4, "loss": 0.05, "duration": 20.0, "phases": "spread",
     "kill": ("antenna-5@9",)},
])
def test_the_windows_do_not_change_the_run(two_walls: Scenario, tmp_path: Path,
                                           opts: dict[str, Any]) -> None:
    """Windows as wide as the smallest delay allows, or one event key each: the same run
    (the lookahead is an optimisation, never a change of semantics)."""
    runs = {}
    for la in (None, 0.0):
        out = tmp_path / f"la-{la}"
        with InMemorySwarm(two_walls, out, {"clock": "virtual", **opts}, lookahead=la) as sw:
            runs[la] = sw.run_virtual()
    assert runs[None] < runs[0.0] / 1.5  # and wider windows are fewer
    assert differences(tmp_path / "la-None", tmp_path / "la-0.0", limit=5) == []


def test_a_run_is_identical_when_repeated(two_walls: Scenario, tmp_path: Path) -> None:
    opts = {"chain": "election", "tc": 0.3, "jitter": 0.1, "jitter_kind": "normal",
            "loss": 0.1, "duration": 20.0, "seed": 7}
    _run(two_walls, tmp_path / "a", **opts)
    _run(two_walls, tmp_path / "b", **opts)
    assert differences(tmp_path / "a", tmp_path / "b") == []
    assert _log(tmp_path / "a", "base", ["state"]).leaf("state")  # not two empty runs


def test_spread_phases_step_each_node_at_its_real_time_offset(two_walls: Scenario,
                                                              tmp_path: Path) -> None:
    from manet_mesh.swarm.clocks import step_phase

    _run(two_walls, tmp_path, chain="election", tc=0.05, duration=3.0, phases="spread")
    offsets = set()
    for name in ("base", "antenna-2", "agent"):
        states = _log(tmp_path, name, ["state"]).leaf("state")
        phase = step_phase(name, two_walls.T, [n.name for n in two_walls.nodes])
        assert [s["t"] for s in states] == [k * two_walls.T + phase for k in range(len(states))]
        offsets.add(phase)
    assert len(offsets) == 3


# -- faults ---------------------------------------------------------------------------------
def test_a_kill_lands_at_its_key_and_everyone_hears_of_it_then(two_walls: Scenario,
                                                               tmp_path: Path) -> None:
    _run(two_walls, tmp_path, chain="election", tc=0.1, duration=20.0,
         kill=("antenna-4@10.1",))
    states = _log(tmp_path, "antenna-4", ["state"]).leaf("state")
    assert states[-1]["t"] < 10.1 <= states[-1]["t"] + two_walls.T
    [inj] = _events(tmp_path, "antenna-4", "fault_injected")
    assert inj["t"] == 10.1 and inj["fields"]["signal"] == "SIGKILL"
    for name in ("base", "antenna-1", "agent"):
        [lost] = _events(tmp_path, name, "peer_lost")
        assert lost["t"] == 10.1 and lost["fields"]["peer"] == "antenna-4", name
    # the election goes on without it: a commit after the kill leaves antenna-4 out
    chains = _log(tmp_path, "base", ["chain"]).leaf("chain")
    after = [c for c in chains if c["t"] > 10.1]
    assert after and all("antenna-4" not in c["order"] for c in after)


def test_a_pause_freezes_a_node_and_its_lease_expires(two_walls: Scenario,
                                                      tmp_path: Path) -> None:
    """--pause antenna-2@5+4: no step of it runs in [5, 9), they are logged held still at
    its resumption; the others see it lost after the 2 s lease, and back at 9."""
    _run(two_walls, tmp_path, chain="election", tc=0.05, duration=14.0,
         pause=("antenna-2@5+4",))
    states = _log(tmp_path, "antenna-2", ["state"]).leaf("state")
    frozen = [s for s in states if 5.0 <= s["t"] < 9.0]
    assert frozen and all(s["vel"] == [0.0, 0.0] for s in frozen)
    assert [s["step"] for s in states] == list(range(len(states)))  # no step lost
    [skipped] = _events(tmp_path, "antenna-2", "steps_skipped")
    assert skipped["t"] == pytest.approx(5.1)  # the first step at or after 5 s
    [lost] = [e for e in _events(tmp_path, "base", "peer_lost")
              if e["fields"]["peer"] == "antenna-2"]
    assert lost["t"] == pytest.approx(7.0)


# -- refusals and the command line ----------------------------------------------------------
def test_virtual_time_takes_any_latency_and_loss_with_the_election(two_walls: Scenario) -> None:
    plan = plan_launch(two_walls, {"clock": "virtual", "tc": 1.5, "loss": 0.3,
                                   "pause": ("antenna-1@3+2",)})
    assert plan.options.clock == "virtual"
    assert not any("T_c" in w for w in plan.warnings)
    with pytest.raises(OptionError, match="needs --loss 0"):
        plan_launch(two_walls, {"clock": "lockstep", "tc": 0.0, "loss": 0.1})


def test_sim_refuses_radio_options_without_the_virtual_clock(tmp_path: Path) -> None:
    assert main(["sim", "two-walls", "--tc", "0.1", "--out", str(tmp_path / "x")]) == 2
    assert main(["sim", "two-walls", "--clock", "realtime", "--out", str(tmp_path / "y")]) == 2
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_sim_virtual_and_diff_from_the_command_line(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    args = ["sim", "two-walls", "--clock", "virtual", "--tc", "0.2", "--duration", "5",
            "--no-plots"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 1  # the goal is not reached in 5 s
    assert main([*args, "--out", str(tmp_path / "b")]) == 1
    assert (tmp_path / "a" / "run.mcap").exists() and (tmp_path / "a" / "run.json").exists()
    capsys.readouterr()
    assert main(["diff", str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    assert "identical" in capsys.readouterr().out
    assert main([*args[:5], "0.3", *args[6:], "--out", str(tmp_path / "c")]) == 1
    assert main(["diff", str(tmp_path / "a"), str(tmp_path / "c")]) == 1
    assert main(["diff", str(tmp_path / "a"), str(tmp_path / "nowhere")]) == 2



@pytest.mark.parametrize("command", [["sim", "two-walls"],
                                     ["sim", "two-walls", "--clock", "virtual", "--duration", "3"],
                                     ["launch", "two-walls", "--clock", "virtual", "--duration",
                                      "3"]])
def test_a_second_run_into_the_directory_of_a_first_is_refused_before_starting(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], command: list[str]) -> None:
    """A run written into a directory that holds one would resume from its persisted epoch
    (nodes/base.epoch: every chain 1024 epochs up) and, with fewer nodes, fail its merge on
    the other run's node logs: refused with exit 2, and the first run's files untouched."""
    first = tmp_path / "first"
    assert main(["sim", "room-door", "--clock", "virtual", "--duration", "3", "--no-plots",
                 "--out", str(first)]) == 1  # the goal is not reached in 3 s
    before = {p: p.stat().st_mtime_ns for p in first.rglob("*")}
    capsys.readouterr()
    assert main([*command, "--no-plots", "--out", str(first)]) == 2
    err = capsys.readouterr().err
    assert f"--out {first}: already holds a run" in err and "nodes" in err
    assert {p: p.stat().st_mtime_ns for p in first.rglob("*")} == before
    # a directory with other files only (a study writes its run.log first) is fine
    other = tmp_path / "other"
    other.mkdir()
    (other / "run.log").write_text("")
    assert main(["sim", "two-walls", "--clock", "virtual", "--duration", "2", "--no-plots",
                 "--out", str(other)]) == 1
    assert (other / "run.mcap").exists()
    (tmp_path / "file").write_text("")
    assert main(["sim", "two-walls", "--no-plots", "--out", str(tmp_path / "file")]) == 2
    assert "is a file, not a directory" in capsys.readouterr().err

# -- real processes -------------------------------------------------------------------------
def _sources() -> str:
    """A digest of the code a process started from ROOT runs (manet_mesh and agents)."""
    h = hashlib.blake2b()
    for f in sorted([*ROOT.glob("manet_mesh/**/*.py"), *ROOT.glob("agents/*.py")]):
        h.update(f.relative_to(ROOT).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def _launch(out: Path, *args: str, command: str = "launch") -> int:
    extra = ["--progress", "none"] if command == "launch" else []
    cmd = [sys.executable, "-m", "manet_mesh.cli", command, "two-walls", "--clock", "virtual",
           "--no-plots", *extra, "--out", str(out), *args]
    proc = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        text, _ = proc.communicate(timeout=900)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    (out.parent / f"{out.name}.log").write_bytes(text)
    return proc.returncode


def _hogs(n: int) -> list[subprocess.Popen[bytes]]:
    """CPU-bound processes (each ends by itself after 600 s at the latest)."""
    code = "import time\nend = time.monotonic() + 600\nwhile time.monotonic() < end: pass\n"
    return [subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
            for _ in range(n)]


@pytest.mark.slow
def test_launched_virtual_run_equals_one_process_even_under_load(tmp_path: Path) -> None:
    """`launch --clock virtual` beside CPU-bound processes (3 on 2 cores), with a kill:
    every node log equals the one-process run's."""
    args = ["--tc", "0.4", "--loss", "0.05", "--duration", "30", "--kill", "antenna-4@15"]
    sources = _sources()
    hogs = _hogs(3)
    try:
        code = _launch(tmp_path / "launched", *args)
    finally:
        for h in hogs:
            os.killpg(h.pid, signal.SIGKILL)
            h.wait()
    assert code in (0, 1), (tmp_path / "launched.log").read_text()[-3000:]
    assert "virtual clock:" in (tmp_path / "launched.log").read_text()
    # the one-process run in a process of its own too, from the same files: this test
    # process imported its modules when the suite started, and a tree edited since (CI on a
    # working copy) made it compare two versions of the code, not the two drivers
    assert _launch(tmp_path / "des", *args, command="sim") in (0, 1)
    assert _sources() == sources, "the sources changed during the test: not one program"
    assert differences(tmp_path / "launched", tmp_path / "des") == []
    pids = [int(p) for p in __import__("json").loads(
        (tmp_path / "launched" / "pids.json").read_text()).values()]
    for pid in pids:  # every node process is gone
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert len(pids) == 9 + 1  # the nodes and the zygote
