"""Open-loop scenarios for people checking the plant model (``motiond sim run SCENARIO.yaml``).

A scenario is a mapping (YAML), all keys optional except ``duration``::

    duration: 2.0              # s of plant time
    seed: 0                    # sensor noise
    realtime: false            # true: paced to the wall clock on absolute deadlines
    initial_pose: [0, 0, 0, 0, 0, 0]   # neutral-relative, m and deg
    events:                    # applied in time order, each from its t on
      - {t: 0.0, spool: [0.2, 0.2, 0.2, 0.2, 0.2, 0.2]}   # open-loop spool, fraction
      - {t: 0.5, hold_pose: [0, 0, 0.1, 0, 0, 5], gain: 5.0}  # P length loop on true lengths
      - {t: 1.0, isolation: false}
      - {t: 1.2, home_valves: true}
      - {t: 0.8, fault: valve_stuck, actuator: 2}           # any fault of sim.faults
      - {t: 1.5, clear: valve_stuck}                        # or clear: all
    output: run.csv            # or .npz (the CLI's --output wins)

:func:`parse_scenario` validates it and :func:`run_scenario` returns the time series as
named arrays (SI; angles in rad), one row per control period.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motiond.config.schema import Config
from motiond.kinematics import inverse_kinematics
from sim.faults import FAULTS, FaultError, make_fault
from sim.plant import Plant

Array = NDArray[np.float64]

EVENT_KEYS = {"t", "spool", "hold_pose", "gain", "isolation", "home_valves", "fault", "clear"}


class ScenarioError(ValueError):
    """A scenario that cannot be run (with the key at fault in the message)."""


@dataclass(frozen=True, slots=True)
class Event:
    """One scenario event: at ``t`` (s) change the inputs, inject or clear a fault."""

    t: float
    spool: Array | None = None
    hold_pose: Array | None = None
    gain: float = 5.0
    isolation: bool | None = None
    home_valves: bool | None = None
    fault: str | None = None
    fault_params: dict[str, Any] = field(default_factory=dict)
    clear: str | None = None


@dataclass(frozen=True, slots=True)
class Scenario:
    """A validated scenario."""

    duration: float
    seed: int | None
    realtime: bool
    initial_pose: Array
    events: tuple[Event, ...]
    output: str | None


def _vector6(value: Any, where: str, degrees: bool = False) -> Array:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ScenarioError(f"{where}: expected 6 numbers") from None
    if arr.shape != (6,) or not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{where}: expected 6 finite numbers, got {value!r}")
    if degrees:
        arr[3:] = np.radians(arr[3:])
    return arr


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _flag(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise ScenarioError(f"{where}: expected true or false, got {value!r}")
    return value


def parse_scenario(data: Any) -> Scenario:
    """Validate a scenario mapping (see the module docstring)."""
    if not isinstance(data, dict):
        raise ScenarioError("scenario: expected a mapping")
    unknown = set(data) - {"duration", "seed", "realtime", "initial_pose", "events", "output"}
    if unknown:
        raise ScenarioError(f"scenario: unknown key(s) {', '.join(sorted(unknown))}")
    if "duration" not in data:
        raise ScenarioError("scenario: duration is required (s)")
    duration = _number(data["duration"], "duration")
    if not 0.0 < duration <= 3600.0:
        raise ScenarioError("duration: must be within (0, 3600] s")
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ScenarioError(f"seed: expected a non-negative integer, got {seed!r}")
    events = []
    for k, raw in enumerate(data.get("events") or []):
        where = f"events[{k}]"
        if not isinstance(raw, dict):
            raise ScenarioError(f"{where}: expected a mapping")
        fault = raw.get("fault")
        bad = set(raw) - EVENT_KEYS
        if fault is None and bad:
            raise ScenarioError(f"{where}: unknown key(s) {', '.join(sorted(bad))}")
        if fault is not None and fault not in FAULTS:
            raise ScenarioError(
                f"{where}: unknown fault {fault!r}; known: {', '.join(sorted(FAULTS))}"
            )
        params = {key: raw[key] for key in bad} if fault is not None else {}
        if fault is not None:
            try:
                make_fault(str(fault), 0.0, **params)
            except FaultError as exc:
                raise ScenarioError(f"{where}: {exc}") from None
        clear = raw.get("clear")
        if clear is not None and clear != "all" and clear not in FAULTS:
            raise ScenarioError(f"{where}: clear: expected a fault name or 'all', got {clear!r}")
        events.append(
            Event(
                t=_number(raw.get("t", 0.0), f"{where}.t"),
                spool=None if "spool" not in raw else _vector6(raw["spool"], f"{where}.spool"),
                hold_pose=None
                if "hold_pose" not in raw
                else _vector6(raw["hold_pose"], f"{where}.hold_pose", degrees=True),
                gain=_number(raw.get("gain", 5.0), f"{where}.gain"),
                isolation=None
                if "isolation" not in raw
                else _flag(raw["isolation"], f"{where}.isolation"),
                home_valves=None
                if "home_valves" not in raw
                else _flag(raw["home_valves"], f"{where}.home_valves"),
                fault=None if fault is None else str(fault),
                fault_params=params,
                clear=None if clear is None else str(clear),
            )
        )
    events.sort(key=lambda e: e.t)
    initial = _vector6(data.get("initial_pose", [0.0] * 6), "initial_pose", degrees=True)
    output = data.get("output")
    if output is not None and not isinstance(output, str):
        raise ScenarioError("output: expected a file name")
    return Scenario(
        duration,
        seed,
        _flag(data.get("realtime", False), "realtime"),
        initial,
        tuple(events),
        output,
    )


COLUMNS_6 = ("pose", "lengths", "blind_pressure", "spool_position", "spool_command",
             "measured_lengths", "pressure_diff", "spool_feedback")  # fmt: skip
COLUMNS_1 = ("t", "supply_pressure", "measured_supply_pressure", "fluid_temperature_c",
             "tank_fluid", "isolation", "substeps")  # fmt: skip


def run_scenario(config: Config, scenario: Scenario, *, compiled: bool = True) -> dict[str, Array]:
    """Run it: returns the time series (``pose`` neutral-relative, m and rad; SI otherwise)."""
    initial = [float(v) for v in scenario.initial_pose]
    plant = Plant(config, seed=scenario.seed, compiled=compiled, relative_pose=initial)
    geometry = plant.model.geometry
    steps = max(1, round(scenario.duration / plant.period))
    series: dict[str, Array] = {name: np.zeros((steps, 6)) for name in COLUMNS_6}
    series.update({name: np.zeros(steps) for name in COLUMNS_1})
    spool = np.zeros(6)
    target: Array | None = None
    gain = 5.0
    isolation = True
    pending = list(scenario.events)
    start = time.monotonic()
    for k in range(steps):
        while pending and pending[0].t <= plant.t + 1e-9:
            event = pending.pop(0)
            if event.spool is not None:
                spool, target = event.spool, None
            if event.hold_pose is not None:
                target = inverse_kinematics(geometry, geometry.to_base(event.hold_pose))
                gain = event.gain
            if event.isolation is not None:
                isolation = event.isolation
            if event.home_valves is not None:
                plant.set_home_valves(event.home_valves)
            if event.clear is not None:
                plant.clear(None if event.clear == "all" else event.clear)
            if event.fault is not None:
                plant.inject(event.fault, **event.fault_params)
        command = spool if target is None else np.clip(gain * (target - plant.state.lengths), -1, 1)
        readings = plant.step(command, isolation)
        state = plant.state
        row = {
            "pose": state.relative_pose, "lengths": state.lengths,
            "blind_pressure": state.blind_pressure, "spool_position": state.spool_position,
            "spool_command": command, "measured_lengths": readings.lengths,
            "pressure_diff": readings.pressure_diff, "spool_feedback": readings.spool_feedback,
        }  # fmt: skip
        for name, value in row.items():
            series[name][k] = value
        series["t"][k] = plant.t
        series["supply_pressure"][k] = state.supply_pressure
        series["measured_supply_pressure"][k] = readings.supply_pressure
        series["fluid_temperature_c"][k] = readings.fluid_temperature_c
        series["tank_fluid"][k] = state.tank_fluid
        series["isolation"][k] = float(isolation)
        series["substeps"][k] = plant.substeps
        if scenario.realtime:
            delay = start + (k + 1) * plant.period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    return series


def to_columns(series: dict[str, Array]) -> tuple[list[str], Array]:
    """Flat CSV columns: ``pose_1 .. pose_6`` etc. (actuators and pose axes numbered 1-6)."""
    names: list[str] = []
    blocks: list[Array] = []
    for name in (*COLUMNS_1[:1], *COLUMNS_6, *COLUMNS_1[1:]):
        value = series[name]
        if value.ndim == 1:
            names.append(name)
            blocks.append(value[:, None])
        else:
            names.extend(f"{name}_{i + 1}" for i in range(value.shape[1]))
            blocks.append(value)
    return names, np.hstack(blocks)
