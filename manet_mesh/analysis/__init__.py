"""Analysis of run logs: re-derived guarantees (check), fault windows and recovery metrics
(recovery), figures (plots), the timing report (timing) and record-by-record comparison
(sameness).

Everything here reads logs, never the controller: check, recovery and plots the merged run
log v1 (manet_mesh.runlog.read_run); timing and sameness the node logs beside it (OUT/nodes/).
"""

from manet_mesh.analysis.check import Check, CheckReport, check_run, main_check
from manet_mesh.analysis.plots import plot_snapshots, plot_timeseries
from manet_mesh.analysis.recovery import fault_timeline, recovery_report

__all__ = ["Check", "CheckReport", "check_run", "fault_timeline", "main_check",
           "plot_snapshots", "plot_timeseries", "recovery_report"]
