"""The base node as its own process: `python -m agents.base_station --help`."""

from __future__ import annotations

import sys

from manet_mesh.swarm.nodecli import config_from_args
from manet_mesh.swarm.process import main

if __name__ == "__main__":
    sys.exit(main(config_from_args("base")))
