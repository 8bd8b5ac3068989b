"""Analysis of run logs: re-derived guarantees (check) and figures (plots).

Everything here reads run log v1 only (manet_mesh.runlog.read_run), never the controller.
"""

from manet_mesh.analysis.check import Check, CheckReport, check_run, main_check
from manet_mesh.analysis.plots import plot_snapshots, plot_timeseries

__all__ = ["Check", "CheckReport", "check_run", "main_check", "plot_snapshots", "plot_timeseries"]
