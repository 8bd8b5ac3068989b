"""Where a study's numbers came from: the project's commit, the packages, the source files
(each run imports the code afresh, so a study is one measurement only if it did not change)."""

from __future__ import annotations

import contextlib
import subprocess
from pathlib import Path


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("manet-mesh", "eclipse-zenoh", "numpy", "scipy", "msgpack", "mcap",
                "matplotlib", "dask", "distributed"):
        with contextlib.suppress(PackageNotFoundError):
            out[pkg] = version(pkg)
    return out


def git_commit() -> str | None:
    """The project's commit (with '-dirty' if its tree has changes), None outside a clone."""
    here = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], check=True,
                              capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                "--untracked-files=no"], check=True, capture_output=True,
                               text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("-dirty" if dirty else "")


def source_stamp() -> dict[str, int]:
    """mtime [ns] of every source file of manet_mesh and agents: each run imports them
    afresh, so a study is one measurement only if they did not change under it."""
    root = Path(__file__).resolve().parents[2]
    files = [*sorted((root / "manet_mesh").rglob("*.py")), *sorted((root / "agents").glob("*.py"))]
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in files}


