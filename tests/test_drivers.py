"""Drivers found by name; the sim driver's DAQ behaviour (timestamps, freshness, dead-man)."""

from __future__ import annotations

import numpy as np
import pytest

from drivers import DriverError, DriverOutputs, driver_class, open_driver
from drivers.sim import SimDriver
from motiond.config import load_config

CONFIG = load_config(None)


def test_drivers_are_found_by_name_and_unknown_names_are_refused() -> None:
    assert driver_class("sim") is SimDriver
    with pytest.raises(DriverError, match=r"driver 'dac': unknown; available: can, sim"):
        driver_class("dac")


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_sim_driver_reads_what_the_plant_senses() -> None:
    clock = Clock()
    driver = open_driver("sim", CONFIG, seed=3, clock=clock)
    assert isinstance(driver, SimDriver)
    inputs = driver.read()
    assert np.all(np.abs(inputs.actuator_lengths - 2.6022) < 1e-3)
    assert inputs.pressure_diff == pytest.approx(np.full(6, -6.56e6), rel=0.01)  # docs/zenoh.md
    assert not inputs.isolation_feedback
    out = DriverOutputs(isolation=True)
    seq = inputs.sequence
    clock.t = 0.001
    driver.write(out)
    assert driver.read().sequence == seq + 1
    assert driver.read().stamp == pytest.approx(0.001)
    assert driver.read().lengths_fresh.all()  # transducers update every 1 ms
    assert driver.read().isolation_feedback


def test_dead_man_drops_isolation_until_rearmed() -> None:
    clock = Clock()
    driver = SimDriver(CONFIG, seed=4, clock=clock)
    on = DriverOutputs(isolation=True)
    for k in range(5):
        clock.t = 0.001 * (k + 1)
        driver.write(on)
    assert driver.read().isolation_feedback
    clock.t += CONFIG.timing.deadman_timeout + 0.005  # the loop stalled past the dead-man
    driver.write(on)
    assert driver.deadman_dropped and not driver.read().isolation_feedback
    clock.t += 0.001
    driver.write(on)  # refreshing again does not re-energise by itself
    assert not driver.read().isolation_feedback
    clock.t += 0.001
    driver.write(DriverOutputs(isolation=False))  # re-armed
    clock.t += 0.001
    driver.write(on)
    assert driver.read().isolation_feedback


def test_the_plant_keeps_to_the_clock_after_skipped_deadlines() -> None:
    """Writes at 1, 2, 4 and 24 ms on the driver's clock: the stamps (the plant's sample
    clock) advance 1, 1, 2 periods, then 1 + CATCH_UP for the 20 ms stall; a plant written
    at 1 and 2 ms then held the same outputs for two single periods is where the skipped
    write left the first one."""
    period = 1.0 / CONFIG.loop.rate_hz
    clock = Clock()
    driver = SimDriver(CONFIG, seed=5, clock=clock)
    twin_clock = Clock()
    twin = SimDriver(CONFIG, seed=5, clock=twin_clock)
    out = DriverOutputs(isolation=True)
    out.spool_command[:] = 0.2
    stamps = []
    for t in (0.001, 0.002, 0.004):
        clock.t = t
        driver.write(out)
        stamps.append(driver.read().stamp)
    for t in (0.001, 0.002, 0.003, 0.004):
        twin_clock.t = t
        twin.write(out)
    assert np.diff(stamps) == pytest.approx([period, 2 * period])
    assert twin.read().stamp == pytest.approx(stamps[-1])
    assert driver.read().actuator_lengths == pytest.approx(twin.read().actuator_lengths, abs=1e-9)
    assert driver.plant.t == pytest.approx(twin.plant.t)
    clock.t = 0.024
    driver.write(out)
    assert driver.read().stamp - stamps[-1] == pytest.approx((1 + SimDriver.CATCH_UP) * period)


def test_fault_injection_by_name_with_clear_errors() -> None:
    driver = SimDriver(CONFIG, seed=5)
    injected = driver.inject_fault("transducer_stuck", {"actuator": 2})
    assert injected["fault"] == "transducer_stuck" and injected["actuator"] == 2
    with pytest.raises(ValueError, match="unknown fault 'melt'"):
        driver.inject_fault("melt", {})
    with pytest.raises(ValueError, match="actuator"):
        driver.inject_fault("transducer_stuck", {"actuator": 9})
    driver.clear_faults()
    assert driver.plant.faults == []
