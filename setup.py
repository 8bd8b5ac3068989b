"""Build hook: the control core compiled by mypyc, the rest as it is (see manet_mesh/_core.py).

MANET_MESH_PURE_PYTHON=1 skips the compilation; a failed one (no C compiler, no Python
headers) warns and leaves the package pure Python, which behaves the same, more slowly.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("_manet_mesh_core", HERE / "manet_mesh" / "_core.py")
assert _spec is not None and _spec.loader is not None
core = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(core)


def ext_modules() -> list:
    if os.environ.get(core.PURE_ENV) == "1":
        return []
    try:
        from mypyc.build import mypycify
    except ImportError as exc:
        print(f"manet-mesh: mypyc not available ({exc}): the control core stays Python",
              file=sys.stderr)
        return []
    sources = [str(p.relative_to(HERE)) for p in core.source_paths(HERE)]
    return mypycify(sources, opt_level="3", group_name="manet_mesh_core")


class BuildCore(build_ext):
    """build_ext that records what it compiled, and gives up cleanly if it cannot."""

    def run(self) -> None:
        try:
            super().run()
        except Exception as exc:  # any compiler failure: fall back to Python
            print(f"manet-mesh: compiling the control core failed ({exc}); it stays Python "
                  f"(set {core.PURE_ENV}=1 to skip the attempt)", file=sys.stderr)
            for path in self.get_outputs():
                Path(path).unlink(missing_ok=True)
            self.extensions = []
            return
        digest = core.source_digest(HERE)
        targets = [HERE / "manet_mesh"] if self.inplace else []
        targets.append(Path(self.build_lib) / "manet_mesh")
        for target in targets:
            target.mkdir(parents=True, exist_ok=True)
            (target / core.STAMP).write_text(digest + "\n")


setup(ext_modules=ext_modules(), cmdclass={"build_ext": BuildCore})
