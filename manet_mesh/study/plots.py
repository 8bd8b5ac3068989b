"""A study's figures, from its tables alone (so they can be redrawn from runs.csv):
- success.png: success rate against each varied option, with its Wilson 95% interval;
- goal_time.png: median goal time (runs that reached the goal) with its bootstrap interval;
- delay.png: realized against modelled one-way delay of delivered poses, per run.
One line per combination of the other varied options (pooled when there are more than
MAX_LINES of them), so no point hides which cell it is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from manet_mesh.study.grid import Run, value_label
from manet_mesh.study.spec import Study
from manet_mesh.study.stats import median_ci, wilson
from manet_mesh.study.tables import COUNTED

MAX_LINES = 6


def _counted(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in rows if r.get("status") in COUNTED and not r.get("flagged")]


def _axis(values: Sequence[Any]) -> tuple[list[float], list[str] | None]:
    """x positions of the option's values, and tick labels when they are not numbers."""
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return [float(v) for v in values], None
    return [float(i) for i in range(len(values))], [value_label(v) for v in values]


def _lines(study: Study, option: str, runs: Sequence[Run],
           rows: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[Any, list[Mapping[str, Any]]]]:
    """label of the other options' values -> option value -> rows of those runs."""
    others = [k for k in study.axes if k != option]
    combos = {tuple((k, dict(r.cell)[k]) for k in others) for r in runs}
    pooled = len(combos) > MAX_LINES
    out: dict[str, dict[Any, list[Mapping[str, Any]]]] = {}
    for r in runs:
        if r.run_id not in rows:
            continue
        cell = dict(r.cell)
        label = ("all (pooled over " + ", ".join(others) + ")" if pooled and others else
                 ", ".join(f"{k}={value_label(cell[k])}" for k in others) or "all runs")
        out.setdefault(label, {}).setdefault(cell.get(option), []).append(rows[r.run_id])
    return out


def plot_study(study: Study, runs: Sequence[Run], rows: Mapping[str, Mapping[str, Any]],
               out: Path) -> list[Path]:
    """Write the study's PNGs into `out`; the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        return []
    options = list(study.axes) or [""]
    fixed = ", ".join(f"{k}={value_label(v)}" for k, v in study.fixed.items())
    names = ", ".join(Path(s).stem for s in study.scenarios)
    title = f"{study.name}: {names}, mode {study.mode}" + (
        f" ({fixed})" if fixed else "") + f", seeds x{len(study.seeds)}"
    written = []
    for what, fname in (("success", "success.png"), ("goal", "goal_time.png")):
        fig, axes = plt.subplots(1, len(options), figsize=(5.5 * len(options), 4.2),
                                 squeeze=False)
        for ax, option in zip(axes[0], options, strict=True):
            values = list(study.axes.get(option, (None,)))
            xs, ticks = _axis(values)
            for label, by_value in _lines(study, option, runs, rows).items():
                ys, lo, hi = [], [], []
                for v in values:
                    counted = _counted(by_value.get(v, []))
                    if what == "success":
                        k, n = sum(bool(r.get("success")) for r in counted), len(counted)
                        a, b = wilson(k, n)
                        ys.append(k / n if n else math.nan)
                    else:
                        med, a, b = median_ci([r["goal_time_s"] for r in counted
                                               if r.get("goal_time_s") is not None])
                        ys.append(med)
                    lo.append(a)
                    hi.append(b)
                err = [[y - a if math.isfinite(a) else 0.0 for y, a in zip(ys, lo, strict=True)],
                       [b - y if math.isfinite(b) else 0.0 for y, b in zip(ys, hi, strict=True)]]
                ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3,
                            label=label)
            if ticks is not None:
                ax.set_xticks(xs, ticks, rotation=20, fontsize=8)
            ax.set_xlabel(_label(option))
            ax.set_ylabel("success rate (Wilson 95%)" if what == "success"
                          else "goal time, median (bootstrap 95%) [s]")
            if what == "success":
                ax.set_ylim(-0.05, 1.05)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        fig.savefig(out / fname, dpi=110)
        plt.close(fig)
        written.append(out / fname)
    timed = [r for r in rows.values() if _finite(r.get("delay_p50_ms"))
             and _finite(r.get("modelled_delay_p50_ms"))]
    if timed:
        fig, ax = plt.subplots(figsize=(5.5, 4.5))
        mx = [float(r["modelled_delay_p50_ms"]) for r in timed]
        ax.plot(mx, [float(r["delay_p50_ms"]) for r in timed], "o", label="realized p50")
        p99 = [(m, float(r["delay_p99_ms"])) for m, r in zip(mx, timed, strict=True)
               if _finite(r.get("delay_p99_ms"))]
        if p99:
            ax.plot(*zip(*p99, strict=True), "x", label="realized p99")
        top = max([*mx, *(y for _, y in p99), 1.0])
        ax.plot([0, top], [0, top], "k--", lw=1, label="realized = modelled")
        ax.set_xlabel("modelled one-way delay, p50 [ms]")
        ax.set_ylabel("realized one-way delay [ms]")
        ax.set_title(f"{title}\none point per run", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "delay.png", dpi=110)
        plt.close(fig)
        written.append(out / "delay.png")
    return written


def _label(option: str) -> str:
    """An axis label: the option's registry name and unit, e.g. 'tc [s]'."""
    from manet_mesh.swarm.options import declared

    if not option:
        return "all runs"
    unit = next((d.spec.unit for d in declared() if d.name == option), "")
    return f"{option} [{unit}]" if unit and unit != "1" else option


def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
