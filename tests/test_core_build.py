"""The compiled control core: which form runs, and never a stale one (manet_mesh/_core.py)."""

from __future__ import annotations

import importlib.machinery
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import manet_mesh
from manet_mesh import _core
from manet_mesh.control import policy, srtp

SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """A copy of the core's sources, laid out as in the project."""
    for src in _core.source_paths():
        dst = tmp_path / src.relative_to(_core.ROOT)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, dst)
    return tmp_path


def build(root: Path, stamp: str | None) -> None:
    """Pretend a build: an extension file beside each source, and the build's stamp."""
    for src in _core.source_paths(root):
        src.with_name(src.stem + SUFFIX).write_bytes(b"")
    if stamp is not None:
        (root / "manet_mesh" / _core.STAMP).write_text(stamp + "\n")


def test_not_built_runs_python(tree: Path) -> None:
    assert _core.decide(tree) == "python"


def test_built_from_these_sources_runs_compiled_unless_pure_is_asked(tree: Path) -> None:
    build(tree, _core.source_digest(tree))
    assert _core.decide(tree) == "compiled"
    assert _core.decide(tree, pure=True) == "python"


@pytest.mark.parametrize("stamp", [None, "0" * 64])
def test_built_from_other_sources_is_stale(tree: Path, stamp: str | None) -> None:
    build(tree, stamp)
    assert _core.decide(tree) == "stale"


def test_an_edit_after_the_build_makes_it_stale(tree: Path) -> None:
    build(tree, _core.source_digest(tree))
    policy_py = tree / "manet_mesh" / "control" / "policy.py"
    policy_py.write_text(policy_py.read_text() + "\n# edited\n")
    assert _core.decide(tree) == "stale"


def test_the_source_finder_loads_the_py_file(tree: Path) -> None:
    spec = _core._SourceFirst(tree).find_spec("manet_mesh.control.srtp", None)
    assert spec is not None and spec.origin == str(tree / "manet_mesh/control/srtp.py")
    assert isinstance(spec.loader, importlib.machinery.SourceFileLoader)
    assert _core._SourceFirst(tree).find_spec("manet_mesh.scenario", None) is None


def test_the_form_in_use_is_the_one_announced() -> None:
    compiled = [m.__file__ is not None and not m.__file__.endswith(".py")
                for m in (srtp, policy)]
    assert compiled == [manet_mesh.CORE == "compiled"] * 2, (manet_mesh.CORE, compiled)
    if os.environ.get("CI") == "true":  # .ci/run installs it: the benchmarks' figures need it
        assert manet_mesh.CORE == "compiled"


CHILD = """
import sys
import numpy as np
import manet_mesh
from manet_mesh.scenario import load_scenario
from manet_mesh.sim import simulate
np.save(sys.argv[1], simulate(load_scenario(sys.argv[2])).pos)
print(manet_mesh.CORE)
"""


@pytest.mark.slow  # two scenarios, each simulated in two child processes
@pytest.mark.parametrize("scenario", ["two-walls", "u-turn"])
def test_the_compiled_core_computes_the_same_floats_as_its_source(
        tmp_path: Path, scenario: str) -> None:
    """Every position of a full run, compiled and as Python: the same to the last bit (the
    same operations on IEEE doubles, and math's own functions).  Where the core is not
    compiled both runs are Python, and this compares the two with each other."""
    forms = {}
    for name, pure in (("as_installed", "0"), ("python", "1")):
        out = tmp_path / f"{name}.npy"
        env = {**os.environ, _core.PURE_ENV: pure}
        done = subprocess.run([sys.executable, "-c", CHILD, str(out), scenario], env=env,
                              capture_output=True, text=True, timeout=300, check=True)
        forms[name] = (done.stdout.strip(), np.load(out))
    assert forms["python"][0] == "python"
    assert forms["as_installed"][0] == manet_mesh.CORE
    a, b = forms["as_installed"][1], forms["python"][1]
    assert a.shape == b.shape, (a.shape, b.shape)
    assert np.array_equal(a, b), float(np.abs(a - b).max())
