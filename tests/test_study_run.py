"""`manet-mesh study` end to end: its rows are what `check` derives from each run's own
directory, a Ctrl-C keeps the finished runs and `--resume` runs only the rest, and a Dask
LocalCluster gives the local run's outcomes."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from manet_mesh.analysis.check import check_run
from manet_mesh.cli import main
from manet_mesh.study.load import load_study
from manet_mesh.study.runner import run_study
from tests.procs import alive

pytestmark = pytest.mark.slow

# A short scenario of our own (3 antennas, no walls, the goal 30 m away: ~30 s of sim time),
# so that whole runs, goal included, take seconds.
SHORT_HOP = """
name = "short-hop"
seed = 1
duration = 60.0
T = 0.3
gain = 0.5
[defaults]
r_max = 24.0
d_max = 16.0
d_min = 6.0
v_max = 1.5
[base]
position = [0.0, 0.0]
[antennas]
count = 3
init = "paper"
square = 30.0
[agent]
kind = "robot"
start = [5.0, 5.0]
v_max = 1.0
clearance = 5.0
route = [{ goal = [0.0, 35.0] }]
"""
# deterministic outcomes: what must agree between two executions of the same study
OUTCOMES = ("status", "success", "goal_time_s", "bridge_fraction", "min_body_distance_m",
            "epochs", "delay_p50_ms", "delay_p99_ms", "delivery_ratio", "age_p50_ms")


def study_file(tmp_path: Path, body: str) -> Path:
    (tmp_path / "short-hop.toml").write_text(SHORT_HOP)
    p = tmp_path / "study.toml"
    p.write_text('scenario = "short-hop.toml"\n' + body)
    return p


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_a_launch_study_tabulates_what_check_derives(tmp_path: Path) -> None:
    p = study_file(tmp_path, 'mode = "launch"\nseeds = [1, 2]\n[fixed]\nclock = "lockstep"\n'
                             '[grid]\ntc = [0.0, 0.1]\n')
    out = tmp_path / "out"
    assert main(["study", str(p), "--out", str(out), "--jobs", "2", "--no-progress"]) == 0
    rows = read_csv(out / "runs.csv")
    assert [r["run_id"] for r in rows] == ["tc-0_seed-1", "tc-0_seed-2", "tc-0.1_seed-1",
                                           "tc-0.1_seed-2"]
    for r in rows:
        assert r["status"] == "ok", r["note"]
        assert r["mode"] == "launch" and r["clock"] == "lockstep"
        report = check_run(out / "runs" / r["run_id"])
        assert report.ok
        assert r["success"] == ("true" if report.outcomes["success"] else "false")
        assert float(r["bridge_fraction"]) == report.outcomes["bridge_fraction"]
        assert float(r["goal_time_s"]) == report.outcomes["goal_time_s"]
        assert int(r["epochs"]) == report.outcomes["epochs"]
        assert float(r["rss_mb_max"]) > 10.0 and float(r["wall_s"]) > 0.0
    summary = read_csv(out / "summary.csv")
    assert [s["tc"] for s in summary] == ["0.0", "0.1"]
    for s in summary:
        assert s["n"] == "2"
        lo, rate, hi = (float(s[k]) for k in ("success_ci_low", "success_rate",
                                              "success_ci_high"))
        assert 0.0 < lo <= rate <= hi <= 1.0
        assert float(s["goal_time_s_median"]) > 0.0
        # 2 seeds: no interval can hold a median with 95 % (study/stats.py), so none is given
        assert s["goal_time_s_ci_low"] == "" and s["goal_time_s_ci_high"] == ""
    meta = json.loads((out / "study.json").read_text())
    assert meta["done"] == 4 and meta["interrupted"] is False and meta["versions"]["numpy"]
    assert (out / "success.png").stat().st_size > 0 and (out / "goal_time.png").exists()


def test_ctrl_c_keeps_finished_runs_and_resume_runs_only_the_rest(tmp_path: Path) -> None:
    p = study_file(tmp_path, 'mode = "sim"\nseeds = [1, 2, 3, 4]\n[fixed]\nclock = "virtual"\n'
                             'tc = 0.1\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "manet_mesh.cli", "study", str(p), "--out", str(out),
           "--jobs", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 300.0
        while time.monotonic() < deadline:  # until one run is done and the next has started
            done = (out / "runs.csv").exists() and len(read_csv(out / "runs.csv")) >= 1
            started = [d for d in (out / "runs").glob("*") if (d / "study-run.pid").exists()
                       and not (d / "row.json").exists()] if (out / "runs").exists() else []
            if done and started:
                break
            assert proc.poll() is None, proc.stdout.read() if proc.stdout else ""
            time.sleep(0.05)  # polling a condition with a deadline, not synchronisation
        else:
            pytest.fail("no run finished within 300 s")
        running_pid = int((started[0] / "study-run.pid").read_text())
        proc.send_signal(signal.SIGINT)
        text = proc.communicate(timeout=120)[0].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, text
    assert "--resume" in text
    assert not alive(running_pid)  # the run under way was ended, not left behind
    kept = {r["run_id"] for r in read_csv(out / "runs.csv")}
    assert 1 <= len(kept) < 4
    stamps = {k: (out / "runs" / k / "row.json").stat().st_mtime_ns for k in kept}
    res = run_study(load_study(p), out, jobs=1, resume=True, progress=False)
    assert sorted(res.reused) == sorted(kept)
    assert len(res.ran) == 4 - len(kept) and not set(res.ran) & kept
    assert {k: (out / "runs" / k / "row.json").stat().st_mtime_ns for k in kept} == stamps
    assert len(read_csv(out / "runs.csv")) == 4
    with pytest.raises(Exception, match="--resume"):
        run_study(load_study(p), out, jobs=1, progress=False)  # not without --resume


def test_a_dask_local_cluster_gives_the_local_outcomes(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")  # in the test extra: installed by CI
    p = study_file(tmp_path, 'mode = "sim"\nseeds = [1, 2]\n[fixed]\nclock = "virtual"\n'
                             '[grid]\ntc = [0.0, 0.2]\n')
    study = load_study(p)
    local = run_study(study, tmp_path / "local", jobs=2, progress=False)
    # workers as threads of this process (no spawned interpreters): a real scheduler and
    # client, the same executor; in CI, spawning nannies failed ("Nanny failed to start")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        remote = run_study(study, tmp_path / "dask", cluster=cluster.scheduler_address,
                           progress=False)
    assert sorted(local.rows) == sorted(remote.rows) and len(local.rows) == 4
    a, b = read_csv(tmp_path / "local" / "runs.csv"), read_csv(tmp_path / "dask" / "runs.csv")
    assert [{k: r[k] for k in OUTCOMES} for r in a] == [{k: r[k] for k in OUTCOMES} for r in b]
    assert all(r["status"] == "ok" for r in a)
    meta = json.loads((tmp_path / "dask" / "study.json").read_text())
    assert meta["cluster"] == cluster.scheduler_address


def test_a_study_over_two_scenarios_tabulates_each_in_its_own_cells(tmp_path: Path) -> None:
    (tmp_path / "short-hop.toml").write_text(SHORT_HOP)
    p = tmp_path / "study.toml"
    p.write_text('scenario = ["short-hop.toml", "two-walls"]\nmode = "sim"\nseeds = [1, 2]\n')
    out = tmp_path / "out"
    assert main(["study", str(p), "--out", str(out), "--jobs", "2", "--no-progress"]) == 0
    rows = read_csv(out / "runs.csv")
    assert [r["run_id"] for r in rows] == ["scenario-short-hop_seed-1", "scenario-short-hop_seed-2",
                                           "scenario-two-walls_seed-1", "scenario-two-walls_seed-2"]
    assert [r["scenario"] for r in rows] == [str((tmp_path / "short-hop.toml").resolve())] * 2 \
        + ["two-walls"] * 2
    for r in rows:
        report = check_run(out / "runs" / r["run_id"])
        assert report.outcomes["goal_time_s"] == float(r["goal_time_s"])
    goal = {r["run_id"]: float(r["goal_time_s"]) for r in rows}
    assert max(goal["scenario-short-hop_seed-1"], goal["scenario-short-hop_seed-2"]) < 60.0
    assert min(goal["scenario-two-walls_seed-1"], goal["scenario-two-walls_seed-2"]) > 60.0
    summary = read_csv(out / "summary.csv")
    assert [(s["scenario"], s["n"]) for s in summary] == [("short-hop", "2"), ("two-walls", "2")]
    assert "| scenario |" in (out / "summary.md").read_text()
