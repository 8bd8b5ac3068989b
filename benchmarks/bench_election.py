"""Election round time, trigger to commit at every member, vs antennas and T_c.

    python -m benchmarks.bench_election [--trials N] [--tick S]

Setup per trial (simulated network, sim seconds): antennas on a line 18 m apart (r_max 24 m,
so each tail hears only the next one: the longest walk), the agent past the last.  After the
first chain has spread, two neighbouring antennas swap places and the base is asked for a
round (an urgent trigger, as a lost member or a broken link would); the round time is from
that round's start at the base to the moment the last member (agent included) adopted its
commit.  A round is 3n + 1 hops when nothing is lost (n token hops out, n report hops back,
n + 1 flood hops), so it grows as (3n + 1) T_c; a loss costs a resend interval per lost hop
(resend = max(0.05, 3 T_c)), and a lost flood hop waits for the next gossip (0.5 s).  The
election is ticked every --tick seconds; messages are handled when they arrive.
"""

from __future__ import annotations

import argparse
import statistics

from benchmarks.figures import write_json
from manet_mesh.election.messages import ElectionParams, Vec
from manet_mesh.election.protocol import ElectionNode
from manet_mesh.election.simnet import Faults, SimNet

STEP = 18.0  # [m] antenna spacing
R_MAX = 24.0  # [m]


def one_round(n: int, tc: float, loss: float, seed: int, tick: float) -> tuple[float, int]:
    """(round time [s], messages sent) of one triggered round."""
    ants = tuple(f"antenna-{i}" for i in range(1, n + 1))
    pos: dict[str, Vec] = {"base": (0.0, 0.0), "agent": (STEP * n + 8.0, 0.0)}
    pos.update({a: (STEP * (i + 1), 0.0) for i, a in enumerate(ants)})
    resend = max(0.05, 3.0 * tc)  # above a hop's round trip
    params = ElectionParams(base="base", antennas=ants, agent="agent",
                            r_max={m: R_MAX for m in pos}, period=1000.0, resend=resend,
                            round_timeout=max(2.0, 4.0 * (3 * n + 1) * tc), gossip_period=0.5)
    net = SimNet(params, pos, seed=seed, tick=tick, faults=Faults(delay=tc, loss=loss))
    t_trig = 2.0 + 2.0 * (3 * n + 1) * tc  # the first chain has spread by then [s]
    net.run(t_trig)
    net.start["antenna-1"], net.start["antenna-2"] = pos["antenna-2"], pos["antenna-1"]
    for known in net.tables.values():  # a teleport: nobody can have heard the new places
        known.clear()
    base = net.nodes["base"]
    assert isinstance(base, ElectionNode) and base.committed is not None
    old, sent0 = base.committed.epoch, net.sent
    base._trigger("benchmark", t_trig)
    members = set(net.names)

    def done() -> bool:
        return all((nd := net.nodes[m]) is not None and nd.committed is not None
                   and nd.committed.epoch > old for m in members)

    net.run(t_trig + 60.0, stop=done)
    if not done():
        raise RuntimeError(f"n={n} tc={tc} loss={loss}: no commit within 60 s")
    start = next(t for t, node, kind, _ in net.log if kind == "round_started" and t >= t_trig)
    last = max(t for t, _, d in net.decisions if d.epoch > old)
    return last - start, net.sent - sent0


def table(ns: tuple[int, ...], tcs: tuple[float, ...], trials: int, tick: float,
          figures: dict[str, float | int | str]) -> str:
    rows = ["| antennas | T_c [s] | hops | no loss [s] | 5 % loss: median [s] | p90 [s] | "
            "msgs/round |", "|---:|---:|---:|---:|---:|---:|---:|"]
    for n in ns:
        for tc in tcs:
            clean = [one_round(n, tc, 0.0, s, tick)[0] for s in range(3)]
            lossy = [one_round(n, tc, 0.05, s, tick) for s in range(trials)]
            times = sorted(t for t, _ in lossy)
            p90 = times[min(len(times) - 1, int(0.9 * len(times)))]
            key = f"n{n}_tc{tc * 1e3:g}ms"
            figures[f"round_{key}_no_loss_s"] = statistics.median(clean)
            figures[f"round_{key}_loss5_median_s"] = statistics.median(times)
            figures[f"round_{key}_loss5_p90_s"] = p90
            rows.append(f"| {n} | {tc:g} | {3 * n + 1} | {statistics.median(clean):.3f} | "
                        f"{statistics.median(times):.3f} | {p90:.3f} | "
                        f"{statistics.median(m for _, m in lossy):.0f} |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--tick", type=float, default=0.05, help="election tick [sim s]")
    ap.add_argument("--json", metavar="PATH", help="also write the figures here")
    args = ap.parse_args()
    figures: dict[str, float | int | str] = {}
    print(table((2, 4, 7, 10, 15), (0.0, 0.01, 0.05, 0.1), args.trials, args.tick, figures))
    write_json(args.json, figures)


if __name__ == "__main__":
    main()
