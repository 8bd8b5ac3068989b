"""Launch configurations (deploy/*.toml): named sets of run options.

A file sets any run option of the registry (manet_mesh.swarm.options) in a `[launch]` table;
a flag given on the command line wins over it, even when it equals the built-in default.
Checked like scenarios, before anything starts: every unknown key (with a did-you-mean) and
every bad value is reported at once, naming the file and the key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from manet_mesh.scenario import ScenarioError, read_toml
from manet_mesh.swarm.options import declared, options_from_table

DEPLOY_DIR = Path(__file__).resolve().parents[2] / "deploy"


def config_path(name_or_path: str) -> Path:
    """A path as given, or a name in deploy/ without .toml."""
    path = Path(name_or_path)
    if not path.exists() and not path.suffix:
        path = DEPLOY_DIR / f"{name_or_path}.toml"
    return path


def load_launch_config(name_or_path: str) -> dict[str, Any]:
    """The checked options of a config file (only the keys it sets)."""
    path = config_path(name_or_path)
    source = str(path)
    data = read_toml(path)
    problems: list[tuple[str, str]] = []
    launch = data.get("launch")
    options: dict[str, Any] = {}
    if not isinstance(launch, dict):
        problems.append(("launch", "expected a [launch] table of run options"))
    else:
        options, more = options_from_table(launch)
        problems += more
    option_names = {d.name for d in declared()}
    for key in sorted(set(data) - {"launch", "description"}):
        problems.append((key, "a run option belongs in the [launch] table" if key in option_names
                         else "unknown key; a config file holds a [launch] table and an "
                              "optional description"))
    if problems:
        raise ScenarioError.from_problems(source, problems)
    return options
