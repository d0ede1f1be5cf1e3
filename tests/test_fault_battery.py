"""The lockstep fault battery (issue #7 item 5, the part without extra processes).

Every docs/safety.md row the controller owns, each of the plant's 15 faults (sim/faults.py)
injected during motion, and NaN / out-of-range on every analog input, through the controller
and the default config's plant in lockstep (plant time). Each case checks its reaction (first
trip, mode sequence), its deadline (cycles from the onset to the isolation output or to the
start of the stop/park, in ms) and that nothing unsafe happened: no NaN reaches a valve, no
actuator leaves its stroke nor reaches a stroke end faster than 0.1 m/s, controlled reactions
stay under 0.5 g; isolation rows report the peak acceleration of the lock (the plant closes
its isolation valves at once: zero closing time, the hardest lock). ``pytest -s`` prints
the table; ``benchmarks/fault_battery.py`` prints the same table by itself.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

import motiond.controller as controller_module
from drivers.base import DriverInputs
from motiond.config import Config, config_from_mapping, load_config
from motiond.lockstep import Lockstep

CONFIG = load_config(None)
PERIOD = 1.0 / CONFIG.loop.rate_hz
G = 9.80665
LMIN, LMAX = CONFIG.actuators.length_min, CONFIG.actuators.length_max
LIM = CONFIG.limits
#: a stroke end: this close to a length limit (m)
STROKE_END = 0.002


@dataclass(frozen=True, slots=True)
class Motion:
    """A sine on one axis that starts at rest and peaks in speed at ``inject_at`` (s)."""

    name: str
    axis: int
    amplitude: float  # m or rad
    frequency: float  # Hz

    @property
    def inject_at(self) -> float:
        return 0.25 / self.frequency if self.amplitude else 0.2

    def command(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Pose ``A (1 - cos wt)`` and its velocity: speed ``A w`` at a quarter period."""
        w = 2.0 * math.pi * self.frequency
        pose, velocity = np.zeros(6), np.zeros(6)
        pose[self.axis] = self.amplitude * (1.0 - math.cos(w * t))
        velocity[self.axis] = self.amplitude * w * math.sin(w * t)
        return pose, velocity


HEAVE = Motion("0.5 m/s heave", 2, 0.1, 0.8)
SURGE = Motion("0.3 m/s surge", 0, 0.1, 0.3 / (2 * math.pi * 0.1))
YAW = Motion("20 deg/s yaw", 5, math.radians(10.0), 20.0 / (2 * math.pi * 10.0))
REST = Motion("at rest", 2, 0.0, 1.0)

Inject = Callable[[Lockstep], None]
Corrupt = Callable[[DriverInputs], None]


@dataclass(frozen=True, slots=True)
class Case:
    """One battery row.

    ``kind``: ``isolate`` (isolation off at once), ``controlled`` (stop or park),
    ``warning``, ``none`` (not detected: a degradation the row documents),
    ``burst_downstream`` (isolated, but the leg cannot be held). ``deadline_ms``: from the
    onset (the injection, or the first input sample ``onset`` accepts) to the isolation
    output or the start of the stop/park. ``modes``: the mode sequence from the injection on.
    """

    id: str
    cause: str
    row: str
    motion: Motion
    trip: str | None
    modes: tuple[str, ...]
    deadline_ms: float
    kind: str
    fault: tuple[str, dict[str, Any]] | None = None
    inject: Inject | None = None
    corrupt: Corrupt | None = None
    onset: Callable[[DriverInputs], bool] | None = None
    post_s: float = 0.5
    stream: bool = True
    config: Config = CONFIG
    shutdown: bool = False
    #: cycles from the injection to the first cycle that reads it: a plant fault (or a
    #: stall) shows in the sample of the next step, a corrupted read or a patch at once
    shows_after: int | None = None
    #: s after the injection in which the fault itself shakes the platform (a step of the
    #: plant's state): reported apart, not charged to the controlled reaction
    shock_s: float = 0.0

    @property
    def first_read(self) -> int:
        if self.shows_after is not None:
            return self.shows_after
        return 1 if self.fault is not None else 0


def _set(name: str, index: int, value: Any) -> Corrupt:
    def corrupt(inp: DriverInputs) -> None:
        current = getattr(inp, name)
        if isinstance(current, np.ndarray):
            current[index] = value
        else:
            setattr(inp, name, value)

    return corrupt


def _switch(name: str) -> tuple[str, dict[str, Any]]:
    return ("switch", {"name": name, "state": True})


def _oor(sensor: str, value: float, actuator: int = 2) -> tuple[str, dict[str, Any]]:
    return ("transducer_out_of_range", {"sensor": sensor, "actuator": actuator, "value": value})


class _FailingFK:
    def __init__(self, fk: Any, left: int) -> None:
        self.fk, self.left = fk, left

    def solve(self, lengths: np.ndarray, guess: np.ndarray | None = None) -> Any:
        sol = self.fk.solve(lengths, guess)
        if self.left > 0:
            self.left -= 1
            sol.converged, sol.residual = False, 1e-3
        return sol

    def __getattr__(self, name: str) -> Any:
        return getattr(self.fk, name)


class _NanLaw:
    def __init__(self, law: Any) -> None:
        self.law = law

    def command(self, *args: Any) -> np.ndarray:
        out = np.asarray(self.law.command(*args)).copy()
        out[3] = math.nan
        return out

    def __getattr__(self, name: str) -> Any:
        return getattr(self.law, name)


def _fail_fk(ls: Lockstep) -> None:
    ls.controller.fk = _FailingFK(ls.controller.fk, 1)  # type: ignore[assignment]


def _nan_law(ls: Lockstep) -> None:
    ls.controller.law = _NanLaw(ls.controller.law)  # type: ignore[assignment]


def _singular(ls: Lockstep) -> None:
    ls.controller._condition_kernel = lambda *args: 70.0  # cond(J) at the measured pose


def _stall_output(ls: Lockstep) -> None:
    ls.t += CONFIG.timing.output_timeout + 0.010  # no fresh output past output_timeout


def _stall(ls: Lockstep) -> None:
    ls.t += CONFIG.timing.deadman_timeout + 0.010  # past the DAQ's dead-man too


def _client_lost(ls: Lockstep) -> None:
    ls.controller.client_lost(ls.t)


FILTER_PARK = config_from_mapping({"limits": {"filter_reaction": "park"}})
# the DAQ's own dead-man, seen alone: the loop's output_timeout widened past it (with the
# default profile the loop's output_stale trips first, in the same cycle: the row above)
DEADMAN_ALONE = config_from_mapping(
    {"timing": {"output_timeout": 2 * CONFIG.timing.deadman_timeout}}
)
ISOLATE = ("engaged", "fault")
PARK = ("engaged", "parking")
HOLD_PARK = ("engaged", "holding", "parking")
I2 = 2 * PERIOD * 1e3  # the sample after the onset, then that cycle's output

CASES: list[Case] = [
    # switches (docs/safety.md: chicken, actuator limit, platform limit chain -> isolate)
    Case("chicken_switch_1", "chicken switch", "switches", HEAVE, "chicken_switch", ISOLATE, I2,
         "isolate", fault=_switch("chicken_switch_1")),
    Case("chicken_switch_2", "chicken switch", "switches", YAW, "chicken_switch", ISOLATE, I2,
         "isolate", fault=_switch("chicken_switch_2")),
    Case("actuator_limit_3", "actuator limit switch", "switches", SURGE, "actuator_limit",
         ISOLATE, I2, "isolate", fault=_switch("actuator_limit_3")),
    Case("platform_limit_chain", "platform limit chain", "switches", HEAVE, "platform_limit",
         ISOLATE, I2, "isolate", fault=_switch("platform_limit_chain")),
    Case("home_button", "home button (no reaction: manual valves)", "switches", REST, None,
         ("engaged",), 0.0, "none", fault=_switch("home_button")),
    # length transducers
    Case("length_out_of_range", "length transducer out of range", "length transducer", HEAVE,
         "transducer_range", ISOLATE, I2, "isolate", fault=_oor("length", 1.5)),
    Case("length_nan", "length transducer NaN", "length transducer", SURGE, "transducer_range",
         ISOLATE, I2, "isolate", corrupt=_set("actuator_lengths", 1, math.nan)),
    Case("length_noisy", "length transducer noisy (implausible rate)", "length transducer",
         YAW, "transducer_rate", ISOLATE, 10.0, "isolate",
         fault=("transducer_noisy", {"sensor": "length", "actuator": 4, "sigma": 3e-3})),
    Case("length_dropout", "length transducer stale", "length transducer", HEAVE,
         "transducer_stale", ISOLATE, (LIM.transducer_stale_cycles + 1) * PERIOD * 1e3, "isolate",
         fault=("transducer_dropout", {"sensor": "length", "actuator": 5})),
    Case("length_stuck", "length transducer stuck at a plausible value", "tracking", HEAVE,
         "tracking_error", ISOLATE, 250.0, "isolate", shutdown=True,
         fault=("transducer_stuck", {"sensor": "length", "actuator": 2})),
    Case("length_delayed", "length transducer delayed 50 ms (not detected: degraded tracking)",
         "length transducer", HEAVE, None, ("engaged",), 0.0, "none", post_s=1.0,
         fault=("transducer_delayed", {"sensor": "length", "actuator": 2, "delay": 0.05})),
    Case("bad_frame", "DAQ frame fault", "length transducer", SURGE, "bad_frame", ISOLATE, I2,
         "isolate", corrupt=_set("frame_faults", 0, ["counter repeated"])),
    Case("stamp_nan", "sample stamp not finite", "stamp", HEAVE, "sample_stamp", ISOLATE, I2,
         "isolate", corrupt=_set("stamp", 0, math.nan)),
    Case("stamp_backwards", "sample stamp going backwards", "stamp", YAW, "sample_stamp",
         ISOLATE, I2, "isolate", corrupt=lambda inp: setattr(inp, "stamp", inp.stamp - 0.01)),
    # valves
    Case("valve_stuck", "valve spool stuck", "spool feedback", HEAVE, "spool_feedback",
         ISOLATE, LIM.spool_tolerance_time * 1e3 + 20.0, "isolate",
         fault=("valve_stuck", {"actuator": 5, "position": 0.5})),
    Case("valve_offset", "valve offset", "spool feedback", SURGE, "spool_feedback", ISOLATE,
         LIM.spool_tolerance_time * 1e3 + 20.0, "isolate",
         fault=("valve_offset", {"actuator": 1, "offset": 0.2})),
    Case("spool_feedback_stuck", "spool feedback transducer stuck", "spool feedback", HEAVE,
         "spool_feedback", ISOLATE, 500.0, "isolate",
         fault=("transducer_stuck", {"sensor": "spool", "actuator": 2})),
    Case("spool_feedback_nan", "spool feedback NaN", "spool feedback", YAW, "spool_feedback",
         ISOLATE, I2, "isolate", corrupt=_set("spool_feedback", 3, math.nan)),
    Case("spool_feedback_out_of_range", "spool feedback out of range", "spool feedback", HEAVE,
         "spool_feedback", ISOLATE, I2, "isolate", fault=_oor("spool", 1.5, 6)),
    Case("valve_law_nan", "valve law output not finite", "valve command", HEAVE,
         "spool_command_invalid", ISOLATE, PERIOD * 1e3, "isolate", inject=_nan_law),
    # analog channels: NaN / out of range -> isolate
    Case("pressure_nan", "differential pressure NaN", "analog", SURGE, "pressure_reading",
         ISOLATE, I2, "isolate", corrupt=_set("pressure_diff", 2, math.nan)),
    Case("pressure_out_of_range", "differential pressure out of range (50 MPa)", "analog",
         HEAVE, "pressure_reading", ISOLATE, I2, "isolate", fault=_oor("pressure", 50e6, 4)),
    Case("supply_nan", "supply pressure NaN", "analog", YAW, "supply_reading", ISOLATE, I2,
         "isolate", corrupt=_set("supply_pressure", 0, math.nan)),
    Case("supply_out_of_range", "supply pressure implausible (negative)", "analog", HEAVE,
         "supply_reading", ISOLATE, I2, "isolate", fault=_oor("supply", -5e6)),
    Case("temperature_nan", "fluid temperature NaN", "analog", SURGE, "temperature_reading",
         ISOLATE, I2, "isolate", corrupt=_set("fluid_temperature_c", 0, math.nan)),
    Case("temperature_out_of_range", "fluid temperature implausible (400 °C)", "analog", HEAVE,
         "temperature_reading", ISOLATE, I2, "isolate", fault=_oor("temperature", 400.0)),
    # supply, fluid, filters
    Case("supply_spike", "supply pressure above range", "supply", HEAVE, "supply_pressure_high",
         ISOLATE, I2, "isolate", fault=("supply_spike", {"pressure": 6e6, "duration": 0.05})),
    Case("pump_failure", "pump failure (supply below range)", "supply", HEAVE,
         "supply_pressure_low", PARK, I2, "controlled",
         fault=("pump_failure", {}), post_s=1.0,
         onset=lambda inp: inp.supply_pressure < LIM.supply_pressure_low),
    Case("accumulator_gas_loss", "accumulator gas loss (supply below range)", "supply", SURGE,
         "supply_pressure_low", PARK, I2, "controlled",
         fault=("accumulator_gas_loss", {"fraction": 0.3}), post_s=1.0, shock_s=0.1,
         onset=lambda inp: inp.supply_pressure < LIM.supply_pressure_low),
    Case("hose_burst_supply", "burst hose upstream of the isolation valve (supply line)",
         "supply", YAW, "supply_pressure_low", ("engaged", "parking", "fault"), I2, "controlled",
         fault=("hose_burst", {"actuator": 3, "line": "supply", "area": 2e-5}), post_s=8.0,
         onset=lambda inp: inp.supply_pressure < LIM.supply_pressure_low),
    Case("hose_burst_blind", "burst hose downstream of the isolation valve (blind end)",
         "tracking", HEAVE, "tracking_error", ISOLATE, 250.0, "burst_downstream", shutdown=True,
         fault=("hose_burst", {"actuator": 2, "line": "blind", "area": 2e-5}), post_s=1.0),
    Case("fluid_leak", "fluid leak (level low)", "fluid", SURGE, "fluid_level", PARK, I2,
         "controlled", fault=("fluid_leak", {"rate": 0.05}), post_s=1.0,
         onset=lambda inp: inp.switches.fluid_level),
    Case("overheating", "overheating (temperature high)", "fluid", HEAVE, "fluid_temperature",
         PARK, I2, "controlled", fault=("overheating", {"heat": 2e7}), post_s=1.0,
         onset=lambda inp: inp.switches.fluid_temperature),
    Case("filter_clog_warning", "pressure filter clogged (warning)", "filter", HEAVE, None,
         ("engaged",), 0.0, "warning", fault=("filter_clog", {"filter": "pressure"})),
    Case("pilot_filter_warning", "pilot filter clogged (warning)", "filter", YAW, None,
         ("engaged",), 0.0, "warning", fault=("filter_clog", {"filter": "pilot"})),
    Case("filter_clog_park", "pressure filter clogged, filter_reaction: park", "filter", HEAVE,
         "pressure_filter", PARK, I2, "controlled", fault=("filter_clog", {"filter": "pressure"}),
         config=FILTER_PARK, post_s=1.0),
    # motion and loop
    Case("fk_failure", "forward kinematics failure", "motion", HEAVE, "fk_failure", HOLD_PARK,
         PERIOD * 1e3, "controlled", inject=_fail_fk, post_s=1.0),
    Case("singularity", "singularity margin crossed", "motion", YAW, "singularity", HOLD_PARK,
         controller_module.CHECK_BUDGET * 1e3 + PERIOD * 1e3, "controlled", inject=_singular,
         post_s=1.0),
    Case("output_stale", "loop stall: no fresh valve output past output_timeout", "stall",
         SURGE, "output_stale", ISOLATE, I2, "isolate", inject=_stall_output, shows_after=1),
    Case("stall_deadman", "loop stall past the DAQ dead-man", "stall", HEAVE, "isolation_lost",
         ISOLATE, I2, "isolate", inject=_stall, shows_after=1, config=DEADMAN_ALONE),
    Case("command_stale", "command stream stale", "command", HEAVE, None,
         ("engaged", "holding", "parking"), LIM.command_stale_time * 1e3 + I2, "controlled",
         stream=False, post_s=LIM.holding_time + 0.5),
    Case("client_lost", "commanding client lost", "command", SURGE, None,
         ("engaged", "holding", "parking"), I2, "controlled", inject=_client_lost,
         post_s=LIM.holding_time + 0.5),
]  # fmt: skip


@dataclass(slots=True)
class Result:
    """What one case measured."""

    case: Case
    trips: list[str] = field(default_factory=list)
    modes: list[str] = field(default_factory=list)
    measured_ms: float = math.nan
    peak_acceleration: float = 0.0  # m/s^2, platform, after the reaction
    stroke_end_speed: float = 0.0  # m/s, largest speed of a leg at a stroke end
    length_range: tuple[float, float] = (math.inf, -math.inf)
    finite: bool = True
    shutdown: bool = False
    displacement: float = 0.0  # m, largest motion of the platform after the reaction
    after_isolation: float = math.nan  # m, largest motion after the isolation output
    fault_shock: float = 0.0  # m/s^2, peak within shock_s of the injection
    injected_speed: float = 0.0
    wall_s: float = 0.0
    notes: list[str] = field(default_factory=list)


def run_case(case: Case, seed: int = 1) -> Result:
    """Engage, move, inject during the motion, run on; measure."""
    start_wall = time.perf_counter()
    res = Result(case)
    ls = Lockstep(case.config, seed=seed)
    assert ls.engage(timeout=20.0), "did not engage"
    motion = case.motion
    t0 = ls.t
    next_command = t0
    while ls.t < t0 + motion.inject_at - 1e-12:  # move until the speed peaks
        command = None
        if ls.t >= next_command - 1e-12:
            command = motion.command(ls.t - t0)
            next_command += 0.01
        ls.step(command, record=False)
    plant = ls.driver.plant
    state = plant.state
    res.injected_speed = float(
        np.linalg.norm(state.twist[:3]) if motion.axis < 3 else abs(state.twist[5])
    )
    modes = [ls.controller.mode.value]
    if case.fault is not None:
        ls.driver.inject_fault(*case.fault)
    if case.inject is not None:
        case.inject(ls)
    if case.corrupt is not None:
        read = ls.driver.read
        corrupt = case.corrupt

        def corrupted() -> DriverInputs:
            inp = dataclasses.replace(read())
            inp.actuator_lengths = inp.actuator_lengths.copy()
            inp.pressure_diff = inp.pressure_diff.copy()
            inp.spool_feedback = inp.spool_feedback.copy()
            corrupt(inp)
            return inp

        ls.driver.read = corrupted  # type: ignore[method-assign]
    injected = ls.t
    # the cycle that first reads the fault (plant time of its cycle)
    onset = None if case.onset is not None else injected + case.first_read * PERIOD
    reaction_t: float | None = None
    reaction_state = None
    isolated_state = None
    previous_velocity = plant.state.twist[:3].copy()
    end = math.inf
    limit = injected + 30.0
    ls.recording.events.clear()
    while ls.t < min(end, limit):
        if onset is None and case.onset is not None and case.onset(ls.driver.read()):
            onset = ls.t
        command = None
        if case.stream and ls.t >= next_command - 1e-12:
            command = motion.command(ls.t - t0)
            next_command += 0.01
        ls.step(command, record=False)
        ctl = ls.controller
        out = ctl.outputs
        mode = ctl.mode.value
        if mode != modes[-1]:
            modes.append(mode)
        res.finite &= bool(np.all(np.isfinite(out.spool_command)))
        res.shutdown |= bool(out.power_unit_shutdown)
        st = plant.state
        lo, hi = res.length_range
        res.length_range = (min(lo, float(st.lengths.min())), max(hi, float(st.lengths.max())))
        at_end = (st.lengths < LMIN + STROKE_END) | (st.lengths > LMAX - STROKE_END)
        if at_end.any():
            speed = float(np.abs(st.velocities[at_end]).max())
            res.stroke_end_speed = max(res.stroke_end_speed, speed)
        velocity = st.twist[:3]
        acceleration = float(np.linalg.norm(velocity - previous_velocity)) / PERIOD
        previous_velocity = velocity.copy()
        reacted = (case.kind in ("isolate", "burst_downstream") and not out.isolation) or (
            case.kind == "controlled" and mode in ("holding", "parking")
        )
        if reaction_t is None and reacted:
            reaction_t = ls.t - PERIOD  # the cycle just stepped
            reaction_state = st
            end = ls.t + case.post_s
        if ls.t - injected <= case.shock_s:
            res.fault_shock = max(res.fault_shock, acceleration)
        elif reaction_t is not None:
            res.peak_acceleration = max(res.peak_acceleration, acceleration)
        if not out.isolation:
            if isolated_state is None:
                isolated_state = st
                res.after_isolation = 0.0
            res.after_isolation = max(
                res.after_isolation,
                float(np.abs(st.relative_pose[:3] - isolated_state.relative_pose[:3]).max()),
            )
        if reaction_t is not None:
            assert reaction_state is not None
            res.displacement = max(
                res.displacement,
                float(np.abs(st.relative_pose[:3] - reaction_state.relative_pose[:3]).max()),
            )
        if case.kind in ("none", "warning") and reaction_t is None and end == math.inf:
            end = ls.t + case.post_s
        if "fault" in case.modes and mode == "fault" and modes[-1] == "fault":
            end = min(end, ls.t + 0.5)  # the park ended in fault: see the lock, then stop
    res.modes = modes
    res.trips = [str(e[3]["name"]) for e in ls.recording.events if e[1] == "trip"]
    if case.kind in ("warning",):
        res.trips = [
            str(e[3].get("name")) for e in ls.recording.events if e[1] == "warning"
        ] or res.trips
    if reaction_t is not None and onset is not None:
        # cycles from the one that reads the fault to the one that writes the reaction,
        # both counted (a reaction in the same cycle is one period)
        res.measured_ms = (reaction_t - onset + PERIOD) * 1e3
    res.wall_s = time.perf_counter() - start_wall
    return res


def check(res: Result) -> None:
    """The case's reaction, deadline and safety assertions."""
    case = res.case
    if case.kind == "warning":
        assert res.trips and res.modes == ["engaged"], (res.trips, res.modes)
        return
    if case.trip is not None:
        assert res.trips and res.trips[0] == case.trip, res.trips
    else:
        assert res.trips == [], res.trips
    assert tuple(res.modes[: len(case.modes)]) == case.modes, res.modes
    assert res.finite, "a non-finite spool command reached a valve"
    if case.kind in ("isolate", "controlled", "burst_downstream"):
        assert res.measured_ms <= case.deadline_ms + 1e-6, (res.measured_ms, case.deadline_ms)
    if case.shutdown:
        assert res.shutdown, "no hydraulic shutdown request"
    if case.kind == "burst_downstream":
        return  # the leg drains: it cannot be held; the table reports the motion
    lo, hi = res.length_range
    assert lo >= LMIN - 1e-3 and hi <= LMAX + 1e-3, res.length_range
    assert res.stroke_end_speed <= 0.1, res.stroke_end_speed
    if case.kind == "controlled":
        assert res.peak_acceleration < 0.5 * G, res.peak_acceleration


def table(results: list[Result]) -> str:
    """The battery as a markdown table."""
    lines = [
        "| fault | motion (speed at injection) | reaction | deadline ms | measured ms "
        "| peak acc. g | moved after reaction mm | moved after isolation mm | note |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        c = r.case
        reaction = (c.trip or ("warning" if c.kind == "warning" else "none")) + (
            " (" + " > ".join(r.modes) + ")"
        )
        note = {
            "isolate": "lock",
            "burst_downstream": "isolated, leg drains",
            "controlled": "stop/park",
        }.get(c.kind, "")
        if r.shutdown:
            note += ", shutdown requested"
        if c.shock_s:
            note += f", fault's own step {r.fault_shock / G:.2f} g in its first {c.shock_s * 1e3:.0f} ms"
        moved_iso = f"{r.after_isolation * 1e3:.0f}" if math.isfinite(r.after_isolation) else "-"
        deadline = f"{c.deadline_ms:.0f}" if c.kind not in ("none", "warning") else "-"
        measured = f"{r.measured_ms:.0f}" if math.isfinite(r.measured_ms) else "-"
        speed = (
            f"{r.injected_speed:.2f} m/s"
            if c.motion.axis < 3
            else f"{math.degrees(r.injected_speed):.1f} deg/s"
        )
        lines.append(
            f"| {c.cause} | {c.motion.name} ({speed}) | {reaction} | {deadline} "
            f"| {measured} | {r.peak_acceleration / G:.2f} | {r.displacement * 1e3:.0f} "
            f"| {moved_iso} | {note} |"
        )
    causes = {c.case.cause for c in results}
    lines.append(f"\n{len(results)} cases, {len(causes)} distinct causes")
    return "\n".join(lines)


RESULTS: list[Result] = []


@pytest.fixture(scope="module", autouse=True)
def _print_table() -> Iterator[None]:
    yield
    if RESULTS:
        print("\n" + table(sorted(RESULTS, key=lambda r: CASES.index(r.case))))


def test_the_battery_counts_30_distinct_causes() -> None:
    """The battery covers at least 30 distinct causes (per-actuator copies count once)."""
    assert len({c.cause for c in CASES}) >= 30


@pytest.mark.parametrize("case", CASES, ids=[f"{c.id}@{c.motion.name}" for c in CASES])
def test_fault(case: Case) -> None:
    """Inject the case's fault during its motion; check reaction, deadline and safety."""
    res = run_case(case)
    RESULTS.append(res)
    check(res)
