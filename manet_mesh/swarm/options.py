"""Command-line options shared by `manet-mesh launch` and the node processes (light: no
Zenoh import, so `manet-mesh sim` stays quick to start)."""

from __future__ import annotations

import argparse


def add_run_options(p: argparse.ArgumentParser) -> None:
    """Clock and link-model options, shared by `manet-mesh launch` and the node processes."""
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--speed", type=float, default=1.0, help="realtime: sim s per wall s")
    p.add_argument("--tc", type=float, default=0.0, help="link latency T_c [s]")
    p.add_argument("--jitter", type=float, default=0.0, help="link jitter [s]")
    p.add_argument("--jitter-kind", choices=("constant", "uniform", "normal"),
                   default="uniform")
    p.add_argument("--loss", type=float, default=0.0, help="per-message drop probability")
    p.add_argument("--los", action="store_true", help="walls attenuate the radio range")
    p.add_argument("--duration", type=float, help="override the scenario duration [s]")
    p.add_argument("--chain", choices=("election", "supervisor"), default="election",
                   help="who owns the virtual chain: the distributed election (default), or "
                        "the paper's central supervisor at the base, for comparison")
