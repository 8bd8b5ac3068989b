"""Post-processing never crashes on a log the swarm can write (issue 11, item 5).

Each case is a run log as a swarm can leave it: a base that committed an empty chain (the
crash of `zip(strict=True)` in the plots and chain_link_lengths), a chain naming nodes the
scenario does not have, a node that never reported, no agent state at all, one sample, no
chain, fault events without a start or a name, and files cut at any byte.  Every one goes
through read_run, check_run, summarise_run and both plots (post_process), and the JSON it
writes is strict JSON (no NaN).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from manet_mesh.analysis.check import check_run
from manet_mesh.analysis.series import (
    chain_holds_series,
    chain_link_lengths,
    named_link_lengths,
)
from manet_mesh.runlog import RunLogWriter, read_run
from manet_mesh.runner import post_process, summarise_run

T = 0.3  # [s]
NAMES = ["base", "antenna-1", "antenna-2", "antenna-3", "agent"]
KINDS = ["base", "antenna", "antenna", "antenna", "agent"]
FULL = ["antenna-1", "antenna-2", "antenna-3"]


def scenario(goals: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    return {
        "name": "robust", "seed": 3, "T": T,
        "nodes": [{"name": n, "kind": k, "r_max": 24.0, "d_max": 16.0, "d_min": 6.0,
                   "v_max": {"base": 0.0, "antenna": 1.5, "agent": 1.0}[k]}
                  for n, k in zip(NAMES, KINDS, strict=True)],
        "obstacles": [{"segment": [[0.0, 20.0], [60.0, 20.0]]}],
        "agent": {"kind": "robot",
                  "goals": goals if goals is not None else [
                      {"pos": [30.0, 5.0], "kind": "via"}, {"pos": [50.0, 0.0], "kind": "goal"}],
                  "clearance": 10.0, "goal_tolerance": 1.0},
    }


def write(out: Path, steps: int = 40, *, absent: tuple[str, ...] = (),
          chains: list[tuple[float, list[str], str | None]] | None = None,
          events: list[tuple[float, str, str, dict[str, Any]]] | None = None,
          goals: list[dict[str, Any]] | None = None) -> Path:
    chains = [(0.0, FULL, "antenna-3")] if chains is None else chains
    with RunLogWriter(out) as w:
        w.scenario(scenario(goals))
        for epoch, (t, order, link) in enumerate(chains):
            w.chain(t, epoch, order, link)
        for t, node, kind, fields in events or []:
            w.event(t, node, kind, "", **fields)
        for k in range(steps):
            for i, (name, kind) in enumerate(zip(NAMES, KINDS, strict=True)):
                if name in absent:
                    continue
                x = [0.0, 12.0, 24.0, 36.0, 44.0 + 0.2 * k][i]
                w.state(k * T, k, name, kind, (x, 0.0), (0.0, 0.0))
    return out


CASES: dict[str, Callable[[Path], Path]] = {
    "an empty chain committed mid-run": lambda d: write(d, chains=[
        (0.0, FULL, "antenna-3"), (3.0, [], None), (4.5, [], "base"), (6.0, ["antenna-1"], None)]),
    "a chain naming nodes not in the scenario": lambda d: write(d, chains=[
        (0.0, ["antenna-9", "antenna-1"], "antenna-9")]),
    "a node that never reported": lambda d: write(d, absent=("antenna-2",)),
    "no agent state at all": lambda d: write(d, absent=("agent",)),
    "no base state at all": lambda d: write(d, absent=("base",)),
    "one sample": lambda d: write(d, steps=1),
    "no chain": lambda d: write(d, chains=[]),
    "no goals": lambda d: write(d, goals=[]),
    "odd fault events": lambda d: write(d, events=[
        (1.0, "antenna-1", "fault_ended", {"fault": "--pause antenna-1@0+1", "signal": "SIGCONT"}),
        (2.0, "antenna-2", "fault_injected", {"fault": "", "signal": "SIGSTOP"}),
        (2.5, "agent", "fault_injected", {"fault": "--weird agent@2.5", "signal": "none"}),
        (3.0, "antenna-3", "node_lost", {"exit_status": -9}),
        (11.0, "antenna-3", "fault_injected",
         {"fault": "--kill antenna-3@11", "signal": "SIGKILL"}),
    ]),
}


def _strict_json(path: Path) -> Any:
    def no_nan(name: str) -> Any:
        raise AssertionError(f"{path.name}: {name} is not JSON")
    return json.loads(path.read_text(), parse_constant=no_nan)


# the crash cases of issue 11 run in the quick suite; the rest (about 2 s of plotting each)
# are marked slow
QUICK = {"an empty chain committed mid-run", "a node that never reported",
         "no agent state at all", "one sample", "odd fault events"}


@pytest.mark.parametrize("case", [c if c in QUICK else pytest.param(c, marks=pytest.mark.slow)
                                  for c in sorted(CASES)])
def test_post_processing_survives(case: str, tmp_path: Path) -> None:
    out = CASES[case](tmp_path / "run")
    summary = post_process(out)
    assert _strict_json(out / "summary.json") == json.loads(json.dumps(summary))
    check = _strict_json(out / "check.json")
    assert "recovery" in check and "outcomes" in check
    for png in ("snapshots.png", "timeseries.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"


def test_empty_chains_give_no_links_not_an_error(tmp_path: Path) -> None:
    run = read_run(CASES["an empty chain committed mid-run"](tmp_path / "run"))
    lengths, labels = chain_link_lengths(run)
    at = {t: int(np.argmin(np.abs(run.t - t))) for t in (1.0, 3.3, 4.8, 6.3)}
    assert np.isfinite(lengths[at[1.0]]).sum() == 4  # 3 antenna links and the agent link
    assert not np.isfinite(lengths[at[3.3]]).any()  # empty chain, no agent link
    assert np.isfinite(lengths[at[4.8], -1])  # the agent attached to the base
    assert np.isfinite(lengths[at[6.3], 0]) and not np.isfinite(lengths[at[6.3], 1:]).any()
    assert labels[-1] == "agent link"
    names = dict(named_link_lengths(run))
    assert set(names) == {"base - antenna-1", "antenna-1 - antenna-2", "antenna-2 - antenna-3",
                          "antenna-3 - agent", "base - agent"}
    holds = chain_holds_series(run)
    assert holds[at[1.0]] and not holds[at[3.3]] and not holds[at[6.3]]


@pytest.mark.parametrize("keep", [0.5, 0.99, *(pytest.param(k, marks=pytest.mark.slow)
                                               for k in (0.02, 0.3, 0.7, 0.9))])
def test_a_cut_file_is_post_processed_up_to_the_cut(keep: float, tmp_path: Path) -> None:
    whole = write(tmp_path / "whole", steps=200, events=[
        (15.0, "antenna-2", "fault_injected", {"fault": "--kill antenna-2@15",
                                               "signal": "SIGKILL"})])
    data = (whole / "run.mcap").read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "run.mcap").write_bytes(data[: int(len(data) * keep)])
    try:
        run = read_run(cut)
    except ValueError as exc:  # cut inside the header or before /scenario: said, not a crash
        assert keep < 0.1 and ("no /scenario" in str(exc) or "metadata" in str(exc)), exc
        return
    assert run.truncated
    if run.t.size == 0:  # cut before the first step: refused clearly, not a crash
        with pytest.raises(RuntimeError, match="no control step"):
            post_process(cut)
        return
    report = check_run(run)
    assert not report.get("log complete").passed
    assert summarise_run(run, report)["truncated_log"] is True
    post_process(cut)  # check, summary and both plots
    assert _strict_json(cut / "summary.json")["truncated_log"] is True
