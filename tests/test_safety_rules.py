"""The in-loop safety rules (docs/safety.md) and the mode machine, without hardware or clocks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safety.modes import Mode, ModeMachine
from safety.rules import InputMonitor, Reaction, SafetyLimits, Trip

LIM = SafetyLimits()
NEUTRAL = np.full(6, 2.6022)
FRESH = np.ones(6, dtype=bool)
DT = 0.001


def _names(trips: list[Trip]) -> set[str]:
    return {t.name for t in trips}


def test_healthy_inputs_raise_nothing() -> None:
    mon = InputMonitor(LIM)
    for _ in range(5):
        assert mon.check_transducers(NEUTRAL, FRESH, DT, []) == []
    assert mon.check_supply(2000 * 6894.757) == []
    off = np.zeros(6, dtype=bool)
    assert mon.check_switches(np.zeros(2, dtype=bool), off, False, False, False, False, False) == []
    assert mon.check_motion(True, 1e-12, 7.3) == []


@pytest.mark.parametrize(
    ("lengths", "name", "actuator"),
    [
        (np.r_[NEUTRAL[:2], 1.70, NEUTRAL[3:]], "transducer_range", 3),
        (np.r_[NEUTRAL[:5], 3.20], "transducer_range", 6),
        (np.r_[np.nan, NEUTRAL[1:]], "transducer_range", 1),
    ],
)
def test_transducer_out_of_range_isolates(lengths: np.ndarray, name: str, actuator: int) -> None:
    trips = InputMonitor(LIM).check_transducers(lengths, FRESH, DT, [])
    trip = next(t for t in trips if t.name == name)
    assert trip.reaction == Reaction.ISOLATE
    assert trip.values["actuators"] == [actuator]


def test_transducer_within_margin_is_accepted() -> None:
    mon = InputMonitor(LIM)
    lengths = np.r_[LIM.length_min - 0.009, NEUTRAL[1:]]
    assert mon.check_transducers(lengths, FRESH, DT, []) == []


def test_transducer_rate_and_staleness() -> None:
    mon = InputMonitor(LIM)
    mon.check_transducers(NEUTRAL, FRESH, DT, [])
    jump = NEUTRAL.copy()
    jump[4] += 0.003  # 3 mm in 1 ms = 3 m/s > 2 m/s
    trips = mon.check_transducers(jump, FRESH, DT, [])
    assert _names(trips) == {"transducer_rate"}
    assert trips[0].values["actuators"] == [5]
    mon = InputMonitor(LIM)
    stale = FRESH.copy()
    stale[1] = False
    for cycle in range(1, 4):
        trips = mon.check_transducers(NEUTRAL, stale, DT, [])
        assert ("transducer_stale" in _names(trips)) == (cycle >= LIM.transducer_stale_cycles)
    assert next(t for t in trips if t.name == "transducer_stale").values["actuators"] == [2]


def test_bad_frame_is_a_fault_not_a_value() -> None:
    trips = InputMonitor(LIM).check_transducers(NEUTRAL, FRESH, DT, ["lengths: counter 5 repeated"])
    assert _names(trips) == {"bad_frame"}
    assert trips[0].reaction == Reaction.ISOLATE


def test_spool_disagreement_needs_its_duration() -> None:
    mon = InputMonitor(LIM)
    cmd, fb = np.zeros(6), np.zeros(6)
    fb[2] = 0.2  # 20 % of stroke off
    t = 0.0
    first = None
    while t < 0.05:
        trips = mon.check_spools(cmd, fb, t, active=True)
        if trips and first is None:
            first = t
        t += DT
    assert first is not None
    assert first == pytest.approx(LIM.spool_tolerance_time, abs=1.5 * DT)
    assert trips[0].values["actuators"] == [3]
    # not while the valves are off, and a short glitch does not count
    mon = InputMonitor(LIM)
    assert mon.check_spools(cmd, fb, 0.0, active=False) == []
    assert mon.check_spools(cmd, fb, 0.0, active=True) == []
    assert mon.check_spools(cmd, np.zeros(6), 0.015, active=True) == []
    assert mon.check_spools(cmd, fb, 0.030, active=True) == []


def test_switch_reactions() -> None:
    mon = InputMonitor(LIM)
    off = np.zeros(6, dtype=bool)
    chicken = np.array([False, True])
    trips = mon.check_switches(chicken, off, False, False, False, False, False)
    assert [(t.name, t.reaction) for t in trips] == [("chicken_switch", Reaction.ISOLATE)]
    assert trips[0].values["switches"] == [2]
    limit = off.copy()
    limit[5] = True
    trips = mon.check_switches(np.zeros(2, dtype=bool), limit, True, True, False, True, True)
    reactions = {t.name: t.reaction for t in trips}
    assert reactions == {
        "actuator_limit": Reaction.ISOLATE,
        "platform_limit": Reaction.ISOLATE,
        "pressure_filter": Reaction.WARNING,
        "fluid_temperature": Reaction.PARK_SHUTDOWN,
        "fluid_level": Reaction.PARK_SHUTDOWN,
    }


def test_supply_pressure_band() -> None:
    mon = InputMonitor(LIM)
    assert _names(mon.check_supply(1500 * 6894.757)) == {"supply_pressure_low"}
    assert mon.check_supply(1500 * 6894.757)[0].reaction == Reaction.PARK
    assert _names(mon.check_supply(2700 * 6894.757)) == {"supply_pressure_high"}
    assert mon.check_supply(float("nan"))[0].reaction == Reaction.ISOLATE


def test_motion_trips() -> None:
    """FK failure and a crossed singularity margin each give their trip."""
    mon = InputMonitor(LIM)
    assert _names(mon.check_motion(False, 1e-3, 7.0)) == {"fk_failure"}
    assert _names(mon.check_motion(True, 0.0, 61.0)) == {"singularity"}


def test_output_gap_isolates_only_beyond_the_timeout_while_energised() -> None:
    """Outputs stale (gap less one period) up to output_timeout pass; longer, a NaN or a clock
    going backwards trips output_stale while energised; nothing trips with the valves off."""
    mon = InputMonitor(LIM)
    period = 0.001
    t = 0.0
    for _ in range(100):  # ordinary stalls up to the timeout
        t += period + 0.999 * LIM.output_timeout
        assert mon.check_output_gap(t, True, period) == []
    t += period + LIM.output_timeout + 0.001
    trips = mon.check_output_gap(t, True, period)
    assert _names(trips) == {"output_stale"} and trips[0].reaction == Reaction.ISOLATE
    assert _names(mon.check_output_gap(t - 0.002, True, period)) == {"output_stale"}
    assert _names(mon.check_output_gap(math.nan, True, period)) == {"output_stale"}
    assert mon.check_output_gap(t + 10.0, False, period) == []


# --- modes -------------------------------------------------------------------------------


def test_normal_cycle_of_modes() -> None:
    m = ModeMachine()
    assert m.mode == Mode.SAFE and not m.isolation
    change, error = m.engage(0.0, [])
    assert error is None and change is not None and m.mode == Mode.ENGAGING and m.isolation
    m.reached_neutral(1.0)
    assert m.mode == Mode.ENGAGED
    m.command_stale(2.0, "stale")
    assert m.mode == Mode.HOLDING
    change, _ = m.engage(2.5, [])
    assert m.mode == Mode.ENGAGED  # engage resumes from holding
    m.park(3.0)
    assert m.mode == Mode.PARKING
    m.reached_park(9.0)
    assert m.mode == Mode.SAFE and not m.latched


def test_isolate_trip_latches_fault_at_once_in_any_mode() -> None:
    trip = Trip("chicken_switch", Reaction.ISOLATE, "chicken switch [1] pressed")
    for setup in ("safe", "engaged"):
        m = ModeMachine()
        if setup == "engaged":
            m.engage(0.0, [])
            m.reached_neutral(0.5)
        _, new = m.trip(1.0, [trip])
        assert m.mode == Mode.FAULT and not m.isolation
        assert [t.name for t in new] == ["chicken_switch"]
        # reset refused while the switch is still pressed, accepted once released
        _, error = m.reset(2.0, [trip])
        assert error is not None and "chicken switch" in error and m.mode == Mode.FAULT
        _change, error = m.reset(3.0, [])
        assert error is None and m.mode == Mode.SAFE


def test_park_trip_parks_then_latches_fault() -> None:
    m = ModeMachine()
    m.engage(0.0, [])
    m.reached_neutral(1.0)
    low = Trip("supply_pressure_low", Reaction.PARK, "supply low")
    m.trip(2.0, [low])
    assert m.mode == Mode.PARKING and m.isolation
    assert m.engage(2.1, [])[1] is not None  # cannot engage out of a trip's park
    m.reached_park(8.0)
    assert m.mode == Mode.FAULT and "supply_pressure_low" in m.latched


def test_stop_park_trip_stops_then_parks() -> None:
    m = ModeMachine()
    m.engage(0.0, [])
    m.reached_neutral(1.0)
    m.trip(2.0, [Trip("singularity", Reaction.STOP_PARK, "cond 61")])
    assert m.mode == Mode.HOLDING
    m.stopped(2.2)
    assert m.mode == Mode.PARKING
    m.reached_park(5.0)
    assert m.mode == Mode.FAULT


def test_park_conditions_in_safe_block_engage_instead_of_latching() -> None:
    m = ModeMachine()
    low = Trip("supply_pressure_low", Reaction.PARK, "supply pressure 0.00 MPa below 11.03 MPa")
    change, new = m.trip(0.0, [low])
    assert change is None and new == [] and m.mode == Mode.SAFE
    _, error = m.engage(0.1, [low])
    assert error is not None and "supply pressure" in error and m.mode == Mode.SAFE


def test_shutdown_request_from_fluid_trip() -> None:
    m = ModeMachine()
    m.engage(0.0, [])
    m.reached_neutral(1.0)
    m.trip(2.0, [Trip("fluid_level", Reaction.PARK_SHUTDOWN, "fluid level low")])
    assert m.mode == Mode.PARKING and m.shutdown_requested
    m.reached_park(7.0)
    assert m.mode == Mode.FAULT


def test_every_trip_name_is_listed() -> None:
    """TRIP_NAMES (what the state object can report) holds every name the rules produce."""
    import re
    from pathlib import Path

    import safety.rules as rules

    source = Path(rules.__file__).read_text()
    produced = set(re.findall(r'Trip\(\s*"([a-z_]+)"', source))
    produced |= {"pressure_filter", "pilot_filter"}  # built from the switch names
    controller = Path(rules.__file__).parents[1] / "motiond" / "controller.py"
    produced |= set(re.findall(r'Trip\(\s*"([a-z_]+)"', controller.read_text()))
    assert produced == set(rules.TRIP_NAMES)


def test_isolation_lost_latches() -> None:
    mon = InputMonitor(LIM)
    assert mon.check_isolation(commanded=True, energised=True) == []
    assert mon.check_isolation(commanded=False, energised=False) == []
    trips = mon.check_isolation(commanded=True, energised=False)
    assert [(t.name, t.reaction) for t in trips] == [("isolation_lost", Reaction.ISOLATE)]


def _engaged_machine() -> ModeMachine:
    m = ModeMachine()
    m.engage(0.0, [])
    m.reached_neutral(1.0)
    return m


def test_engage_in_a_trips_hold_is_refused_and_the_reaction_completes() -> None:
    """A stop-then-park trip holds; engage in that hold is refused, the hold goes on to park
    and ends in fault."""
    m = _engaged_machine()
    m.trip(2.0, [Trip("fk_failure", Reaction.STOP_PARK, "fk")])
    assert m.mode == Mode.HOLDING
    change, error = m.engage(2.1, [])  # this cycle's trips are empty
    assert change is None and error is not None and "fk_failure" in error
    assert m.mode == Mode.HOLDING and m.fault_after_park
    m.stopped(2.3)
    assert m.mode == Mode.PARKING
    m.reached_park(6.0)
    assert m.mode == Mode.FAULT
    m.reset(7.0, [])
    m.engage(7.1, [])
    m.reached_neutral(8.0)
    _, new = m.trip(9.0, [Trip("fk_failure", Reaction.STOP_PARK, "fk")])
    assert [t.name for t in new] == ["fk_failure"]  # fires again after the reset


def test_stop_is_refused_with_its_reason_only_when_it_would_cancel_a_trip() -> None:
    """stop returns an error during a trip's park; holding already, and safe, are no error."""
    m = _engaged_machine()
    change, error = m.stop(1.5)
    assert change is not None and error is None and m.mode == Mode.HOLDING
    assert m.stop(1.6) == (None, None)  # already holding
    m = _engaged_machine()
    m.trip(2.0, [Trip("supply_pressure_low", Reaction.PARK, "low")])
    change, error = m.stop(2.1)
    assert change is None and error is not None and "supply_pressure_low" in error
    assert m.mode == Mode.PARKING
    m = ModeMachine()
    assert m.stop(0.0) == (None, None) and m.mode == Mode.SAFE


def test_bad_stamps_trip_and_the_rate_check_keeps_the_last_good_interval() -> None:
    """NaN, repeated and backward stamps each trip sample_stamp; a length jump in such a cycle
    is still judged against the last good interval."""
    for bad in (float("nan"), float("inf"), 1.0, 0.5):
        mon = InputMonitor(LIM, DT)
        assert mon.check_stamp(0.999) == []
        mon.check_transducers(NEUTRAL, FRESH, mon.interval, [])
        assert mon.check_stamp(1.0) == []
        mon.check_transducers(NEUTRAL, FRESH, mon.interval, [])
        trips = mon.check_stamp(bad)
        assert [(t.name, t.reaction) for t in trips] == [("sample_stamp", Reaction.ISOLATE)]
        assert mon.interval == pytest.approx(0.001)
        jump = NEUTRAL.copy()
        jump[2] += 0.003  # 3 m/s over the last good 1 ms
        assert "transducer_rate" in _names(mon.check_transducers(jump, FRESH, 0.0, []))


def test_a_repeated_stamp_without_fresh_data_is_a_missed_sample_not_a_clock_fault() -> None:
    """The same stamp on a sample with no fresh transducer: no stamp trip (staleness counts
    it); with fresh data, or NaN, it trips sample_stamp."""
    mon = InputMonitor(LIM, DT)
    assert mon.check_stamp(1.0) == []
    assert mon.check_stamp(1.0, new_data=False) == []
    assert _names(mon.check_stamp(1.0, new_data=True)) == {"sample_stamp"}
    assert _names(mon.check_stamp(float("nan"), new_data=False)) == {"sample_stamp"}


@pytest.mark.parametrize(
    ("pressure_diff", "supply", "temperature", "name"),
    [
        (np.r_[np.nan, np.zeros(5)], 13.8e6, 40.0, "pressure_reading"),
        (np.r_[np.zeros(3), 50e6, np.zeros(2)], 13.8e6, 40.0, "pressure_reading"),
        (np.r_[np.zeros(5), -np.inf], 13.8e6, 40.0, "pressure_reading"),
        (np.zeros(6), 13.8e6, float("nan"), "temperature_reading"),
        (np.zeros(6), 13.8e6, 400.0, "temperature_reading"),
        (np.zeros(6), float("nan"), 40.0, "supply_reading"),
        (np.zeros(6), -5e6, 40.0, "supply_reading"),
        (np.zeros(6), 60e6, 40.0, "supply_reading"),
    ],
)
def test_analog_readings_not_finite_or_implausible_isolate(
    pressure_diff: np.ndarray, supply: float, temperature: float, name: str
) -> None:
    """Each analog channel: NaN, inf or outside its plausible range -> its isolating trip."""
    mon = InputMonitor(LIM)
    trips = mon.check_analog(pressure_diff, temperature) + mon.check_supply(supply)
    assert [(t.name, t.reaction) for t in trips] == [(name, Reaction.ISOLATE)]
    assert "high" not in trips[0].reason and "low" not in trips[0].reason
    if not np.all(np.isfinite(np.r_[pressure_diff, supply, temperature])):
        assert "not finite" in trips[0].reason


def test_spool_rule_judges_with_the_valves_off() -> None:
    """A spool stuck off centre while the valves are off (command 0) trips after its time."""
    mon = InputMonitor(LIM)
    feedback = np.r_[0.0, 0.5, np.zeros(4)]
    trips: list[Trip] = []
    for k in range(30):
        trips = mon.check_spools(np.zeros(6), feedback, k * DT, active=False)
    assert _names(trips) == {"spool_feedback"} and trips[0].values["actuators"] == [2]
    assert mon.check_spools(np.zeros(6), np.r_[np.nan, np.zeros(5)], 1.0, active=False)


#: each numeric input of a DAQ sample, the trip its non-finite value must raise, and whether
#: the trip names the actuator
SAMPLE_FIELDS = {
    "stamp": ("sample_stamp", False),
    "actuator_lengths": ("transducer_range", True),
    "pressure_diff": ("pressure_reading", True),
    "spool_feedback": ("spool_feedback", True),
    "supply_pressure": ("supply_reading", False),
    "fluid_temperature_c": ("temperature_reading", False),
}


def _check_sample(mon: InputMonitor, k: int, bad: dict[str, float | np.ndarray]) -> list[Trip]:
    """The controller's input rules, in its order, on sample ``k`` (healthy unless ``bad``)."""
    sample: dict[str, float | np.ndarray] = {
        "stamp": k * DT,
        "actuator_lengths": NEUTRAL.copy(),
        "pressure_diff": np.zeros(6),
        "spool_feedback": np.zeros(6),
        "supply_pressure": 2000 * 6894.757,
        "fluid_temperature_c": 40.0,
    }
    sample.update(bad)
    lengths = np.asarray(sample["actuator_lengths"])
    trips = mon.check_stamp(float(sample["stamp"]))
    trips += mon.check_transducers(lengths, FRESH, mon.interval, [])
    trips += mon.check_spools(np.zeros(6), np.asarray(sample["spool_feedback"]), k * DT, True)
    trips += mon.check_tracking(NEUTRAL, lengths, k * DT, True)
    trips += mon.check_supply(float(sample["supply_pressure"]))
    temperature = float(sample["fluid_temperature_c"])
    return trips + mon.check_analog(np.asarray(sample["pressure_diff"]), temperature)


@settings(max_examples=120, deadline=None)
@given(
    name=st.sampled_from(sorted(SAMPLE_FIELDS)),
    index=st.integers(0, 5),
    value=st.sampled_from([math.nan, math.inf, -math.inf]),
    healthy=st.integers(1, 20),
)
def test_a_non_finite_value_in_any_input_isolates_in_its_own_sample(
    name: str, index: int, value: float, healthy: int
) -> None:
    """``healthy`` good samples, then one with ``value`` in field ``name`` (element ``index``
    of an array field): that sample raises the field's trip with an isolating reaction, names
    the actuator where the rule has one, and every trip raised isolates."""
    mon = InputMonitor(LIM)
    for k in range(healthy):
        assert _check_sample(mon, k, {}) == []
    expected, per_actuator = SAMPLE_FIELDS[name]
    if name in ("actuator_lengths", "pressure_diff", "spool_feedback"):
        bad_array = np.zeros(6) if name != "actuator_lengths" else NEUTRAL.copy()
        bad_array[index] = value
        bad: float | np.ndarray = bad_array
    else:
        bad = value
    trips = _check_sample(mon, healthy, {name: bad})
    assert expected in _names(trips)
    assert all(t.reaction.severity >= Reaction.ISOLATE.severity for t in trips)
    if per_actuator:
        trip = next(t for t in trips if t.name == expected)
        assert trip.values["actuators"] == [index + 1]
