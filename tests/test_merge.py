"""merge_run: node logs -> run log v1 that read_run and check_run accept, also from cut logs."""

from __future__ import annotations

import copy
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from manet_mesh.analysis.check import check_run
from manet_mesh.runlog import read_run
from manet_mesh.runlog.merge import merge_run
from manet_mesh.runlog.nodelog import NodeLogWriter, node_log_path, read_node_log

NAMES = ("base", "antenna-1", "agent")
KINDS = ("base", "antenna", "agent")
STEPS = 30
T = 0.3


def scenario() -> dict[str, Any]:
    def node(name: str, kind: str, v_max: float) -> dict[str, Any]:
        return {"name": name, "kind": kind, "r_max": 24.0, "d_max": 16.0, "d_min": 6.0,
                "v_max": v_max}

    return {
        "name": "trio", "seed": 3, "T": T,
        "nodes": [node(n, k, v) for n, k, v in zip(NAMES, KINDS, (0.0, 1.5, 1.0), strict=True)],
        "obstacles": [{"segment": [[-10.0, 30.0], [40.0, 30.0]]}],
        "agent": {"kind": "robot", "goals": [{"pos": [26.0, 0.0], "kind": "goal"}],
                  "clearance": 10.0, "goal_tolerance": 1.0},
    }


def trajectory() -> np.ndarray:
    """(STEPS, 3, 2): base still, antenna-1 drifting up slowly, agent driving to its goal."""
    k = np.arange(STEPS, dtype=np.float64)
    pos = np.zeros((STEPS, 3, 2))
    pos[:, 1] = np.stack([12.0 + 0.0 * k, 0.1 * k], axis=1)
    pos[:, 2, 0] = np.minimum(20.0 + 0.9 * T * k, 26.0)
    return pos


def write_node(out: Path, i: int, scene: dict[str, Any], *, steps: range = range(STEPS),
               run_id: str = "run-1", suffix: str = "", flush_each_step: bool = False) -> Path:
    pos = trajectory()
    vel = np.diff(pos, axis=0, append=pos[-1:]) / T
    name, kind = NAMES[i], KINDS[i]
    path = node_log_path(out, name, suffix)
    with NodeLogWriter(path, name=name, run_id=run_id, incarnation=suffix or "0",
                       clock="lockstep") as w:
        w.scenario(scene)
        if name in ("base", "agent") and steps.start == 0:
            w.chain(0.0, 0, ["antenna-1"], "antenna-1")
        for k in steps:
            t = k * T
            if k == 10 and name != "antenna-1":  # the agent logs a stale epoch: base wins
                w.chain(t, 1 if name == "base" else 7, ["antenna-1"], None)
            if k == 11 and name == "base":
                w.chain(t, 1, ["antenna-1"], None)  # repeated epoch: dropped
            w.rx(t, "x", "pose", k, t, True, "in range", 0.001)
            w.state(t, k, name, kind, (pos[k, i, 0], pos[k, i, 1]), (vel[k, i, 0], vel[k, i, 1]),
                    ["avoid", "keep-prev"])
            w.used(t, k, {"base": 0.0}, ["avoid"], 100.0, False)
            if k == 5 * (i + 1):
                w.event(t, name, "steps_skipped", f"{name} at step {k}", first_step=k, count=i)
            if k == 20:  # logged by all three: kept once
                w.event(t, "agent", "goal_reached", "goal 0", index=0, x=26.0, y=0.0)
            if flush_each_step:
                w.flush()
    return path


def write_trio(out: Path, **kw: Any) -> None:
    for i in range(3):
        write_node(out, i, scenario(), **kw)


def test_merge_of_three_node_logs_is_a_valid_run(tmp_path: Path) -> None:
    write_trio(tmp_path)
    report = merge_run(tmp_path, extra_events=[
        {"t": None, "node": "antenna-1", "kind": "node_lost", "detail": "exit status -9",
         "fields": {"exit_status": -9}}])
    assert report.nodes == NAMES and not report.missing and not report.truncated
    assert report.states == 3 * STEPS and report.steps == STEPS
    assert report.last_common_step == STEPS - 1 and report.last_step["agent"] == STEPS - 1
    assert "merged 3 node logs" in report.format()
    run = read_run(tmp_path)
    assert not run.truncated and run.names == NAMES and run.scenario == scenario()
    np.testing.assert_array_equal(run.steps, np.arange(STEPS))
    np.testing.assert_allclose(run.t, np.arange(STEPS) * T)
    np.testing.assert_array_equal(run.pos, trajectory())
    assert [(c["t"], c["epoch"]) for c in run.chains] == [(0.0, 0), (3.0, 1)]  # the base's
    assert [(e["t"], e["node"], e["kind"], e["fields"]) for e in run.events] == [
        (1.5, "base", "steps_skipped", {"first_step": 5, "count": 0}),
        (3.0, "antenna-1", "steps_skipped", {"first_step": 10, "count": 1}),
        (3.3, "base", "chain_epoch_not_rising",
         {"epoch": 1, "order": ["antenna-1"], "after_epoch": 1}),
        (4.5, "agent", "steps_skipped", {"first_step": 15, "count": 2}),
        (6.0, "agent", "goal_reached", {"index": 0, "x": 26.0, "y": 0.0}),
        (29 * T, "antenna-1", "node_lost", {"exit_status": -9})]
    assert run.topics["/scene"] == 10  # every round(1 / T) = 3 steps, as in `manet-mesh sim`
    assert run.metadata["run_id"] == "run-1" and run.metadata["scenario"] == "trio"
    assert not any("/rx" in topic or "/used" in topic for topic in run.topics)
    report_check = check_run(run)
    failed = [c.name for c in report_check.checks if not c.passed and not c.informational]
    # merge keeps one record of the base's repeated epoch 1 (and says so in an event); check
    # reads the node logs
    assert failed == ["chain epochs"], report_check.format()
    assert "base: epoch 1 after 1" in report_check.get("chain epochs").detail


@pytest.mark.parametrize(("extra", "error", "match"), [
    ({"t": 1.0, "node": "antenna-1", "kind": "node_lost", "detail": "exit status -9"},
     ValueError, r"extra event 0: event node_lost: required field 'exit_status' is missing"),
    ({"t": 1.0, "node": "antenna-1", "kind": "node_lost", "fields": {"exit_status": "-9"}},
     TypeError, r"extra event 0: event node_lost: field 'exit_status': must be int"),
    ({"t": 1.0, "node": "antenna-1", "kind": "node_gone"},
     ValueError, r"extra event 0: event kind 'node_gone' is not registered"),
])
def test_bad_extra_events_raise_naming_the_kind_and_field(
    tmp_path: Path, extra: dict[str, Any], error: type[Exception], match: str,
) -> None:
    write_trio(tmp_path)
    with pytest.raises(error, match=match):
        merge_run(tmp_path, extra_events=[extra])
    assert not (tmp_path / "run.mcap").exists()


def test_agent_chain_without_a_base_log(tmp_path: Path) -> None:
    write_node(tmp_path, 1, scenario())
    write_node(tmp_path, 2, scenario())
    report = merge_run(tmp_path, scene_every=1)
    assert report.missing == ("base",) and report.last_common_step is None
    run = read_run(tmp_path)
    assert [c["epoch"] for c in run.chains] == [0, 7] and run.topics["/scene"] == STEPS
    assert np.isnan(run.pos[:, 0]).all()


def test_truncated_node_log_merges_up_to_the_cut(tmp_path: Path) -> None:
    full_dir = tmp_path / "full"
    write_trio(full_dir, flush_each_step=True)
    cut_file = node_log_path(full_dir, "antenna-1")
    full = cut_file.read_bytes()
    kept_lengths = set()
    for cut in np.linspace(40, len(full) - 1, 13).astype(int):
        out = tmp_path / f"cut{cut}"
        shutil.copytree(full_dir, out)
        node_log_path(out, "antenna-1").write_bytes(full[:cut])
        report = merge_run(out)
        run = read_run(out)
        assert not run.truncated and run.pos.shape == (STEPS, 3, 2)
        col = run.pos[:, 1, 0]
        m = int(np.isfinite(col).sum())
        kept_lengths.add(m)
        np.testing.assert_array_equal(run.pos[:m, 1], trajectory()[:m, 1])  # a prefix
        assert np.isnan(run.pos[m:, 1]).all()
        np.testing.assert_array_equal(run.pos[:, [0, 2]], trajectory()[:, [0, 2]])
        if report.unreadable:  # cut inside the header: skipped, the others still merge
            assert report.missing == ("antenna-1",) and m == 0
            continue
        assert report.truncated == (node_log_path(out, "antenna-1"),)
        assert m == len(read_node_log(node_log_path(out, "antenna-1")).leaf("state"))
        assert report.last_common_step == (m - 1 if m else None)
        lost = [e for e in run.events if e["kind"] == "log_truncated"]
        assert len(lost) == 1 and lost[0]["node"] == "antenna-1"
        cut_log = read_node_log(node_log_path(out, "antenna-1"))
        assert lost[0]["fields"] == {"file": "antenna-1.mcap", "records": cut_log.messages}
    assert len(kept_lengths) > 5 and 0 in kept_lengths and STEPS in kept_lengths  # cut footer


def test_restarted_node_logs_are_merged(tmp_path: Path) -> None:
    write_node(tmp_path, 0, scenario())
    write_node(tmp_path, 2, scenario())
    write_node(tmp_path, 1, scenario(), steps=range(0, 12))
    write_node(tmp_path, 1, scenario(), steps=range(12, STEPS), suffix=".b")
    report = merge_run(tmp_path)
    assert report.states == 3 * STEPS and report.last_common_step == STEPS - 1
    np.testing.assert_array_equal(read_run(tmp_path).pos, trajectory())


def test_disagreeing_scenarios_raise_naming_the_nodes(tmp_path: Path) -> None:
    other = copy.deepcopy(scenario())
    other["seed"] = 4
    write_node(tmp_path, 0, scenario())
    write_node(tmp_path, 1, scenario())
    write_node(tmp_path, 2, other)
    pattern = r"disagree on /scenario: antenna-1 .*base .*seed 3.* vs agent .*seed 4"
    with pytest.raises(ValueError, match=pattern):
        merge_run(tmp_path)
    assert not (tmp_path / "run.mcap").exists()


def test_logs_of_other_runs_raise_or_are_skipped(tmp_path: Path) -> None:
    write_trio(tmp_path)
    write_node(tmp_path, 1, scenario(), run_id="old", suffix=".old")
    with pytest.raises(ValueError, match="node logs of different runs"):
        merge_run(tmp_path)
    report = merge_run(tmp_path, run_id="run-1")
    assert [p.name for p, _ in report.unreadable] == ["antenna-1.old.mcap"]
    assert report.states == 3 * STEPS


def test_missing_or_empty_nodes_dir_is_clear(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"no node logs directory .*nodes"):
        merge_run(tmp_path)
    (tmp_path / "nodes").mkdir()
    with pytest.raises(FileNotFoundError, match=r"no node logs \(\*\.mcap\)"):
        merge_run(tmp_path)
    (tmp_path / "nodes" / "base.mcap").write_bytes(b"")
    with pytest.raises(ValueError, match=r"no readable node log.*empty file"):
        merge_run(tmp_path)


def test_failed_merge_keeps_the_previous_run_file(tmp_path: Path) -> None:
    write_node(tmp_path, 0, scenario())
    with NodeLogWriter(tmp_path, name="antenna-1", run_id="run-1", incarnation=0,
                       clock="lockstep") as w:  # no /scenario, so the writer cannot tell
        w.state(0.0, 0, "antenna-1", "agent", (12.0, 0.0), (0.0, 0.0))
    (tmp_path / "run.mcap").write_bytes(b"previous")
    with pytest.raises(ValueError, match="kind 'agent', but antenna-1 is 'antenna'"):
        merge_run(tmp_path)
    assert (tmp_path / "run.mcap").read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nodes", "run.mcap"]
