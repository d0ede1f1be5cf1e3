"""The in-process simulated plant as a driver (docs/architecture.md): ``driver: {name: sim}``.

Each ``write()`` advances the plant (:class:`sim.plant.Plant`) by one control period with
the outputs it is given; ``read()`` returns the plant's latest DAQ readings as
:class:`~drivers.base.DriverInputs`. The loop calls read, then write, so the plant runs in
lockstep with the loop: as fast as the caller calls it (tests, benchmarks) or in real time
under ``motiond run``. Like the DAQ, it drops the isolation valves by itself when the enable
is not refreshed within ``timing.deadman_timeout`` and keeps them dropped until the enable
is written False once (re-armed).

Once :meth:`SimDriver.enable_sink` has been asked (the daemon does, to start the watchdog),
the plant's isolation is the loop's isolation output AND the watchdog's enable, read from a
shared-memory slot (:class:`safety.enable.ShmEnableSource`) with the same dead-man on wall
time (``time.monotonic()``): the simulation shows what the real DAQ would. Without it
(lockstep runs, no watchdog) the loop's output alone decides.

Each sample is stamped with the plant's own sample clock (``stamp`` = the clock at start +
plant time), as a real DAQ stamps its frames, so two samples are always as far apart in
stamp as in motion, whatever the wall clock did between the writes (a stall must not look
like a leg moving at many m/s). The plant keeps to the caller's clock as a real one keeps to
time: a write that comes more than one period after the last (the loop skipped deadlines)
advances it by the periods missed too, the outputs held over them as the valves hold them,
up to ``CATCH_UP`` periods; a longer stall leaves the plant's clock behind by the rest. The
dead-man runs on the wall clock.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from drivers.base import Driver, DriverInputs, DriverOutputs, FaultInjector
from motiond.config import Config
from motiond.loop import missed_periods
from safety.enable import ShmEnableSource
from safety.shm import slot_name


class SimDriver(Driver, FaultInjector):
    """The simulated hydraulic plant behind the driver interface."""

    #: at most this many periods the caller's clock ran ahead are caught up in one write
    CATCH_UP = 4

    name = "sim"

    @classmethod
    def validate_options(cls, options: dict[str, Any]) -> None:
        """``driver.options`` of the sim driver: ``seed`` (integer >= 0), ``compiled`` (bool),
        ``relative_pose`` (six numbers, m and rad).
        ValueError names the key and what was expected."""
        for key, value in options.items():
            if key == "seed":
                if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                    raise ValueError(f"seed: expected an integer >= 0, got {value!r}")
            elif key == "compiled":
                if not isinstance(value, bool):
                    raise ValueError(f"compiled: expected true or false, got {value!r}")
            elif key == "relative_pose":
                if (
                    not isinstance(value, list)
                    or len(value) != 6
                    or not all(
                        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                        for x in value
                    )
                ):
                    raise ValueError(
                        f"relative_pose: expected six finite numbers (m, rad), got {value!r}"
                    )
            else:
                raise ValueError(
                    f"{key}: unknown option; expected one of compiled, relative_pose, seed "
                    "(the DAQ dead-man is timing.deadman_timeout)"
                )

    def __init__(
        self,
        config: Config,
        *,
        seed: int | None = None,
        compiled: bool = True,
        clock: Callable[[], float] | None = None,
        relative_pose: list[float] | None = None,
    ) -> None:
        from sim.plant import Plant

        self.plant = Plant(config, seed=seed, compiled=compiled, relative_pose=relative_pose)
        # one step and back: numba compiles (or loads its cache) on the first call, which must
        # not happen in the loop's first cycle (it would stall past the dead-man)
        self.plant.step(np.zeros(6), False, 1.0 / config.loop.rate_hz)
        self.plant.reset(relative_pose)
        self.period = 1.0 / config.loop.rate_hz
        self._clock = clock if clock is not None else time.monotonic
        self.config = config
        self.deadman_timeout = config.timing.deadman_timeout
        self._enable: ShmEnableSource | None = None
        self._enable_seen = False  # the watchdog's enable read True since isolation was asked
        self._inputs = DriverInputs()
        self._last_counters = np.full(6, -1, dtype=np.int64)
        self._last_write: float | None = None
        self.deadman_dropped = False
        self._closed = False
        self._clock_start = self._clock()  # the sample clock's zero, on the caller's clock
        self._fill(self.plant.read())

    def _fill(self, readings: Any) -> None:
        inp = self._inputs
        inp.stamp = self._clock_start + self.plant.t  # the plant's sample clock
        inp.actuator_lengths[:] = readings.lengths
        counters = np.asarray(readings.length_counters)
        np.not_equal(counters, self._last_counters, out=inp.lengths_fresh)
        self._last_counters[:] = counters
        inp.pressure_diff[:] = readings.pressure_diff
        inp.spool_feedback[:] = readings.spool_feedback
        inp.supply_pressure = readings.supply_pressure
        inp.fluid_temperature_c = readings.fluid_temperature_c
        sw, out = readings.switches, inp.switches
        out.chicken[0] = sw.chicken_switch_1
        out.chicken[1] = sw.chicken_switch_2
        out.actuator_limit[:] = sw.actuator_limit
        out.platform_limit = sw.platform_limit_chain
        out.pressure_filter = sw.pressure_filter
        out.pilot_filter = sw.pilot_filter
        out.fluid_temperature = sw.fluid_temperature
        out.fluid_level = sw.fluid_level
        out.home_button = sw.home_button
        inp.sequence += 1

    def read(self) -> DriverInputs:
        """The latest readings (from the last step)."""
        return self._inputs

    def write(self, outputs: DriverOutputs) -> None:
        """Advance the plant by one period with these outputs, and by the periods missed
        since the last write (at most ``CATCH_UP``) with them held (module docstring)."""
        now = self._clock()
        periods = 1
        if self._last_write is not None:
            since = now - self._last_write
            if not (since <= self.deadman_timeout):
                self.deadman_dropped = True
            periods += missed_periods(since, self.period, self.CATCH_UP)
        self._last_write = now
        if not outputs.isolation:
            self.deadman_dropped = False
            self._enable_seen = False
        isolation = outputs.isolation and not self.deadman_dropped
        if isolation and self._enable is not None:
            if self._enable.enabled(time.monotonic(), self.deadman_timeout):
                self._enable_seen = True
            else:  # not granted yet (engage), or lapsed / withdrawn: latched until re-armed
                self.deadman_dropped = self._enable_seen
                isolation = False
        self._inputs.isolation_feedback = isolation
        for _ in range(periods):
            readings = self.plant.step(
                outputs.spool_command, isolation, self.period, shutdown=outputs.power_unit_shutdown
            )
        self._fill(readings)

    def enable_sink(self) -> tuple[str, dict[str, Any]]:
        """``("shm", {"name": ...})``: the slot the watchdog writes its enable into. The first
        call creates it (a fresh name, or ``motiond-<prefix>-enable`` when the watchdog runs
        as its own unit, ``watchdog.start: false``) and from then on the plant's isolation
        needs the watchdog's enable too."""
        if self._enable is None:
            name = (
                None
                if self.config.watchdog.start
                else slot_name(self.config.zenoh.prefix, "enable")
            )
            self._enable = ShmEnableSource(name)
        return "shm", {"name": self._enable.name}

    def close(self) -> None:
        """Write the safe outputs (isolation off, spools 0) once, then
        release the enable slot; idempotent."""
        if not self._closed:
            self._closed = True
            self.write(DriverOutputs())
        if self._enable is not None:
            self._enable.close()
            self._enable = None

    def inject_fault(self, name: str, params: dict[str, Any]) -> dict[str, Any]:
        """A plant fault by name (:mod:`sim.faults`); FaultError (a ValueError) names bad input."""
        fault = self.plant.inject(name, **params)
        return {"fault": fault.name, **fault.params}

    def clear_faults(self) -> None:
        """Clear every injected fault."""
        self.plant.clear()

    def describe(self) -> dict[str, Any]:
        """Name, integration and seed."""
        return {"name": self.name, "compiled": self.plant.compiled}
