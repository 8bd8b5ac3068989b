"""`manet-mesh sweep`: success over seeds, and each seed's check (issue 12)."""

from __future__ import annotations

import json
from pathlib import Path

from manet_mesh.cli import EXIT_GUARANTEE_FAILED, EXIT_OK, STALL_CHECK, main


def test_a_sweep_logs_and_checks_every_seed(tmp_path: Path) -> None:
    code = main(["sweep", "two-walls", "--seeds", "2", "--first", "11", "--jobs", "1",
                 "--out", str(tmp_path)])
    report = json.loads((tmp_path / "sweep.json").read_text())
    assert [r["seed"] for r in report["runs"]] == [11, 12]
    for r in report["runs"]:
        check = json.loads((tmp_path / "runs" / f"seed-{r['seed']}" / "check.json").read_text())
        failed = [c["name"] for c in check["checks"]
                  if not c["passed"] and not c.get("informational")]
        assert r["checks_failed"] == failed and r["check_ok"] == (not failed)
        assert r["success"] == (r["route_done"] and r["bridge_every_step"])
    assert report["check_passed"] == sum(r["check_ok"] for r in report["runs"])
    assert report["stalled_with_spare_chain"] == sum(
        STALL_CHECK in r["checks_failed"] for r in report["runs"])
    assert code == (EXIT_OK if report["successes"] == 2 else EXIT_GUARANTEE_FAILED)


def test_a_sweep_without_logs_reports_the_same_success(tmp_path: Path) -> None:
    main(["sweep", "two-walls", "--seeds", "1", "--first", "11", "--jobs", "1",
          "--out", str(tmp_path / "a")])
    main(["sweep", "two-walls", "--seeds", "1", "--first", "11", "--jobs", "1", "--no-logs",
          "--out", str(tmp_path / "b")])
    a, b = (json.loads((tmp_path / d / "sweep.json").read_text())["runs"][0] for d in "ab")
    assert not (tmp_path / "b" / "runs").exists()
    assert (a["success"], a["route_done"], a["bridge_every_step"]) == (
        b["success"], b["route_done"], b["bridge_every_step"])
    assert a["goal_times"] == b["goal_times"]
