"""Per-sample series re-derived from a run log's positions: the geometry that `check`, the
recovery metrics and the plots share (one definition of the bridge, of a distance, of a
chain link).

Every function takes a RunData and tolerates absent nodes (NaN positions), runs without
samples and chains with an empty `order` (a base that committed no antenna).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manet_mesh.geometry import as_segment_array, point_segment_distances
from manet_mesh.network.radio import line_cut, radio_graph
from manet_mesh.runlog.reader import RunData

FloatArray = NDArray[np.float64]


# -- series ----------------------------------------------------------------


def walls(run: RunData) -> FloatArray:
    """(M, 4) wall segments [m]."""
    segs = [(*o["segment"][0], *o["segment"][1]) for o in run.scenario["obstacles"]]
    return as_segment_array(segs)


def run_options(run: RunData) -> dict[str, Any]:
    """The run's options from `run.json` beside its log (launch and `sim --clock virtual`);
    `{"mode": "sim"}` for the one-process reference simulation, `{}` when unknown."""
    if run.path is not None:
        meta = run.path.parent / "run.json"
        try:
            data = json.loads(meta.read_text())
        except (OSError, ValueError):
            data = None
        if isinstance(data, dict) and isinstance(data.get("options"), dict):
            return dict(data["options"])
    return {"mode": "sim"} if run.metadata.get("mode") == "sim" else {}


def los_walls(run: RunData) -> tuple[FloatArray | None, float]:
    """(walls, los_factor) of a run whose radio was attenuated by walls (`--los`), else
    (None, 1.0): the centralized `sim` has no radio model, and walls cut nothing there."""
    opts = run_options(run)
    if not opts.get("los"):
        return None, 1.0
    return walls(run), float(opts.get("los_factor", 0.5))


def antenna_columns(run: RunData) -> NDArray[np.intp]:
    return np.array([i for i, k in enumerate(run.kinds) if k == "antenna"], dtype=np.intp)


def body_distances(run: RunData) -> FloatArray:
    """(S, N, N) distances between nodes [m]; NaN where either is absent, inf on the diagonal."""
    d = run.pos[:, :, None, :] - run.pos[:, None, :, :]
    dist = np.hypot(d[..., 0], d[..., 1])
    idx = np.arange(len(run.names))
    dist[:, idx, idx] = np.inf
    return np.asarray(dist)


def wall_distances(run: RunData, columns: NDArray[np.intp]) -> FloatArray:
    """(S, len(columns)) distance of each chosen node to its nearest wall [m] (inf: no walls)."""
    segs = walls(run)
    s, c = run.pos.shape[0], len(columns)
    if segs.shape[0] == 0 or s == 0 or c == 0:
        return np.full((s, c), np.inf)
    pts = run.pos[:, columns, :].reshape(-1, 2)
    d = point_segment_distances(pts, segs).min(axis=1)
    return np.asarray(d.reshape(s, c))


def step_speeds(run: RunData) -> tuple[FloatArray, FloatArray]:
    """(S-1, N) speeds |p[k+1]-p[k]| / (steps between * T) [m/s] and the start time of each."""
    period = float(run.scenario["T"])
    dt = np.diff(run.steps).astype(np.float64) * period  # [s]
    dp = np.diff(run.pos, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        speed = np.hypot(dp[..., 0], dp[..., 1]) / dt[:, None]
    return np.asarray(speed), run.t[:-1]


def reach_series(run: RunData, columns: NDArray[np.intp] | None = None) -> NDArray[np.bool_]:
    """(S, m, m) reachability over G restricted to `columns` (default: every node).

    G comes from radio_graph (each node's own r_max) per sample; reachability is a boolean
    transitive closure by repeated squaring over all samples at once, which equals
    radio.bridge_holds (tested) at a fraction of the cost of a graph search per sample.
    """
    cols = np.arange(run.pos.shape[1]) if columns is None else columns
    r_max = run.node_param("r_max")[cols]
    pos = run.pos[:, cols, :]
    s, n = pos.shape[0], pos.shape[1]
    segs, factor = los_walls(run)
    reach = np.zeros((s, n, n), dtype=bool)
    for k in range(s):  # absent (NaN) nodes get no edges
        reach[k] = radio_graph(pos[k], r_max, segs, factor)
    reach |= np.eye(n, dtype=bool)[None]
    hops = 1
    while hops < n - 1:  # after m squarings every walk of up to 2**m hops is covered
        r32 = reach.astype(np.float32)
        reach = np.matmul(r32, r32) > 0.0
        hops *= 2
    return np.asarray(reach)


def bridge_series(run: RunData) -> NDArray[np.bool_]:
    """(S,) eq. (13) at each sample: base and agent reach each other both ways over G."""
    reach = reach_series(run)
    return np.asarray(reach[:, 0, -1] & reach[:, -1, 0])


def antennas_reach_base(run: RunData) -> NDArray[np.bool_]:
    """(S,) every antenna and the base reach each other both ways without the agent.

    An antenna with no position at a sample (it stopped reporting: killed, or its log cut)
    is left out of that sample: the swarm can only be asked to keep the living connected.
    A sample without the base fails.
    """
    cols = np.arange(run.pos.shape[1] - 1)
    reach = reach_series(run, cols)
    heard = np.asarray(np.isfinite(run.pos[:, cols, :]).all(axis=2))  # (S, n+1)
    both = reach[:, 0, :] & reach[:, :, 0]
    return np.asarray((both | ~heard).all(axis=1) & heard[:, 0])


def silent_antennas(run: RunData) -> NDArray[np.int_]:
    """(S,) how many antennas have no position at each sample."""
    cols = np.arange(1, run.pos.shape[1] - 1)
    return np.asarray((~np.isfinite(run.pos[:, cols, :]).all(axis=2)).sum(axis=1))


def chain_links(chain: dict[str, Any] | None) -> list[tuple[str, str]]:
    """The links of one /chain record, as name pairs: base -> k_1 -> ... -> k_n, then the
    agent link -> agent.  An empty `order` has no antenna links (the agent link may still
    name the base or an antenna)."""
    if chain is None:
        return []
    order = [str(o) for o in chain.get("order") or []]
    pairs = list(zip(["base", *order], order, strict=False))  # n pairs for n antennas
    link = chain.get("agent_link")
    if link is not None:
        pairs.append((str(link), "agent"))
    return pairs


def chain_rows(run: RunData) -> list[tuple[dict[str, Any], NDArray[np.intp]]]:
    """Each /chain record with the sample rows it was in force at (latest at or before)."""
    if not run.chains or run.pos.shape[0] == 0:
        return []
    times = np.array([float(c["t"]) for c in run.chains])
    which = np.searchsorted(times, run.t + 1e-9, side="right") - 1
    return [(run.chains[int(ci)], np.nonzero(which == ci)[0])
            for ci in np.unique(which[which >= 0])]


def link_length(run: RunData, a: str, b: str, rows: NDArray[np.intp]) -> FloatArray | None:
    if a not in run.names or b not in run.names:
        return None
    d = run.pos[rows, run.index(a), :] - run.pos[rows, run.index(b), :]
    return np.asarray(np.hypot(d[:, 0], d[:, 1]))


def chain_link_lengths(run: RunData) -> tuple[FloatArray, list[str]]:
    """(S, n+1) lengths [m] of chain link j (base->k1, ..., k_{n-1}->k_n) and the agent link.

    Each sample uses the latest /chain at its time; NaN where no chain, no such link (a
    shorter or empty chain) or an end is absent.
    """
    n_ant = len(antenna_columns(run))
    labels = [f"k{j}->k{j + 1}" if j else "base->k1" for j in range(n_ant)] + ["agent link"]
    out = np.full((run.pos.shape[0], n_ant + 1), np.nan)
    for chain, rows in chain_rows(run):
        pairs = chain_links(chain)
        links = [p for p in pairs if p[1] != "agent"][:n_ant]
        agent = [p for p in pairs if p[1] == "agent"]
        for j, (a, b) in [*enumerate(links), *((n_ant, p) for p in agent)]:
            d = link_length(run, a, b, rows)
            if d is not None:
                out[rows, j] = d
    return out, labels


def named_link_lengths(run: RunData) -> list[tuple[str, FloatArray]]:
    """(label, (S,) length [m]) for every distinct link of any chain in force, labelled by
    its two ends (`base - antenna-7`, `antenna-3 - agent`), in order of first use; NaN at
    the samples where that link is not in the chain in force or an end is absent."""
    s = run.pos.shape[0]
    out: dict[str, FloatArray] = {}
    for chain, rows in chain_rows(run):
        for a, b in chain_links(chain):
            d = link_length(run, a, b, rows)
            if d is None:
                continue
            series = out.setdefault(f"{a} - {b}", np.full(s, np.nan))
            series[rows] = d
    return list(out.items())


def chain_holds_series(run: RunData) -> NDArray[np.bool_]:
    """(S,) the chain in force carries the bridge: every link from the base along `order` up
    to the agent link, then to the agent, is a two-way radio edge (each end within the
    other's r_max), both ends present.  False without a chain or an agent link."""
    s = run.pos.shape[0]
    out = np.zeros(s, dtype=bool)
    r_max = run.node_param("r_max") if s else np.zeros(0)
    segs, factor = los_walls(run)
    for chain, rows in chain_rows(run):
        link = chain.get("agent_link")
        order = [str(o) for o in chain.get("order") or []]
        if link is None or (str(link) not in order and str(link) != "base"):
            continue
        used = order[: order.index(str(link)) + 1] if str(link) in order else []
        path = [*zip(["base", *used], used, strict=False), (str(link), "agent")]
        ok = np.ones(rows.size, dtype=bool)
        for a, b in path:
            d = link_length(run, a, b, rows)
            if d is None:
                ok[:] = False
                break
            reach = min(r_max[run.index(a)], r_max[run.index(b)])
            ok &= np.isfinite(d) & (d <= reach)
            if segs is not None:  # a wall between the ends cuts the range (`--los`)
                ia, ib = run.index(a), run.index(b)
                near = ok & (d > reach * factor)
                for k in np.nonzero(near)[0]:
                    row = rows[k]
                    ok[k] = not line_cut(run.pos[row, ia], run.pos[row, ib], segs)
        out[rows] = ok
    return out
