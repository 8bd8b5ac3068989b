"""Shared test configuration: a hypothesis profile without per-example deadlines.

Deadlines make property tests flaky on a loaded machine (the first call of a numpy routine
can be slow); the suite bounds its run time by example counts instead.
"""

from __future__ import annotations

from hypothesis import settings

settings.register_profile("manet", deadline=None, max_examples=100)
settings.load_profile("manet")
