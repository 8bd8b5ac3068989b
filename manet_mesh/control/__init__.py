"""Pure control core: task functions, SRTP composition (eq. 8), CLIK and the task policy.

Everything here is plain arithmetic on the node's own 2-D velocity: no clocks, no I/O.
"""
