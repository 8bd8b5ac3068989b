"""The nemesis: a seeded campaign of random faults, drawn before the run starts (pure).

`--nemesis kinds=kill+pause+partition,interval=15,target=one|minority|majority,seed=7`
draws one fault after another: a gap of U[0.5, 1.5] x interval after the previous one has
healed (the first one after `start`, by default one interval), a kind chosen uniformly among
`kinds`, its targets, and a length of U[0.5, 1.5] x `duration` (by default interval / 2).
Each fault heals before the next one starts, and the campaign stops drawing when a fault
would not heal `margin` seconds (default: one interval) before the run's end, so everything
is healed before the end.

Targets (`target`): how many nodes one fault takes.
- kill, restart and pause: antennas only (the base holds the chain's epoch, the agent is the
  mission), `one` = 1, `minority` = the most antennas below half of them, `majority` = the
  fewest above half; never an antenna already killed.
- partition: a group of that many nodes, of the whole roster (base and agent included),
  cut off from the others (`*`): `one` isolates one node.

A kill is permanent; a `restart` is a kill healed by a respawn (real time only): SIGKILL at
T, `--restart` at T + length, after which the antenna is a target again.  Killed antennas
are never targeted again, and a kill or restart that would leave no antenna alive is drawn
as another kind.

Determinism: the schedule is a function of (spec, roster, run length) only, through
`random.Random(seed)` (Mersenne Twister, stable across platforms and Python versions for int
seeds and the calls used here), so the same seed gives the same faults whatever the clock.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass

from manet_mesh.swarm.faults import Fault
from manet_mesh.swarm.restart import Restart

NEMESIS_KINDS: tuple[str, ...] = ("kill", "pause", "partition", "restart")
TARGETS: tuple[str, ...] = ("one", "minority", "majority")
KEYS: tuple[str, ...] = ("kinds", "interval", "target", "seed", "duration", "start", "margin")


@dataclass(frozen=True)
class Nemesis:
    kinds: tuple[str, ...]
    interval: float  # [sim s] mean gap between faults
    target: str
    seed: int
    duration: float | None = None  # [sim s] mean fault length; None: interval / 2
    start: float | None = None  # [sim s] no fault before; None: one interval
    margin: float | None = None  # [sim s] all healed this long before the end; None: interval

    def spec(self) -> str:
        bits = [f"kinds={'+'.join(self.kinds)}", f"interval={self.interval:g}",
                f"target={self.target}", f"seed={self.seed}"]
        bits += [f"{k}={getattr(self, k):g}" for k in ("duration", "start", "margin")
                 if getattr(self, k) is not None]
        return ",".join(bits)


def parse_nemesis(text: str) -> Nemesis:
    """The --nemesis spec; ValueError naming the option and the key otherwise."""
    where = f"--nemesis {text!r}"
    values: dict[str, str] = {}
    for item in text.split(","):
        key, eq, value = item.strip().partition("=")
        if not eq or not value:
            raise ValueError(f"{where}: {item!r}: expected KEY=VALUE (keys: {', '.join(KEYS)})")
        if key not in KEYS:
            raise ValueError(f"{where}: unknown key {key!r} (keys: {', '.join(KEYS)})")
        if key in values:
            raise ValueError(f"{where}: {key} given twice")
        values[key] = value
    missing = [k for k in ("kinds", "interval", "target", "seed") if k not in values]
    if missing:
        raise ValueError(f"{where}: {', '.join(missing)} missing (e.g. kinds=kill+pause+"
                         "partition,interval=15,target=one,seed=7)")
    kinds = tuple(values["kinds"].split("+"))
    for k in kinds:
        if k not in NEMESIS_KINDS:
            raise ValueError(f"{where}: kinds: {k!r} is not one of {', '.join(NEMESIS_KINDS)}")
    if len(set(kinds)) != len(kinds):
        raise ValueError(f"{where}: kinds: a kind listed twice")
    if values["target"] not in TARGETS:
        raise ValueError(f"{where}: target: expected one of {', '.join(TARGETS)}, got "
                         f"{values['target']!r}")
    try:
        seed = int(values["seed"])
    except ValueError:
        raise ValueError(f"{where}: seed: expected an integer, got {values['seed']!r}") from None

    def seconds(key: str, positive: bool) -> float | None:
        if key not in values:
            return None
        try:
            v = float(values[key])
        except ValueError:
            raise ValueError(f"{where}: {key}: expected sim seconds, got {values[key]!r}"
                             ) from None
        if not math.isfinite(v) or v < 0 or (positive and v == 0):
            raise ValueError(f"{where}: {key}: expected a finite time {'>' if positive else '>='}"
                             f" 0 s, got {values[key]}")
        return v

    interval = seconds("interval", True)
    assert interval is not None
    return Nemesis(kinds, interval, values["target"], seed, seconds("duration", True),
                   seconds("start", False), seconds("margin", False))


def _count(target: str, n: int) -> int:
    """How many of n a target takes (at least 1, at most n)."""
    if n <= 0:
        return 0
    if target == "one":
        return 1
    if target == "minority":
        return max(1, (n - 1) // 2)
    return min(n, n // 2 + 1)


def draw(nem: Nemesis, names: Sequence[str], run_end: float) -> list[Fault]:
    """The campaign's faults for this roster (base first, agent last) and run length [s]."""
    return draw_campaign(nem, names, run_end)[0]


def draw_campaign(nem: Nemesis, names: Sequence[str], run_end: float
                  ) -> tuple[list[Fault], list[Restart]]:
    """The campaign: its faults (the nodes' and the launcher's kills) and its restarts."""
    rng = random.Random(nem.seed)
    antennas = [n for n in names[1:-1]]
    alive = list(antennas)
    mean_len = nem.duration if nem.duration is not None else nem.interval / 2
    t = nem.start if nem.start is not None else nem.interval
    margin = nem.margin if nem.margin is not None else nem.interval
    origin = f"--nemesis {nem.spec()}"
    out: list[Fault] = []
    restarts: list[Restart] = []
    while True:
        at = round(t + rng.uniform(0.5, 1.5) * nem.interval, 3)
        length = round(rng.uniform(0.5, 1.5) * mean_len, 3)
        kind = rng.choice(nem.kinds)
        if kind in ("kill", "restart") and len(alive) - _count(nem.target, len(alive)) < 1:
            others = [k for k in nem.kinds if k not in ("kill", "restart")]
            if not others:
                break  # nothing left to kill
            kind = rng.choice(others)
        heal = at if kind == "kill" else at + length
        if heal > run_end - margin:
            break
        if kind == "partition":
            k = _count(nem.target, len(names))
            group = sorted(rng.sample(list(names), k), key=list(names).index)
            out.append(Fault("partition", "", at, length, groups=(tuple(group), ("*",)),
                             origin=origin))
        else:
            pool = alive if kind == "kill" else [a for a in antennas if a in alive]
            chosen = sorted(rng.sample(pool, _count(nem.target, len(pool))),
                            key=antennas.index)
            for node in chosen:
                if kind == "kill":
                    out.append(Fault("kill", node, at, origin=origin))
                    alive.remove(node)
                elif kind == "restart":  # down for `length`, then back (and a target again)
                    out.append(Fault("kill", node, at, origin=origin))
                    restarts.append(Restart(node, heal, origin=origin))
                else:
                    out.append(Fault("pause", node, at, length, origin=origin))
        t = heal
    return out, restarts
