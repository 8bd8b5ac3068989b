"""A study's tables: runs.csv (one row per run) and summary.csv (one row per grid cell).

Both are plain CSV that `csv.DictReader` and `pandas.read_csv` load as they are: a header
row, one value per cell, an empty cell for "no value" (a goal not reached, a figure with no
data), `true`/`false` for booleans, full-precision floats, and a repeatable option (faults)
as its values joined by `;` (`none` when empty).  Option columns carry the registry's names.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from manet_mesh.study.grid import Run, iter_cells
from manet_mesh.study.spec import Study
from manet_mesh.study.stats import median_ci, wilson

OUTCOME_COLUMNS = (
    "status", "success", "goal_time_s", "bridge_fraction", "min_body_distance_m", "epochs",
    "slack_wait_s", "faults_injected", "detect_s", "detect_s_max", "recover_s",
    "recover_s_max", "rejoin_s",
    "bridge_down_s", "bridge_down_outside_s", "goal_delay_s",
    "delay_p50_ms", "delay_p95_ms", "delay_p99_ms", "modelled_delay_p50_ms",
    "middleware_delay_p50_ms", "middleware_delay_p99_ms", "delivery_ratio",
    "age_p50_ms", "age_p99_ms", "step_us_p50", "deadline_miss_fraction", "flagged",
    "cpu_percent_mean", "rss_mb_max", "wall_s", "exit_code", "note",
)
# numeric outcomes summarised per cell by their median and its bootstrap interval
SUMMARY_METRICS = (
    "goal_time_s", "bridge_fraction", "min_body_distance_m", "epochs", "slack_wait_s",
    "detect_s", "recover_s", "bridge_down_s", "goal_delay_s", "delay_p50_ms",
    "delay_p99_ms", "delivery_ratio", "age_p50_ms", "age_p99_ms", "step_us_p50",
    "deadline_miss_fraction", "cpu_percent_mean", "rss_mb_max", "wall_s",
)
COUNTED = ("ok", "failed")  # statuses whose runs are outcomes (error and flagged are not)


def cell_text(value: Any) -> str:
    """One CSV cell."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    if isinstance(value, tuple | list):
        return ";".join(str(v) for v in value) if value else "none"
    return str(value)


def _write(path: Path, header: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([cell_text(r.get(h)) for h in header])
    tmp.replace(path)  # a reader never sees half a table


def option_columns(study: Study) -> list[str]:
    return [*study.fixed, *study.grid]


FAULT_OPTIONS = ("kill", "pause", "restart", "partition", "degrade", "faults", "nemesis")


def _baseline_key(run: Run) -> tuple[Any, ...]:
    """What a run is apart from its faults: its scenario, seed and other options."""
    return (run.scenario, run.seed,
            tuple((k, v) for k, v in run.options if k not in FAULT_OPTIONS))


def _faulty(run: Run) -> bool:
    return any(v for k, v in run.options if k in FAULT_OPTIONS)


def goal_delays(runs: Sequence[Run], rows: Mapping[str, Mapping[str, Any]]
                ) -> dict[str, float]:
    """goal_delay_s per run with faults: its goal time minus that of the run of the same
    study with the same seed and options but no faults, when the study has it and both
    reached the goal [s]."""
    base: dict[tuple[Any, ...], float] = {}
    for r in runs:
        g = rows.get(r.run_id, {}).get("goal_time_s")
        if not _faulty(r) and isinstance(g, int | float) and _finite(g):
            base[_baseline_key(r)] = float(g)
    out = {}
    for r in runs:
        g = rows.get(r.run_id, {}).get("goal_time_s")
        b = base.get(_baseline_key(r))
        if _faulty(r) and isinstance(g, int | float) and _finite(g) and b is not None:
            out[r.run_id] = float(g) - b
    return out


def run_rows(study: Study, runs: Sequence[Run], rows: Mapping[str, Mapping[str, Any]]
             ) -> list[dict[str, Any]]:
    """The rows of runs.csv for the runs that have one, in expansion order."""
    delays = goal_delays(runs, rows)
    out = []
    for r in runs:
        row = rows.get(r.run_id)
        if row is None or row.get("status") == "interrupted":
            continue
        out.append({"run_id": r.run_id, "scenario": r.scenario, "mode": r.mode,
                    "seed": r.seed, **r.option_map, **row,
                    "goal_delay_s": delays.get(r.run_id)})
    return out


def write_runs(path: Path, study: Study, runs: Sequence[Run],
               rows: Mapping[str, Mapping[str, Any]]) -> int:
    """runs.csv; how many rows it holds."""
    table = run_rows(study, runs, rows)
    _write(path, ["run_id", "scenario", "mode", "seed", *option_columns(study),
                  *OUTCOME_COLUMNS], table)
    return len(table)


def summary_rows(study: Study, runs: Sequence[Run], rows: Mapping[str, Mapping[str, Any]]
                 ) -> list[dict[str, Any]]:
    """One row per grid cell that has at least one finished run."""
    delays = goal_delays(runs, rows)
    out = []
    for cell, cell_runs in iter_cells(list(runs)):
        done = [{**rows[r.run_id], "goal_delay_s": delays.get(r.run_id)} for r in cell_runs
                if r.run_id in rows and rows[r.run_id].get("status") != "interrupted"]
        if not done:
            continue
        counted = [x for x in done if x.get("status") in COUNTED and not x.get("flagged")]
        ok = sum(bool(x.get("success")) for x in counted)
        lo, hi = wilson(ok, len(counted))
        row: dict[str, Any] = {
            "scenario": study.scenario, "mode": study.mode, **dict(cell),
            "runs": len(cell_runs), "finished": len(done), "n": len(counted),
            "n_error": sum(x.get("status") == "error" for x in done),
            "n_flagged": sum(bool(x.get("flagged")) for x in done
                             if x.get("status") in COUNTED),
            "successes": ok, "success_rate": ok / len(counted) if counted else math.nan,
            "success_ci_low": lo, "success_ci_high": hi,
            "goal_reached_n": sum(_finite(x.get("goal_time_s")) for x in counted),
        }
        for m in SUMMARY_METRICS:
            med, m_lo, m_hi = median_ci([x[m] for x in counted if _finite(x.get(m))])
            row[f"{m}_median"], row[f"{m}_ci_low"], row[f"{m}_ci_high"] = med, m_lo, m_hi
        out.append(row)
    return out


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def summary_header(study: Study) -> list[str]:
    head = ["scenario", "mode", *study.grid, "runs", "finished", "n", "n_error", "n_flagged",
            "successes", "success_rate", "success_ci_low", "success_ci_high", "goal_reached_n"]
    for m in SUMMARY_METRICS:
        head += [f"{m}_median", f"{m}_ci_low", f"{m}_ci_high"]
    return head


def write_summary(path: Path, study: Study, runs: Sequence[Run],
                  rows: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    table = summary_rows(study, runs, rows)
    _write(path, summary_header(study), table)
    path.with_suffix(".md").write_text(summary_markdown(study, table))
    return table


def _interval(row: Mapping[str, Any], m: str, spec: str) -> str:
    med, lo, hi = row.get(f"{m}_median"), row.get(f"{m}_ci_low"), row.get(f"{m}_ci_high")
    if not _finite(med):
        return "-"
    text = format(med, spec)
    if _finite(lo) and _finite(hi):
        text += f" [{format(lo, spec)}, {format(hi, spec)}]"
    return text


def summary_markdown(study: Study, table: Sequence[Mapping[str, Any]]) -> str:
    """summary.md: the per-cell summary as a Markdown table a reader can paste (the same
    numbers as summary.csv, rounded for reading)."""
    faults = any(_finite(r.get("detect_s_median")) for r in table)
    head = [*study.axes, "n", "success [Wilson 95%]", "goal time, median [95%] (reached)",
            "chain epochs, median [95%]", "bridge held, median"]
    if faults:
        head += ["detect_s, median", "recover_s, median", "bridge down [s], median"]
    lines = [f"# {study.name}: {study.scenario}, mode {study.mode}",
             "", study.description, "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in table:
        rate = r["success_rate"]
        success = (f"{r['successes']}/{r['n']} = {rate:.0%} [{r['success_ci_low']:.0%}, "
                   f"{r['success_ci_high']:.0%}]" if r["n"] else "-")
        cells = [cell_text(r.get(k)) for k in study.axes] + [
            str(r["n"]) + (f" ({r['n_error']} errors)" if r["n_error"] else "")
            + (f" ({r['n_flagged']} flagged)" if r["n_flagged"] else ""),
            success, f"{_interval(r, 'goal_time_s', '.1f')} ({r['goal_reached_n']})",
            _interval(r, "epochs", ".0f"), _interval(r, "bridge_fraction", ".0%").split(" ")[0]]
        if faults:
            cells += [_interval(r, "detect_s", ".1f"), _interval(r, "recover_s", ".1f"),
                      _interval(r, "bridge_down_s", ".1f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
