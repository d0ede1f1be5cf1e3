"""The per-leg rules of :class:`~safety.rules.InputMonitor` as scalar kernels.

One pass over the six legs updates the rule's counters and marks each leg's conditions in
``legs`` (bit flags below); the return value ORs them over the legs. The rule methods
build their :class:`~safety.rules.Trip` messages from ``legs`` only when a bit is set, so
a healthy cycle costs one call. Every comparison is written so that NaN reads unhealthy.
Valid Python as written: the watchdog process runs them uncompiled (it imports no numba);
the control loop hands :class:`~safety.rules.InputMonitor` compiled ones (this package
imports nothing from ``motiond``; the compiling is the controller's).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: ``legs`` bits of :func:`transducer_kernel`
STALE = 1
OUT_OF_RANGE = 2
TOO_FAST = 4
#: the return value's bit for "every leg was finite and fresh" (the rate check may start)
ALL_KEPT = 8
#: ``legs`` bits of :func:`persistence_kernel`
DISAGREES = 1
TOO_LONG = 2
#: ``legs`` bit of :func:`beyond_kernel`: not finite or beyond the bound
BEYOND = 4


def transducer_kernel(
    lengths: Array,
    fresh: NDArray[np.bool_],
    dt: float,
    low: float,
    high: float,
    rate_max: float,
    stale_cycles: int,
    have_last: bool,
    stale: NDArray[np.int64],
    last_lengths: Array,
    rate: Array,
    legs: NDArray[np.uint8],
) -> int:
    """Staleness (cycles without a fresh sample >= ``stale_cycles``), range (``low``..``high``,
    m) and rate (``|l - l_prev| / dt`` > ``rate_max`` m/s, legs finite and fresh, once
    ``have_last``) of the six length transducers; keeps the finite fresh lengths."""
    flags = ALL_KEPT
    for i in range(6):
        bits = 0
        length = lengths[i]
        stale[i] = 0 if fresh[i] else stale[i] + 1
        if stale[i] >= stale_cycles:
            bits |= STALE
        if not (length >= low and length <= high):
            bits |= OUT_OF_RANGE
        finite = math.isfinite(length)
        if have_last:
            rate[i] = abs(length - last_lengths[i]) / dt
            if finite and fresh[i] and rate[i] > rate_max:
                bits |= TOO_FAST
        if finite and fresh[i]:
            last_lengths[i] = length
        else:
            flags &= ~ALL_KEPT
        legs[i] = bits
        flags |= bits
    return flags


def persistence_kernel(
    value: Array,
    reference: Array,
    tolerance: float,
    now: float,
    duration: float,
    since: Array,
    legs: NDArray[np.uint8],
) -> int:
    """``|value - reference| <= tolerance`` failing (NaN fails) since ``since`` (s, NaN while it
    holds) for at least ``duration`` s at ``now`` -> ``TOO_LONG``; failing at all -> ``DISAGREES``."""
    flags = 0
    for i in range(6):
        if abs(value[i] - reference[i]) <= tolerance:
            since[i] = math.nan
            legs[i] = 0
            continue
        if math.isnan(since[i]):
            since[i] = now
        bits = DISAGREES
        if now - since[i] >= duration:
            bits |= TOO_LONG
        legs[i] = bits
        flags |= bits
    return flags


def beyond_kernel(values: Array, bound: float, legs: NDArray[np.uint8]) -> int:
    """``|value| <= bound`` failing (NaN fails) -> ``BEYOND`` in ``legs``, ORed in the return
    value: a spool's feedback beyond its travel, a differential pressure beyond the relief's."""
    flags = 0
    for i in range(6):
        if abs(values[i]) <= bound:
            legs[i] = 0
        else:
            legs[i] = BEYOND
            flags = BEYOND
    return flags


class LegKernels(NamedTuple):
    """The three kernels as :class:`~safety.rules.InputMonitor` calls them."""

    transducer: Callable[..., Any]
    beyond: Callable[..., Any]
    persistence: Callable[..., Any]


#: the kernels as plain Python (the watchdog's; the tests' reference)
PLAIN = LegKernels(transducer_kernel, beyond_kernel, persistence_kernel)
