"""manet-mesh: mobile repeater antennas keeping an agent connected to a base station.

Implements Antonelli, Arrichiello, Chiaverini and Setola, "Coordinated control of mobile
antennas for ad-hoc networks": singularity-robust task-priority (SRTP) kinematic control of
every node, the virtual chain of Section 3.2, and the run log users' tools read.
"""

__version__ = "0.1.0"

from manet_mesh._core import choose as _choose_core

CORE = _choose_core()  # "compiled", "python" or "stale": how the control core runs
