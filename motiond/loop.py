"""The fixed-rate loop runner (docs/control.md): absolute deadlines, timing statistics, real-time setup.

The runner owns the clock; the cycle itself (:class:`motiond.controller.Controller`) is pure.
Deadlines are ``t0 + k·period`` (never ``sleep(period)``), a cycle that misses its next
deadline is an overrun and the missed deadlines are skipped, not caught up in a burst.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

PR_SET_TIMERSLACK = 29
MCL_CURRENT, MCL_FUTURE = 1, 2


@dataclass(slots=True)
class LoopStats:
    """Ring buffers of the last ``size`` cycles' period error and compute time (s)."""

    size: int = 10_000
    period_error: Array = field(init=False)
    compute: Array = field(init=False)
    cycles: int = 0
    overruns: int = 0

    def __post_init__(self) -> None:
        self.period_error = np.zeros(self.size)
        self.compute = np.zeros(self.size)

    def record(self, period_error: float, compute: float, overran: bool) -> None:
        """One cycle: lateness of the wake-up after its deadline and the controller's work (s)."""
        i = self.cycles % self.size
        self.period_error[i] = period_error
        self.compute[i] = compute
        self.cycles += 1
        if overran:
            self.overruns += 1

    def summary(self, rate_hz: float, last: int | None = None) -> dict[str, Any]:
        """Percentiles over the buffered cycles, or the ``last`` N of them (s); off the hot path."""
        n = min(self.cycles, self.size)
        if n == 0:
            return {
                "rate_hz": rate_hz,
                "period_error_p99_s": 0.0,
                "compute_p50_s": 0.0,
                "overruns": 0,
            }
        if last is not None and last < n:
            end = self.cycles % self.size
            idx = np.arange(end - last, end) % self.size
            err, comp = np.abs(self.period_error[idx]), self.compute[idx]
        else:
            err = np.abs(self.period_error[:n])
            comp = self.compute[:n]
        p = np.percentile(err, [50, 99, 99.9])
        return {
            "rate_hz": rate_hz,
            "period_error_p50_s": float(p[0]),
            "period_error_p99_s": float(p[1]),
            "period_error_p999_s": float(p[2]),
            "period_error_max_s": float(err.max()),
            "compute_p50_s": float(np.median(comp)),
            "compute_p99_s": float(np.percentile(comp, 99)),
            "overruns": self.overruns,
            "cycles": self.cycles,
        }


@dataclass(slots=True)
class RealtimeOptions:
    """What the runner asks of the OS (each optional, failures become warnings)."""

    fifo_priority: int = 0  # 0: SCHED_OTHER
    cpu_affinity: tuple[int, ...] = ()
    lock_memory: bool = False
    cpu_dma_latency: bool = True
    timer_slack_ns: int = 1_000
    freeze_gc: bool = True


class RealtimeSetup:
    """Context manager applying :class:`RealtimeOptions`; ``warnings`` lists what failed."""

    def __init__(self, options: RealtimeOptions) -> None:
        self.options = options
        self.warnings: list[str] = []
        self._dma_fd: int | None = None
        self._gc_was_enabled = gc.isenabled()

    def __enter__(self) -> RealtimeSetup:
        o = self.options
        libc_name = ctypes.util.find_library("c")
        libc = ctypes.CDLL(libc_name, use_errno=True) if libc_name else None
        if (
            o.timer_slack_ns > 0
            and libc is not None
            and libc.prctl(PR_SET_TIMERSLACK, o.timer_slack_ns, 0, 0, 0) != 0
        ):
            self.warnings.append(f"timer slack: {os.strerror(ctypes.get_errno())}")
        if o.cpu_affinity:
            try:
                os.sched_setaffinity(0, o.cpu_affinity)
            except OSError as exc:
                self.warnings.append(f"cpu affinity {o.cpu_affinity}: {exc.strerror}")
        if o.lock_memory and libc is not None and libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            self.warnings.append(f"mlockall: {os.strerror(ctypes.get_errno())}")
        if o.cpu_dma_latency:
            try:
                self._dma_fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
                os.write(self._dma_fd, struct.pack("i", 0))
            except OSError as exc:
                self.warnings.append(f"/dev/cpu_dma_latency: {exc.strerror}")
                self._dma_fd = None
        if o.fifo_priority > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(o.fifo_priority))
            except OSError as exc:
                self.warnings.append(f"SCHED_FIFO {o.fifo_priority}: {exc.strerror}")
        if o.freeze_gc:
            gc.collect()
            gc.freeze()
            gc.disable()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.options.freeze_gc:
            gc.unfreeze()
            if self._gc_was_enabled:
                gc.enable()
        if self.options.fifo_priority > 0:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        if self._dma_fd is not None:
            os.close(self._dma_fd)
            self._dma_fd = None


def missed_periods(since: float, period: float, cap: int) -> int:
    """Deadlines skipped between two cycles ``since`` s apart (``period`` s each; 0 up to 1.5
    periods, or for a NaN), at most ``cap``: what :func:`run_fixed_rate` skipped, for a
    component that advances one period per call and catches up."""
    if not since > 1.5 * period:
        return 0
    return min(int(since / period + 0.5) - 1, cap)


def run_fixed_rate(
    cycle: Callable[[float, bool], float | None],
    period: float,
    stats: LoopStats,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> None:
    """Call ``cycle(now, overran)`` on absolute deadlines ``t0 + k·period`` until it returns None.

    ``cycle`` returns the seconds of its run that were not the controller's own work (the
    driver's read and write, e.g. the simulated plant's step), which the compute time
    excludes. ``overran``: the previous cycle ended after the next deadline.
    """
    start = clock()
    k = 0
    overran = False
    while True:
        deadline = start + k * period
        now = clock()
        if deadline > now:
            sleep(deadline - now)
            now = clock()
        excluded = cycle(now, overran)
        if excluded is None:
            return
        end = clock()
        k += 1
        overran = end > start + k * period
        if overran:  # skip the deadlines already missed
            k = int((end - start) / period) + 1
        stats.record(now - deadline, end - now - excluded, overran)
