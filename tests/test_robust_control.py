"""Each robustness part of the valve law improves a tracking figure on a plant it does not model
(lockstep; the controller on the default config, the plant changed)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motiond.config import Config, load_config
from motiond.config.schema import PSI
from motiond.demos import DEMOS, sine
from motiond.lockstep import Lockstep, raw_setpoints

Array = NDArray[np.float64]
TOUR = DEMOS["tour"][0]
REPOSITORY = Path(__file__).resolve().parent.parent


def configs(plant: dict[str, dict[str, Any]], **control: Any) -> tuple[Config, Config]:
    """(controller config with ``control`` fields and raw setpoints, plant config)."""
    base = load_config(None)
    ctl = raw_setpoints(base, **{"identification": True, **control})
    plant_cfg = base
    for section, fields in plant.items():
        plant_cfg = dataclasses.replace(
            plant_cfg, **{section: dataclasses.replace(getattr(plant_cfg, section), **fields)}
        )
    return ctl, plant_cfg


def session(plant: dict[str, dict[str, Any]], **control: Any) -> Lockstep:
    ctl, plant_cfg = configs(plant, **control)
    ls = Lockstep(ctl, plant_config=plant_cfg)
    assert ls.engage(10.0)
    return ls


def stream(ls: Lockstep, source: Callable[[float], tuple[Array, Array]], duration: float,
           every: int = 1) -> tuple[Array, Array, Array]:  # fmt: skip
    """Stream ``source`` (every ``every`` cycles); times, commands and true poses."""
    start, k = ls.t, 0
    ts, cmd, true = [], [], []
    command = source(0.0)
    while ls.t < start + duration - 1e-12:
        if k % every == 0:
            command = source(ls.t - start)
            ls.step(command, record=False)
        else:
            ls.step(None, record=False)
        k += 1
        ts.append(ls.t - start)
        cmd.append(command[0])
        true.append(ls.driver.plant.state.relative_pose)
    return np.array(ts), np.array(cmd), np.array(true)


def hold_error(ls: Lockstep) -> float:
    """Largest mean leg-length error (m) over the last of 3 s held at neutral."""
    zero = (np.zeros(6), np.zeros(6))
    stream(ls, lambda t: zero, 2.0, every=10)
    errors = []
    for _ in range(1000):
        ls.step(zero, record=False)
        errors.append(ls.controller.state.length_setpoints - ls.driver.plant.state.lengths)
    return float(np.max(np.abs(np.mean(errors, axis=0))))


def gain_db(ls: Lockstep, axis: int, amplitude: float, frequency: float) -> float:
    """Gain (dB) of the plant's pose over a raw sine command, fitted after 1 s."""
    t, cmd, true = stream(ls, sine(axis, amplitude, frequency), 1.0 + max(1.0 / frequency, 1.0))
    m = t >= 1.0
    w = 2 * math.pi * frequency
    basis = np.column_stack([np.sin(w * t[m]), np.cos(w * t[m]), np.ones(m.sum())])
    out = np.linalg.lstsq(basis, true[m, axis], rcond=None)[0]
    inp = np.linalg.lstsq(basis, cmd[m, axis], rcond=None)[0]
    return 20 * math.log10(math.hypot(out[0], out[1]) / math.hypot(inp[0], inp[1]))


OFFSET = {"plant": {"spool_offset": np.array([0.02, 0, 0, 0, 0, 0])}}


def test_position_integral_removes_the_spool_offsets_hold_error() -> None:
    """Spool 1 offset by 2 %: the PI position loop holds leg 1 to < 10 % of the P loop's error."""
    without = hold_error(session(OFFSET))
    with_integral = hold_error(session(OFFSET, position_integral=0.1))
    assert without > 1e-3  # the offset really costs a millimetre or more
    assert with_integral < 0.1 * without


def test_valve_adaptation_removes_most_of_the_spool_offsets_hold_error() -> None:
    """Spool 1 offset by 2 %: fitting the valve's flow offset holds leg 1 to < 20 % of the
    error without it."""
    without = hold_error(session(OFFSET))
    adapted = hold_error(session(OFFSET, valve_adaptation=True))
    assert adapted < 0.2 * without


def test_design_bulk_modulus_lowers_the_3_hz_peak_on_soft_oil() -> None:
    """β 600 MPa in the plant: scheduling the gains on 450 MPa brings the x sweep's 3 Hz gain
    closer to 0 dB than scheduling on the model's 900 MPa."""
    soft = {"fluid": {"bulk_modulus": 600e6}}
    nominal = gain_db(session(soft), 0, 0.005, 3.0)
    robust = gain_db(session(soft, design_bulk_modulus=450e6), 0, 0.005, 3.0)
    assert nominal > 1.0  # the soft oil's peak is there
    assert abs(robust) < abs(nominal) - 0.5


def test_identified_friction_feedforward_restores_small_motion() -> None:
    """300 N of friction per leg: after 3 s of tour, the identified friction in the force
    feed-forward brings the 2 mm 0.3 Hz x sine's gain to within a third of its shortfall."""
    friction = {"plant": {"coulomb_friction": np.full(6, 300.0)}}
    results = []
    for ff in (False, True):
        ls = session(friction, friction_feedforward=ff)
        stream(ls, TOUR, 3.0, every=10)
        stream(ls, lambda t: (np.zeros(6), np.zeros(6)), 1.0, every=10)
        results.append(gain_db(ls, 0, 0.002, 0.3))
    without, with_ff = results
    assert without < -0.4  # friction holds the small motion back
    assert abs(with_ff) < abs(without) / 3


def test_identified_load_restores_the_sine_on_a_heavier_platform() -> None:
    """350 kg against a 250 kg model: after 3 s of tour, the identified load cuts the 0.15 m
    1 Hz sine's RMS error to under a third."""
    heavy = {"platform": {"mass": 350.0}}
    rms = []
    for identified in (False, True):
        ls = session(heavy, identified_load=identified)
        stream(ls, TOUR, 3.0, every=10)
        stream(ls, lambda t: (np.zeros(6), np.zeros(6)), 1.0, every=10)
        t, cmd, true = stream(ls, sine(0, 0.15, 1.0), 3.0)
        m = t >= 1.0
        rms.append(float(np.sqrt(np.mean((true[m, 0] - cmd[m, 0]) ** 2))))
    assert rms[0] > 3e-3
    assert rms[1] < rms[0] / 3


def test_flow_observer_restores_the_sine_on_soft_oil() -> None:
    """β 600 MPa and the valve gains ±10 % in the plant: the flow observer cuts the 0.15 m 1 Hz
    sine's RMS error to under 70 % of the law's without it, and under 1 mm."""
    plant: dict[str, dict[str, Any]] = {
        "fluid": {"bulk_modulus": 600e6},
        "plant": {"valve_gain": np.array([1.1, 0.9, 1.1, 0.9, 1.1, 0.9])},
    }
    rms = []
    for observer in (False, True):
        t, cmd, true = stream(session(plant, flow_observer=observer), sine(0, 0.15, 1.0), 3.0)
        m = t >= 1.0
        rms.append(float(np.sqrt(np.mean((true[m, 0] - cmd[m, 0]) ** 2))))
    without, with_observer = rms
    assert without > 1.2e-3  # the soft oil costs the feed-forward
    assert with_observer < 0.7 * without
    assert with_observer < 1.0e-3


def test_flow_observer_removes_the_spool_offsets_hold_error() -> None:
    """Spool 1 offset by 2 %: the flow observer holds leg 1 to < 10 % of the error without it."""
    without = hold_error(session(OFFSET))
    observed = hold_error(session(OFFSET, flow_observer=True))
    assert without > 1e-3
    assert observed < 0.1 * without


def test_flow_observer_never_sends_a_nan_spool_and_nan_supply_still_trips() -> None:
    """The robust set with the observer, moving: a NaN supply reading trips the loop to fault
    and every spool command written stays finite; so does a NaN load-pressure reading."""
    for name, index in (("supply_pressure", -1), ("pressure_diff", 2)):
        ls = session({}, flow_observer=True, identified_load=True, friction_feedforward=True)
        stream(ls, sine(0, 0.05, 1.0), 0.5)
        read = ls.driver.read

        def corrupted(read: Any = read, name: str = name, index: int = index) -> Any:
            inputs = read()
            if index < 0:
                inputs.supply_pressure = math.nan
            else:
                getattr(inputs, name)[index] = math.nan
            return inputs

        ls.driver.read = corrupted  # type: ignore[method-assign]
        spools = []
        for _ in range(50):
            ls.step(None, record=False)
            spools.append(ls.controller.outputs.spool_command.copy())
        assert np.all(np.isfinite(spools)), name
        assert ls.controller.mode.value in ("fault", "parking"), name
        assert ls.controller.active_trips, name


def test_config_robust_keeps_the_worst_combination_flat_at_3_hz() -> None:
    """config/robust.yaml as shipped, raw setpoints, on 350 kg, CoM 0.1 m forward, β 600 MPa,
    spool 1 offset 2 %, 2300 psi and 300 N of friction per leg: after 5 s of tour, the 5 mm
    3 Hz x sweep's gain is within ±1 dB, and at least 0.2 dB nearer 0 dB than with the same
    file's observer at 5 Hz."""
    plant = {
        "platform": {"mass": 350.0, "com_offset": np.array([0.1, 0.0, 0.0])},
        "fluid": {"bulk_modulus": 600e6},
        "plant": {
            "spool_offset": np.array([0.02, 0, 0, 0, 0, 0]),
            "coulomb_friction": np.full(6, 300.0),
        },
        "power_unit": {"supply_pressure": 2300 * PSI},
    }
    robust = raw_setpoints(load_config(REPOSITORY / "config" / "robust.yaml"))
    _, plant_cfg = configs(plant)
    gains = []
    for observer_hz in (robust.control.observer_filter_hz, 5.0):
        ctl = dataclasses.replace(
            robust, control=dataclasses.replace(robust.control, observer_filter_hz=observer_hz)
        )
        ls = Lockstep(ctl, plant_config=plant_cfg)
        assert ls.engage(10.0)
        stream(ls, TOUR, 5.0, every=10)
        stream(ls, lambda t: (np.zeros(6), np.zeros(6)), 0.5, every=10)
        gains.append(gain_db(ls, 0, 0.005, 3.0))
    shipped, slower = gains
    assert abs(shipped) <= 1.0
    assert abs(shipped) < abs(slower) - 0.2
