"""Project contract: lint and types are clean, and CI runs exactly the README's test command."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=600, check=False)


@pytest.mark.slow  # ruff over the whole tree in a subprocess
def test_ruff_clean() -> None:
    proc = _run("ruff", "check", ".")
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.slow  # strict mypy in a subprocess: tens of seconds
def test_mypy_strict_clean() -> None:
    proc = _run("mypy")
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _quick_start() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return [m.strip() for m in re.findall(r"^\s*(python3 -m venv .+)$", block, re.M)]


def test_readme_quick_start_is_two_commands_and_ci_runs_the_test_one() -> None:
    commands = _quick_start()
    assert len(commands) == 2, commands
    main_job, test_job = commands
    assert "manet-mesh" in main_job and "pytest" in test_job
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test_job in [line.strip() for line in ci], "'.ci/run' must run the README command"
