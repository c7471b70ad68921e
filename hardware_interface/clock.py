"""Wall-clock pacing and cycle statistics for the deployment processes (no pydrake).

Both ``deploy`` and ``emulate`` run a fixed-period loop: cycle ``k`` is due at
``start + k * period`` on ``time.monotonic()`` (Linux ``CLOCK_MONOTONIC``, one clock shared
by every process of the host). :class:`Pacer` sleeps until a cycle is due and records, per
cycle, when it was due, when it really began and how long its work took, so the cycle
period, its jitter and the missed deadlines are measured where they happen rather than
inferred. A late cycle is run at once and no cycle is skipped: after a stall the missed
cycles run back to back, as Drake's ``Simulator.set_target_realtime_rate`` catches up, so
simulated time stays tied to the wall clock. That is what keeps the emulator's robot time
and deploy's clock together (re-anchoring deploy's schedule after a stall instead would
leave its clock behind the robot's for good: its measurements would then be newer than it
believes).

Units: seconds everywhere; the statistics report milliseconds and say so in their names.
"""

from __future__ import annotations

import math
import time

import numpy as np


def now() -> float:
    """The shared monotonic clock [s] (``CLOCK_MONOTONIC`` on Linux)."""
    return time.monotonic()


class Pacer:
    """Runs cycle ``k`` no earlier than ``start + k * period_s`` of :func:`now`.

    Usage::

        pacer = Pacer(0.004)
        pacer.start()
        for k in range(n):
            pacer.wait(k)   # sleeps until cycle k is due, records its start
            ...             # the cycle's work
            pacer.done()    # records its end

    Args:
        period_s: the cycle period [s].
    """

    def __init__(self, period_s: float):
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be positive, got {period_s}")
        self.period_s = float(period_s)
        self.start_s: float | None = None
        self._dues: list[float] = []
        self._starts: list[float] = []
        self._ends: list[float] = []

    def start(self, at: float | None = None) -> float:
        """Sets the instant of cycle 0 (default: now); returns it."""
        self.start_s = now() if at is None else float(at)
        self._dues.clear()
        self._starts.clear()
        self._ends.clear()
        return self.start_s

    def due(self, k: int) -> float:
        """When cycle ``k`` is due [s, monotonic]."""
        if self.start_s is None:
            raise RuntimeError("Pacer.start() first")
        return self.start_s + k * self.period_s

    def wait(self, k: int) -> float:
        """Sleeps until cycle ``k`` is due (not at all when late); returns the start time."""
        due = self.due(k)
        sleep_until(due)
        t = now()
        self._dues.append(due)
        self._starts.append(t)
        return t

    def begin(self, k: int, due: float | None = None) -> float:
        """Records cycle ``k`` as begun now, without waiting: for a loop started by an event
        (a datagram's arrival). ``due``: when it was due [s] (default: now)."""
        t = now()
        if self.start_s is None:
            self.start(t)
        self._dues.append(t if due is None else float(due))
        self._starts.append(t)
        return t

    def done(self) -> float:
        """Marks the end of the current cycle's work; returns that time."""
        t = now()
        self._ends.append(t)
        return t

    def records(self) -> tuple[np.ndarray, np.ndarray]:
        """(starts, ends) of the completed cycles [s, monotonic]."""
        n = len(self._ends)
        return np.asarray(self._starts[:n]), np.asarray(self._ends[:n])

    def statistics(self) -> dict:
        """:func:`cycle_statistics` of the cycles run so far."""
        starts, ends = self.records()
        return cycle_statistics(starts, ends, self.period_s, self._dues[: starts.size])


def sleep_until(t: float) -> None:
    """Sleeps until :func:`now` reaches ``t`` [s] (not at all when it has)."""
    remaining = t - now()
    if remaining > 0.0:
        time.sleep(remaining)


def _percentiles_ms(values) -> dict:
    x = np.asarray(values, float)
    if x.size == 0:
        return {"p50_ms": None, "p99_ms": None, "max_ms": None}
    return {
        "p50_ms": float(1e3 * np.percentile(x, 50)),
        "p99_ms": float(1e3 * np.percentile(x, 99)),
        "max_ms": float(1e3 * np.max(x)),
    }


def cycle_statistics(starts, ends, period_s: float, dues=None) -> dict:
    """Period, jitter and compute time of a run of cycles.

    Args:
        starts, ends: per cycle, when its work began and ended [s, monotonic], in order.
        period_s: the nominal period [s].
        dues: per cycle, when it was due [s]; default ``starts[0] + k period_s``.

    Returns a JSON-ready dict: ``cycles``; ``period`` (p50/p99/max of ``diff(starts)``);
    ``jitter`` (the same of ``|diff(starts) - period_s|``); ``compute`` (``ends - starts``);
    ``missed_deadlines``: cycles whose work ended after the next cycle was due;
    ``late_starts``: cycles that began more than half a period after they were due.
    """
    starts = np.asarray(starts, float).reshape(-1)
    ends = np.asarray(ends, float).reshape(-1)
    if starts.shape != ends.shape:
        raise ValueError(f"starts {starts.shape} and ends {ends.shape} differ")
    n = starts.size
    periods = np.diff(starts)
    compute = _percentiles_ms(ends - starts)
    compute["median_ms"] = compute["p50_ms"]
    out = {
        "cycles": int(n),
        "nominal_period_ms": 1e3 * float(period_s),
        "period": _percentiles_ms(periods),
        "jitter": _percentiles_ms(np.abs(periods - period_s)),
        "compute": compute,
        "missed_deadlines": 0,
        "late_starts": 0,
    }
    if n:
        due = (starts[0] + period_s * np.arange(n) if dues is None
               else np.asarray(dues, float).reshape(-1))
        out["missed_deadlines"] = int(np.sum(ends > due + period_s))
        out["late_starts"] = int(np.sum(starts > due + 0.5 * period_s))
    return out


def monotonic_of_sim_time(t_capture: float, t_now: float, monotonic_now: float) -> float:
    """A simulated instant on the shared clock: ``monotonic_now - (t_now - t_capture)`` [s].

    Used by a sender whose own clock is a Simulator paced to the wall clock (the emulator):
    the age of the instant is the same on both clocks.
    """
    return float(monotonic_now) - (float(t_now) - float(t_capture))


def sim_time_of_monotonic(monotonic_capture: float, t_now: float, monotonic_now: float
                          ) -> float:
    """A shared-clock instant in a receiver's Simulator clock (PROTOCOL.md section 3).

    ``t_now - max(0, monotonic_now - monotonic_capture)``: the instant's age on the shared
    clock, subtracted from the receiver's current simulated time. A capture stamped in the
    future (a clock that is not shared) is clamped to ``t_now``.
    """
    age = max(0.0, float(monotonic_now) - float(monotonic_capture))
    return float(t_now) - age
