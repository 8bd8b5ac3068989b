"""Run log v1: one MCAP file per run (OUT/run.mcap) that users' tools read.

The contract is docs/run-log-v1.md: topics /scenario, /nodes/<name>/state, /chain, /events
(JSON with embedded JSON Schemas) and /scene (foxglove.SceneUpdate, for Foxglove's 3D panel).
"""

from manet_mesh.runlog.reader import RunData, read_run, recover
from manet_mesh.runlog.writer import RunLogWriter, run_file

__all__ = ["RunData", "RunLogWriter", "read_run", "recover", "run_file"]
