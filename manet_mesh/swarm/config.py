"""Launch configurations (deploy/*.toml): named sets of `manet-mesh launch` options.

A file gives defaults for the command-line options; flags given on the command line win.
Validated like scenarios: an unknown or mistyped key is an error naming the file and field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from manet_mesh.scenario import ScenarioError, read_toml

DEPLOY_DIR = Path(__file__).resolve().parents[2] / "deploy"
FIELDS: dict[str, tuple[type, ...]] = {
    "clock": (str,), "speed": (int, float), "tc": (int, float), "jitter": (int, float),
    "jitter_kind": (str,), "loss": (int, float), "los": (bool,), "duration": (int, float),
    "seed": (int,), "chain": (str,),
}
CHOICES = {"clock": ("lockstep", "realtime"), "jitter_kind": ("constant", "uniform", "normal"),
           "chain": ("supervisor", "election")}


def load_launch_config(name_or_path: str) -> dict[str, Any]:
    """The options of a config file (a path, or a name in deploy/ without .toml)."""
    path = Path(name_or_path)
    if not path.exists() and not path.suffix:
        path = DEPLOY_DIR / f"{name_or_path}.toml"
    data = read_toml(path)
    launch = data.get("launch")
    if not isinstance(launch, dict) or set(data) - {"launch", "description"}:
        raise ScenarioError(str(path), "launch", "expected a [launch] table (and an optional "
                                                 "description)")
    for key, value in launch.items():
        if key not in FIELDS:
            raise ScenarioError(str(path), f"launch.{key}",
                                f"unknown option; expected one of {', '.join(FIELDS)}")
        kinds = FIELDS[key]
        if (isinstance(value, bool) and bool not in kinds) or not isinstance(value, kinds):
            raise ScenarioError(str(path), f"launch.{key}", f"wrong type {type(value).__name__}")
        if key in CHOICES and value not in CHOICES[key]:
            raise ScenarioError(str(path), f"launch.{key}",
                                f"expected one of {', '.join(CHOICES[key])}, got {value!r}")
    return dict(launch)
