"""Figures of a run: snapshots in the style of the paper's Figs. 4-5, and time series.

Both read only a RunData, so they work on truncated and recovered logs alike.  matplotlib is
imported inside the functions with the Agg backend: plotting must work on a headless machine
and importing this module must not cost pyplot's start-up time.  Layout is fixed, not
tight_layout: measuring the tick labels of six panels cost half the rendering time.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from manet_mesh.analysis.check import (
    antenna_columns,
    body_distances,
    chain_link_lengths,
    step_speeds,
    wall_distances,
    walls,
)
from manet_mesh.runlog.reader import RunData


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _legend(ax: Any, **kwargs: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kwargs)


def _limits(run: RunData) -> tuple[float, float, float, float]:
    """One square-ish view for all panels: every position, wall and goal, plus a margin."""
    xs = [run.pos[..., 0][np.isfinite(run.pos[..., 0])]]
    ys = [run.pos[..., 1][np.isfinite(run.pos[..., 1])]]
    segs = walls(run)
    xs += [segs[:, 0], segs[:, 2]]
    ys += [segs[:, 1], segs[:, 3]]
    goals = np.array([g["pos"] for g in run.scenario["agent"]["goals"]], dtype=np.float64)
    if goals.size:
        xs.append(goals[:, 0])
        ys.append(goals[:, 1])
    x, y = np.concatenate(xs), np.concatenate(ys)
    if x.size == 0:
        return -1.0, 1.0, -1.0, 1.0
    pad = 0.05 * max(float(np.ptp(x)), float(np.ptp(y)), 10.0)  # [m]
    return float(x.min()) - pad, float(x.max()) + pad, float(y.min()) - pad, float(y.max()) + pad


def _links_at(run: RunData, k: int) -> list[tuple[int, int]]:
    chain = run.chain_at(float(run.t[k]))
    if chain is None:
        return []
    order = [str(o) for o in chain["order"] if o in run.names]
    pairs = list(zip(["base", *order[:-1]], order, strict=True))
    link = chain.get("agent_link")
    if link is not None and link in run.names:
        pairs.append((str(link), "agent"))
    return [(run.index(a), run.index(b)) for a, b in pairs]


def plot_snapshots(run: RunData, out_png: Path, panels: int = 6) -> None:
    """`panels` snapshots evenly spread over the run (2 x 3 for the default six)."""
    if panels < 1:
        raise ValueError(f"plot_snapshots: panels must be >= 1, got {panels}")
    if run.pos.shape[0] == 0:
        raise ValueError(f"plot_snapshots: run {run.path} has no state samples")
    plt = _pyplot()
    x0, x1, y0, y1 = _limits(run)
    tall = (y1 - y0) / max(x1 - x0, 1e-9)  # scene aspect: a tall scene reads best in one row
    cols = panels if tall > 1.8 else min(3, panels)
    rows = math.ceil(panels / cols)
    panel_w = 4.0 if tall <= 1.8 else max(1.6, 6.0 / tall)  # [in]
    fig, axes = plt.subplots(rows, cols, figsize=(panel_w * cols + 0.6, 4.2 * rows + 0.4),
                             squeeze=False)
    picks = np.unique(np.linspace(0, run.pos.shape[0] - 1, panels).round().astype(int))
    segs = walls(run)
    goals = np.array([g["pos"] for g in run.scenario["agent"]["goals"]], dtype=np.float64)
    ant = antenna_columns(run)
    for ax in axes.flat[len(picks) :]:
        ax.set_visible(False)
    for ax, k in zip(axes.flat, picks, strict=False):
        p = run.pos[k]
        for x_a, y_a, x_b, y_b in segs:
            ax.plot([x_a, x_b], [y_a, y_b], color="black", linewidth=2.0)
        for a, b in _links_at(run, int(k)):
            ax.plot(p[[a, b], 0], p[[a, b], 1], color="0.45", linewidth=0.7, zorder=2)
        ax.plot(
            run.pos[: k + 1, -1, 0],
            run.pos[: k + 1, -1, 1],
            color="tab:blue",
            linewidth=0.6,
            alpha=0.5,
        )
        if goals.size:
            ax.plot(goals[:, 0], goals[:, 1], "x", color="black", markersize=8, mew=2)
        ax.plot(p[0, 0], p[0, 1], "*", color="black", markersize=14, zorder=4)
        ax.plot(p[ant, 0], p[ant, 1], "o", color="red", markersize=5, zorder=4)
        ax.plot(p[-1, 0], p[-1, 1], "o", color="blue", markersize=7, zorder=5)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"t = {run.t[k]:.1f} s")
        ax.tick_params(labelsize=7)
    fig.subplots_adjust(left=0.05, right=0.98, bottom=0.05, top=0.94, wspace=0.25, hspace=0.3)
    fig.savefig(out_png, dpi=100)
    plt.close(fig)


def plot_timeseries(run: RunData, out_png: Path) -> None:
    """Chain link lengths vs d_max/r_max, agent speed vs v_max, clearances vs thresholds."""
    if run.pos.shape[0] == 0:
        raise ValueError(f"plot_timeseries: run {run.path} has no state samples")
    plt = _pyplot()
    fig, (ax_l, ax_v, ax_c) = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    t = run.t
    ant = antenna_columns(run)

    lengths, labels = chain_link_lengths(run)
    for j, label in enumerate(labels):
        if np.isfinite(lengths[:, j]).any():
            ax_l.plot(t, lengths[:, j], linewidth=0.9, label=label)
    for value in np.unique(run.node_param("d_max")[ant]):
        ax_l.axhline(value, color="green", linestyle="--", linewidth=1.0)
    for value in np.unique(run.node_param("r_max")[ant]):
        ax_l.axhline(value, color="red", linestyle="--", linewidth=1.0)
    ax_l.set_ylabel("link length [m]")
    ax_l.set_title("chain links (dashed: d_max green, r_max red)")
    _legend(ax_l, fontsize=6, ncol=4, loc="upper left")

    speed, t0 = step_speeds(run)
    ax_v.plot(t0, speed[:, -1], linewidth=0.9, label="agent |dp|/T")
    ax_v.plot(
        t,
        np.hypot(run.vel[:, -1, 0], run.vel[:, -1, 1]),
        linewidth=0.7,
        linestyle=":",
        label="agent |v| commanded",
    )
    ax_v.axhline(run.node_param("v_max")[-1], color="red", linestyle="--", linewidth=1.0)
    ax_v.set_ylabel("speed [m/s]")
    _legend(ax_v, fontsize=7, loc="upper right")

    d_min = run.node_param("d_min")[ant]
    if len(ant):
        bodies = body_distances(run)[:, ant, :]
        nearest = np.where(np.isnan(bodies), np.inf, bodies).min(axis=(1, 2))
        ax_c.plot(
            t,
            np.where(np.isfinite(nearest), nearest, np.nan),
            linewidth=0.9,
            label="antenna-body min",
        )
        to_wall = wall_distances(run, ant)
        if np.isfinite(to_wall).any():
            ax_c.plot(
                t,
                np.where(np.isnan(to_wall), np.inf, to_wall).min(axis=1),
                linewidth=0.9,
                label="antenna-wall min",
            )
        for value in np.unique(d_min):
            ax_c.axhline(value, color="red", linestyle="--", linewidth=1.0)
    agent_wall = wall_distances(run, np.array([len(run.names) - 1], dtype=np.intp))[:, 0]
    if np.isfinite(agent_wall).any():
        ax_c.plot(t, agent_wall, linewidth=0.9, label="agent-wall")
        ax_c.axhline(
            float(run.scenario["agent"]["clearance"]), color="blue", linestyle="--", linewidth=1.0
        )
    ax_c.set_ylabel("distance [m]")
    ax_c.set_title("clearances (dashed: d_min red, agent clearance blue)")
    ax_c.set_xlabel("t [s]")
    _legend(ax_c, fontsize=7, loc="upper right")
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.06, top=0.96, hspace=0.25)
    fig.savefig(out_png, dpi=100)
    plt.close(fig)
