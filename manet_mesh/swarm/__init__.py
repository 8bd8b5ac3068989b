"""The node runtime: everything that makes the pure core run as a swarm of OS processes.

Options (the one registry of run options), one node process and the clocks that step it,
the election port, the outbox, the Zenoh transport and its in-memory stand-in, the launcher,
its live monitor and scheduled faults.  The pure core (geometry, control/, network/,
election/, wire/, scenario, node, sim) imports nothing from here.
"""
