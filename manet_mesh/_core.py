"""The control core runs compiled (mypyc) when its build matches its source, else as Python.

The control step (Node.control: the task policy, SRTP) is typed Python on floats in tuples.
Interpreted it costs about 33 us an antenna step on this machine kind (bench_control);
compiled by mypyc from the very same source about 16 us, with the same floats
(benchmarks/same_positions.py: 0 m on every built-in scenario).  Nothing else is compiled.

`pip install` compiles it (setup.py) unless MANET_MESH_PURE_PYTHON=1, and falls back to
Python where no C compiler is found.  The compiled modules sit beside their sources, so an
edit after the build would leave them stale: the build records a digest of the sources, and
at import a mismatch (or MANET_MESH_PURE_PYTHON=1) makes the sources load instead, with a
warning for a stale build.  stdlib only: setup.py loads this file before the package's
dependencies exist.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

PURE_ENV = "MANET_MESH_PURE_PYTHON"  # "1": never the compiled core
COMPILED = ("manet_mesh.geometry", "manet_mesh.control.tasks", "manet_mesh.control.srtp",
            "manet_mesh.control.visibility", "manet_mesh.control.policy", "manet_mesh.node")
STAMP = "_core_build.txt"  # beside this file: the digest of the sources it was built from
ROOT = Path(__file__).resolve().parent.parent  # holds manet_mesh/


def source_paths(root: Path = ROOT) -> list[Path]:
    return [root.joinpath(*name.split(".")).with_suffix(".py") for name in COMPILED]


def source_digest(root: Path = ROOT) -> str:
    h = hashlib.sha256()
    for path in source_paths(root):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _built(name: str, root: Path) -> bool:
    """A compiled extension of module `name` lies beside its source."""
    path = root.joinpath(*name.split("."))
    return any(path.with_name(path.name + suffix).exists()
               for suffix in importlib.machinery.EXTENSION_SUFFIXES)


def decide(root: Path = ROOT, pure: bool = False) -> str:
    """Which form of the core runs: "compiled"; "python" (not built, or `pure` asked for);
    "stale" (built from other sources than those beside it: Python)."""
    if not any(_built(name, root) for name in COMPILED):
        return "python"
    stamp = root / "manet_mesh" / STAMP
    if not (stamp.exists() and stamp.read_text().strip() == source_digest(root)):
        return "stale"
    return "python" if pure else "compiled"


class _SourceFirst(importlib.abc.MetaPathFinder):
    """Loads the compiled core's modules from their .py sources."""

    def __init__(self, root: Path) -> None:
        self.root = root

    def find_spec(self, fullname: str, path: Sequence[str] | None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname not in COMPILED:
            return None
        file = self.root.joinpath(*fullname.split(".")).with_suffix(".py")
        return importlib.util.spec_from_file_location(fullname, file)


def choose() -> str:
    """Apply `decide` before the core is first imported (manet_mesh/__init__.py)."""
    form = decide(ROOT, os.environ.get(PURE_ENV) == "1")
    if form != "compiled" and any(_built(name, ROOT) for name in COMPILED):
        sys.meta_path.insert(0, _SourceFirst(ROOT))
    if form == "stale":
        warnings.warn("manet_mesh: the compiled control core was built from other sources "
                      "than these; running them as Python (`pip install -e .` recompiles)",
                      RuntimeWarning, stacklevel=2)
    return form
