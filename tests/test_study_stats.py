"""The study's intervals and tables: the Wilson interval against its formula, the bootstrap
median interval seeded and sane, and the CSVs readable as they are."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from manet_mesh.study.grid import expand
from manet_mesh.study.load import load_study
from manet_mesh.study.stats import median_ci, min_n_for_median_ci, wilson
from manet_mesh.study.tables import cell_text, summary_rows, write_runs, write_summary


def wilson_formula(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


@given(st.integers(1, 200).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_is_the_score_interval(kn: tuple[int, int]) -> None:
    k, n = kn
    lo, hi = wilson(k, n)
    flo, fhi = wilson_formula(k, n)
    assert lo == pytest.approx(flo, abs=1e-9) and hi == pytest.approx(fhi, abs=1e-9)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


def test_wilson_edges() -> None:
    assert all(math.isnan(v) for v in wilson(0, 0))
    lo, hi = wilson(5, 5)
    assert hi == pytest.approx(1.0) and 0.5 < lo < 0.6  # never the zero-width [1, 1]
    with pytest.raises(ValueError, match="not in"):
        wilson(6, 5)


@given(st.lists(st.floats(-1e6, 1e6), min_size=6, max_size=40))
def test_median_interval_holds_the_median_and_is_repeatable(xs: list[float]) -> None:
    med, lo, hi = median_ci(xs)
    assert med == pytest.approx(sorted(xs)[len(xs) // 2] if len(xs) % 2
                                else (sorted(xs)[len(xs) // 2 - 1] + sorted(xs)[len(xs) // 2]) / 2)
    assert min(xs) <= lo <= hi <= max(xs)
    assert median_ci(xs) == (med, lo, hi)  # seeded: a summary is a function of its rows


def test_median_interval_degenerate_samples() -> None:
    assert all(math.isnan(v) for v in median_ci([]))
    med, lo, hi = median_ci([3.0, float("nan"), None])  # type: ignore[list-item]
    assert med == 3.0 and math.isnan(lo) and math.isnan(hi)
    assert median_ci([2.0] * 6) == (2.0, 2.0, 2.0)
    # below 6 values no interval can hold the median with 95 % (1 - 2 * 0.5**n < 0.95)
    assert min_n_for_median_ci() == 6 and min_n_for_median_ci(0.8) == 4
    for n in range(2, 6):
        med, lo, hi = median_ci([float(i) for i in range(n)])
        assert math.isfinite(med) and math.isnan(lo) and math.isnan(hi)


def test_cells() -> None:
    assert [cell_text(v) for v in (None, True, False, float("nan"), 0.1, (), ("a", "b"), 3)] \
        == ["", "true", "false", "", "0.1", "none", "a;b", "3"]


def _row(run_id: str, status: str, success: bool, goal: float | None, **kw: Any
         ) -> dict[str, Any]:
    return {"run_id": run_id, "status": status, "success": success, "goal_time_s": goal,
            "bridge_fraction": 1.0 if success else 0.9, "epochs": 3, "flagged": False,
            "wall_s": 1.5, **kw}


def test_tables_count_what_they_say(tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text('scenario = "two-walls"\nseeds = [1, 2, 3, 4]\n[fixed]\nclock = "realtime"\n'
                 '[grid]\ntc = [0.0, 0.2]\n')
    study = load_study(p)
    runs = expand(study)
    rows = {
        "tc-0_seed-1": _row("tc-0_seed-1", "ok", True, 120.0),
        "tc-0_seed-2": _row("tc-0_seed-2", "ok", True, 130.0),
        "tc-0_seed-3": _row("tc-0_seed-3", "failed", False, None),
        "tc-0_seed-4": _row("tc-0_seed-4", "ok", True, 500.0, flagged=True),
        "tc-0.2_seed-1": _row("tc-0.2_seed-1", "error", False, None),
        "tc-0.2_seed-2": {"run_id": "tc-0.2_seed-2", "status": "interrupted"},
    }
    assert write_runs(tmp_path / "runs.csv", study, runs, rows) == 5  # not the interrupted
    with (tmp_path / "runs.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert [r["run_id"] for r in table] == ["tc-0_seed-1", "tc-0_seed-2", "tc-0_seed-3",
                                            "tc-0_seed-4", "tc-0.2_seed-1"]
    assert table[0]["clock"] == "realtime" and table[0]["tc"] == "0.0"
    assert table[2]["goal_time_s"] == "" and table[2]["success"] == "false"
    summary = summary_rows(study, runs, rows)
    first = summary[0]
    assert (first["n"], first["successes"], first["n_flagged"]) == (3, 2, 1)  # flagged out
    assert first["success_rate"] == pytest.approx(2 / 3)
    assert (first["success_ci_low"], first["success_ci_high"]) == pytest.approx(wilson(2, 3))
    assert first["goal_time_s_median"] == 125.0 and first["goal_reached_n"] == 2
    second = summary[1]
    assert (second["n"], second["n_error"], second["finished"]) == (0, 1, 1)
    assert math.isnan(second["success_rate"])
    write_summary(tmp_path / "summary.csv", study, runs, rows)
    with (tmp_path / "summary.csv").open() as fh:
        back = list(csv.DictReader(fh))
    assert len(back) == 2 and back[1]["success_rate"] == ""
    md = (tmp_path / "summary.md").read_text().splitlines()
    lines = [line for line in md if line.startswith("| 0.")]
    assert len(lines) == 2
    assert "2/3 = 67%" in lines[0] and "125.0" in lines[0] and "(1 flagged)" in lines[0]
    assert "(1 errors)" in lines[1]


def test_goal_delay_is_against_the_same_seed_without_faults(tmp_path: Path) -> None:
    from manet_mesh.study.tables import run_rows

    p = tmp_path / "s.toml"
    p.write_text('scenario = "two-walls"\nseeds = [1, 2]\n[fixed]\nclock = "realtime"\n'
                 '[grid]\nkill = [[], ["antenna-4@30"]]\ntc = [0.0, 0.1]\n')
    study = load_study(p)
    runs = expand(study)
    goal = {("none", 1, 0.0): 120.0, ("none", 2, 0.0): 125.0, ("none", 1, 0.1): 130.0,
            ("antenna-4@30", 1, 0.0): 126.5, ("antenna-4@30", 2, 0.0): None,
            ("antenna-4@30", 1, 0.1): 131.0, ("antenna-4@30", 2, 0.1): 140.0}
    rows = {}
    for r in runs:
        key = (";".join(dict(r.cell)["kill"]) or "none", r.seed, dict(r.cell)["tc"])
        if key in goal:
            rows[r.run_id] = _row(r.run_id, "ok", goal[key] is not None, goal[key])
    delays = {(row["kill"], row["seed"], row["tc"]): row["goal_delay_s"]
              for row in run_rows(study, runs, rows)}
    assert delays[(("antenna-4@30",), 1, 0.0)] == pytest.approx(6.5)
    assert delays[(("antenna-4@30",), 1, 0.1)] == pytest.approx(1.0)  # same tc, same seed
    assert delays[(("antenna-4@30",), 2, 0.0)] is None  # the faulty run missed the goal
    assert delays[(("antenna-4@30",), 2, 0.1)] is None  # no fault-free run to compare with
    assert delays[((), 1, 0.0)] is None  # a fault-free run has no delay


@pytest.mark.parametrize(("rc", "ok", "status"), [
    (0, True, "ok"), (1, False, "failed"), (1, True, "error"), (2, None, "error"),
    (3, None, "error"), (None, None, "error"), (130, None, "interrupted")])
def test_a_row_says_how_the_run_ended(tmp_path: Path, rc: int | None, ok: bool | None,
                                      status: str) -> None:
    import json

    from manet_mesh.study.execute import collect_row

    p = tmp_path / "s.toml"
    p.write_text('scenario = "two-walls"\nmode = "sim"\nseeds = [1]\n')
    run = expand(load_study(p))[0]
    d = tmp_path / "run"
    d.mkdir()
    if ok is not None:
        outcomes = {"success": ok, "goal_time_s": 120.0 if ok else None,
                    "bridge_fraction": 1.0, "min_body_distance_m": 6.1, "epochs": 3}
        checks = [{"name": "bridge (eq. 13)", "passed": ok, "informational": False}]
        (d / "check.json").write_text(json.dumps({"ok": ok, "checks": checks,
                                                  "outcomes": outcomes}))
    row = collect_row(run, d, rc, 12.5, "timed out" if rc is None else "")
    assert row["status"] == status
    if status == "failed":
        assert "bridge (eq. 13)" in row["note"] and row["success"] is False
    if status == "ok":
        assert row["goal_time_s"] == 120.0 and row["note"] == ""
    if rc is None:
        assert "timed out" in row["note"]
