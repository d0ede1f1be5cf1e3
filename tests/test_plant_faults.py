"""Plant faults (issue #3 item 5), sensors and switches: each fault does what its name says."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from motiond.config.schema import GPM, PSI, Config
from sim import FAULTS, FaultError, Plant
from sim.faults import SWITCHES
from sim.sensors import DigitalInputs


def quiet() -> Config:
    c = Config()
    return replace(
        c,
        sensors=replace(
            c.sensors, length_noise=0.0, pressure_noise=0.0, supply_noise=0.0, spool_noise=0.0,
            temperature_noise=0.0,
        ),
    )  # fmt: skip


def run(plant: Plant, steps: int, command: float = 0.0, isolation: bool = True) -> None:
    for _ in range(steps):
        plant.step(np.full(6, command), isolation)


# --- names and parameters -------------------------------------------------------------------
def test_unknown_fault_and_bad_parameters_are_rejected() -> None:
    plant = Plant()
    with pytest.raises(FaultError, match=r"unknown fault 'valve_melted'.*known:"):
        plant.inject("valve_melted")
    with pytest.raises(FaultError, match=r"unknown parameter.*colour.*accepted: actuator, offset"):
        plant.inject("valve_offset", colour="red")
    with pytest.raises(FaultError, match=r"actuator must be within \[0, 6\]"):
        plant.inject("valve_stuck", actuator=7)
    with pytest.raises(FaultError, match="actuator must be an integer"):
        plant.inject("valve_stuck", actuator=1.5)
    with pytest.raises(FaultError, match="sensor must be one of length"):
        plant.inject("transducer_stuck", sensor="thermometer")
    with pytest.raises(FaultError, match="must be a number"):
        plant.inject("pump_failure", flow_fraction="none")
    with pytest.raises(FaultError, match="name must be one of"):
        plant.inject("switch", name="big_red_button")
    with pytest.raises(FaultError, match="unknown fault"):
        plant.clear("nonsense")
    assert plant.faults == []


def test_every_fault_can_be_injected_with_its_defaults_and_cleared() -> None:
    plant = Plant()
    for name in FAULTS:
        plant.inject(name)
        plant.step(np.zeros(6), True)
    assert len(plant.faults) == len(FAULTS)
    assert plant.clear("switch") == 1
    assert plant.clear() == len(FAULTS) - 1
    assert plant.faults == []


# --- transducers ------------------------------------------------------------------------------
def test_transducer_stuck_noisy_out_of_range_dropout_delayed() -> None:
    plant = Plant(quiet())
    run(plant, 20)
    plant.inject("transducer_stuck", actuator=1)
    plant.inject("transducer_noisy", actuator=2, sigma=1e-3)
    plant.inject("transducer_out_of_range", actuator=3)
    plant.inject("transducer_dropout", actuator=4)
    plant.inject("transducer_delayed", actuator=5, delay=0.05)
    counters0 = plant.read().length_counters
    first = plant.step(np.full(6, -0.5), True)
    series = [plant.step(np.full(6, -0.5), True) for _ in range(200)]
    lengths = np.array([r.lengths for r in series])
    truth = plant.state.lengths
    assert np.ptp(lengths[:, 0]) == 0.0 and abs(lengths[-1, 0] - truth[0]) > 0.05  # stuck
    residual = lengths[:, 1] - lengths[:, 5]  # same motion on legs 2 and 6 (symmetry)
    assert 0.5e-3 < np.std(residual) < 2e-3  # noisy, sigma 1 mm
    assert np.all(lengths[:, 2] > Config().actuators.length_max + 0.1)  # out of range
    assert np.ptp(lengths[:, 3]) == 0.0  # dropout holds ...
    assert series[-1].length_counters[3] == counters0[3]  # ... and its counter stops
    assert series[-1].length_counters[0] == counters0[0] + 201  # stuck still counts
    # delayed: the reading is leg 5's true value 50 ms (50 samples) earlier
    assert lengths[-1, 4] == pytest.approx(lengths[-51, 5], abs=1e-5)
    assert first.lengths[4] != pytest.approx(lengths[-1, 4])


def test_supply_and_pressure_channel_faults() -> None:
    plant = Plant(quiet())
    plant.inject("transducer_out_of_range", sensor="supply", value=0.0)
    plant.inject("transducer_stuck", sensor="pressure", actuator=0)
    held = plant.read().pressure_diff
    run(plant, 100, command=-1.0)
    r = plant.read()
    assert r.supply_pressure == 0.0
    assert np.array_equal(r.pressure_diff, held)


# --- valves, hoses, power unit ----------------------------------------------------------------
def test_valve_stuck_and_offset() -> None:
    plant = Plant(quiet())
    plant.inject("valve_stuck", actuator=2, position=0.0)
    run(plant, 200, command=1.0)
    s = plant.state
    assert s.spool_position[1] == 0.0 and np.all(s.spool_position[[0, 2, 3, 4, 5]] > 0.99)
    assert plant.read().spool_feedback[1] == pytest.approx(0.0, abs=1e-12)
    offset = Plant(quiet())
    offset.inject("valve_offset", actuator=3, offset=0.25)
    run(offset, 100, command=0.0)
    s = offset.state
    assert s.spool_position[2] == pytest.approx(0.25, abs=0.01)
    assert s.velocities[2] > 0.1 > abs(s.velocities[0])


def test_hose_burst_on_one_actuator() -> None:
    plant = Plant(quiet())
    tank0 = plant.tank_fluid()
    plant.inject("hose_burst", actuator=4)
    run(plant, 300, isolation=False)
    s = plant.state
    # its blind end drains through the break, the rod-end pressure pulls it in while the
    # five locked legs hold the platform's other five degrees of freedom
    assert s.blind_pressure[3] < 0.6 * s.blind_pressure[[0, 1, 2, 4, 5]].min()
    assert s.lengths[3] < s.lengths[0] - 0.1
    # the oil on the floor came out of the blind end; the tank refills the growing rod end
    rod_end_growth = Config().actuators.annulus_area * (2.60223 - s.lengths[3])
    assert plant.tank_fluid() == pytest.approx(tank0 - rod_end_growth, rel=0.05)


def test_pump_failure_and_gas_loss_and_spike() -> None:
    plant, healthy = Plant(quiet()), Plant(quiet())
    plant.inject("pump_failure")
    run(plant, 700, command=-1.0)
    run(healthy, 700, command=-1.0)
    assert plant.state.pump_flow == 0.0 and healthy.state.pump_flow > 25 * GPM
    # the accumulators alone give all the ~55 gpm: the supply sags much further
    assert plant.state.supply_pressure < healthy.state.supply_pressure - 40 * PSI
    gas = Plant(quiet())
    before = gas.state.supply_pressure
    gas.inject("accumulator_gas_loss", fraction=0.5)
    assert gas.state.supply_pressure == pytest.approx(0.5 * before)
    # the pump recharges it, on half the gas: 17 l to compress at 30 gpm, ~9 s
    run(gas, 10_000, isolation=False)
    assert gas.state.supply_pressure == pytest.approx(2000 * PSI, abs=20 * PSI)
    spike = Plant(quiet())
    spike.inject("supply_spike", pressure=800 * PSI, duration=0.01)
    assert spike.step(np.zeros(6), False).supply_pressure == pytest.approx(2800 * PSI, abs=10 * PSI)
    run(spike, 20, isolation=False)
    assert spike.read().supply_pressure < 2010 * PSI


# --- slow variables and switches --------------------------------------------------------------
def test_fluid_leak_trips_the_level_switch() -> None:
    plant = Plant(quiet())
    margin = plant.tank_fluid() - Config().power_unit.level_switch_volume
    plant.inject("fluid_leak", rate=margin / 0.5)  # all of the margin in 0.5 s
    run(plant, 400, isolation=False)
    assert not plant.read().switches.fluid_level
    run(plant, 200, isolation=False)
    assert plant.read().switches.fluid_level


def test_overheating_trips_the_temperature_switch() -> None:
    plant = Plant(quiet())
    pu = Config().power_unit
    heat = (pu.temperature_switch_c - pu.initial_temperature_c) * pu.heat_capacity / 0.5
    plant.inject("overheating", heat=heat)
    run(plant, 400, isolation=False)
    assert not plant.read().switches.fluid_temperature
    run(plant, 200, isolation=False)
    r = plant.read()
    assert r.switches.fluid_temperature and r.fluid_temperature_c > pu.temperature_switch_c


def test_filter_clog_trips_the_filter_switches() -> None:
    plant = Plant(quiet())
    plant.inject("filter_clog", filter="pilot", level=1.0)
    plant.inject("filter_clog", filter="pressure", level=1.0)
    run(plant, 5, isolation=False)
    assert plant.read().switches.pilot_filter
    assert not plant.read().switches.pressure_filter  # no flow through it yet: no drop
    run(plant, 300, command=-1.0)  # full flow: the clogged filter drops 150 psi
    assert plant.read().switches.pressure_filter
    plant.clear("filter_clog")
    run(plant, 5, isolation=False)
    assert not plant.read().switches.pilot_filter


@pytest.mark.parametrize("name", SWITCHES)
def test_any_switch_can_be_toggled(name: str) -> None:
    plant = Plant()

    def value(sw: DigitalInputs) -> bool:
        if name.startswith("actuator_limit_"):
            return bool(sw.actuator_limit[int(name[-1]) - 1])
        return bool(getattr(sw, name))

    assert not value(plant.read().switches)
    plant.inject("switch", name=name, state=True)
    assert value(plant.step(np.zeros(6), False).switches)
    plant.clear("switch")
    assert not value(plant.step(np.zeros(6), False).switches)


def test_limit_switches_and_chain_from_the_motion() -> None:
    plant = Plant(quiet())
    run(plant, 1200, command=1.0)  # full extension: into the rod-end stop
    sw = plant.read().switches
    assert all(sw.actuator_limit)
    plant.reset([1.15, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert plant.read().switches.platform_limit_chain
    assert not Plant().read().switches.platform_limit_chain
