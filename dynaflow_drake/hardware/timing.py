"""Timing of a fixed-rate loop (the link's, the emulator's) and the real-time scheduling it asks for.

`LoopTimer.cycle(start, deadline)` per cycle and `LoopTimer.packet(t)` per packet of the stream
watched (the link: states received; the emulator: states sent). `summary()` gives, over the whole
run: the cycle period, the jitter |interval - period|, the lateness of each start behind its
deadline, missed deadlines (a start more than one period late, so a send slot was lost), and the
packet gaps longer than `gap_s`, each put down to one side: this loop's own (it did not run for
that long) or the peer's (it kept cycling; the peer sent nothing to read or answer). Percentiles
come from fixed 5 us bins, so a run of any length costs the same memory.
"""

from __future__ import annotations

import gc
import os

import numpy as np

BIN_S = 5e-6
SPAN_S = 0.2  # longer values land in the last bin (the max is kept exactly)
MAX_GAPS_KEPT = 1000
WORST_GAPS = 5


class Histogram:
    """Counts of non-negative durations in BIN_S bins; percentiles to one bin."""

    def __init__(self):
        self.counts = np.zeros(int(SPAN_S / BIN_S) + 1, dtype=np.int64)
        self.n, self.total, self.max = 0, 0.0, 0.0

    def add(self, x: float) -> None:
        self.counts[min(int(x / BIN_S), len(self.counts) - 1)] += 1
        self.n += 1
        self.total += x
        self.max = max(self.max, x)

    def summary_ms(self, mean: bool = False) -> dict:
        if not self.n:
            return {}
        cum = np.cumsum(self.counts)
        out = {f"p{q}": round(min(self.max, (np.searchsorted(cum, q / 100 * self.n) + 1) * BIN_S) * 1e3, 3) for q in (50, 99)}
        return ({"mean": round(self.total / self.n * 1e3, 4)} if mean else {}) | out | {"max": round(self.max * 1e3, 3)}


class LoopTimer:
    """See the module docstring. `sides`: names of (this loop, its peer) in the gap counts."""

    def __init__(self, period: float, gap_s: float, stale_s: float, sides: tuple[str, str] = ("link", "robot")):
        self.period, self.gap_s, self.stale_s, self.sides = period, gap_s, stale_s, sides
        self.interval, self.jitter, self.lateness, self.packet_gap = Histogram(), Histogram(), Histogram(), Histogram()
        self.cycles = self.missed = 0
        self.gap_counts = {s: 0 for s in sides}
        self.stale_counts = {s: 0 for s in sides}
        self.gaps: list[tuple[float, float, str]] = []  # (start, length, side), the first MAX_GAPS_KEPT
        self.t0: float | None = None
        self._last_start: float | None = None
        self._last_rx: float | None = None
        self._pause = 0.0  # longest interval between two of our cycles since the last packet

    def cycle(self, start: float, deadline: float) -> None:
        late = max(0.0, start - deadline)
        if self._last_start is None:
            self.t0 = start
        else:
            interval = start - self._last_start
            self.interval.add(interval)
            self.jitter.add(abs(interval - self.period))
            self._pause = max(self._pause, interval)
        self.lateness.add(late)
        self.missed += late > self.period
        self.cycles += 1
        self._last_start = start

    def packet(self, t: float) -> None:
        if self._last_rx is not None:
            gap = t - self._last_rx
            self.packet_gap.add(gap)
            if gap > self.gap_s:
                pause = max(self._pause, t - self._last_start) if self._last_start is not None else gap
                side = self.sides[0] if pause > self.gap_s else self.sides[1]
                self.gap_counts[side] += 1
                self.stale_counts[side] += gap > self.stale_s
                if len(self.gaps) < MAX_GAPS_KEPT:
                    self.gaps.append((self._last_rx, gap, side))
        self._last_rx, self._pause = t, 0.0

    def summary(self) -> dict:
        t0 = self.t0 or 0.0
        worst = sorted(self.gaps, key=lambda g: -g[1])[:WORST_GAPS]
        return {
            "cycles": self.cycles, "period_ms": self.interval.summary_ms(mean=True), "jitter_ms": self.jitter.summary_ms(),
            "lateness_ms": self.lateness.summary_ms(), "missed_deadlines": self.missed,
            "packet_gap_ms": self.packet_gap.summary_ms(),
            f"packet_gaps_over_{self.gap_s * 1e3:g}ms": dict(self.gap_counts),
            f"packet_gaps_over_{self.stale_s * 1e3:g}ms": dict(self.stale_counts),
            "worst_packet_gaps": [{"at_s": round(t - t0, 3), "ms": round(g * 1e3, 2), "side": s} for t, g, s in worst],
            "t0_monotonic": t0,
        }


def request_nice(nice: int) -> tuple[str, dict[int, int]]:
    """Set the nice value of every thread of this process (Linux nice values are per thread: the
    planner's thread pools too); returns (what it got, in words; {thread id: its value before})."""
    tids = [int(t) for t in os.listdir("/proc/self/task")] if os.path.isdir("/proc/self/task") else [0]
    before: dict[int, int] = {}
    for tid in tids:
        try:
            old = os.getpriority(os.PRIO_PROCESS, tid)
            os.setpriority(os.PRIO_PROCESS, tid, nice)
        except ProcessLookupError:  # the thread has ended
            continue
        except OSError as e:  # lowering it needs CAP_SYS_NICE or an RLIMIT_NICE
            restore_nice(before)
            return f"nice {old} (nice {nice} refused: {e.strerror})", {}
        before[tid] = old
    return f"nice {nice} ({len(before)} threads)", before


def restore_nice(before: dict[int, int]) -> None:
    """Undo request_nice (threads that have ended are skipped)."""
    for tid, old in before.items():
        try:
            os.setpriority(os.PRIO_PROCESS, tid, old)
        except OSError:
            pass


def request_realtime(priority: int) -> str:
    """Ask for SCHED_FIFO `priority` for this process (0: do not ask) and stop the cyclic garbage collector
    (its pauses are the loop's, and the loop makes no reference cycles); returns what it got, in words."""
    gc.freeze()
    gc.disable()
    if priority <= 0:
        return "SCHED_OTHER (realtime_priority 0: not asked)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as e:  # no permission (EPERM), or a platform without SCHED_FIFO
        return f"SCHED_OTHER (SCHED_FIFO {priority} refused: {getattr(e, 'strerror', None) or e})"
    return f"SCHED_FIFO {priority}"
