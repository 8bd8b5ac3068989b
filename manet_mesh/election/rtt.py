"""A hop's round trip as measured, for the election's resend and round timers (sans-IO).

The configured timers (`ElectionParams.resend`, `round_timeout`) are derived from the
modelled link (T_c + jitter); what they cannot know is the host: under CPU load or with
many processes a hop's real round trip grows by the middleware's and the scheduler's
delays (measured beside a CPU hog on 2 cores: a middleware delay of p99 99-120 ms of wall
time on top of the modelled T_c, 0.4-0.5 s of sim time at 4x). A resend
timer below the real round trip resends every hop (harmless, as hops are idempotent, but it
doubles the traffic of a loaded host), and a round timeout below a real round abandons
every round, so that no chain is ever decided.

The estimator is RFC 6298's (TCP's): smoothed RTT and its mean deviation, alpha 1/8 and
beta 1/4, a sample only from a hop acknowledged without a resend (Karn's rule: the Ack of a
resent hop cannot say which copy it answers). The measured timers only ever lengthen the
configured ones: `resend_after` >= `floor`, so a quiet host runs exactly as configured.
"""

from __future__ import annotations

from dataclasses import dataclass

ALPHA = 1.0 / 8.0  # RFC 6298, 2.3
BETA = 1.0 / 4.0
K = 4.0  # deviations of margin


@dataclass(slots=True)
class RttEstimator:
    srtt: float | None = None  # smoothed round trip [s]; None before the first sample
    rttvar: float = 0.0  # its mean deviation [s]
    samples: int = 0

    def sample(self, rtt: float) -> None:
        """One measured round trip [s] (negative values, a clock step, are ignored)."""
        if rtt < 0.0:
            return
        if self.srtt is None:
            self.srtt, self.rttvar = rtt, rtt / 2.0
        else:
            self.rttvar = (1.0 - BETA) * self.rttvar + BETA * abs(self.srtt - rtt)
            self.srtt = (1.0 - ALPHA) * self.srtt + ALPHA * rtt
        self.samples += 1

    def rto(self, floor: float) -> float:
        """How long to wait for an Ack before resending [s]: srtt + 4 rttvar, at least
        `floor` (the configured resend)."""
        if self.srtt is None:
            return floor
        return max(floor, self.srtt + K * self.rttvar)
