"""The in-loop safety rules of docs/safety.md as a small state machine over plain numbers.

:class:`InputMonitor` takes one sample per cycle (lengths, spool command and feedback, supply
pressure, switches, frame faults, FK and conditioning results) and returns the conditions
that are active now, each a :class:`Trip` with its reaction, cause and values. It owns only
counters and the previous sample; it never does I/O. Units SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from safety import _legs
from safety._legs import PLAIN, LegKernels

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class Reaction(StrEnum):
    """What a trip asks for (docs/safety.md)."""

    ISOLATE = "isolate"  # isolation valves off at once (stop in place)
    PARK = "park"  # controlled park while the accumulators still hold
    PARK_SHUTDOWN = "park_shutdown"  # controlled park, then hydraulic shutdown request
    STOP_PARK = "stop_park"  # controlled stop, then park
    WARNING = "warning"  # an event, nothing latches

    @property
    def severity(self) -> int:
        """Higher wins when several trips are active."""
        return _SEVERITY[self]


_SEVERITY = {
    Reaction.WARNING: 0,
    Reaction.STOP_PARK: 1,
    Reaction.PARK: 2,
    Reaction.PARK_SHUTDOWN: 3,
    Reaction.ISOLATE: 4,
}


#: every trip name the rules below produce (the state object reports them; a test checks the list)
TRIP_NAMES = (
    "bad_frame",
    "transducer_stale",
    "transducer_range",
    "transducer_rate",
    "spool_feedback",
    "chicken_switch",
    "actuator_limit",
    "platform_limit",
    "fluid_level",
    "fluid_temperature",
    "pressure_filter",
    "pilot_filter",
    "supply_pressure_high",
    "supply_pressure_low",
    "fk_failure",
    "singularity",
    "output_stale",
    "isolation_lost",
    "pressure_reading",
    "supply_reading",
    "temperature_reading",
    "spool_command_invalid",
    "sample_stamp",
    "tracking_error",
    "bus_off",
    "bus_error_passive",
    "watchdog_lost",
    "watchdog_trip",
)


@dataclass(frozen=True, slots=True)
class Trip:
    """An active safety condition: ``name`` (stable identifier), its reaction, a one-line
    reason naming the actuator or switch, and the values that caused it."""

    name: str
    reaction: Reaction
    reason: str
    values: dict[str, Any] = field(default_factory=dict)
    #: also ask for the hydraulic power unit to stop (fluid may be escaping)
    shutdown: bool = False


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """Thresholds of docs/parameters.md in SI; built by the daemon from its config."""

    length_min: float = 1.778
    length_max: float = 3.150
    transducer_margin: float = 0.010
    transducer_rate_max: float = 2.0
    transducer_stale_cycles: int = 3
    spool_tolerance: float = 0.10
    spool_tolerance_time: float = 0.020
    supply_pressure_low: float = 1600 * 6894.757293168
    supply_pressure_high: float = 2600 * 6894.757293168
    condition_trip: float = 60.0
    filter_reaction: Reaction = Reaction.WARNING
    # plausible ranges of the analog channels (docs/safety.md): beyond them a reading is a
    # broken channel, not a value. |Pc - Ps| cannot exceed the relief setting (Pc and Ps both
    # lie in 0..relief): 2300 psi relief plus margin
    pressure_diff_plausible: float = 3000 * 6894.757293168  # Pa, |blind - rod end|
    supply_pressure_plausible_min: float = -50 * 6894.757293168  # Pa (noise around tank)
    supply_pressure_plausible_max: float = 5000 * 6894.757293168  # Pa (transducer range)
    fluid_temperature_plausible_min: float = -30.0  # °C
    fluid_temperature_plausible_max: float = 130.0  # °C
    spool_feedback_plausible: float = 1.05  # fraction of stroke (the spool's travel is ±1)
    tracking_tolerance: float = 0.040  # m, |length setpoint - length| ...
    tracking_time: float = 0.050  # s, ... for this long, valves on
    output_timeout: float = 0.050  # s without a fresh output while energised -> isolate


def _actuators(mask: NDArray[Any]) -> list[int]:
    """The 1-based actuator numbers where ``mask`` is nonzero."""
    return [int(i) + 1 for i in np.flatnonzero(mask)]


def _not_plausible(values: Array, scale: float, unit: str) -> str:
    """``not finite`` when any value is NaN or infinite, else the values in ``unit``."""
    if not np.all(np.isfinite(values)):
        return "not finite"
    return "reads " + ", ".join(f"{v * scale:.3g} {unit}" for v in values)


class InputMonitor:
    """Evaluates the rules every cycle; keeps counters for rates, staleness and durations."""

    __slots__ = (
        "_have_last",
        "_kernels",
        "_last_lengths",
        "_last_output",
        "_last_stamp",
        "_legs",
        "_rates",
        "_spool_bad_since",
        "_stale",
        "_tracking_bad_since",
        "interval",
        "limits",
    )

    def __init__(
        self, limits: SafetyLimits, period: float = 0.001, kernels: LegKernels = PLAIN
    ) -> None:
        """``kernels``: the per-leg rules (:mod:`safety._legs`), plain Python unless the
        caller compiled them (the control loop does; the watchdog process does not)."""
        self.limits = limits
        #: the last good interval between samples (s); starts at the loop period
        self.interval = period
        self._last_stamp = math.nan
        self._last_lengths = np.zeros(6)
        self._have_last = False
        self._stale = np.zeros(6, dtype=np.int64)
        self._spool_bad_since = np.full(6, math.nan)
        self._tracking_bad_since = np.full(6, math.nan)
        self._last_output = math.nan
        self._rates = np.zeros(6)
        self._legs = np.zeros(6, dtype=np.uint8)
        self._kernels = kernels

    @property
    def kernels(self) -> LegKernels:
        """The per-leg rules' kernels in use."""
        return self._kernels

    @property
    def sample_time(self) -> float:
        """The sample clock (s): the last finite DAQ stamp (NaN before the first one). The
        rules that time a physical response (a spool following its command, a leg its
        setpoint) run on it, not on the wall clock: a loop that wakes late must not count
        its own lateness as the valve's (the in-process plant advances one period per
        write), while the deadlines (heartbeat, dead-man, fresh output) stay on wall time."""
        return self._last_stamp

    def reset(self) -> None:
        """Forget history (after a reset of the machine)."""
        self._have_last = False
        self._stale[:] = 0
        self._spool_bad_since[:] = math.nan
        self._tracking_bad_since[:] = math.nan
        self._last_output = math.nan

    def check_stamp(self, stamp: float, new_data: bool = True) -> list[Trip]:
        """The sample's stamp (s): not finite, repeated or going backwards -> isolate.

        ``new_data``: the sample carries a fresh reading (any transducer fresh). A repeated
        stamp on a sample without fresh data is a missed sample, which the staleness rule
        counts; with fresh data it is a clock fault. A good stamp updates :attr:`interval`; a
        bad one leaves it at the last good interval, so the rate check never switches itself
        off. A finite stamp is remembered even when it went backwards (a DAQ clock that
        jumped back trips once, not for ever)."""
        last = self._last_stamp
        if not math.isfinite(stamp):
            problem = "not finite"
        elif stamp == last and not new_data:
            return []
        elif math.isnan(last):
            self._last_stamp = stamp
            return []
        else:
            self._last_stamp = stamp
            dt = stamp - last
            if dt > 0.0:
                self.interval = dt
                return []
            problem = "repeated" if dt == 0.0 else "going backwards"
        return [
            Trip(
                "sample_stamp",
                Reaction.ISOLATE,
                f"DAQ sample stamp {problem} ({stamp!r} s after {last!r} s)",
                {"stamp": stamp, "previous": last},
            )
        ]

    def check_transducers(
        self, lengths: Array, fresh: BoolArray, dt: float, frame_faults: list[str]
    ) -> list[Trip]:
        """Out of range (limits ± margin), implausible rate, stale, bad frames -> isolate.

        ``dt``: the interval since the previous sample (s), the last good one when the stamp
        is bad (:meth:`check_stamp`); a ``dt`` that is not a positive number is taken as the
        last good interval."""
        lim = self.limits
        trips: list[Trip] = []
        if frame_faults:
            trips.append(
                Trip(
                    "bad_frame",
                    Reaction.ISOLATE,
                    "DAQ frame fault: " + "; ".join(frame_faults),
                    {"faults": list(frame_faults)},
                )
            )
        if not (dt > 0.0 and math.isfinite(dt)):
            dt = self.interval
        low, high = lim.length_min - lim.transducer_margin, lim.length_max + lim.transducer_margin
        have_last, legs = self._have_last, self._legs
        flags = self._kernels.transducer(
            lengths,
            fresh,
            dt,
            low,
            high,
            lim.transducer_rate_max,
            lim.transducer_stale_cycles,
            have_last,
            self._stale,
            self._last_lengths,
            self._rates,
            legs,
        )
        self._have_last = have_last or bool(flags & _legs.ALL_KEPT)
        if flags & _legs.STALE:
            stale = _actuators(legs & _legs.STALE)
            trips.append(
                Trip(
                    "transducer_stale",
                    Reaction.ISOLATE,
                    f"length transducer(s) {stale} stale for "
                    f">= {lim.transducer_stale_cycles} cycles",
                    {"actuators": stale, "cycles": self._stale.tolist()},
                )
            )
        if flags & _legs.OUT_OF_RANGE:  # NaN reads as out of range
            out = _actuators(legs & _legs.OUT_OF_RANGE)
            trips.append(
                Trip(
                    "transducer_range",
                    Reaction.ISOLATE,
                    f"length transducer(s) {out} out of range {low:.3f}..{high:.3f} m",
                    {"actuators": out, "lengths": lengths.tolist()},
                )
            )
        if flags & _legs.TOO_FAST:
            fast = _actuators(legs & _legs.TOO_FAST)
            trips.append(
                Trip(
                    "transducer_rate",
                    Reaction.ISOLATE,
                    f"length transducer(s) {fast} moved implausibly fast "
                    f"(> {lim.transducer_rate_max:g} m/s)",
                    {"actuators": fast, "rates": self._rates.tolist()},
                )
            )
        return trips

    def check_spools(self, command: Array, feedback: Array, now: float, active: bool) -> list[Trip]:
        """Spool feedback beyond tolerance of the command for longer than allowed -> isolate;
        feedback not finite or beyond the spool's travel -> isolate at once. ``now``: the
        sample clock (:attr:`sample_time`, s).

        ``command`` is what was commanded in the previous cycle (0 while the valves are off:
        the valve amplifiers stay powered, so a healthy spool sits at centre). The rule judges
        in every mode, isolation on or off (``active`` is kept for the callers; it no longer
        switches the rule off): a spool stuck open shows with the valves off too, and blocks
        ``reset`` (docs/safety.md).
        """
        del active
        lim = self.limits
        legs = self._legs
        kernels = self._kernels
        since = self._spool_bad_since
        if kernels.beyond(feedback, lim.spool_feedback_plausible, legs):  # NaN reads beyond
            broken = legs != 0
            since[broken] = now
            return [
                Trip(
                    "spool_feedback",
                    Reaction.ISOLATE,
                    f"valve spool feedback of actuator(s) {_actuators(broken)} not finite or "
                    f"beyond ±{lim.spool_feedback_plausible:g} of stroke",
                    {"actuators": _actuators(broken), "feedback": feedback.tolist()},
                )
            ]
        flags = kernels.persistence(
            feedback, command, lim.spool_tolerance, now, lim.spool_tolerance_time, since, legs
        )
        if not flags & _legs.TOO_LONG:
            return []
        long_bad = _actuators(legs & _legs.TOO_LONG)
        return [
            Trip(
                "spool_feedback",
                Reaction.ISOLATE,
                f"valve spool feedback of actuator(s) {long_bad} disagrees with the "
                f"command by more than {lim.spool_tolerance:.0%} for "
                f"{lim.spool_tolerance_time * 1e3:.0f} ms",
                {
                    "actuators": long_bad,
                    "command": command.tolist(),
                    "feedback": feedback.tolist(),
                },
            )
        ]

    def check_tracking(
        self, length_setpoints: Array, lengths: Array, now: float, active: bool
    ) -> list[Trip]:
        """A leg that does not follow its setpoint: |l_d - l| beyond ``tracking_tolerance``
        for ``tracking_time`` with the valves on -> isolate and ask for the hydraulic
        shutdown. It catches what the other rules cannot see: a burst hose downstream of
        the isolation valve, a transducer stuck at a plausible value, a blocked leg.

        ``length_setpoints``: the previous cycle's (m); ``active``: valves energised; ``now``:
        the sample clock (:attr:`sample_time`, s)."""
        lim = self.limits
        if not active:
            self._tracking_bad_since[:] = math.nan
            return []
        legs = self._legs
        flags = self._kernels.persistence(
            length_setpoints,
            lengths,
            lim.tracking_tolerance,
            now,
            lim.tracking_time,
            self._tracking_bad_since,
            legs,
        )
        if not flags & _legs.TOO_LONG:
            return []
        long_bad = _actuators(legs & _legs.TOO_LONG)
        return [
            Trip(
                "tracking_error",
                Reaction.ISOLATE,
                f"actuator(s) {long_bad} more than "
                f"{lim.tracking_tolerance * 1e3:.0f} mm from the setpoint for "
                f"{lim.tracking_time * 1e3:.0f} ms (burst hose, stuck transducer, blocked leg)",
                {
                    "actuators": long_bad,
                    "errors": (length_setpoints - lengths).tolist(),
                },
                shutdown=True,
            )
        ]

    def check_switches(
        self,
        chicken: BoolArray,
        actuator_limit: BoolArray,
        platform_limit: bool,
        pressure_filter: bool,
        pilot_filter: bool,
        fluid_temperature: bool,
        fluid_level: bool,
    ) -> list[Trip]:
        """Chicken, limit switches -> isolate; level/temperature -> park + shutdown; filters."""
        trips: list[Trip] = []
        if chicken.any():
            which = [i + 1 for i in range(len(chicken)) if chicken[i]]
            trips.append(
                Trip(
                    "chicken_switch",
                    Reaction.ISOLATE,
                    f"chicken switch {which} pressed",
                    {"switches": which},
                )
            )
        if actuator_limit.any():
            trips.append(
                Trip(
                    "actuator_limit",
                    Reaction.ISOLATE,
                    f"actuator limit switch(es) {_actuators(actuator_limit)} open",
                    {"actuators": _actuators(actuator_limit)},
                )
            )
        if platform_limit:
            trips.append(Trip("platform_limit", Reaction.ISOLATE, "platform limit chain pulled"))
        if fluid_level:
            trips.append(Trip("fluid_level", Reaction.PARK_SHUTDOWN, "fluid level low"))
        if fluid_temperature:
            trips.append(
                Trip("fluid_temperature", Reaction.PARK_SHUTDOWN, "fluid temperature high")
            )
        for name, active in (("pressure_filter", pressure_filter), ("pilot_filter", pilot_filter)):
            if active:
                trips.append(
                    Trip(name, self.limits.filter_reaction, f"{name.replace('_', ' ')} clogged")
                )
        return trips

    def check_bus(self, bus_state: str) -> list[Trip]:
        """The DAQ's field bus (docs/can.md): bus-off (or a bus that cannot be used) ->
        isolate, latched until reset; error-passive -> a warning; anything but ``active``,
        ``passive`` counts as off."""
        if bus_state == "active":
            return []
        if bus_state == "passive":
            return [
                Trip(
                    "bus_error_passive",
                    Reaction.WARNING,
                    "CAN error-passive: the controller's CAN node sees repeated bus errors",
                    {"bus_state": bus_state},
                )
            ]
        return [
            Trip(
                "bus_off",
                Reaction.ISOLATE,
                f"CAN bus-off: the controller cannot use the DAQ's bus (state {bus_state!r})",
                {"bus_state": bus_state},
            )
        ]

    def check_analog(self, pressure_diff: Array, fluid_temperature_c: float) -> list[Trip]:
        """Differential pressures and the fluid temperature: not finite or outside their
        plausible ranges -> isolate at once (every comparison written so NaN reads bad)."""
        lim = self.limits
        trips: list[Trip] = []
        legs = self._legs
        if self._kernels.beyond(pressure_diff, lim.pressure_diff_plausible, legs):
            bad = legs != 0
            trips.append(
                Trip(
                    "pressure_reading",
                    Reaction.ISOLATE,
                    f"differential pressure of actuator(s) {_actuators(bad)} "
                    f"{_not_plausible(pressure_diff[bad], 1e-6, 'MPa')}: plausible within "
                    f"±{lim.pressure_diff_plausible / 1e6:.1f} MPa",
                    {"actuators": _actuators(bad), "pressure_diff": pressure_diff.tolist()},
                )
            )
        lo, hi = lim.fluid_temperature_plausible_min, lim.fluid_temperature_plausible_max
        if not (lo <= fluid_temperature_c <= hi):
            trips.append(
                Trip(
                    "temperature_reading",
                    Reaction.ISOLATE,
                    f"fluid temperature reading "
                    f"{_not_plausible(np.array([fluid_temperature_c]), 1.0, '°C')}: plausible "
                    f"within {lo:g}..{hi:g} °C",
                    {"fluid_temperature_c": fluid_temperature_c},
                )
            )
        return trips

    def check_supply(self, supply_pressure: float) -> list[Trip]:
        """Not finite or implausible -> isolate; below range -> controlled park; above range
        -> isolate."""
        lim = self.limits
        values = {"supply_pressure": supply_pressure}
        lo, hi = lim.supply_pressure_plausible_min, lim.supply_pressure_plausible_max
        if not (lo <= supply_pressure <= hi):
            return [
                Trip(
                    "supply_reading",
                    Reaction.ISOLATE,
                    f"supply pressure reading "
                    f"{_not_plausible(np.array([supply_pressure]), 1e-6, 'MPa')}: plausible "
                    f"within {lo / 1e6:.2f}..{hi / 1e6:.2f} MPa",
                    values,
                )
            ]
        if not supply_pressure <= lim.supply_pressure_high:
            return [
                Trip(
                    "supply_pressure_high",
                    Reaction.ISOLATE,
                    f"supply pressure {supply_pressure / 1e6:.2f} MPa above "
                    f"{lim.supply_pressure_high / 1e6:.2f} MPa",
                    values,
                )
            ]
        if not supply_pressure >= lim.supply_pressure_low:
            return [
                Trip(
                    "supply_pressure_low",
                    Reaction.PARK,
                    f"supply pressure {supply_pressure / 1e6:.2f} MPa below "
                    f"{lim.supply_pressure_low / 1e6:.2f} MPa",
                    values,
                )
            ]
        return []

    def check_spool_command(self, command: Array) -> list[Trip]:
        """The valve law's output not finite -> isolate (the caller writes 0 in its place)."""
        bad = ~np.isfinite(command)
        if not bad.any():
            return []
        return [
            Trip(
                "spool_command_invalid",
                Reaction.ISOLATE,
                f"valve law gave a non-finite spool command for actuator(s) {_actuators(bad)}",
                {"actuators": _actuators(bad), "command": command.tolist()},
            )
        ]

    def check_motion(self, fk_converged: bool, fk_residual: float, condition: float) -> list[Trip]:
        """FK failure or singularity margin crossed -> controlled stop, then park."""
        trips: list[Trip] = []
        if not fk_converged:
            trips.append(
                Trip(
                    "fk_failure",
                    Reaction.STOP_PARK,
                    f"forward kinematics did not converge (residual {fk_residual:.3g} m)",
                    {"residual": fk_residual},
                )
            )
        if not condition < self.limits.condition_trip:
            trips.append(
                Trip(
                    "singularity",
                    Reaction.STOP_PARK,
                    f"jacobian condition {condition:.3g} beyond {self.limits.condition_trip:g}",
                    {"condition": condition},
                )
            )
        return trips

    def check_isolation(self, commanded: bool, energised: bool) -> list[Trip]:
        """Isolation valves commanded on but reported off (the DAQ's dead-man dropped them, or
        the relay chain opened): the platform is locked where it is -> latch fault."""
        if commanded and not energised:
            return [
                Trip(
                    "isolation_lost",
                    Reaction.ISOLATE,
                    "isolation valves dropped by the DAQ (enable not refreshed in time, or "
                    "the safety relay opened)",
                )
            ]
        return []

    def check_output_gap(self, now: float, energised: bool, period: float) -> list[Trip]:
        """No fresh valve output for longer than ``output_timeout`` while the valves were
        energised (the loop stalled: it was not controlling) -> isolate. ``now``: this cycle's
        wake time on wall time (s); the previous output stays fresh for one loop ``period``,
        so the output was stale for ``now - previous - period``. A NaN or a clock going
        backwards reads as stale."""
        lim = self.limits
        last, self._last_output = self._last_output, now
        if not energised or math.isnan(last):
            return []
        stale = now - last - period
        if not (-period <= stale <= lim.output_timeout):
            return [
                Trip(
                    "output_stale",
                    Reaction.ISOLATE,
                    f"no fresh valve output for {stale * 1e3:.1f} ms "
                    f"(> {lim.output_timeout * 1e3:.0f} ms): the loop stalled",
                    {"stale_s": stale, "output_timeout_s": lim.output_timeout},
                )
            ]
        return []
