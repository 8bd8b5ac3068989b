"""Typed, checked access to the tables of a decoded TOML document, reporting every problem.

Shared by the loaders of user-written files (scenarios, launch configs) so that they refuse a
file the same way: each wrong, missing or unknown key is one (field path, expected) problem in a
list the caller turns into a single error, and an unknown key is worded by
`unknown_key_message` everywhere.  Nothing here raises for a bad value: collecting the problems
lets the user fix a file in one round instead of one per run.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from typing import Any

Vec = tuple[float, float]
Problem = tuple[str, str]  # (field path, what was expected)


def _close_match(key: str, candidates: Iterable[str]) -> str | None:
    """The candidate `key` is most likely a misspelling of; case is ignored, so t finds T."""
    by_lower = {c.lower(): c for c in sorted(candidates)}
    close = difflib.get_close_matches(key.lower(), by_lower, n=1)
    return by_lower[close[0]] if close else None


def unknown_key_message(key: str, allowed: Iterable[str], *, noun: str = "field") -> str:
    """The wording of an unknown-key problem, shared by every loader so they all read alike:
    the closest allowed key if one is close (a typo), else the list to choose from."""
    names = sorted(set(allowed))
    close = _close_match(key, names)
    if close is not None:
        return f"unknown {noun}; did you mean '{close}'?"
    return f"unknown {noun}; expected one of {', '.join(names)}" if names else f"unknown {noun}"


UNUSABLE: Any = object()  # what `Fields.raw` gives for a value that is absent or unusable


class Fields:
    """Typed access to one TOML table, recording problems in a list shared by the whole file.

    An accessor returns None for a value it cannot use, having recorded why, so the caller goes
    on and skips only the checks that need that value.  A table that is missing or is not a
    table is a stand-in that returns None and records nothing: its own absence is the problem,
    and listing each of its fields too would only repeat it.  Every key asked about is allowed
    and `done` reports the others as unknown, so a loader must still ask about every key it
    accepts after an earlier one turned out bad.
    """

    def __init__(self, problems: list[Problem], table: Any, path: str, *,
                 report: bool = True) -> None:
        self.problems, self.path = problems, path
        self.table: dict[str, Any] | None = table if isinstance(table, dict) else None
        self.known: set[str] = set()
        self.missing: list[tuple[int, str]] = []  # (index into problems, key) of missing keys
        if self.table is None and report:
            problems.append((path or "<top>", "expected a table"))

    def _name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def problem(self, key: str, expected: str) -> None:
        """Record a problem with `key`; a stand-in table records none (see the class)."""
        if self.table is not None:
            self.problems.append((self._name(key), expected))

    def has(self, key: str) -> bool:
        self.known.add(key)
        return self.table is not None and key in self.table

    def raw(self, key: str, default: Any = ...) -> Any:
        """The value, else the default, else UNUSABLE.  A default of `...` makes the key
        required; a default of None is one that is itself unusable (e.g. inherited from a
        table whose value was bad, and reported there), so an absent key is UNUSABLE without a
        problem of its own."""
        self.known.add(key)
        if self.table is None:
            return UNUSABLE
        if key in self.table:
            return self.table[key]
        if default is ...:
            self.missing.append((len(self.problems), key))
            self.problem(key, "required field is missing")
        return UNUSABLE if default is ... or default is None else default

    def number(self, key: str, default: Any = ..., *, lo: float | None = None,
               hi: float | None = None, strict_lo: bool = False) -> float | None:
        v = self.raw(key, default)
        if v is UNUSABLE:
            return None
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            why = f"expected a finite number, got {v!r}"
        elif lo is not None and (v <= lo if strict_lo else v < lo):
            why = f"expected a number {'>' if strict_lo else '>='} {lo}, got {v}"
        elif hi is not None and v > hi:
            why = f"expected a number <= {hi}, got {v}"
        else:
            return float(v)
        self.problem(key, why)
        return None

    def integer(self, key: str, default: Any = ..., *, lo: int | None = None) -> int | None:
        v = self.raw(key, default)
        if v is UNUSABLE:
            return None
        if isinstance(v, bool) or not isinstance(v, int):
            why = f"expected an integer, got {v!r}"
        elif lo is not None and v < lo:
            why = f"expected an integer >= {lo}, got {v}"
        else:
            return v
        self.problem(key, why)
        return None

    def string(self, key: str, default: Any = ..., *,
               choices: tuple[str, ...] = ()) -> str | None:
        v = self.raw(key, default)
        if v is UNUSABLE:
            return None
        if not isinstance(v, str):
            why = f"expected a string, got {v!r}"
        elif choices and v not in choices:
            why = f"expected one of {', '.join(choices)}, got {v!r}"
        else:
            return v
        self.problem(key, why)
        return None

    def _point(self, key: str, v: Any) -> Vec | None:
        why = point_problem(v)
        if why is not None:
            self.problem(key, why)
            return None
        return float(v[0]), float(v[1])

    def point(self, key: str, default: Any = ...) -> Vec | None:
        v = self.raw(key, default)
        return None if v is UNUSABLE else self._point(key, v)

    def points(self, key: str, *, min_len: int = 0) -> tuple[Vec, ...] | None:
        """All the points, or None if any is bad (each bad one is a problem of its own)."""
        v = self.raw(key)
        if v is UNUSABLE:
            return None
        if not isinstance(v, list) or len(v) < min_len:
            self.problem(key, f"expected a list of at least {min_len} [x, y] points")
            return None
        pts = [self._point(f"{key}[{i}]", p) for i, p in enumerate(v)]
        good = [p for p in pts if p is not None]
        return tuple(good) if len(good) == len(pts) else None

    def table_list(self, key: str) -> list[Fields] | None:
        v = self.raw(key, [])
        if v is UNUSABLE:
            return None
        if not isinstance(v, list):
            self.problem(key, "expected an array of tables")
            return None
        return [Fields(self.problems, t, f"{self._name(key)}[{i}]") for i, t in enumerate(v)]

    def sub(self, key: str) -> Fields:
        v = self.raw(key)
        return Fields(self.problems, v, self._name(key), report=v is not UNUSABLE)

    def done(self) -> None:
        """Report the keys nobody asked about.  A required key that is missing while an
        unknown one resembles it was most likely misspelt as that one, so it says so."""
        if self.table is None:
            return
        unknown = sorted(set(self.table) - self.known)
        for i, key in self.missing:
            close = _close_match(key, unknown)
            if close is not None:
                field, expected = self.problems[i]
                self.problems[i] = (field, f"{expected} (is '{close}' a misspelling of it?)")
        for key in unknown:
            self.problem(key, unknown_key_message(key, self.known))


def point_problem(v: Any) -> str | None:
    """Why `v` is not an [x, y] point of finite numbers, or None if it is one."""
    if (
        not isinstance(v, list) or len(v) != 2
        or any(isinstance(c, bool) or not isinstance(c, int | float) or not math.isfinite(c)
               for c in v)
    ):
        return f"expected a point [x, y] of finite numbers, got {v!r}"
    return None


