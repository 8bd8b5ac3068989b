"""The timing report (manet_mesh/analysis/timing.py) on node logs whose figures are known.

Synthetic runs are written with NodeLogWriter record by record, so every percentile, ratio
and count below follows from the records by hand.  Then an in-process virtual run (realized
delay == the modelled one exactly, no middleware share) and, slow, a real-time launch with
T_c = 50 ms.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import pytest

from manet_mesh.analysis.timing import (
    TimingInputError,
    default_warmup,
    timing_report,
)
from manet_mesh.cli import main
from manet_mesh.runlog.nodelog import NodeLogWriter
from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.resources import COLUMNS, RESOURCES_CSV

T = 0.3  # two-walls' control period [s]
STEPS = 110
WARMUP = 2.95  # steps 10.. are measured [sim s]
POS = {"base": (0.0, 0.0), "antenna-1": (10.0, 0.0), "agent": (20.0, 0.0)}  # r_max 24 m
KIND = {"base": "base", "antenna-1": "antenna", "agent": "agent"}


def _run_json(out: Path, clock: str, **opts: Any) -> None:
    options = {"clock": clock, "speed": 2.0, "tc": 0.05, "jitter": 0.0,
               "jitter_kind": "uniform", "loss": 0.0, "los": False, "los_factor": 0.5, **opts}
    out.mkdir(parents=True, exist_ok=True)
    (out / "run.json").write_text(json.dumps({"run_id": "t", "options": options}))


def _writer(out: Path, name: str, clock: str) -> NodeLogWriter:
    log = NodeLogWriter(out, name=name, run_id="t", incarnation="1", clock=clock)
    log.scenario(load_scenario("two-walls").to_record())
    for k in range(STEPS):
        log.state(k * T, k, name, KIND[name], POS[name], (0.0, 0.0), ())
    return log


def _resources(out: Path, rows: list[list[Any]]) -> None:
    with (out / RESOURCES_CSV).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        w.writerows(rows)


@pytest.fixture
def realtime_run(tmp_path: Path) -> Path:
    """Real time at speed 2, T_c = 50 ms.  antenna-1 alone sends a pose at every step
    (seq k at step k); the agent and the base receive them.

    agent <- antenna-1, steps 10..109: the middleware took k - 10 ms (0..99 ms) of sim time,
    so the realized delay is max(k - 10, 50) ms and 49 poses are late (51..99 ms); before
    the warm-up it took 1 s (must not show).
    base <- antenna-1, 10 ms each: 13 handled before 12 (out of order) and 13 again
    (duplicate); 16 handled, 15 then dropped by the sequence filter ("stale seq", out of
    order) and 16 again ("duplicate seq"); 20 and 21 never handed over (missing, in range);
    30 lost by the link model; 31 out of range.
    """
    out = tmp_path / "rt"
    _run_json(out, "realtime")
    with _writer(out, "antenna-1", "realtime") as a1:
        for k in range(STEPS):
            a1.tx(k * T, "pose", k, 144)
    with _writer(out, "agent", "realtime") as ag:
        for k in range(STEPS):
            mw = 1.0 if k < 10 else (k - 10) / 1000
            ag.rx(k * T + mw, "antenna-1", "pose", k, k * T, True, "in range", 0.05)
            ages = [("antenna-1", 9.0), ("base", 9.0)] if k < 10 else [("antenna-1", 0.3),
                                                                         ("base", 0.6)]
            ag.used(k * T, k, ages, [], 1e6 if k < 10 else float(k), 10 <= k < 15)
    with _writer(out, "base", "realtime") as base:
        order = [k for k in range(STEPS) if k not in (12, 13, 15, 20, 21)]
        order[order.index(14):order.index(14)] = [13, 12, 13]
        for k in order:
            if k == 30:
                base.rx(k * T + 0.01, "antenna-1", "pose", k, k * T, False, "lost", None)
            elif k == 31:
                base.rx(k * T + 0.01, "antenna-1", "pose", k, k * T, False, "out of range",
                        None)
            else:
                base.rx(k * T + 0.01, "antenna-1", "pose", k, k * T, True, "in range", 0.05)
            if k == 16:
                for reason in ("stale seq 15 <= 16 from antenna-1",
                               "duplicate seq 16 from antenna-1"):
                    base.event(k * T + 0.02, "base", "malformed_message", f"from antenna-1: "
                               f"{reason}", src="antenna-1", reason=reason)
        for k in range(STEPS):
            base.used(k * T, k, [], [], 5.0, False)
        base.event(25.0, "base", "steps_skipped", "woke late", first_step=83, count=3)
    _resources(out, [
        [1000.0, 1.0, "agent", 7, 0.0, "", 50.0, 70.0],
        [1001.0, 3.0, "agent", 7, 0.5, 50.0, 50.0, 70.0],
        [1002.0, 5.0, "agent", 7, 1.5, 100.0, 50.0, 70.0],
        [1000.0, 3.0, "base", 8, 1.0, "", 40.0, 40.0],
        [1004.0, 5.0, "base", 8, 2.0, 25.0, 40.0, 41.0],
        [1000.0, 3.0, "launcher", 9, 0.0, "", 30.0, 30.0],
        [1004.0, 5.0, "launcher", 9, 4.0, 100.0, 30.0, 30.0],
    ])
    return out


def test_realtime_delays_are_max_of_middleware_and_modelled(realtime_run: Path) -> None:
    rep = timing_report(realtime_run, warmup=WARMUP)
    cls = rep.to_dict()["link_classes"]
    ag = cls["antenna<->agent"]
    # realized: 51 x 50 ms, then 51..99 ms; linear percentiles of those 100 values
    assert ag["delivered_count"] == 100
    assert ag["delay_p50_ms"] == pytest.approx(50.0)
    assert ag["delay_p95_ms"] == pytest.approx(94.05)
    assert ag["delay_p99_ms"] == pytest.approx(98.01)
    assert ag["delay_max_ms"] == pytest.approx(99.0)
    assert ag["modelled_delay_p50_ms"] == pytest.approx(50.0)
    assert ag["middleware_delay_p50_ms"] == pytest.approx(49.5)
    assert ag["middleware_delay_p99_ms"] == pytest.approx(98.01)
    assert ag["middleware_wall_p50_ms"] == pytest.approx(49.5 / 2.0)  # speed 2
    assert ag["late_count"] == 49
    assert ag["delivery_ratio"] == 1.0
    assert ag["age_p50_ms"] == pytest.approx(300.0)
    ba = cls["base<->antenna"]
    assert ba["delay_p99_ms"] == pytest.approx(50.0)
    assert ba["middleware_delay_p50_ms"] == pytest.approx(10.0)
    assert ba["late_count"] == 0


def test_realtime_counts_delivery_order_and_missing(realtime_run: Path) -> None:
    rep = timing_report(realtime_run, warmup=WARMUP)
    f = rep.figures()
    ba = rep.to_dict()["link_classes"]["base<->antenna"]
    # base: steps 10..109 = 100 poses sent; 95 delivered (not 15, 20, 21, 30, 31), the
    # second 13 is a duplicate and not delivered twice
    assert ba["delivered_count"] == 95
    assert ba["lost_count"] == 1
    assert ba["out_of_order_count"] == 2  # 12 after 13; 15 after 16 (filter)
    assert ba["duplicate_count"] == 2  # 13 again; 16 again (filter)
    assert ba["middleware_missing_count"] == 2  # 20, 21
    assert ba["middleware_missing_in_range_count"] == 2
    assert ba["sent_in_range_count"] == 95 + 1 + 2
    assert f["delivered_count"] == 195
    assert f["sent_in_range_count"] == 198
    assert f["delivery_ratio"] == pytest.approx(195 / 198)
    assert (f["late_count"], f["out_of_order_count"], f["duplicate_count"]) == (49, 2, 2)
    assert f["middleware_missing_count"] == 2
    assert f["warmup_s"] == WARMUP


def test_realtime_steps_deadlines_ages_and_processes(realtime_run: Path) -> None:
    f = timing_report(realtime_run, warmup=WARMUP).figures()
    assert f["step_us_p50_agent"] == pytest.approx(59.5)  # 10..109 us
    assert f["step_us_p50_base"] == pytest.approx(5.0)
    assert "step_us_p50_antenna" not in f  # antenna-1 ran no controller step here
    # 5 missed by the agent + 3 skipped by the base, of 100 + 100 steps + 3 skipped
    assert f["deadline_miss_count"] == 8
    assert f["deadline_miss_fraction"] == pytest.approx(8 / 203)
    # 100 ages of 300 ms and 100 of 600 ms
    assert f["age_p50_ms"] == pytest.approx(450.0)
    assert f["age_p99_ms"] == pytest.approx(600.0)
    # agent: 1 s of CPU in the wall second after the warm-up; base: 1 s in 4 s
    assert f["cpu_percent_mean"] == pytest.approx((100.0 + 25.0) / 2)
    assert f["cpu_percent_max"] == pytest.approx(100.0)
    assert f["rss_mb_max"] == pytest.approx(70.0)
    assert f["processes"] == 3


def test_the_warm_up_is_excluded_and_defaults_to_5_s(realtime_run: Path) -> None:
    rep = timing_report(realtime_run)
    assert rep.warmup_s == 5.0 == default_warmup(32.7)
    assert default_warmup(8.0) == 2.0  # at most a quarter of a short run
    f = rep.figures()
    assert f["delay_max_ms"] < 1000.0  # the 1 s pick-ups of steps 0..9
    everything = timing_report(realtime_run, warmup=0.0).figures()
    assert everything["delay_max_ms"] == pytest.approx(1000.0)
    # the 9 s old poses of steps 0..9 are listed but ignored by the controller (stale_after)
    assert everything["age_p99_ms"] == pytest.approx(600.0)
    assert everything["age_stale_fraction"] == pytest.approx(20 / 220)
    assert f["age_stale_fraction"] == 0.0


def test_json_has_flat_figures_and_null_for_no_data(realtime_run: Path, tmp_path: Path) -> None:
    (realtime_run / RESOURCES_CSV).unlink()
    rep = timing_report(realtime_run, warmup=WARMUP)
    path = rep.write_json(tmp_path / "t.json")
    data = json.loads(path.read_text())
    for key in ("delay_p50_ms", "delay_p95_ms", "delay_p99_ms", "modelled_delay_p50_ms",
                "modelled_delay_p99_ms", "middleware_delay_p50_ms", "middleware_delay_p99_ms",
                "delivery_ratio", "late_count", "out_of_order_count", "duplicate_count",
                "age_p50_ms", "age_p99_ms", "step_us_p50", "deadline_miss_fraction",
                "cpu_percent_mean", "rss_mb_max", "warmup_s", "middleware_missing_count"):
        assert key in data, key
    assert data["cpu_percent_mean"] is None and data["rss_mb_max"] is None
    assert math.isnan(rep.figures()["cpu_percent_mean"])
    text = rep.format()
    assert "antenna<->agent" in text and "base<->antenna" in text and "warm-up" in text
    png = rep.write_png(tmp_path / "t.png")
    assert png.stat().st_size > 1000


def _one_link(out: Path, clock: str, rx: list[tuple[float, float, float]]) -> None:
    """agent <- antenna-1 only: (t, t_send, delay) per pose."""
    _run_json(out, clock)
    with _writer(out, "antenna-1", clock) as a1:
        for k, (_, ts, _) in enumerate(rx):
            a1.tx(ts, "pose", k, 144)
    with _writer(out, "agent", clock) as ag:
        for k, (t, ts, d) in enumerate(rx):
            ag.rx(t, "antenna-1", "pose", k, ts, True, "in range", d)


def test_lockstep_releases_whole_steps_and_virtual_the_delay(tmp_path: Path) -> None:
    _one_link(tmp_path / "l", "lockstep", [(0.3, 0.3, 0.05), (0.6, 0.6, 0.35),
                                           (0.9, 0.9, 0.65)])
    f = timing_report(tmp_path / "l", warmup=0.0).figures()
    assert f["delay_p50_ms"] == pytest.approx(300.0)  # 0, 1 and 2 steps
    assert f["delay_max_ms"] == pytest.approx(600.0)
    assert f["middleware_delay_p99_ms"] == 0.0
    assert math.isnan(f["deadline_miss_fraction"])  # no deadlines in lockstep
    # virtual time: handled at a window key before it is due; it costs its delay exactly
    _one_link(tmp_path / "v", "virtual", [(0.3, 0.3, 0.4), (0.3, 0.3, 0.45), (0.6, 0.6, 0.5)])
    f = timing_report(tmp_path / "v", warmup=0.0).figures()
    assert f["delay_p50_ms"] == pytest.approx(450.0)
    assert f["delay_max_ms"] == pytest.approx(500.0)
    assert (f["middleware_delay_p99_ms"], f["late_count"]) == (0.0, 0)


def test_a_directory_without_node_logs_is_refused_naming_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(TimingInputError, match=str(tmp_path)):
        timing_report(tmp_path)
    (tmp_path / "nodes").mkdir()
    (tmp_path / "run.mcap").write_bytes(b"")  # as a centralized `sim` leaves it
    assert main(["timing", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path) in err and "nodes/*.mcap" in err
    assert main(["timing", str(tmp_path / "absent")]) == 2


def test_the_timing_command_prints_and_writes(realtime_run: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["timing", str(realtime_run), "--warmup", "2.95"]) == 0
    out = capsys.readouterr().out
    assert "antenna<->agent" in out and "CPU %" in out
    data = json.loads((realtime_run / "timing.json").read_text())
    assert data["late_count"] == 49 and data["warmup_s"] == 2.95
    assert (realtime_run / "timing.png").exists()
    alt = realtime_run / "alt.json"
    assert main(["timing", str(realtime_run), "--json", str(alt), "--no-plot"]) == 0
    assert json.loads(alt.read_text())["late_count"] == 49
    assert main(["timing", str(realtime_run), "--warmup", "-1"]) == 2


def test_virtual_in_process_run_realizes_exactly_the_modelled_delay(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`sim --clock virtual` writes timing.json and resources.csv: every realized delay is
    its modelled one, bit for bit, and the middleware has no share."""
    out = tmp_path / "v"
    main(["sim", "two-walls", "--clock", "virtual", "--tc", "0.05", "--jitter", "0.02",
          "--duration", "6", "--out", str(out), "--no-plots"])
    assert "timing (after a 1.5 s warm-up)" in capsys.readouterr().out
    data = json.loads((out / "timing.json").read_text())
    rep = timing_report(out)
    assert rep.rx.realized == rep.rx.modelled and len(rep.rx.realized) > 100
    assert 50.0 <= data["delay_p50_ms"] <= 70.0
    assert data["delay_p50_ms"] == data["modelled_delay_p50_ms"]
    assert data["middleware_delay_p50_ms"] == 0.0 == data["middleware_delay_p99_ms"]
    assert data["late_count"] == 0 and data["delivery_ratio"] == 1.0
    assert data["deadline_miss_fraction"] is None
    assert data["cpu_percent_mean"] > 0 and data["rss_mb_max"] > 0  # the one process
    assert data["processes"] == 1


@pytest.mark.slow  # starts the swarm: 9 node processes over Zenoh, in real time
def test_realtime_launch_with_50_ms_latency(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """The issue's measure: real time with T_c = 50 ms realizes p50 in [50, 55] ms, and the
    report names the middleware's share; every node process was sampled."""
    out = tmp_path / "rt"
    main(["launch", "two-walls", "--clock", "realtime", "--speed", "4", "--tc", "0.05",
          "--duration", "20", "--progress", "none", "--no-plots", "--out", str(out)])
    printed = capsys.readouterr().out
    assert "middleware p50" in printed
    data = json.loads((out / "timing.json").read_text())
    assert 50.0 <= data["delay_p50_ms"] <= 55.0, data
    assert data["modelled_delay_p50_ms"] == pytest.approx(50.0)
    assert data["middleware_delay_p50_ms"] > 0.0  # Zenoh and the loops cost something
    assert data["middleware_wall_p50_ms"] == pytest.approx(data["middleware_delay_p50_ms"] / 4)
    # the wall stamps split into Zenoh's delivery (to the callback) and the loop's pick-up
    assert 0.0 < data["arrival_wall_p50_ms"] <= data["transit_wall_p50_ms"]
    assert 0.0 <= data["pickup_wall_p50_ms"] <= data["transit_wall_p50_ms"]
    assert data["deadline_miss_fraction"] is not None
    assert data["cpu_percent_mean"] > 0 and data["rss_mb_max"] > 10
    nodes = {r["node"] for r in csv.DictReader((out / RESOURCES_CSV).open())}
    assert nodes == {"launcher", "zygote", "base", "agent",
                     *(f"antenna-{i}" for i in range(1, 8))}
    assert main(["timing", str(out), "--no-plot"]) == 0
