"""`--faults FILE.toml`: a schedule of faults in a file, validated like a scenario.

    [[faults]]
    kind = "partition"             # kill | pause | partition | degrade | restart
    groups = [["base", "antenna-1", "antenna-2"], ["*"]]
    at = 30.0                      # [sim s]
    duration = 10.0                # [sim s] (pause, partition, degrade)

    [[faults]]
    kind = "degrade"
    links = ["antenna-3-antenna-4", "agent"]   # "*", "A-B", "A>B" or a node name
    at = 60.0
    duration = 5.0
    tc = 0.3                       # any of tc [s], jitter [s], loss [0, 1)
    loss = 0.2

    [[faults]]
    kind = "kill"
    node = "antenna-4"
    at = 90.0

    [[faults]]
    kind = "restart"               # real time: respawn it (a running node is killed first)
    node = "antenna-4"
    at = 100.0

Every problem of the file is reported at once, each naming the entry and the field
(`faults[2].at`), as scenario files are (manet_mesh/scenario.py ScenarioError): unknown keys
(with a did-you-mean), a missing or wrong-typed field, a node not in the scenario, a time past
the run's end.  Overlaps between entries are refused by faults.validate, naming the entry.
The entries become the same Fault (and Restart) objects as the flags.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from manet_mesh.scenario import ScenarioError, read_toml
from manet_mesh.swarm.faults import (
    DEGRADE_KEYS,
    FAULT_KINDS,
    Fault,
    check_degrade,
    check_groups,
    resolve_link,
)
from manet_mesh.swarm.restart import Restart
from manet_mesh.tomlfields import UNUSABLE, Fields, Problem


def load_fault_file(path: str | Path, names: Sequence[str], duration: float) -> list[Fault]:
    """The file's faults for a run of this roster and length [s]; ScenarioError otherwise."""
    return load_schedule(path, names, duration)[0]


def load_schedule(path: str | Path, names: Sequence[str], duration: float
                  ) -> tuple[list[Fault], list[Restart]]:
    """The file's faults and restarts (which the launcher carries out, not the nodes)."""
    source = str(path)
    doc = read_toml(Path(path))
    problems: list[Problem] = []
    top = Fields(problems, doc, "")
    entries = top.table_list("faults")
    top.done()
    out: list[Fault] = []
    restarts: list[Restart] = []
    for i, fe in enumerate(entries or []):
        f = _entry(fe, names, duration, f"{source}: faults[{i}]")
        fe.done()
        if isinstance(f, Restart):
            restarts.append(f)
        elif f is not None:
            out.append(f)
    if entries is not None and not entries and not problems:
        problems.append(("faults", "no [[faults]] entry"))
    if problems:
        raise ScenarioError(source, problems[0][0], problems[0][1], problems=problems)
    return out, restarts


def _entry(fe: Fields, names: Sequence[str], duration: float, origin: str
           ) -> Fault | Restart | None:
    kind = fe.string("kind", choices=(*FAULT_KINDS, "restart"))
    at = fe.number("at", lo=0.0)
    if at is not None and at > duration:
        fe.problem("at", f"{at:g} s is after the run's end ({duration:g} s)")
        at = None
    if kind is None:
        for key in ("node", "groups", "links", "duration", *DEGRADE_KEYS):
            fe.raw(key, None)  # known keys: only the kind is reported
        return None
    dur = 0.0
    if kind == "restart":
        node = fe.string("node")
        if node is not None and node not in names:
            fe.problem("node", f"{node!r} is not a node of the scenario ({', '.join(names)})")
            node = None
        return Restart(node, at, origin=origin) if node is not None and at is not None \
            else None
    if kind != "kill":
        d = fe.number("duration", lo=0.0, strict_lo=True)
        if d is not None and at is not None and kind != "pause" and at + d > duration + 1e-9:
            fe.problem("duration", f"the fault heals at {at + d:g} s, after the run's end "
                       f"({duration:g} s)")
            d = None
        dur = d if d is not None else -1.0
    fault: Fault | None = None
    if kind in ("kill", "pause"):
        node = fe.string("node")
        if node is not None and node not in names:
            fe.problem("node", f"{node!r} is not a node of the scenario ({', '.join(names)})")
            node = None
        if node is not None and at is not None and dur >= 0:
            fault = Fault(kind, node, at, dur, origin=origin)  # type: ignore[arg-type]
    elif kind == "partition":
        groups = _groups(fe, names)
        if groups is not None and at is not None and dur > 0:
            fault = Fault("partition", "", at, dur, groups=groups, origin=origin)
    else:
        links = _links(fe, names)
        vals = {k: fe.number(k, None, lo=0.0) for k in DEGRADE_KEYS}
        if all(fe.raw(k, None) is UNUSABLE for k in DEGRADE_KEYS):
            fe.problem("tc", "a degrade needs at least one of tc, jitter, loss")
        if links is not None and at is not None and dur > 0 and all(
                v is not None or fe.raw(k, None) is UNUSABLE for k, v in vals.items()):
            fault = Fault("degrade", "", at, dur, links=links, tc=vals["tc"],
                          jitter=vals["jitter"], loss=vals["loss"], origin=origin)
            try:
                check_degrade(fault, origin)
            except ValueError as exc:
                fe.problem("loss", str(exc).split(": ")[-1])
                fault = None
    return fault


def _groups(fe: Fields, names: Sequence[str]) -> tuple[tuple[str, ...], ...] | None:
    v = fe.raw("groups")
    if v is UNUSABLE:
        return None
    if not isinstance(v, list) or not all(
            isinstance(g, list) and all(isinstance(n, str) for n in g) for g in v):
        fe.problem("groups", f'expected a list of lists of node names (["*"]: the others), '
                   f"got {v!r}")
        return None
    groups = tuple(tuple(g) for g in v)
    try:
        check_groups(groups, "groups")
    except ValueError as exc:
        fe.problem("groups", str(exc).split(": ", 1)[1])
        return None
    bad = [n for g in groups for n in g if n != "*" and n not in names]
    if bad:
        fe.problem("groups", f"{bad[0]!r} is not a node of the scenario ({', '.join(names)})")
        return None
    return groups


def _links(fe: Fields, names: Sequence[str]) -> tuple[str, ...] | None:
    v = fe.raw("links")
    if v is UNUSABLE:
        return None
    if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
        fe.problem("links", f'expected a list of links ("*", "A-B", "A>B" or a node name), '
                   f"got {v!r}")
        return None
    for x in v:
        try:
            resolve_link(x, names)
        except ValueError as exc:
            fe.problem("links", str(exc))
            return None
    return tuple(v)
