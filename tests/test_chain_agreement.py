"""analysis/chains.py: the node logs' chains per epoch, checked after a run."""

from __future__ import annotations

from pathlib import Path

from manet_mesh.analysis.chains import chain_agreement
from manet_mesh.runlog.nodelog import NodeLogWriter

Record = tuple[float, int, list[str], str | None]  # t [s], epoch, order, agent link


def _log(nodes: Path, name: str, chains: list[Record], run_id: str = "r1") -> None:
    with NodeLogWriter(nodes / f"{name}.mcap", name=name, run_id=run_id, incarnation="0",
                       clock="realtime") as w:
        for t, epoch, order, link in chains:
            w.chain(t, epoch, order, link)


A: Record = (0.0, 1, ["antenna-1", "antenna-2"], "antenna-2")
B: Record = (1.0, 3, ["antenna-2", "antenna-1"], "antenna-1")


def test_nodes_that_follow_the_same_chains_agree(tmp_path: Path) -> None:
    _log(tmp_path, "base", [A, B])
    _log(tmp_path, "antenna-1", [A, B])
    _log(tmp_path, "agent", [B])  # missed epoch 1: fine, it followed the newer one
    got = chain_agreement(tmp_path, "r1")
    assert got.ok and (got.logs, got.records, got.epochs) == (3, 5, 2)


def test_one_epoch_with_two_chains_is_a_conflict(tmp_path: Path) -> None:
    _log(tmp_path, "base", [A, B])
    _log(tmp_path, "antenna-1", [A, (1.0, 3, ["antenna-2", "antenna-1"], "antenna-2")])
    got = chain_agreement(tmp_path)
    assert not got.ok and got.regressions == []
    assert len(got.conflicts) == 1 and "epoch 3" in got.conflicts[0]
    assert "antenna-1" in got.conflicts[0] and "base" in got.conflicts[0]


def test_an_epoch_going_back_in_one_log_is_a_regression(tmp_path: Path) -> None:
    _log(tmp_path, "base", [A, B])
    _log(tmp_path, "antenna-2", [B, A])
    got = chain_agreement(tmp_path)
    assert not got.ok and got.conflicts == []
    assert got.regressions == ["antenna-2: epoch 1 after 3 at t=0.00 s"]


def test_logs_of_another_run_and_unreadable_files_are_left_out(tmp_path: Path) -> None:
    _log(tmp_path, "base", [A, B])
    _log(tmp_path, "antenna-1", [B, A], run_id="old-run")  # would be a regression
    (tmp_path / "antenna-2.mcap").write_bytes(b"not an mcap file")
    got = chain_agreement(tmp_path, "r1")
    assert got.ok and got.logs == 1
    assert len(got.unreadable) == 1 and got.unreadable[0].startswith("antenna-2.mcap")
