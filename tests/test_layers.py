"""The package's layering, checked on the source with `ast` (no module is imported).

The import graph has an edge for every `import manet_mesh.x.y`, every `from manet_mesh.x
import y` (to manet_mesh.x.y when that is a module, else to the package manet_mesh.x, i.e. its
__init__), every relative import and every `importlib.import_module("...")` with a literal
name, wherever the statement is: at the top, inside a function, or under `if TYPE_CHECKING:`
(a cycle hidden from the interpreter is still a cycle of the design).

Rules:
(a) no import cycle anywhere in manet_mesh (or agents);
(b) the pure core (geometry, control, network, election, wire, scenario, node, events,
    initial, supervisor, sim) reaches neither zenoh, mcap nor the node runtime
    manet_mesh.swarm, directly or through other manet_mesh modules; importing a.b.c also
    runs the __init__ of a and a.b, so those count as reached;
(c) control, network, election and wire are sans-IO: they import none of zenoh, mcap,
    time, threading, socket, subprocess, asyncio (the caller passes `now` in);
(d) agents/*.py are thin entry points: of the project they import only manet_mesh.swarm,
    besides the standard library.
"""

from __future__ import annotations

import ast
import functools
import itertools
import sys
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("manet_mesh", "agents")

CORE_MODULES = ("manet_mesh.geometry", "manet_mesh.scenario", "manet_mesh.node",
                "manet_mesh.initial", "manet_mesh.supervisor", "manet_mesh.sim")
CORE_OPTIONAL = ("manet_mesh.events",)
CORE_PACKAGES = ("manet_mesh.control", "manet_mesh.network", "manet_mesh.election",
                 "manet_mesh.wire")
CORE_FORBIDDEN_EXTERNAL = frozenset({"zenoh", "mcap"})
CORE_FORBIDDEN_INTERNAL = ("manet_mesh.swarm",)
SANS_IO_PACKAGES = CORE_PACKAGES
IO_MODULES = frozenset({"zenoh", "mcap", "time", "threading", "socket", "subprocess", "asyncio"})
RUNTIME_PACKAGE = "manet_mesh.swarm"
MAX_CYCLES = 200


# -- the graph ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Import:
    """One edge of the graph: a statement of `importer` that imports `target`."""

    importer: str
    target: str  # a module of the project, or the top-level name of an outside one
    internal: bool
    path: str
    line: int
    text: str
    context: str  # "", "under TYPE_CHECKING", "in function f", ...

    def describe(self) -> str:
        where = f" ({self.context})" if self.context else ""
        return f"{self.path}:{self.line}: {self.text}{where}"


@dataclass
class Graph:
    modules: dict[str, str] = field(default_factory=dict)  # dotted name -> path
    packages: set[str] = field(default_factory=set)
    imports: dict[str, list[Import]] = field(default_factory=dict)

    def internal(self, name: str) -> list[Import]:
        """The edges of `name` to modules of the project that exist."""
        return [i for i in self.imports.get(name, []) if i.internal and i.target in self.modules]

    def successors(self, name: str) -> set[str]:
        return {i.target for i in self.internal(name)}


def module_name(path: str) -> tuple[str, bool]:
    """'manet_mesh/wire/__init__.py' -> ('manet_mesh.wire', True)."""
    parts = path.removesuffix(".py").split("/")
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def _ancestors(name: str) -> list[str]:
    """'a.b.c' -> ['a', 'a.b']: the packages whose __init__ runs before a.b.c."""
    parts = name.split(".")
    return [".".join(parts[:k]) for k in range(1, len(parts))]


def _is_type_checking(test: ast.expr) -> bool:
    return ((isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
            or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def _one_line(node: ast.AST) -> str:
    text = " ".join(ast.unparse(node).split())
    return text if len(text) <= 160 else text[:157] + "..."


def _statements(tree: ast.AST) -> Iterator[tuple[ast.AST, str]]:
    """Every import statement (and import_module call) of `tree`, with where it sits."""

    def walk(node: ast.AST, ctx: tuple[str, ...]) -> Iterator[tuple[ast.AST, str]]:
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node, ", ".join(ctx)
            return
        if isinstance(node, ast.Call):
            func = node.func
            fname = (func.attr if isinstance(func, ast.Attribute)
                     else func.id if isinstance(func, ast.Name) else "")
            if (fname in ("import_module", "__import__") and node.args
                    and isinstance(node.args[0], ast.Constant)
                    and isinstance(node.args[0].value, str)):
                yield node, ", ".join((*ctx, "dynamic"))
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for stmt in node.body:
                yield from walk(stmt, (*ctx, "under TYPE_CHECKING"))
            for stmt in node.orelse:
                yield from walk(stmt, ctx)
            return
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            inner = (*ctx, f"in function {node.name}")
            for child in ast.iter_child_nodes(node):
                yield from walk(child, inner)
            return
        for child in ast.iter_child_nodes(node):
            yield from walk(child, ctx)

    yield from walk(tree, ())


def build_graph(sources: Mapping[str, str]) -> Graph:
    """The import graph of `sources` (path relative to the root, '/'-separated -> text)."""
    g = Graph()
    for path in sources:
        name, is_pkg = module_name(path)
        g.modules[name] = path
        if is_pkg:
            g.packages.add(name)
    tops = {name.split(".")[0] for name in g.modules}

    def resolve(dotted: str) -> str:
        """The longest prefix of `dotted` that is a module of the project (else itself)."""
        parts = dotted.split(".")
        for k in range(len(parts), 0, -1):
            if ".".join(parts[:k]) in g.modules:
                return ".".join(parts[:k])
        return dotted

    for path, text in sources.items():
        name, is_pkg = module_name(path)
        edges: list[Import] = []

        def add(target: str, node: ast.AST, ctx: str, *, internal: bool,
                name: str = name, path: str = path, edges: list[Import] = edges) -> None:
            line = getattr(node, "lineno", 0)
            item = Import(name, target, internal, path, line, _one_line(node), ctx)
            if not any(e.target == item.target and e.line == item.line for e in edges):
                edges.append(item)

        for node, ctx in _statements(ast.parse(text, filename=path)):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    top = alias.name.split(".")[0]
                    if top in tops:
                        add(resolve(alias.name), node, ctx, internal=True)
                    else:
                        add(top, node, ctx, internal=False)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_pkg else name.split(".")[:-1]
                    base = base[: len(base) - (node.level - 1)]
                    mod = ".".join([*base, *([node.module] if node.module else [])])
                else:
                    mod = node.module or ""
                top = mod.split(".")[0]
                if top == "__future__":
                    continue
                if top not in tops and not node.level:
                    add(top, node, ctx, internal=False)
                    continue
                for alias in node.names:
                    sub = f"{mod}.{alias.name}"
                    add(sub if sub in g.modules else resolve(mod), node, ctx, internal=True)
            elif isinstance(node, ast.Call):
                arg = node.args[0]
                assert isinstance(arg, ast.Constant) and isinstance(arg.value, str)
                top = arg.value.split(".")[0]
                if top in tops:
                    add(resolve(arg.value), node, ctx, internal=True)
                elif top:
                    add(top, node, ctx, internal=False)
        g.imports[name] = edges
    return g


def project_sources(root: Path = ROOT) -> dict[str, str]:
    out: dict[str, str] = {}
    for pkg in PACKAGES:
        for p in sorted((root / pkg).rglob("*.py")):
            out[p.relative_to(root).as_posix()] = p.read_text(encoding="utf-8")
    return out


@functools.cache
def project_graph() -> Graph:
    return build_graph(project_sources())


# -- the rules -----------------------------------------------------------------------------


def strongly_connected(g: Graph) -> list[list[str]]:
    """Tarjan: the components of the internal graph, each sorted, in a stable order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(g.successors(v)):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            out.append(sorted(comp))

    for v in sorted(g.modules):
        if v not in index:
            visit(v)
    return sorted(out)


def elementary_cycles(g: Graph, comp: list[str], limit: int) -> list[list[str]]:
    """Every cycle inside one component, each once, starting at its smallest module."""
    members = set(comp)
    rank = {v: k for k, v in enumerate(comp)}
    found: list[list[str]] = []
    for start in comp:
        path = [start]
        on_path = {start}

        def dfs(v: str, start: str = start, path: list[str] = path,
                on_path: set[str] = on_path) -> None:
            for w in sorted(g.successors(v) & members):
                if len(found) >= limit:
                    return
                if w == start:
                    found.append([*path, start])
                elif rank[w] > rank[start] and w not in on_path:
                    path.append(w)
                    on_path.add(w)
                    dfs(w)
                    path.pop()
                    on_path.discard(w)

        dfs(start)
    return found


def find_cycles(g: Graph, within: Callable[[str], bool] = lambda _: True,
                limit: int = MAX_CYCLES) -> list[str]:
    """One readable report per import cycle: 'a -> b -> a' and the statement of each edge."""
    reports: list[str] = []
    for comp in strongly_connected(g):
        if not any(within(m) for m in comp):
            continue
        if len(comp) == 1 and comp[0] not in g.successors(comp[0]):
            continue
        for cycle in elementary_cycles(g, comp, limit - len(reports)):
            lines = [" -> ".join(cycle)]
            for a, b in itertools.pairwise(cycle):
                lines += [f"    {i.describe()}" for i in g.internal(a) if i.target == b]
            reports.append("\n".join(lines))
        if len(reports) >= limit:
            reports.append(f"(stopped after {limit} cycles)")
            break
    return reports


def is_core(name: str) -> bool:
    return (name in CORE_MODULES or name in CORE_OPTIONAL
            or any(name == p or name.startswith(p + ".") for p in CORE_PACKAGES))


def _under(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def forbidden_reach(g: Graph, roots: list[str], external: frozenset[str],
                    internal: tuple[str, ...]) -> list[str]:
    """For each root, the shortest import path to each forbidden module it reaches.

    Reached: what the root imports, what those import, and so on; a module's parent
    packages are reached with it (their __init__ runs first).
    """
    reports: list[str] = []
    for root in roots:
        # parent[m] = (module it was reached from, the statement or None for an __init__)
        parent: dict[str, tuple[str, Import | None] | None] = {root: None}
        queue = deque([root])
        order: list[str] = []
        while queue:
            m = queue.popleft()
            order.append(m)
            for imp in g.internal(m):
                for nxt in [*_ancestors(imp.target), imp.target]:
                    if nxt in g.modules and nxt not in parent:
                        parent[nxt] = (m, imp if nxt == imp.target else None)
                        queue.append(nxt)
        hits: dict[str, tuple[str, Import]] = {}  # forbidden name -> (reached module, stmt)
        for m in order:
            for imp in g.imports.get(m, []):
                if imp.internal:
                    key = next((p for p in internal if _under(imp.target, (p,))), "")
                else:
                    key = imp.target if imp.target in external else ""
                if key and key not in hits:
                    hits[key] = (m, imp)
        for key, (m, last) in sorted(hits.items()):
            chain: list[str] = []
            steps: list[str] = [f"    {last.describe()}"]
            at: str = m
            while (link := parent[at]) is not None:
                src, via = link
                chain.append(at)
                steps.append(f"    {via.describe()}" if via else
                             f"    (importing a module of {at} first runs "
                             f"{g.modules[at]})")
                at = src
            path = " -> ".join([root, *reversed(chain), last.target])
            reports.append(f"{root} imports {key}: {path}\n" + "\n".join(reversed(steps)))
    return reports


def direct_forbidden(g: Graph, modules: list[str], external: frozenset[str]) -> list[str]:
    return [f"{m} imports {imp.target}: {imp.describe()}"
            for m in modules for imp in g.imports.get(m, [])
            if not imp.internal and imp.target in external]


def thin_entry_points(g: Graph, modules: list[str]) -> list[str]:
    allowed_outside = set(sys.stdlib_module_names)
    return [f"{m} imports {imp.target}, not {RUNTIME_PACKAGE}: {imp.describe()}"
            for m in modules for imp in g.imports.get(m, [])
            if (imp.internal and not _under(imp.target, (RUNTIME_PACKAGE,)))
            or (not imp.internal and imp.target not in allowed_outside)]


def _fail(what: str, reports: list[str]) -> str:
    return f"{len(reports)} {what}:\n" + "\n".join(reports)


# -- the project ---------------------------------------------------------------------------


def test_the_checker_sees_the_whole_package() -> None:
    g = project_graph()
    missing = [m for m in (*CORE_MODULES, *CORE_PACKAGES, RUNTIME_PACKAGE) if m not in g.modules]
    assert not missing, f"the layering rules name modules that do not exist: {missing}"
    assert "manet_mesh.node" in g.successors("manet_mesh.sim")
    assert "zenoh" in {i.target for i in g.imports["manet_mesh.swarm.transport"]}
    assert [m for m in g.modules if m.startswith("agents.")], "no agents/*.py found"


def test_no_import_cycle() -> None:
    g = project_graph()
    reports = find_cycles(g, lambda m: m.split(".")[0] in PACKAGES)
    assert not reports, _fail("import cycles", reports)


def test_pure_core_reaches_neither_zenoh_mcap_nor_the_swarm() -> None:
    g = project_graph()
    core = sorted(m for m in g.modules if is_core(m))
    reports = forbidden_reach(g, core, CORE_FORBIDDEN_EXTERNAL, CORE_FORBIDDEN_INTERNAL)
    assert not reports, _fail("pure-core modules reach the runtime", reports)


def test_control_network_election_wire_are_sans_io() -> None:
    g = project_graph()
    mods = sorted(m for m in g.modules if _under(m, SANS_IO_PACKAGES))
    reports = direct_forbidden(g, mods, IO_MODULES)
    assert not reports, _fail("IO imports in sans-IO packages", reports)


def test_agents_are_thin_entry_points_into_the_swarm() -> None:
    g = project_graph()
    mods = sorted(m for m in g.modules if m == "agents" or m.startswith("agents."))
    reports = thin_entry_points(g, mods)
    assert not reports, _fail("imports of agents/*.py outside manet_mesh.swarm", reports)


# -- the checker can fail --------------------------------------------------------------------


BROKEN = {
    "manet_mesh/__init__.py": '__version__ = "0"\n',
    "manet_mesh/swarm/__init__.py": "",
    "manet_mesh/swarm/clocks.py": (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n"
        "    from manet_mesh.swarm.process import NodeProcess\n"),
    "manet_mesh/swarm/process.py": "from manet_mesh.swarm import clocks\n",
    "manet_mesh/geometry.py": "def hub():\n    import zenoh\n    return zenoh\n",
    "manet_mesh/helper.py": "import mcap.writer\n",
    "manet_mesh/sim.py": "from manet_mesh import helper\n",
    "manet_mesh/node.py": "from manet_mesh.swarm.clocks import run\n",
    "manet_mesh/wire/__init__.py": "from .codec import encode\n",
    "manet_mesh/wire/codec.py": "import threading\nimport zenoh.ext\n",
    "manet_mesh/wire/messages.py": "",
    "manet_mesh/scenario.py": "from manet_mesh.wire.messages import Pose\n",
    "agents/__init__.py": "",
    "agents/agent.py": ("import sys\nfrom manet_mesh.swarm.process import main\n"
                        "from manet_mesh.sim import simulate\nimport numpy\n"),
}


def test_resolution_of_from_imports_and_relative_imports() -> None:
    g = build_graph({
        "p/__init__.py": "",
        "p/a/__init__.py": "X = 1\n",
        "p/a/m.py": "",
        "p/b.py": ("from p.a import m, X\nfrom .a import X as Y\nfrom . import a\n"
                   "import p.a.m as mm\nimport numpy.linalg\nfrom os import path\n"),
        "p/a/c.py": "from .. import b\nfrom ..a.m import z\n",
    })
    assert g.successors("p.b") == {"p.a.m", "p.a"}
    assert {i.target for i in g.imports["p.b"] if not i.internal} == {"numpy", "os"}
    assert g.successors("p.a.c") == {"p.b", "p.a.m"}


def test_the_checker_reports_a_cycle_under_type_checking() -> None:
    reports = find_cycles(build_graph(BROKEN))
    assert len(reports) == 1, reports
    first, *lines = reports[0].splitlines()
    assert first == ("manet_mesh.swarm.clocks -> manet_mesh.swarm.process -> "
                     "manet_mesh.swarm.clocks")
    assert lines[0].strip() == ("manet_mesh/swarm/clocks.py:3: from manet_mesh.swarm.process "
                                "import NodeProcess (under TYPE_CHECKING)")
    assert lines[1].strip() == "manet_mesh/swarm/process.py:1: from manet_mesh.swarm import clocks"


def test_the_checker_reports_a_core_module_reaching_zenoh_mcap_or_the_swarm() -> None:
    g = build_graph(BROKEN)
    core = sorted(m for m in g.modules if is_core(m))
    reports = forbidden_reach(g, core, CORE_FORBIDDEN_EXTERNAL, CORE_FORBIDDEN_INTERNAL)
    heads = sorted(r.splitlines()[0] for r in reports)
    assert heads == [
        "manet_mesh.geometry imports zenoh: manet_mesh.geometry -> zenoh",
        "manet_mesh.node imports manet_mesh.swarm: manet_mesh.node -> manet_mesh.swarm.clocks",
        "manet_mesh.scenario imports zenoh: manet_mesh.scenario -> manet_mesh.wire -> "
        "manet_mesh.wire.codec -> zenoh",
        "manet_mesh.sim imports mcap: manet_mesh.sim -> manet_mesh.helper -> mcap",
        "manet_mesh.wire imports zenoh: manet_mesh.wire -> manet_mesh.wire.codec -> zenoh",
        "manet_mesh.wire.codec imports zenoh: manet_mesh.wire.codec -> zenoh",
    ], "\n".join(reports)
    text = "\n".join(reports)
    assert "manet_mesh/geometry.py:2: import zenoh (in function hub)" in text
    assert "manet_mesh/sim.py:1: from manet_mesh import helper" in text
    assert "manet_mesh/helper.py:1: import mcap.writer" in text
    assert "first runs manet_mesh/wire/__init__.py" in text
    assert "manet_mesh/wire/__init__.py:1: from .codec import encode" in text


def test_the_checker_reports_io_in_sans_io_packages_and_fat_agents() -> None:
    g = build_graph(BROKEN)
    io = direct_forbidden(g, sorted(m for m in g.modules if _under(m, SANS_IO_PACKAGES)),
                          IO_MODULES)
    assert io == ["manet_mesh.wire.codec imports threading: "
                  "manet_mesh/wire/codec.py:1: import threading",
                  "manet_mesh.wire.codec imports zenoh: "
                  "manet_mesh/wire/codec.py:2: import zenoh.ext"]
    fat = thin_entry_points(g, ["agents", "agents.agent"])
    assert fat == [
        "agents.agent imports manet_mesh.sim, not manet_mesh.swarm: "
        "agents/agent.py:3: from manet_mesh.sim import simulate",
        "agents.agent imports numpy, not manet_mesh.swarm: agents/agent.py:4: import numpy"]


def test_a_layered_tree_passes_every_rule() -> None:
    g = build_graph({
        "manet_mesh/__init__.py": "",
        "manet_mesh/geometry.py": "import math\n",
        "manet_mesh/node.py": "from manet_mesh.geometry import seg\n",
        "manet_mesh/swarm/__init__.py": "",
        "manet_mesh/swarm/process.py": "import time\nimport zenoh\nfrom manet_mesh import node\n",
        "agents/__init__.py": "",
        "agents/agent.py": "import sys\nfrom manet_mesh.swarm.process import main\n",
    })
    core = sorted(m for m in g.modules if is_core(m))
    assert core == ["manet_mesh.geometry", "manet_mesh.node"]
    assert find_cycles(g) == []
    assert forbidden_reach(g, core, CORE_FORBIDDEN_EXTERNAL, CORE_FORBIDDEN_INTERNAL) == []
    assert thin_entry_points(g, ["agents", "agents.agent"]) == []
