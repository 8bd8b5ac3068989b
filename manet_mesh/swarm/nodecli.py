"""Argument parsing shared by the node entry points in agents/ (parsing only, at the edge).

The run options come from the registry (manet_mesh.swarm.options), the same declarations as
`manet-mesh launch`, so the launcher's `node_argv` and this parser cannot drift apart.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path

from manet_mesh.scenario import load_scenario
from manet_mesh.swarm.options import add_flags, given, resolve
from manet_mesh.swarm.process import NodeConfig


def parser(role: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=f"manet-mesh {role} node process")
    if role == "antenna":
        p.add_argument("--name", required=True, help="antenna-<i>")
    p.add_argument("--scenario", required=True, help="built-in name or TOML path")
    p.add_argument("--run-id", required=True, help="key prefix chunk: manet/<run-id>/...")
    p.add_argument("--run-dir", required=True, type=Path, help="output directory of the run")
    p.add_argument("--listen", default="tcp/127.0.0.1:0", help="own Zenoh endpoint")
    p.add_argument("--connect", action="append", default=[], help="Zenoh endpoint to join")
    p.add_argument("--t0", type=float, default=0.0, help="realtime: wall time of sim t=0 [s]")
    p.add_argument("--await-start", action="store_true",
                   help="realtime: take t0 from the launcher's start announcement")
    p.add_argument("--parent-pid", type=int, help="exit when this process is gone")
    p.add_argument("--startup-timeout", type=float, default=60.0,
                   help="wait this long for every node to come alive [wall s]")
    p.add_argument("--start-number", type=int, default=0,
                   help="launcher: this is the node's k-th restart (real time; 0 = first start)")
    p.add_argument("--start-pos", type=_point, help="a restarted node's position: X,Y [m]")
    add_flags(p, "node")
    return p


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y (two numbers), got {text!r}") from None
    return x, y


def config_from_args(role: str, argv: Sequence[str] | None = None) -> NodeConfig:
    a = parser(role).parse_args(argv)
    name = {"base": "base", "agent": "agent"}.get(role) or a.name
    opts = resolve(given(a))
    sc = load_scenario(a.scenario)
    if opts.seed is not None:
        sc = sc.with_seed(opts.seed)
    names = [n.name for n in sc.nodes]
    if name not in names:
        raise SystemExit(f"--name {name!r}: not a node of {sc.name} ({', '.join(names)})")
    return NodeConfig(
        name=name, scenario=sc, run_id=a.run_id, run_dir=a.run_dir, listen=a.listen,
        connect=a.connect, options=opts, t0_wall=a.t0,
        parent_pid=a.parent_pid if a.parent_pid is not None else os.getppid(),
        startup_timeout=a.startup_timeout, restart=a.start_number, start_pos=a.start_pos,
        await_start=a.await_start)
