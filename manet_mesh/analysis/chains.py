"""Chain agreement, re-derived from every node's own log after a swarm run.

Each node process logs the chain it follows (`/nodes/<name>/chain`) whenever it changes. Two
safety rules of the election (docs/election.md, I3 and I4) are visible there without trusting
any process's bookkeeping, because the logs are written independently:

- per node, epochs strictly increase: a committed epoch never decreases, and re-receiving a
  commit (idempotent) writes nothing;
- across nodes, one epoch names one chain: the same order and agent link in every log.

The supervisor's chains obey the same two rules, so the check applies to either owner.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from manet_mesh.runlog.nodelog import read_node_log

Chain = tuple[tuple[str, ...], str | None]  # (order, agent link)
MAX_LISTED = 5  # violations quoted in a report; all are counted


@dataclass
class ChainAgreement:
    logs: int = 0  # node logs read
    records: int = 0  # chain records over all logs
    epochs: int = 0  # distinct epochs seen
    regressions: list[str] = field(default_factory=list)  # a node's epoch did not increase
    conflicts: list[str] = field(default_factory=list)  # one epoch, two chains
    unreadable: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.regressions and not self.conflicts


def chain_agreement(nodes_dir: Path, run_id: str | None = None) -> ChainAgreement:
    """Compare the chain records of every `*.mcap` node log in `nodes_dir`.

    Logs of another run (a different `run_id` in their metadata) are skipped, as merge skips
    them; a log that cannot be read is listed in `unreadable` and otherwise ignored.
    """
    out = ChainAgreement()
    first: dict[int, tuple[Chain, str]] = {}  # epoch -> (chain, first node that logged it)
    for path in sorted(nodes_dir.glob("*.mcap")):
        try:
            log = read_node_log(path, ["chain"])
        except ValueError as exc:
            out.unreadable.append(f"{path.name}: {exc}")
            continue
        if run_id is not None and log.metadata.get("run_id") not in (None, run_id):
            continue
        out.logs += 1
        last: int | None = None
        for rec in log.leaf("chain"):
            out.records += 1
            epoch = int(rec["epoch"])
            link = rec.get("agent_link")
            chain: Chain = (tuple(str(a) for a in rec["order"]),
                            None if link is None else str(link))
            if last is not None and epoch <= last:
                out.regressions.append(f"{log.name}: epoch {epoch} after {last} "
                                       f"at t={float(rec['t']):.2f} s")
            last = epoch
            seen = first.setdefault(epoch, (chain, log.name))
            if seen[0] != chain:
                out.conflicts.append(f"epoch {epoch}: {seen[1]} followed {_fmt(seen[0])}, "
                                     f"{log.name} {_fmt(chain)}")
    out.epochs = len(first)
    return out


def _fmt(chain: Chain) -> str:
    order, link = chain
    return ">".join(order) + f" (agent at {link})"
