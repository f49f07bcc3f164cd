"""How late the bus process wakes up, measured inside it, so the wire model does not
count it as wire time.

A real Dynamixel wire has no sleeping process. The bus does: it waits in the
kernel for the client's bytes and for the moment a reply is due, and a
sleeping process runs later than the event that wakes it. That lateness grows
with the sleep (a virtual CPU that idles longer halts deeper: ~20 us after a
0.1 ms sleep, ~160 us after 50 ms on a 2-core VM with ``haltpoll``), so every
timed wait of the bus records how much later than asked it woke, by class of
sleep length (an idle bus waits short and long in turn to keep both classes
measured). The bus then

- dates a request that woke it that much earlier (a low quantile: it may
  not answer early), and
- stops sleeping a little before a reply is due and polls the rest (a high
  quantile of the short-sleep lateness: the reply must rarely be late, and
  the poll must stay short, for it holds a CPU the pty's kernel worker and
  the client need on a small machine).
"""

from __future__ import annotations

import collections
import itertools

#: A sleep at least this long counts as a long one (deeper idle), s.
LONG_SLEEP_S = 10e-3
#: Lateness samples kept per class.
SAMPLES = 128
#: Quantile of the lateness taken out of a request's arrival time.
WAKE_QUANTILE = 0.1
#: Quantile of the short-sleep lateness the final poll before a reply covers.
SPIN_QUANTILE = 0.95
#: Bounds and margin of that poll, s.
SPIN_MIN_S, SPIN_MAX_S, SPIN_MARGIN_S = 30e-6, 300e-6, 20e-6
#: The poll before any lateness was measured, s.
SPIN_DEFAULT_S = 200e-6
#: Timed waits of an idle bus, in turn: each one that runs out is a sample (the
#: bus still wakes at once for a byte or a control request), s.
IDLE_WAITS_S = (1e-3, 3e-3, 20e-3, 100e-3)


def _quantile(values, q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class HostLatency:
    """The wake-up lateness of the bus process, as measured so far."""

    def __init__(self):
        self._lateness = {False: collections.deque(maxlen=SAMPLES),
                          True: collections.deque(maxlen=SAMPLES)}
        self._idle_waits = itertools.cycle(IDLE_WAITS_S)

    def idle_wait_s(self) -> float:
        """How long an idle bus waits next, s (short and long sleeps in turn, so both
        classes keep fresh samples as the machine's load changes)."""
        return next(self._idle_waits)

    def record_wait(self, asked_s: float, slept_s: float) -> None:
        """A timed wait of ``asked_s`` that ran out after ``slept_s``."""
        self._lateness[asked_s >= LONG_SLEEP_S].append(max(0.0, slept_s - asked_s))

    def wake_s(self, blocked_s: float) -> float:
        """How late the process likely woke after blocking ``blocked_s`` (at most that), s."""
        samples = self._lateness[blocked_s >= LONG_SLEEP_S]
        if not samples or blocked_s <= 0.0:
            return 0.0
        return min(blocked_s, _quantile(samples, WAKE_QUANTILE))

    def spin_s(self) -> float:
        """How long before a reply is due the bus stops sleeping and polls, s."""
        samples = self._lateness[False]
        if not samples:
            return SPIN_DEFAULT_S
        return min(SPIN_MAX_S, max(SPIN_MIN_S, _quantile(samples, SPIN_QUANTILE)
                                   + SPIN_MARGIN_S))

    def figures(self) -> dict[str, float]:
        """The estimates in use, s: wake-up after a short and a long sleep, final poll."""
        return {"wake_short_s": self.wake_s(LONG_SLEEP_S / 2),
                "wake_long_s": self.wake_s(10 * LONG_SLEEP_S),
                "reply_spin_s": self.spin_s()}
