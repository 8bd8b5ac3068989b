"""Figures of a run: snapshots in the style of the paper's Figs. 4-5, and time series.

Both read only a RunData (and `run.json` beside it, for the title), so they work on
truncated and recovered logs alike, and on anything the swarm can write: empty chains,
nodes that never reported, a single sample.  matplotlib is imported inside the functions
with the Agg backend: plotting must work on a headless machine and importing this module
must not cost pyplot's start-up time.  Layout is fixed, not tight_layout: measuring the
tick labels of many panels cost half the rendering time.

What a reader sees (docs/recovery.md has a picture of each):
- a title with the scenario, its seed and how it ran (clock, chain owner, link options,
  faults), every axis with its unit, a legend for every mark;
- snapshots: walls, the chain's links, the agent's path so far, goals (orange X) and via
  points (gold diamond) numbered in route order, the base, every antenna with its number,
  the agent, and the last position of a node that stopped reporting (grey x);
- time series: each chain link by the names of its two ends, the bridge (eq. 13) and the
  antennas reporting, the agent's speed, and the clearances with the limits `check`
  applies (d_min and the clearance less its 0.5 m tolerance); every fault window shaded,
  with the grace period after it (recovery.py) lighter, each fault labelled at its start.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manet_mesh.analysis.check import TOLERANCE
from manet_mesh.analysis.recovery import FaultTimeline, broken_series, fault_timeline
from manet_mesh.analysis.series import (
    antenna_columns,
    body_distances,
    chain_links,
    named_link_lengths,
    run_options,
    step_speeds,
    wall_distances,
    walls,
)
from manet_mesh.runlog.reader import RunData

FAULT_COLOUR = "tab:orange"
GOAL_COLOUR = "darkorange"
VIA_COLOUR = "goldenrod"


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _short(name: str) -> str:
    """`antenna-4` -> `4` for labels on the map; other names as they are."""
    head, _, tail = name.rpartition("-")
    return tail if head == "antenna" and tail.isdigit() else name


def run_title(run: RunData, timeline: FaultTimeline | None = None) -> str:
    """`two-walls, seed 1: virtual clock, election, T_c 0.1 s, ...; faults: kill antenna-4
    @30 s` from /scenario and run.json (the one-process reference says so)."""
    sc = run.scenario
    head = f"{sc.get('name', '?')}, seed {sc.get('seed', '?')}, T = {float(sc['T']):g} s"
    opts = run_options(run)
    if opts.get("mode") == "sim":
        how = "manet-mesh sim: one process, central supervisor, ideal radio"
    elif opts:
        parts = [f"{opts.get('clock', '?')} clock", f"chain by {opts.get('chain', '?')}",
                 f"T_c {float(opts.get('tc') or 0.0):g} s"]
        if opts.get("jitter"):
            parts.append(f"jitter {float(opts['jitter']):g} s ({opts.get('jitter_kind', '')})")
        if opts.get("loss"):
            parts.append(f"loss {float(opts['loss']):g}")
        if opts.get("los"):
            parts.append(f"line of sight (x{float(opts.get('los_factor') or 0.5):g})")
        if opts.get("clock") == "realtime":
            parts.append(f"speed x{float(opts.get('speed') or 1.0):g}")
        how = ", ".join(parts)
    else:
        how = "run options unknown (no run.json beside the log)"
    faults = "" if timeline is None or not timeline.windows else (
        "\nfaults: " + _clip(timeline.labels(), 150))
    return f"{head}: {how}{faults}"


def _clip(text: str, n: int) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


def _limits(run: RunData) -> tuple[float, float, float, float]:
    """One square-ish view for all panels: every position, wall and goal, plus a margin."""
    xs = [run.pos[..., 0][np.isfinite(run.pos[..., 0])]]
    ys = [run.pos[..., 1][np.isfinite(run.pos[..., 1])]]
    segs = walls(run)
    xs += [segs[:, 0], segs[:, 2]]
    ys += [segs[:, 1], segs[:, 3]]
    goals = _goals(run)
    if goals.size:
        xs.append(goals[:, 0])
        ys.append(goals[:, 1])
    x, y = np.concatenate(xs), np.concatenate(ys)
    if x.size == 0:
        return -1.0, 1.0, -1.0, 1.0
    pad = 0.05 * max(float(np.ptp(x)), float(np.ptp(y)), 10.0)  # [m]
    return float(x.min()) - pad, float(x.max()) + pad, float(y.min()) - pad, float(y.max()) + pad


def _goals(run: RunData) -> NDArray[np.float64]:
    pts = [g["pos"] for g in run.scenario["agent"]["goals"]]
    return np.array(pts, dtype=np.float64).reshape(-1, 2)


def _links_at(run: RunData, k: int) -> list[tuple[int, int]]:
    pairs = chain_links(run.chain_at(float(run.t[k])))
    return [(run.index(a), run.index(b)) for a, b in pairs if a in run.names and b in run.names]


def _last_seen(run: RunData, k: int) -> list[tuple[int, NDArray[np.float64]]]:
    """Nodes absent at sample k that reported before it, with their last position."""
    out = []
    seen = np.isfinite(run.pos[: k + 1, :, 0])
    for i in range(len(run.names)):
        if not seen[k, i] and seen[:, i].any():
            last = int(np.nonzero(seen[:, i])[0][-1])
            out.append((i, run.pos[last, i]))
    return out


def _active(timeline: FaultTimeline, t: float) -> list[str]:
    return [w.label() for w in timeline.windows if w.start - 1e-9 <= t <= w.end + 1e-9]


def plot_snapshots(run: RunData, out_png: Path, panels: int = 6) -> None:
    """`panels` snapshots evenly spread over the run (2 x 3 for the default six, one row for
    a tall scene)."""
    if panels < 1:
        raise ValueError(f"plot_snapshots: panels must be >= 1, got {panels}")
    if run.pos.shape[0] == 0:
        raise ValueError(f"plot_snapshots: run {run.path} has no state samples")
    plt = _pyplot()
    from matplotlib.lines import Line2D

    timeline = fault_timeline(run)
    x0, x1, y0, y1 = _limits(run)
    tall = (y1 - y0) / max(x1 - x0, 1e-9)  # scene aspect: a tall scene reads best in one row
    cols = panels if tall > 1.8 else min(3, panels)
    rows = math.ceil(panels / cols)
    panel_w = 4.0 if tall <= 1.8 else max(2.0, 6.0 / tall)  # [in]
    fig_h = 4.2 * rows + 1.6  # [in]: a title above, a legend below
    fig, axes = plt.subplots(rows, cols, figsize=(max(panel_w * cols + 0.8, 9.0), fig_h),
                             squeeze=False)
    picks = np.unique(np.linspace(0, run.pos.shape[0] - 1, panels).round().astype(int))
    segs = walls(run)
    route = run.scenario["agent"]["goals"]
    ant = antenna_columns(run)
    agent = len(run.names) - 1
    for ax in axes.flat[len(picks) :]:
        ax.set_visible(False)
    for n, (ax, k) in enumerate(zip(axes.flat, picks, strict=False)):
        p = run.pos[k]
        for x_a, y_a, x_b, y_b in segs:
            ax.plot([x_a, x_b], [y_a, y_b], color="black", linewidth=2.0)
        for a, b in _links_at(run, int(k)):
            ax.plot(p[[a, b], 0], p[[a, b], 1], color="0.45", linewidth=0.8, zorder=2)
        ax.plot(run.pos[: k + 1, agent, 0], run.pos[: k + 1, agent, 1], color="tab:blue",
                linewidth=0.6, alpha=0.5)
        for g, goal in enumerate(route):
            gx, gy = goal["pos"]
            if goal["kind"] == "goal":
                ax.plot(gx, gy, "X", color=GOAL_COLOUR, markersize=9, mec="black", mew=0.5,
                        zorder=3)
            else:
                ax.plot(gx, gy, "D", color="none", mec=VIA_COLOUR, markersize=7, mew=1.5,
                        zorder=3)
            ax.annotate(str(g + 1), (gx, gy), xytext=(5, 4), textcoords="offset points",
                        fontsize=6, color="0.3")
        for i, last in _last_seen(run, int(k)):
            ax.plot(last[0], last[1], "x", color="0.5", markersize=6, mew=1.5, zorder=3)
            ax.annotate(_short(run.names[i]), (last[0], last[1]), xytext=(4, -8),
                        textcoords="offset points", fontsize=6, color="0.5")
        ax.plot(p[0, 0], p[0, 1], "*", color="black", markersize=14, zorder=4)
        ax.plot(p[ant, 0], p[ant, 1], "o", color="red", markersize=5, zorder=4)
        for i in ant:
            if np.isfinite(p[i]).all():
                ax.annotate(_short(run.names[i]), (p[i, 0], p[i, 1]), xytext=(4, 3),
                            textcoords="offset points", fontsize=6, color="darkred", zorder=6)
        ax.plot(p[agent, 0], p[agent, 1], "o", color="blue", markersize=7, zorder=5)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box")
        faults = _active(timeline, float(run.t[k]))
        title = f"t = {run.t[k]:.1f} s"
        if faults:
            title += "\n" + _clip("; ".join(faults), 40)
        ax.set_title(title, y=1.0, fontsize=9, color="darkred" if faults else "black")
        ax.tick_params(labelsize=7)
        if n % cols == 0:
            ax.set_ylabel("y [m]", fontsize=8)
        if n // cols == rows - 1 or n + cols >= len(picks):
            ax.set_xlabel("x [m]", fontsize=8)
    handles = [
        Line2D([], [], color="black", linewidth=2.0, label="wall"),
        Line2D([], [], marker="*", color="black", linestyle="", markersize=11, label="base"),
        Line2D([], [], marker="o", color="red", linestyle="", markersize=5,
               label="antenna (number i: antenna-i)"),
        Line2D([], [], marker="o", color="blue", linestyle="", markersize=7, label="agent"),
        Line2D([], [], color="tab:blue", linewidth=0.8, alpha=0.6, label="agent's path so far"),
        Line2D([], [], color="0.45", linewidth=0.8, label="virtual chain in force (links)"),
        Line2D([], [], marker="X", color=GOAL_COLOUR, mec="black", mew=0.5, linestyle="",
               markersize=8, label="goal (route order)"),
        Line2D([], [], marker="D", color="none", mec=VIA_COLOUR, mew=1.5, linestyle="",
               markersize=6, label="via point (route order)"),
        Line2D([], [], marker="x", color="0.5", mew=1.5, linestyle="", markersize=6,
               label="last position of a node no longer reporting"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=7, frameon=False)
    fig.suptitle(run_title(run, timeline), fontsize=9)
    bottom = 1.0 / fig_h  # [fraction]: room for the legend
    fig.subplots_adjust(left=0.06, right=0.98, bottom=bottom + 0.04, top=1 - 1.0 / fig_h,
                        wspace=0.3, hspace=0.35)
    fig.savefig(out_png, dpi=100)
    plt.close(fig)


def _shade(axes: list[Any], timeline: FaultTimeline, t_end: float) -> None:
    """Fault windows shaded on every panel, the grace after each lighter, a line at each
    start; the labels go on the first panel."""
    import matplotlib.transforms as mtransforms

    for w in timeline.windows:
        for ax in axes:
            if w.end > w.start:
                ax.axvspan(w.start, w.end, color=FAULT_COLOUR, alpha=0.18, linewidth=0)
            ax.axvspan(w.end, min(w.end + timeline.grace_s, max(t_end, w.end)),
                       color=FAULT_COLOUR, alpha=0.07, linewidth=0)
            ax.axvline(w.start, color=FAULT_COLOUR, linewidth=1.0)
    top = axes[0]
    trans = mtransforms.blended_transform_factory(top.transData, top.transAxes)
    for j, w in enumerate(timeline.windows[:12]):
        top.text(w.start, 1.01 + 0.065 * (j % 2), w.label(), transform=trans, fontsize=7,
                 color="saddlebrown", ha="left", va="bottom", clip_on=False)


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[first, last] index pairs of the True runs of mask."""
    out = []
    k, n = 0, mask.shape[0]
    while k < n:
        if mask[k]:
            j = k
            while j + 1 < n and mask[j + 1]:
                j += 1
            out.append((k, j))
            k = j + 1
        else:
            k += 1
    return out


def plot_timeseries(run: RunData, out_png: Path) -> None:
    """Chain links by name vs d_max/r_max, bridge and antennas reporting, agent speed vs
    v_max, clearances vs the check's limits; fault windows shaded."""
    if run.pos.shape[0] == 0:
        raise ValueError(f"plot_timeseries: run {run.path} has no state samples")
    plt = _pyplot()
    from matplotlib.patches import Patch

    timeline = fault_timeline(run)
    fig, (ax_l, ax_b, ax_v, ax_c) = plt.subplots(
        4, 1, figsize=(12, 11), sharex=True, gridspec_kw={"height_ratios": [3, 1.2, 1.6, 2.4]})
    t = run.t
    period = float(run.scenario["T"])
    t_end = float(t[-1])
    ant = antenna_columns(run)
    right = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=7)

    links = named_link_lengths(run)
    colours = plt.get_cmap("tab20")
    for j, (label, series) in enumerate(links):
        if np.isfinite(series).any():
            ax_l.plot(t, series, linewidth=0.9, color=colours(j % 20), label=label)
    for value in np.unique(run.node_param("d_max")[ant]):
        ax_l.axhline(value, color="green", linestyle="--", linewidth=1.0,
                     label=f"d_max = {value:g} m (comfort radius, eq. 10)")
    for value in np.unique(run.node_param("r_max")[ant]):
        ax_l.axhline(value, color="red", linestyle="--", linewidth=1.0,
                     label=f"r_max = {value:g} m (radio range)")
    ax_l.set_ylabel("link length [m]")
    ax_l.set_title("chain links in force, by the names of their two ends", y=1.0, fontsize=9,
                   loc="left", pad=30 if timeline.windows else 6)
    handles, labels = ax_l.get_legend_handles_labels()
    if handles:
        ax_l.legend(handles, labels, ncol=1 if len(handles) <= 22 else 2,
                    **{**right, "fontsize": 6})

    broken = broken_series(run)
    for a, b in _runs(broken):
        ax_b.axvspan(t[a], t[b] + period, color="red", alpha=0.5, linewidth=0)
    reporting = np.isfinite(run.pos[:, ant, 0]).sum(axis=1) if len(ant) else np.zeros(t.size)
    ax_b.step(t, reporting, where="post", color="black", linewidth=1.0,
              label="antennas reporting")
    epochs = [float(c["t"]) for c in run.chains]
    ax_b.plot(epochs, np.full(len(epochs), len(ant) + 0.6), "|", color="tab:purple",
              markersize=7, label="chain committed (/chain)")
    for kind, marker, colour, text in (("node_lost", "v", "black", "node lost (exit)"),
                                       ("disconnected", "x", "red",
                                        "disconnected (logged by the base)")):
        times = [float(e["t"]) for e in run.events if e.get("kind") == kind]
        if times:
            ax_b.plot(times, np.full(len(times), 0.4), marker, color=colour, linestyle="",
                      label=text)
    ax_b.set_ylim(0, len(ant) + 1.2)
    ax_b.set_ylabel("antennas [1]")
    ax_b.set_title("bridge (eq. 13) and the swarm: red where the bridge is broken", y=1.0,
                   fontsize=9, loc="left")
    h, _ = ax_b.get_legend_handles_labels()
    h.append(Patch(color="red", alpha=0.5, label="bridge broken" if broken.any()
                   else "bridge broken (never in this run)"))
    ax_b.legend(handles=h, **right)

    speed, t0 = step_speeds(run)
    agent = len(run.names) - 1
    ax_v.plot(t0, speed[:, agent], linewidth=0.9, label="agent |dp|/T")
    ax_v.plot(t, np.hypot(run.vel[:, agent, 0], run.vel[:, agent, 1]), linewidth=0.7,
              linestyle=":", label="agent |v| commanded")
    v_max = float(run.node_param("v_max")[agent])
    ax_v.axhline(v_max, color="red", linestyle="--", linewidth=1.0,
                 label=f"v_max = {v_max:g} m/s")
    goal_times = [float(e["t"]) for e in run.events if e.get("kind") == "goal_reached"]
    for g, gt in enumerate(goal_times):
        ax_v.axvline(gt, color=GOAL_COLOUR, linestyle=":", linewidth=1.2,
                     label="goal reached" if g == 0 else None)
    ax_v.set_ylabel("speed [m/s]")
    ax_v.set_title("the agent's speed", y=1.0, fontsize=9, loc="left")
    ax_v.legend(**right)

    d_min = run.node_param("d_min")[ant]
    if len(ant):
        bodies = body_distances(run)[:, ant, :]
        nearest = np.where(np.isnan(bodies), np.inf, bodies).min(axis=(1, 2))
        ax_c.plot(t, np.where(np.isfinite(nearest), nearest, np.nan), linewidth=0.9,
                  label="antenna to nearest body")
        to_wall = wall_distances(run, ant)
        if np.isfinite(to_wall).any():
            wall_min = np.where(np.isnan(to_wall), np.inf, to_wall).min(axis=1)
            ax_c.plot(t, np.where(np.isfinite(wall_min), wall_min, np.nan), linewidth=0.9,
                      label="antenna to nearest wall")
        for value in np.unique(d_min):
            ax_c.axhline(value, color="red", linestyle="--", linewidth=1.0,
                         label=f"d_min = {value:g} m")
            ax_c.axhline(value - TOLERANCE, color="red", linestyle=":", linewidth=1.0,
                         label=f"check's limit: d_min - {TOLERANCE:g} m (tolerance)")
    agent_wall = wall_distances(run, np.array([agent], dtype=np.intp))[:, 0]
    if np.isfinite(agent_wall).any():
        clearance = float(run.scenario["agent"]["clearance"])
        ax_c.plot(t, np.where(np.isfinite(agent_wall), agent_wall, np.nan), linewidth=0.9,
                  label="agent to nearest wall")
        ax_c.axhline(clearance, color="blue", linestyle="--", linewidth=1.0,
                     label=f"agent clearance = {clearance:g} m")
        ax_c.axhline(clearance - TOLERANCE, color="blue", linestyle=":", linewidth=1.0,
                     label=f"check's limit: clearance - {TOLERANCE:g} m")
    ax_c.set_ylabel("distance [m]")
    ax_c.set_title("clearances", y=1.0, fontsize=9, loc="left")
    ax_c.set_xlabel("sim time t [s]")
    h, _ = ax_c.get_legend_handles_labels()
    if timeline.windows:
        h += [Patch(color=FAULT_COLOUR, alpha=0.35, label="fault window"),
              Patch(color=FAULT_COLOUR, alpha=0.12,
                    label=f"grace after it ({timeline.grace_s:.1f} s); check judges "
                          "only outside both")]
    if h:
        ax_c.legend(handles=h, **right)
    axes = [ax_l, ax_b, ax_v, ax_c]
    _shade(axes, timeline, t_end)
    for ax in axes:
        ax.set_xlim(float(t[0]), max(t_end, float(t[0]) + period))
    fig.suptitle(run_title(run, timeline), fontsize=10)
    fig.subplots_adjust(left=0.07, right=0.70, bottom=0.05,
                        top=0.875 if timeline.windows else 0.93, hspace=0.32)
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
