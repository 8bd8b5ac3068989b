"""The timing report as a table (`TimingReport.format`) and as timing.png.

matplotlib is imported inside the plot function with the Agg backend, as in plots.py.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from manet_mesh.analysis.timingdata import Process, Receipts, RunInfo


class TimingReport(Protocol):
    """What of manet_mesh.analysis.timing.TimingReport is shown here (that module imports
    this one, so this one does not import it)."""

    info: RunInfo
    warmup_s: float
    warmup_given: bool
    rx: Receipts
    procs: list[Process]

    def figures(self) -> dict[str, float | int]: ...
    def class_figures(self, cls: str | None) -> dict[str, float | int]: ...
    def delays(self, cls: str | None = None) -> dict[str, np.ndarray]: ...
    def link_classes(self) -> list[str]: ...
    def to_dict(self) -> dict[str, Any]: ...


def _c(x: float | int, spec: str = ".1f") -> str:
    if isinstance(x, float) and math.isnan(x):
        return "-"
    return format(x, spec) if isinstance(x, float) else str(x)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    line = "  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in
                     enumerate(zip(header, widths, strict=True)))
    out = [line, "-" * len(line)]
    for r in rows:
        out.append("  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in
                             enumerate(zip(r, widths, strict=True))))
    return out


def format_report(rep: TimingReport) -> str:
    info, f = rep.info, rep.figures()
    how = "given" if rep.warmup_given else "default: 5 s, at most a quarter of the run"
    lines = [
        f"timing of {info.run_dir}: clock {info.clock}"
        + (f" at speed {info.speed:g}" if info.clock == "realtime" else "")
        + f", {info.driver}; T_c {info.link.tc:g} s, jitter {info.link.jitter:g} s "
        f"({info.link.jitter_kind}), loss {info.link.loss:g}",
        f"warm-up excluded: poses sent, steps run and samples taken before "
        f"t = {rep.warmup_s:g} s ({how})", "",
        "one-way delay of delivered poses [sim ms] (realized = max(middleware, modelled) in "
        "real time; floor(modelled/T)*T in lockstep; modelled in virtual time)"]
    header = ["link class", "delivered", "ratio", "real p50", "p95", "p99", "model p50",
              "p99", "mw p50", "p99", "late", "ooo", "dup", "missing", "age p50", "p99"]
    rows = []
    for cls in [*rep.link_classes(), None]:
        g = rep.class_figures(cls)
        rows.append([cls or "all", _c(g["delivered_count"]), _c(g["delivery_ratio"], ".4f"),
                     _c(g["delay_p50_ms"]), _c(g["delay_p95_ms"]), _c(g["delay_p99_ms"]),
                     _c(g["modelled_delay_p50_ms"]), _c(g["modelled_delay_p99_ms"]),
                     _c(g["middleware_delay_p50_ms"]), _c(g["middleware_delay_p99_ms"]),
                     _c(g["late_count"]), _c(g["out_of_order_count"]),
                     _c(g["duplicate_count"]), _c(g["middleware_missing_count"]),
                     _c(g["age_p50_ms"]), _c(g["age_p99_ms"])])
    lines += _table(header, rows)
    lines += ["",
              f"middleware share in wall time: p50 {_c(f['middleware_wall_p50_ms'], '.2f')} ms, "
              f"p99 {_c(f['middleware_wall_p99_ms'], '.2f')} ms; tx -> rx wall stamps: p50 "
              f"{_c(f['transit_wall_p50_ms'], '.2f')} ms, p99 "
              f"{_c(f['transit_wall_p99_ms'], '.2f')} ms (to the callback p50 "
              f"{_c(f['arrival_wall_p50_ms'], '.2f')} / p99 "
              f"{_c(f['arrival_wall_p99_ms'], '.2f')}; the loop's pick-up p50 "
              f"{_c(f['pickup_wall_p50_ms'], '.2f')} / p99 "
              f"{_c(f['pickup_wall_p99_ms'], '.2f')})",
              f"sent in range {f['sent_in_range_count']} = delivered {f['delivered_count']} + "
              f"lost by the model {f['lost_count']} + never handed over "
              f"{f['middleware_missing_in_range_count']} (of {f['middleware_missing_count']} "
              "missing)", ""]
    roles = rep.to_dict()["roles"]
    miss = f["deadline_miss_fraction"]
    lines += _table(["role", "steps", "compute p50 [us]", "p99 [us]"],
                    [[r, str(v["steps"]), _c(v["step_us_p50"] or math.nan),
                      _c(v["step_us_p99"] or math.nan)] for r, v in roles.items()])
    lines.append("deadlines missed: " + ("n/a (no deadlines on this clock)" if math.isnan(miss)
                 else f"{f['deadline_miss_count']} = {miss:.2%} of steps"))
    lines.append("")
    if rep.procs:
        lines += _table(["process", "pid", "samples", "CPU %", "RSS max [MiB]"],
                        [[p.node, str(p.pid), str(p.samples), _c(p.cpu_percent),
                          _c(p.rss_mb_max)] for p in rep.procs])
        lines.append(f"CPU % per process: mean {_c(f['cpu_percent_mean'])}, max "
                     f"{_c(f['cpu_percent_max'])} (100 = one core; the launcher left out)")
    else:
        lines.append("CPU and RSS: no resources.csv in the run directory")
    return "\n".join(lines)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_timing(rep: TimingReport, path: Path) -> Path:
    """Delay histograms (realized, modelled, middleware) and realized against modelled."""
    plt = _pyplot()
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.5))
    real = np.asarray(rep.rx.realized) * 1e3
    model = np.asarray(rep.rx.modelled) * 1e3
    mw = np.asarray(rep.rx.middleware) * 1e3
    top = max([1.0, *(float(np.percentile(a, 99.9)) for a in (real, model, mw) if a.size)])
    bins = np.linspace(0.0, top * 1.05, 60)
    for a, label in ((real, "realized"), (model, "modelled"), (mw, "middleware share")):
        if a.size:
            ax1.hist(np.clip(a, 0, bins[-1]), bins=bins, histtype="step", label=label)
    ax1.set(xlabel="one-way delay [sim ms] (last bin: p99.9 and above)",
            ylabel="poses", yscale="log",
            title=f"delivered poses ({rep.info.clock}, after {rep.warmup_s:g} s)")
    if real.size:
        ax1.legend()
    classes = rep.link_classes()
    for cls in classes:
        d = rep.delays(cls)["realized"] * 1e3
        if d.size:
            ax2.hist(np.clip(d, 0, bins[-1]), bins=bins, histtype="step", label=cls)
    ax2.set(xlabel="realized delay [sim ms] (last bin: p99.9 and above)",
            ylabel="poses", yscale="log",
            title="realized delay by link class")
    if real.size:
        ax2.legend()
    if real.size:
        ax3.scatter(model, real, s=4, alpha=0.3)
    ax3.plot([0, top], [0, top], color="k", lw=0.8, label="realized = modelled")
    ax3.set(xlabel="modelled delay [sim ms]", ylabel="realized delay [sim ms]",
            title="realized against modelled", xlim=(0, top * 1.05), ylim=(0, top * 1.05))
    ax3.legend(loc="upper left")
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.12, top=0.92, wspace=0.25)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
