"""Loading a study file: its fields checked (study/spec.py), then every run planned as its
command would plan it (study/grid.py), so that a study never stops half-way on a run its
command refuses: all of it is refused, before any run starts, naming file and field."""

from __future__ import annotations

from pathlib import Path

from manet_mesh.scenario import load_scenario
from manet_mesh.study.grid import expand, plan_run
from manet_mesh.study.spec import Study, StudyError, read_study
from manet_mesh.swarm.options import OptionError


def load_study(path: str | Path) -> Study:
    """The checked study of a TOML file, every run of it planned."""
    study = read_study(path)
    refuse_unrunnable(study)
    return study


def refuse_unrunnable(study: Study) -> None:
    """Plan every run as its command would, so that a study never stops half-way on a run
    its command refuses (a kill of an unknown node, lockstep with loss, ...)."""
    scenarios = {ref: load_scenario(ref) for ref in study.scenarios}
    problems: list[tuple[str, str]] = []
    seen: set[str] = set()
    for run in expand(study):
        try:
            plan_run(run, scenarios[run.scenario])
        except (OptionError, ValueError) as exc:
            text = str(exc)
            if text not in seen:  # the same reason for many seeds: said once
                seen.add(text)
                where = ", ".join(f"{k}={v!r}" for k, v in run.cell) or "every run"
                problems.append((f"grid ({where})" if run.cell else "fixed", text))
    if problems:
        raise StudyError.from_problems(study.source, problems)
