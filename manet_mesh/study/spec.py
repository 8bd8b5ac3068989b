"""Study files: a scenario, a mode, repetitions, fixed run options and a grid of them.

```toml
scenario = "two-walls"        # built-in name, or a path (relative to this file, then cwd);
                              # or a list of them: the slowest axis of the grid
mode = "launch"               # "launch" (the swarm, default) or "sim" (one process)
seeds = [1, 2, 3]             # or seeds = { first = 1, count = 20 }
timeout_s = 1800              # optional: a run still going after this is ended [wall s]
[fixed]                       # any run option of the registry (manet_mesh.swarm.options)
clock = "lockstep"
[grid]                        # any run option as a list of values: the cross product is run
tc = [0.0, 0.1]
kill = [[], ["antenna-4@30"]] # a repeatable option: one list per grid value
```

Refused like scenarios, before anything runs: every unknown key (with a did-you-mean), every
bad value (checked by the option's own Spec), an option both fixed and varied, an empty grid
axis, a duplicate grid value, and every run that `plan_launch` (or the centralized sim) would
refuse, each named by file and field.  `seed` is not an option here: repetitions are `seeds`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from manet_mesh.scenario import ScenarioError, builtin_names, read_toml
from manet_mesh.swarm.options import Declared, OptionError, check_value, declared
from manet_mesh.tomlfields import unknown_key_message

Mode = Literal["launch", "sim"]
MODES: tuple[str, ...] = ("launch", "sim")
TOP_KEYS = ("scenario", "mode", "seeds", "fixed", "grid", "timeout_s", "description", "name")
NOT_STUDY_OPTIONS = {"seed": "repetitions are the study's `seeds`",
                     "progress": "a study shows one progress bar over its runs"}
DEFAULT_TIMEOUT_S = 3600.0  # per run [wall s]; a two-walls real-time run takes ~3 min


class StudyError(ScenarioError):
    """A study file that cannot be run: every problem, each a field and what was wrong."""


@dataclass(frozen=True)
class Study:
    """A validated study: what to run, before expansion into runs (study/grid.py)."""

    source: str  # the study file [path]
    name: str
    scenario: str  # a built-in name or an absolute path; several: their labels, joined
    mode: Mode
    seeds: tuple[int, ...]
    fixed: Mapping[str, Any]  # option name -> checked value
    grid: Mapping[str, tuple[Any, ...]]  # option name -> checked values, in file order
    timeout_s: float  # [wall s]
    description: str = ""
    scenarios: tuple[str, ...] = ()  # every scenario, as runs are given it (default: scenario)

    def __post_init__(self) -> None:
        if not self.scenarios:
            object.__setattr__(self, "scenarios", (self.scenario,))

    @property
    def varied(self) -> tuple[str, ...]:
        return tuple(self.axes)

    @property
    def axes(self) -> dict[str, tuple[Any, ...]]:
        """What varies between cells: the scenario (when there are several), then the grid."""
        if len(self.scenarios) == 1:
            return dict(self.grid)
        return {"scenario": tuple(scenario_label(s) for s in self.scenarios), **self.grid}

    def to_json(self) -> dict[str, Any]:
        def plain(v: Any) -> Any:
            return list(v) if isinstance(v, tuple) else v
        return {"source": self.source, "name": self.name,
                "scenario": self.scenario if len(self.scenarios) == 1 else list(self.scenarios),
                "mode": self.mode, "seeds": list(self.seeds), "timeout_s": self.timeout_s,
                "description": self.description,
                "fixed": {k: plain(v) for k, v in self.fixed.items()},
                "grid": {k: [plain(v) for v in vs] for k, vs in self.grid.items()}}


def scenario_label(ref: str) -> str:
    """How a study's cell names a scenario: a built-in name as is, a file by its stem."""
    return ref if ref in builtin_names() else Path(ref).stem


def _scenario_refs(value: Any, here: Path, problems: list[tuple[str, str]]
                   ) -> tuple[str, ...]:
    """The scenario, or the list of scenarios, each resolved (problems: each one named)."""
    if not isinstance(value, list):
        one = _scenario_ref(value, here, problems, "scenario")
        return () if one is None else (one,)
    if not value:
        problems.append(("scenario", "expected a scenario or a non-empty list of them, got []"))
    refs: list[str] = []
    for i, v in enumerate(value):
        ref = _scenario_ref(v, here, problems, f"scenario[{i}]")
        if ref is None:
            continue
        clash = [r for r in refs if scenario_label(r) == scenario_label(ref)]
        if clash:
            problems.append((f"scenario[{i}]", f"{v!r} is named {scenario_label(ref)!r} in the "
                                               f"study's tables, as {clash[0]!r} already is"))
            continue
        refs.append(ref)
    return tuple(refs)


def _scenario_ref(value: Any, here: Path, problems: list[tuple[str, str]],
                  field: str) -> str | None:
    if not isinstance(value, str) or not value:
        problems.append((field, f"expected a built-in name ({', '.join(builtin_names())}) "
                                f"or a path to a scenario TOML file, got {value!r}"))
        return None
    if value in builtin_names():
        return value
    for cand in (here / value, Path(value)):
        if cand.is_file():
            return str(cand.resolve())
    problems.append((field, f"no built-in scenario or file {value!r} (looked beside the "
                                 f"study file and in the working directory); built-in ones: "
                                 f"{', '.join(builtin_names())}"))
    return None


def _seeds(value: Any, problems: list[tuple[str, str]]) -> tuple[int, ...]:
    def ok_int(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and v >= 0
    if isinstance(value, list):
        if not value or not all(ok_int(v) for v in value):
            problems.append(("seeds", f"expected a non-empty list of integers >= 0, got "
                                      f"{value!r}"))
            return ()
        if len(set(value)) != len(value):
            problems.append(("seeds", f"a seed is listed twice: {value!r}"))
            return ()
        return tuple(value)
    if isinstance(value, dict):
        extra = sorted(set(value) - {"first", "count"})
        for k in extra:
            problems.append((f"seeds.{k}", unknown_key_message(k, ("first", "count"))))
        first: Any = value.get("first", 1)
        count: Any = value.get("count")
        good_first = ok_int(first)
        good_count = ok_int(count) and int(count) >= 1
        if not good_first:
            problems.append(("seeds.first", f"expected an integer >= 0, got {first!r}"))
        if not good_count:
            problems.append(("seeds.count", f"expected an integer >= 1, got {count!r}"))
        if extra or not good_first or not good_count:
            return ()
        return tuple(range(int(first), int(first) + int(count)))
    problems.append(("seeds", f"expected a list of integers or {{ first = .., count = .. }}, "
                              f"got {value!r}"))
    return ()


def _option(d: Declared, value: Any, where: str, problems: list[tuple[str, str]]) -> Any:
    if d.repeatable and isinstance(value, str):
        value = [value]  # one fault: a string is the list of it
    try:
        return check_value(d, value, "x.")
    except OptionError as exc:
        problems.append((where, str(exc).split(": ", 1)[1]))
        return None


def _options(table: Any, path: str, problems: list[tuple[str, str]], *,
             axis: bool) -> dict[str, Any]:
    if table is None:
        return {}
    if not isinstance(table, dict):
        problems.append((path, "expected a table of run options"))
        return {}
    by_name = {d.name: d for d in declared()}
    out: dict[str, Any] = {}
    for key, value in table.items():
        where = f"{path}.{key}"
        if key in NOT_STUDY_OPTIONS:
            problems.append((where, f"not a study option: {NOT_STUDY_OPTIONS[key]}"))
            continue
        d = by_name.get(key)
        if d is None:
            problems.append((where, unknown_key_message(key, set(by_name) - set(NOT_STUDY_OPTIONS),
                                                        noun="run option")))
            continue
        if not axis:
            v = _option(d, value, where, problems)
            if v is not None or d.optional:
                out[key] = v
            continue
        if not isinstance(value, list) or not value:
            problems.append((where, "expected a non-empty list of values (a grid axis); a "
                                    "single value belongs in [fixed]"))
            continue
        vals = [_option(d, v, f"{where}[{i}]", problems) for i, v in enumerate(value)]
        if any(v is None and not d.optional for v in vals):
            continue
        if len(set(vals)) != len(vals):
            problems.append((where, f"a value is listed twice: {value!r}"))
            continue
        out[key] = tuple(vals)
    return out


PATH_OPTIONS = ("faults",)  # options naming a file: relative to the study file, if there


def _beside(options: dict[str, Any], here: Path) -> dict[str, Any]:
    """A relative file name in a path option, found beside the study file, made absolute
    (each run's command runs in the study's working directory, not beside the file)."""
    def fix(v: Any) -> Any:
        if isinstance(v, str) and not Path(v).is_absolute() and (here / v).is_file():
            return str((here / v).resolve())
        return v
    out = dict(options)
    for k in PATH_OPTIONS:
        if k in out:
            v = out[k]
            out[k] = tuple(fix(x) for x in v) if isinstance(v, tuple) else fix(v)
    return out


def read_study(path: str | Path) -> Study:
    """The study of a TOML file, every field checked (study/load.py also plans its runs)."""
    p = Path(path)
    source = str(p)
    data = read_toml(p)  # a missing or broken file: ScenarioError naming it
    problems: list[tuple[str, str]] = []
    for key in sorted(set(data) - set(TOP_KEYS)):
        problems.append((key, unknown_key_message(key, TOP_KEYS, noun="key")))
    scenarios = _scenario_refs(data.get("scenario"), p.parent, problems)
    mode = data.get("mode", "launch")
    if mode not in MODES:
        problems.append(("mode", f"expected one of {', '.join(MODES)}, got {mode!r}"))
    seeds = _seeds(data["seeds"], problems) if "seeds" in data else ()
    if "seeds" not in data:
        problems.append(("seeds", "missing: the repetitions, e.g. seeds = [1, 2, 3] or "
                                  "seeds = { first = 1, count = 20 }"))
    timeout = data.get("timeout_s", DEFAULT_TIMEOUT_S)
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) \
            or not math.isfinite(timeout) or timeout <= 0:
        problems.append(("timeout_s", f"expected a number of wall seconds > 0, got {timeout!r}"))
    desc = data.get("description", "")
    if not isinstance(desc, str):
        problems.append(("description", f"expected a string, got {desc!r}"))
    name = data.get("name", p.stem)
    if not isinstance(name, str) or not name:
        problems.append(("name", f"expected a non-empty string, got {name!r}"))
    fixed = _beside(_options(data.get("fixed"), "fixed", problems, axis=False), p.parent)
    grid = _beside(_options(data.get("grid"), "grid", problems, axis=True), p.parent)
    for key in sorted(set(fixed) & set(grid)):
        problems.append((f"grid.{key}", "also set in [fixed]: an option is fixed or varied, "
                                        "not both"))
    if problems:
        raise StudyError.from_problems(source, problems)
    label = scenarios[0] if len(scenarios) == 1 else ", ".join(map(scenario_label, scenarios))
    return Study(source=source, name=str(name), scenario=label, mode=mode,
                 seeds=seeds, fixed=fixed, grid=grid, timeout_s=float(timeout),
                 description=str(desc), scenarios=scenarios)
