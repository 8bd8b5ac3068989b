"""Plots render real PNGs from a RunData (12 nodes), including partial and empty runs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from manet_mesh.analysis.plots import plot_snapshots, plot_timeseries
from manet_mesh.runlog import RunData, RunLogWriter, read_run

T = 0.3  # [s]
N_ANT = 10
NAMES = ["base", *[f"antenna-{i}" for i in range(1, N_ANT + 1)], "agent"]
KINDS = ["base", *["antenna"] * N_ANT, "agent"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def make_run(out: Path, steps: int = 120) -> RunData:
    scenario = {
        "name": "plots",
        "seed": 0,
        "T": T,
        "nodes": [
            {
                "name": n,
                "kind": k,
                "r_max": 24.0,
                "d_max": 16.0,
                "d_min": 6.0,
                "v_max": 0.0 if k == "base" else 1.5,
            }
            for n, k in zip(NAMES, KINDS, strict=True)
        ],
        "obstacles": [
            {"segment": [[-10.0, 40.0], [60.0, 40.0]]},
            {"segment": [[60.0, 40.0], [60.0, -10.0]]},
        ],
        "agent": {
            "kind": "robot",
            "goals": [{"pos": [30.0, 30.0], "kind": "via"}, {"pos": [50.0, 10.0], "kind": "goal"}],
            "clearance": 10.0,
            "goal_tolerance": 1.0,
        },
    }
    order = [f"antenna-{i}" for i in range(1, N_ANT + 1)]
    with RunLogWriter(out) as w:
        w.scenario(scenario)
        w.chain(0.0, 0, order, order[-1])
        for k in range(steps):
            t = k * T
            if k == steps // 2:
                w.chain(t, 1, list(reversed(order)), order[0])
            for i, (name, kind) in enumerate(zip(NAMES, KINDS, strict=True)):
                if kind == "base":
                    xy = (0.0, 0.0)
                else:
                    angle = 0.01 * k + i
                    xy = (4.0 * i + math.cos(angle), 2.0 * i * math.sin(0.02 * k) + 1.0)
                w.state(t, k, name, kind, xy, (0.1, 0.0), active=["avoid"])
    return read_run(out)


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > 20_000  # a blank canvas of this size compresses to far less


def test_snapshots_and_timeseries_write_pngs(tmp_path: Path) -> None:
    run = make_run(tmp_path / "run")
    plot_snapshots(run, tmp_path / "snap.png")
    plot_timeseries(run, tmp_path / "ts.png")
    assert_png(tmp_path / "snap.png")
    assert_png(tmp_path / "ts.png")


def test_snapshot_panel_counts_and_bad_input(tmp_path: Path) -> None:
    run = make_run(tmp_path / "run", steps=10)
    plot_snapshots(run, tmp_path / "four.png", panels=4)
    plot_snapshots(run, tmp_path / "one.png", panels=1)
    assert_png(tmp_path / "four.png")
    assert (tmp_path / "one.png").read_bytes()[:8] == PNG_MAGIC
    with pytest.raises(ValueError, match="panels"):
        plot_snapshots(run, tmp_path / "none.png", panels=0)


def test_run_without_states_is_refused_clearly(tmp_path: Path) -> None:
    run = make_run(tmp_path / "run", steps=0)
    with pytest.raises(ValueError, match="no state samples"):
        plot_snapshots(run, tmp_path / "x.png")
    with pytest.raises(ValueError, match="no state samples"):
        plot_timeseries(run, tmp_path / "x.png")


def test_absent_nodes_and_no_walls_still_plot(tmp_path: Path) -> None:
    run = make_run(tmp_path / "run", steps=20)
    pos = run.pos.copy()
    pos[5:, 3] = np.nan  # antenna-3 vanishes
    scenario = {**run.scenario, "obstacles": []}
    partial = RunData(
        scenario=scenario,
        names=run.names,
        t=run.t,
        pos=pos,
        vel=run.vel,
        chains=run.chains,
        events=run.events,
        steps=run.steps,
        kinds=run.kinds,
    )
    plot_snapshots(partial, tmp_path / "snap.png")
    plot_timeseries(partial, tmp_path / "ts.png")
    assert_png(tmp_path / "snap.png")
    assert_png(tmp_path / "ts.png")
