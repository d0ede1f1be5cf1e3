"""The safety chain's defects of issue #7 through the controller in lockstep (plant time).

Each test drives :class:`~motiond.lockstep.Lockstep` (or a bare :class:`Controller` fed
recorded inputs) and checks the reaction docs/safety.md gives.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.base import DriverInputs, DriverOutputs
from drivers.sim import SimDriver
from motiond.config import Config, ConfigError, config_from_mapping, load_config
from motiond.controller import Controller, check_every
from motiond.lockstep import Lockstep
from safety.modes import Mode

CONFIG = load_config(None)
PERIOD = 1.0 / CONFIG.loop.rate_hz
ZERO = np.zeros(6)


def engaged(seed: int = 0, config: Config = CONFIG) -> Lockstep:
    ls = Lockstep(config, seed=seed)
    assert ls.engage(timeout=20.0)
    ls.run(lambda t: (ZERO, None), 0.1, command_period=0.01)
    return ls


def trips_after(ls: Lockstep, t: float) -> list[dict[str, Any]]:
    return [e[3] for e in ls.recording.events if e[1] == "trip" and e[0] >= t]


class _FailingFK:
    """The controller's forward kinematics, reporting no convergence for ``left`` solves."""

    def __init__(self, fk: Any, left: int) -> None:
        self.fk, self.left = fk, left

    def solve(self, lengths: np.ndarray, guess: np.ndarray | None = None) -> Any:
        sol = self.fk.solve(lengths, guess)
        if self.left > 0:
            self.left -= 1
            sol.converged = False
            sol.residual = 1e-3
        return sol

    def __getattr__(self, name: str) -> Any:
        return getattr(self.fk, name)


def fail_fk(ls: Lockstep, cycles: int) -> None:
    """Make the controller's forward kinematics fail for ``cycles`` solves."""
    fk = ls.controller.fk
    ls.controller.fk = _FailingFK(getattr(fk, "fk", fk), cycles)  # type: ignore[assignment]


def test_engage_in_a_trips_hold_is_refused_and_later_trips_still_fire() -> None:
    """One FK failure holds; engage there is refused, stop answers holding, the trip's park
    runs to fault; after reset a 50-cycle FK failure trips again with an event."""
    ls = engaged(seed=3)
    heave = np.array([0.0, 0.0, -0.2, 0.0, 0.0, 0.0])  # m/s: moving, so the stop takes time
    ls.run(lambda t: (heave * t, heave), 0.3, command_period=0.01)
    fail_fk(ls, 1)
    t0 = ls.t
    ls.step()
    assert ls.controller.mode == Mode.HOLDING
    assert [e["name"] for e in trips_after(ls, t0)] == ["fk_failure"]
    reply = ls.request("engage")
    assert reply["ok"] is False and "fk_failure" in str(reply["error"])
    reply = ls.request("stop")
    assert reply == {"ok": True, "mode": "holding"}  # it is holding: the truth
    assert ls.run_until(lambda s: s.controller.mode == Mode.PARKING, 5.0)
    reply = ls.request("stop")
    assert reply["ok"] is False and "fk_failure" in str(reply["error"])
    assert ls.controller.mode == Mode.PARKING
    assert ls.run_until(lambda s: s.controller.mode == Mode.FAULT, 30.0)
    assert ls.request("reset")["ok"]
    assert ls.engage(timeout=30.0)
    fail_fk(ls, 50)
    t1 = ls.t
    for _ in range(50):
        ls.step()
    assert [e["name"] for e in trips_after(ls, t1)] == ["fk_failure"]
    assert ls.controller.mode in (Mode.HOLDING, Mode.PARKING)  # at rest the stop is done at once


def test_stop_in_safe_finds_the_platform_at_rest() -> None:
    """stop in safe (isolation off) replies ok: true with mode safe and changes nothing."""
    ls = Lockstep(CONFIG)
    reply = ls.request("stop")
    assert reply == {"ok": True, "mode": "safe"} or (reply["ok"] and reply["mode"] == "safe")
    assert ls.controller.mode == Mode.SAFE and not ls.controller.outputs.isolation


def test_pressure_channel_out_of_range_isolates_at_once() -> None:
    """A differential-pressure channel reading 50 MPa isolates within two cycles."""
    ls = engaged(seed=4)
    t0 = ls.t
    ls.driver.inject_fault(
        "transducer_out_of_range", {"sensor": "pressure", "actuator": 2, "value": 50e6}
    )
    assert ls.run_until(lambda s: s.controller.mode == Mode.FAULT, 2 * PERIOD + 1e-9)
    assert [e["name"] for e in trips_after(ls, t0)] == ["pressure_reading"]
    assert not ls.controller.outputs.isolation


def test_nan_stamp_isolates_and_latency_is_measured_to_the_write() -> None:
    """A NaN sample stamp trips sample_stamp; every trip's latency is sample stamp -> output
    write, non-negative in lockstep."""
    ls = engaged(seed=5)
    read = ls.driver.read
    ls.driver.read = lambda: dataclasses.replace(read(), stamp=math.nan)  # type: ignore[method-assign]
    t0 = ls.t
    ls.step()
    ls.driver.read = read  # type: ignore[method-assign]
    assert ls.controller.mode == Mode.FAULT
    assert [e["name"] for e in trips_after(ls, t0)] == ["sample_stamp"]
    ls2 = engaged(seed=6)
    ls2.driver.inject_fault("switch", {"name": "chicken_switch_1", "state": True})
    t1 = ls2.t
    ls2.run_until(lambda s: s.controller.mode == Mode.FAULT, 0.01)
    (trip,) = trips_after(ls2, t1)
    assert 0.0 <= trip["latency_s"] <= 2 * PERIOD


def test_a_nan_from_the_valve_law_is_replaced_by_zero_and_trips() -> None:
    """The valve law returning NaN: 0 goes to the valve, isolation off, spool_command_invalid."""
    ls = engaged(seed=7)
    real = ls.controller.law

    class NanLaw:
        def command(self, *args: Any) -> np.ndarray:
            return np.full(6, np.nan)

        def __getattr__(self, name: str) -> Any:
            return getattr(real, name)

    ls.controller.law = NanLaw()  # type: ignore[assignment]
    t0 = ls.t
    ls.step()
    ls.controller.law = real
    out = ls.controller.outputs
    assert np.all(out.spool_command == 0.0) and not out.isolation
    assert [e["name"] for e in trips_after(ls, t0)] == ["spool_command_invalid"]


def test_filter_reaction_park_is_read_from_the_config() -> None:
    """limits.filter_reaction: park makes a clogged filter park; a bad value is refused."""
    cfg = config_from_mapping({"limits": {"filter_reaction": "park"}})
    ls = engaged(seed=8, config=cfg)
    ls.driver.inject_fault("switch", {"name": "pressure_filter", "state": True})
    assert ls.run_until(lambda s: s.controller.mode == Mode.PARKING, 2 * PERIOD + 1e-9)
    with pytest.raises(ConfigError, match="filter_reaction"):
        config_from_mapping({"limits": {"filter_reaction": "explode"}})


@pytest.mark.parametrize("rate", [250.0, 333.0, 500.0, 1000.0, 1500.0, 2000.0])
def test_singularity_check_runs_within_10_ms_at_every_rate(rate: float) -> None:
    """cond(J) is evaluated at least every 10 ms of cycles, whatever the loop rate."""
    cfg = config_from_mapping({"loop": {"rate_hz": rate}})
    ctl = Controller(cfg)
    assert ctl.condition_every == check_every(1.0 / rate)
    assert ctl.condition_every / rate <= 0.010 + 1e-12
    calls: list[int] = []
    real = ctl._condition_kernel
    ctl._condition_kernel = lambda *args: calls.append(ctl._cycle) or real(*args)
    ls = Lockstep(cfg)
    ls.controller = ctl
    ls.run_until(lambda s: False, 0.05)
    gaps = np.diff(calls) / rate
    assert calls and gaps.max() <= 0.010 + 1e-12


def test_sim_driver_close_writes_isolation_off_first() -> None:
    """SimDriver.close() drops the isolation valves and centres the spools before closing."""
    driver = SimDriver(CONFIG, seed=0)
    on = DriverOutputs(spool_command=np.full(6, 0.1), isolation=True)
    driver.write(on)
    assert driver.read().isolation_feedback
    driver.close()
    assert not driver.read().isolation_feedback
    driver.close()  # idempotent


# --- every input field: NaN / inf / implausible on one -> its documented reaction ----------

HEALTHY: DriverInputs | None = None


def healthy_inputs() -> DriverInputs:
    """Inputs of the plant engaged at neutral (recorded once)."""
    global HEALTHY
    if HEALTHY is None:
        ls = engaged(seed=11)
        HEALTHY = copy.deepcopy(ls.driver.read())
    return HEALTHY


def _set(field: str, index: int, value: Any) -> Callable[[DriverInputs], None]:
    def apply(inp: DriverInputs) -> None:
        target: Any = inp.switches if field.startswith("sw.") else inp
        name = field.removeprefix("sw.")
        current = getattr(target, name)
        if isinstance(current, np.ndarray):
            current[index % current.size] = value
        else:
            setattr(target, name, value)

    return apply


BAD_NUMBERS = [math.nan, math.inf, -math.inf]
#: (field, bad values beside NaN/inf, trip, mode it ends in, cycles it may take)
CASES: list[tuple[str, list[Any], str, Mode, int]] = [
    ("actuator_lengths", [*BAD_NUMBERS, 1.0, 4.0], "transducer_range", Mode.FAULT, 1),
    ("pressure_diff", [*BAD_NUMBERS, 50e6, -30e6], "pressure_reading", Mode.FAULT, 1),
    ("spool_feedback", [*BAD_NUMBERS, 1.5, -2.0], "spool_feedback", Mode.FAULT, 1),
    ("supply_pressure", [*BAD_NUMBERS, -5e6, 80e6], "supply_reading", Mode.FAULT, 1),
    ("fluid_temperature_c", [*BAD_NUMBERS, -80.0, 400.0], "temperature_reading", Mode.FAULT, 1),
    ("stamp", [*BAD_NUMBERS, -1.0], "sample_stamp", Mode.FAULT, 1),
    ("lengths_fresh", [False], "transducer_stale", Mode.FAULT, 3),
    ("isolation_feedback", [False], "isolation_lost", Mode.FAULT, 1),
    ("frame_faults", [["counter repeated"]], "bad_frame", Mode.FAULT, 1),
    ("sw.chicken", [True], "chicken_switch", Mode.FAULT, 1),
    ("sw.actuator_limit", [True], "actuator_limit", Mode.FAULT, 1),
    ("sw.platform_limit", [True], "platform_limit", Mode.FAULT, 1),
    ("sw.fluid_level", [True], "fluid_level", Mode.PARKING, 1),
    ("sw.fluid_temperature", [True], "fluid_temperature", Mode.PARKING, 1),
    ("sw.pressure_filter", [True], "", Mode.ENGAGED, 1),
    ("sw.pilot_filter", [True], "", Mode.ENGAGED, 1),
]


@st.composite
def corruption(draw: st.DrawFn) -> tuple[str, int, Any, str, Mode, int]:
    field, values, trip, mode, cycles = draw(st.sampled_from(CASES))
    value = draw(st.sampled_from(values))
    index = draw(st.integers(0, 5))
    return field, index, value, trip, mode, cycles


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(corruption())
def test_any_bad_input_field_gives_its_reaction_and_finite_outputs(
    case: tuple[str, int, Any, str, Mode, int],
) -> None:
    """One input field of an engaged controller corrupted: its trip and mode; outputs finite
    every cycle; isolating trips drop the valves."""
    field, index, value, trip, mode, cycles = case
    base = healthy_inputs()
    ctl = Controller(CONFIG)
    inp = copy.deepcopy(base)
    now = 0.0
    ctl.request("engage", {}, now)
    for _ in range(200):
        now += PERIOD
        inp.stamp = now - PERIOD
        ctl.cycle(inp, now)
        ctl.written(now)
        if ctl.mode == Mode.ENGAGED:
            break
    assert ctl.mode == Mode.ENGAGED, ctl.events
    ctl.events.clear()
    bad = copy.deepcopy(inp)
    for _ in range(cycles):
        now += PERIOD
        bad.stamp = now - PERIOD
        _set(field, index, value)(bad)
        out = ctl.cycle(bad, now)
        ctl.written(now)
        assert np.all(np.isfinite(out.spool_command))
    names = [v["name"] for kind, _, v in ctl.events if kind == "trip"]
    if trip:
        assert trip in names, ctl.events
        latency = next(v["latency_s"] for kind, _, v in ctl.events if kind == "trip")
        assert field == "stamp" or latency >= 0.0
    else:
        assert names == [] and any(kind == "warning" for kind, _, _ in ctl.events)
    assert ctl.mode == mode
    if mode == Mode.FAULT:
        assert not out.isolation and np.all(out.spool_command == 0.0)
