"""A test bed of "hosts" made of Linux network namespaces joined by one bridge.

It lets a test run the system across real (virtual) network links instead of loopback, so
that partitions and rate limits hit the kernel's TCP stack the way a lost radio link would.
See `manet_mesh.testbed.netns.TestBed`.
"""

from manet_mesh.testbed.netns import TestBed, available, leftovers, sweep

__all__ = ["TestBed", "available", "leftovers", "sweep"]
