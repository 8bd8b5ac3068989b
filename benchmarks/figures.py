"""The one way a benchmark hands its figures to tools: a flat JSON object, units in the keys."""

from __future__ import annotations

import json
import math
from pathlib import Path


def write_json(path: str | None, figures: dict[str, float | int | str]) -> None:
    """Write `figures` to `path` (nothing when path is None); NaN becomes null."""
    if path is None:
        return
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
             for k, v in figures.items()}
    Path(path).write_text(json.dumps(clean, indent=2, sort_keys=True) + "\n")
