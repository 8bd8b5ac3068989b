"""Analysis of run logs: re-derived guarantees (check), figures (plots), the timing report
(timing) and record-by-record comparison (sameness).

Everything here reads logs, never the controller: check and plots the merged run log v1
(manet_mesh.runlog.read_run); timing and sameness the node logs beside it (OUT/nodes/).
"""

from manet_mesh.analysis.check import Check, CheckReport, check_run, main_check
from manet_mesh.analysis.plots import plot_snapshots, plot_timeseries

__all__ = ["Check", "CheckReport", "check_run", "main_check", "plot_snapshots", "plot_timeseries"]
