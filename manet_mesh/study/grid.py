"""A study's runs: the cross product of its grid, times its seeds, each with a stable id and the
exact command that runs it.

A run id is spelled from the values that make the run (grid values, then the seed), e.g.
`tc-0.1_loss-0_seed-3`, not from its position: so `--resume` after the grid or the seeds were
extended finds every finished run again, and a directory name tells what ran in it.
"""

from __future__ import annotations

import hashlib
import itertools
import re
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from manet_mesh.scenario import Scenario
from manet_mesh.study.spec import Study, scenario_label
from manet_mesh.swarm.options import OptionError, flags
from manet_mesh.swarm.plan import LaunchPlan, plan_launch

_UNSAFE = re.compile(r"[^A-Za-z0-9.,@+-]+")


@dataclass(frozen=True)
class Run:
    """One run of a study: the options its command is given, and which grid cell it is in."""

    run_id: str
    scenario: str  # built-in name or absolute path
    mode: str  # launch | sim
    seed: int
    cell: tuple[tuple[str, Any], ...]  # the grid values of this run, in grid order
    options: tuple[tuple[str, Any], ...]  # fixed, then grid options (not the seed)

    @property
    def option_map(self) -> dict[str, Any]:
        return dict(self.options)

    @property
    def clock(self) -> str:
        return str(self.option_map.get("clock", "lockstep" if self.mode == "launch" else "sim"))

    @property
    def realtime(self) -> bool:
        """Runs on the wall clock: it needs the cores to itself (study/runner.py)."""
        return self.mode == "launch" and self.clock == "realtime"

    def to_json(self) -> dict[str, Any]:
        def plain(v: Any) -> Any:
            return list(v) if isinstance(v, tuple) else v
        return {"run_id": self.run_id, "scenario": self.scenario, "mode": self.mode,
                "seed": self.seed, "cell": {k: plain(v) for k, v in self.cell},
                "options": {k: plain(v) for k, v in self.options}}


def value_label(value: Any) -> str:
    """A value as a run id spells it: 0.1 -> '0.1', 1.0 -> '1', () -> 'none', True -> 'on'."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        return f"{value:g}" if float(f"{value:g}") == value else repr(value)
    if isinstance(value, tuple):
        return ",".join(value_label(v) for v in value) if value else "none"
    return str(value)


MAX_ID = 120  # [characters] a longer run id is cut and told apart by a hash


def _slug(cell: tuple[tuple[str, Any], ...], seed: int) -> str:
    """The run id: readable, and a function of this run alone (so that extending the grid
    never renames a run already done): when spelling it lost something (a character a file
    name should not hold, or its length), a hash of the exact values tells it apart."""
    parts = [f"{k}-{value_label(v)}" for k, v in cell] + [f"seed-{seed}"]
    text = "_".join(parts)
    slug = _UNSAFE.sub("_", text)
    if slug != text or len(slug) > MAX_ID:
        digest = hashlib.sha1(repr((cell, seed)).encode()).hexdigest()[:8]
        slug = f"{slug[:MAX_ID - 9]}-{digest}"
    return slug


def expand(study: Study) -> list[Run]:
    """Every run: scenarios slowest (when several), grid cells in file order (the first axis
    slowest), seeds innermost.  The scenario is part of a cell, never a run option."""
    axes = list(study.grid.items())
    several = len(study.scenarios) > 1
    runs: list[Run] = []
    for ref in study.scenarios:
        head = (("scenario", scenario_label(ref)),) if several else ()
        for values in itertools.product(*(vs for _, vs in axes)):
            opts = tuple((name, v) for (name, _), v in zip(axes, values, strict=True))
            cell = head + opts
            options = tuple(study.fixed.items()) + opts
            for seed in study.seeds:
                runs.append(Run(_slug(cell, seed), ref, study.mode, seed, cell, options))
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):  # value_label is one to one on what a spec can hold
        raise AssertionError(f"run ids collide: {sorted(i for i in ids if ids.count(i) > 1)}")
    return runs


def option_flags(options: Mapping[str, Any]) -> list[str]:
    """The command-line flags that give a run these options (registry spelling)."""
    return flags(options)


def command(run: Run, out_dir: str) -> list[str]:
    """The command that runs `run` into `out_dir` (what --dry-run prints)."""
    argv = [sys.executable, "-m", "manet_mesh.cli", run.mode, run.scenario, "--out", out_dir,
            "--no-plots", "--progress", "none", "--seed", str(run.seed)]
    return argv + option_flags(run.option_map)


def plan_run(run: Run, scenario: Scenario) -> LaunchPlan | None:
    """Refuse a run exactly as its command would; the plan (None: the centralized sim)."""
    opts = {**run.option_map, "seed": run.seed}
    if run.mode == "sim":
        if "clock" not in opts:
            extra = sorted(set(opts) - {"seed"})
            if extra:
                raise OptionError(
                    f"{', '.join(extra)}: mode = \"sim\" without clock = \"virtual\" is the "
                    "centralized reference sim, which has no radio, clock or faults; set "
                    "clock = \"virtual\" in [fixed] to run the swarm's node runtime in one "
                    "process")
            return None
        if opts["clock"] != "virtual":
            raise OptionError(f"clock = {opts['clock']!r}: mode = \"sim\" runs in one process, "
                              "on the virtual clock only; use mode = \"launch\" for lockstep "
                              "or realtime")
    return plan_launch(scenario, opts)


def iter_cells(runs: list[Run]) -> Iterator[tuple[tuple[tuple[str, Any], ...], list[Run]]]:
    """The runs grouped by grid cell, cells in expansion order."""
    order: dict[tuple[tuple[str, Any], ...], list[Run]] = {}
    for r in runs:
        order.setdefault(r.cell, []).append(r)
    yield from order.items()
