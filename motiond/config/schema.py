"""The configuration schema: one frozen dataclass per YAML section, every value in SI.

Each field's metadata says what the loader (:mod:`motiond.config.loader`) accepts for it:
its physical quantity (which decides the unit suffixes a YAML key may carry, docs/interface.md), its
range and its array shape. Defaults are the thesis simulator (docs/parameters.md); ``config/default.yaml``
states them again so that people can read them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motiond.hydraulics import ValveCylinder
from motiond.kinematics.dynamics import RigidBody
from motiond.kinematics.stewart import Geometry, circle_joints
from motiond.kinematics.workspace import WorkspaceLimits

Array = NDArray[np.float64]

INCH = 0.0254
PSI = 6894.757293168
GALLON = 3.785411784e-3
GPM = GALLON / 60.0


def spec(
    default: Any,
    quantity: str | None = None,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    shape: tuple[int, ...] | None = None,
    optional: bool = False,
    kind: str = "float",
    doc: str = "",
) -> Any:
    """A schema field: default, quantity (for unit suffixes), range [lo, hi], shape, kind.

    ``kind`` is ``float``, ``int``, ``bool``, ``str``, ``strings`` (a list of non-empty
    strings), ``array`` (numeric, of ``shape``) or ``mapping`` (free-form, passed through). ``lo_open`` makes the lower bound exclusive.
    """
    meta = {
        "quantity": quantity,
        "lo": lo,
        "hi": hi,
        "lo_open": lo_open,
        "shape": shape,
        "optional": optional,
        "kind": kind,
        "doc": doc,
    }
    if isinstance(default, np.ndarray):
        array = np.array(default, dtype=np.float64)
        array.setflags(write=False)  # shared by every instance: read-only, as the loader's
        return field(default_factory=lambda: array, metadata=meta)
    if isinstance(default, (dict, list)):
        value = default
        return field(default_factory=lambda: type(value)(value), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True, slots=True)
class GeometryConfig:
    """Joint layout (README.md): the thesis parametrisation, or explicit joints (explicit wins)."""

    platform_radius: float = spec(0.5, "length", lo=0.0, lo_open=True, doc="rp, Table 1.1")
    platform_joint_angle: float = spec(math.radians(8.0), "angle", lo=0.0, hi=math.pi / 3)
    base_radius: float = spec(1.0, "length", lo=0.0, lo_open=True, doc="rb, Table 1.1")
    base_joint_angle: float = spec(math.radians(51.25), "angle", lo=0.0, hi=math.pi / 3)
    neutral_height: float = spec(2.5, "length", lo=0.0, lo_open=True, doc="neutral z = -h")
    platform_joint_height: float = spec(0.0, "length", doc="joint plane above the CoM")
    base_joints: Array | None = spec(None, "length", kind="array", shape=(6, 3), optional=True)
    platform_joints: Array | None = spec(None, "length", kind="array", shape=(6, 3), optional=True)
    neutral_position: Array | None = spec(None, "length", kind="array", shape=(3,), optional=True)
    neutral_orientation: Array | None = spec(None, "angle", kind="array", shape=(3,), optional=True)
    base_mount_tilt: float = spec(
        math.radians(45.0), "angle", lo=0.0, hi=math.pi / 2, doc="from vertical, toward the centre"
    )
    platform_mount_tilt: float = spec(0.0, "angle", lo=0.0, hi=math.pi / 2, doc="from vertical")
    joint_angle_max: float = spec(
        math.radians(45.0), "angle", lo=0.0, lo_open=True, hi=math.pi / 2, doc="§3.5.1"
    )

    def geometry(self) -> Geometry:
        """The kinematic :class:`~motiond.kinematics.stewart.Geometry` this section describes."""
        base = (
            self.base_joints
            if self.base_joints is not None
            else circle_joints(self.base_radius, self.base_joint_angle)
        )
        platform = (
            self.platform_joints
            if self.platform_joints is not None
            else circle_joints(
                self.platform_radius, self.platform_joint_angle, self.platform_joint_height
            )
        )
        position = (
            self.neutral_position
            if self.neutral_position is not None
            else np.array([0.0, 0.0, -self.neutral_height])
        )
        orientation = (
            self.neutral_orientation if self.neutral_orientation is not None else np.zeros(3)
        )
        return Geometry(base, platform, np.concatenate([position, orientation]))


@dataclass(frozen=True, slots=True)
class PlatformConfig:
    """The moving platform with its payload (§3.2): a solid cylinder unless inertia is given."""

    mass: float = spec(250.0, "mass", lo=0.0, lo_open=True, doc="kg, platform + seat + operator")
    height: float = spec(0.3, "length", lo=0.0, doc="hp of eqs. 3.58-3.60 (an assumption)")
    radius: float | None = spec(
        None, "length", lo=0.0, optional=True, doc="default: platform_radius"
    )
    inertia: Array | None = spec(
        None,
        "inertia",
        kind="array",
        shape=(3,),
        optional=True,
        doc="principal Ixx Iyy Izz, kg m^2",
    )
    com_offset: Array | None = spec(
        None,
        "length",
        kind="array",
        shape=(3,),
        optional=True,
        doc="centre of mass from the platform origin, platform frame (m); default 0",
    )

    def principal_inertia(self, platform_radius: float) -> Array:
        """Ixx, Iyy, Izz (kg m^2) of eqs. 3.58-3.60, or the configured ones."""
        if self.inertia is not None:
            return np.array(self.inertia, dtype=np.float64)
        r = self.radius if self.radius is not None else platform_radius
        ixx = self.mass * (3.0 * r * r + self.height * self.height) / 12.0
        return np.array([ixx, ixx, self.mass * r * r / 2.0])


@dataclass(frozen=True, slots=True)
class ActuatorConfig:
    """One hydraulic cylinder, three-way connected (Fig. 4.41, Table 4.7)."""

    length_min: float = spec(1.778, "length", lo=0.0, lo_open=True, doc="joint to joint, 70 in")
    length_max: float = spec(3.150, "length", lo=0.0, lo_open=True, doc="70 + 54 in")
    bore: float = spec(1.5 * INCH, "length", lo=0.0, lo_open=True)
    rod: float = spec(1.0 * INCH, "length", lo=0.0, lo_open=True)
    mass: float = spec(40.0, "mass", lo=0.0, doc="whole actuator, §3.2")
    moving_mass: float = spec(8.0, "mass", lo=0.0, lo_open=True, doc="piston + rod, ma")
    dead_volume: float = spec(5.0e-5, "volume", lo=0.0, lo_open=True, doc="blind end at l_min")
    viscous_damping: float = spec(5000.0, "damping", lo=0.0, doc="B, Table 4.7")
    force_limit: float = spec(4000.0, "force", lo=0.0, lo_open=True, doc="Table 3.5")
    speed_limit: float = spec(1.5, "velocity", lo=0.0, lo_open=True, doc="Table 3.5")
    acceleration_limit: float = spec(11.0, "acceleration", lo=0.0, lo_open=True, doc="Table 3.5")
    cushion_length: float = spec(0.025, "length", lo=0.0, doc="cushion spear at each stroke end")
    cushion_bleed_area: float = spec(
        1.5e-5, "area", lo=0.0, lo_open=True, doc="cushion orifice at the very end of the stroke"
    )
    stop_stiffness: float = spec(2.0e7, "stiffness", lo=0.0, lo_open=True, doc="hard stops")
    stop_damping: float = spec(3.0e4, "damping", lo=0.0, doc="hard stops")
    home_orifice_area: float = spec(
        1.5e-6, "area", lo=0.0, doc="home valve: ~0.1 m/s extension at 2000 psi (§3.4.3)"
    )
    limit_switch_margin: float = spec(
        0.005, "length", lo=0.0, doc="limit switches this far inside each stroke end"
    )

    @property
    def piston_area(self) -> float:
        """A (m^2)."""
        return math.pi * self.bore**2 / 4.0

    @property
    def annulus_area(self) -> float:
        """a = A - rod area (m^2)."""
        return self.piston_area - math.pi * self.rod**2 / 4.0


@dataclass(frozen=True, slots=True)
class FluidConfig:
    """Hydraulic oil (Table 4.7)."""

    bulk_modulus: float = spec(900e6, "pressure", lo=0.0, lo_open=True)
    density: float = spec(858.2, "density", lo=0.0, lo_open=True)
    temperature_coefficient: float = spec(
        0.0, None, lo=0.0, hi=0.05, doc="1/K: beta falls by this fraction per K above reference"
    )
    reference_temperature_c: float = spec(
        35.0, None, lo=-20.0, hi=120.0, doc="°C at which bulk_modulus holds"
    )
    entrained_air: float = spec(
        0.0, None, lo=0.0, hi=0.2, doc="air volume fraction at atmospheric pressure"
    )

    def oil_bulk_modulus(self, temperature_c: float) -> float:
        """Bulk modulus of the air-free oil at ``temperature_c`` (Pa), linear in T, floored at 10 %."""
        scale = 1.0 - self.temperature_coefficient * (temperature_c - self.reference_temperature_c)
        return self.bulk_modulus * max(scale, 0.1)


@dataclass(frozen=True, slots=True)
class ValveConfig:
    """Proportional valve metering the blind end (Table 4.7, §3.3)."""

    discharge_coefficient: float = spec(0.611, None, lo=0.0, lo_open=True, hi=1.0)
    port_width: float = spec(5.7e-3, "length", lo=0.0, lo_open=True)
    underlap: float = spec(55.4e-6, "length", lo=0.0)
    spool_stroke: float = spec(3.6e-3, "length", lo=0.0, lo_open=True, doc="+/- full stroke")
    natural_frequency: float = spec(100.0, "frequency", lo=0.0, lo_open=True, doc="Hz")
    damping: float = spec(0.7, None, lo=0.0, lo_open=True)
    full_stroke_time: float = spec(0.010, "time", lo=0.0, doc="rate limit: s for 0 -> full")
    laminar_pressure: float = spec(
        5.0e4, "pressure", lo=0.0, lo_open=True, doc="orifice law turns laminar below this drop"
    )


@dataclass(frozen=True, slots=True)
class PowerUnitConfig:
    """Pump, accumulators and relief valve (Ch. 1, §3.4)."""

    supply_pressure: float = spec(2000 * PSI, "pressure", lo=0.0, lo_open=True, doc="Table 4.7")
    tank_pressure: float = spec(0.0, "pressure", lo=0.0)
    pump_flow: float = spec(30 * GPM, "flow", lo=0.0)
    accumulator_count: int = spec(2, None, lo=0, kind="int")
    accumulator_volume: float = spec(10 * GALLON, "volume", lo=0.0)
    accumulator_precharge: float = spec(1000 * PSI, "pressure", lo=0.0, lo_open=True)
    polytropic_index: float = spec(1.4, None, lo=1.0, hi=1.7)
    relief_pressure: float = spec(2300 * PSI, "pressure", lo=0.0, lo_open=True)
    relief_gain: float = spec(2.75e-9, None, lo=0.0, lo_open=True, doc="m^3/s per Pa above relief")
    compensator_band: float = spec(
        50 * PSI, "pressure", lo=0.0, lo_open=True, doc="pump flow falls from full to 0 over this"
    )
    line_volume: float = spec(5.0e-3, "volume", lo=0.0, lo_open=True, doc="lines and rod ends")
    reservoir_fluid: float = spec(80 * GALLON, "volume", lo=0.0, doc="initial fluid in the tank")
    level_switch_volume: float = spec(60 * GALLON, "volume", lo=0.0, doc="level switch below")
    initial_temperature_c: float = spec(35.0, None, lo=-20.0, hi=120.0)
    temperature_switch_c: float = spec(60.0, None, lo=0.0, hi=120.0)
    cooler_on_c: float = spec(45.0, None, lo=0.0, hi=120.0, doc="heat exchanger opens above")
    cooling_water_c: float = spec(15.0, None, lo=0.0, hi=60.0)
    cooler_conductance: float = spec(500.0, None, lo=0.0, doc="W/K when the cooler is open")
    heat_capacity: float = spec(5.5e5, None, lo=0.0, lo_open=True, doc="J/K, oil and tank")
    idle_heat: float = spec(1500.0, None, lo=0.0, doc="W, pump and motor losses into the oil")
    filter_clogged_drop: float = spec(150 * PSI, "pressure", lo=0.0, doc="at full flow, clogged")
    filter_switch_drop: float = spec(50 * PSI, "pressure", lo=0.0, doc="pressure filter switch")
    pilot_filter_switch_clog: float = spec(0.5, None, lo=0.0, hi=1.0, doc="pilot switch level")


@dataclass(frozen=True, slots=True)
class SensorsConfig:
    """What the DAQ sees of the simulated plant (docs/can.md): resolution, noise, update period."""

    length_resolution: float = spec(5e-6, "length", lo=0.0, doc="<= 25 um, docs/can.md")
    length_noise: float = spec(2e-6, "length", lo=0.0, doc="standard deviation")
    length_period: float = spec(1e-3, "time", lo=0.0, doc="transducer update period")
    pressure_noise: float = spec(1e4, "pressure", lo=0.0, doc="differential pressure, std")
    pressure_resolution: float = spec(1e3, "pressure", lo=0.0)
    supply_noise: float = spec(2e4, "pressure", lo=0.0)
    spool_noise: float = spec(0.002, None, lo=0.0, doc="fraction of full stroke, std")
    temperature_noise: float = spec(0.05, None, lo=0.0, doc="K, std")
    limit_chain_reach: float = spec(1.1, "length", lo=0.0, doc="any axis from neutral")


@dataclass(frozen=True, slots=True)
class PlantConfig:
    """The simulated plant (sim/): integration, seed, and what the controller does not model.

    ``coulomb_friction`` (N per actuator, f_c tanh(l̇ / friction_velocity) against the motion),
    ``valve_gain`` (factor on each valve's flow gain, 1 = datasheet) and ``spool_offset``
    (each spool's null, fraction of stroke) are the plant's truth only (docs/plant.md).
    """

    seed: int = spec(0, None, lo=0, kind="int")
    substep_safety: float = spec(1.0, None, lo=0.05, hi=2.5, doc="RK4 step x fastest rate")
    max_substeps: int = spec(400, None, lo=1, kind="int", doc="per control period")
    coulomb_friction: Array | None = spec(
        None, "force", lo=0.0, kind="array", shape=(6,), optional=True, doc="N per leg; default 0"
    )
    friction_velocity: float = spec(
        0.005, "velocity", lo=0.0, lo_open=True, doc="f_c tanh(l̇ / this): the smooth sign"
    )
    valve_gain: Array | None = spec(
        None,
        None,
        lo=0.0,
        lo_open=True,
        hi=2.0,
        kind="array",
        shape=(6,),
        optional=True,
        doc="flow gain factor; default 1",
    )
    spool_offset: Array | None = spec(
        None,
        None,
        lo=-0.5,
        hi=0.5,
        kind="array",
        shape=(6,),
        optional=True,
        doc="spool null, fraction of stroke; default 0",
    )


@dataclass(frozen=True, slots=True)
class EnvelopeConfig:
    """Motion envelope per axis, neutral-relative (Table 1.2) and trajectory jerk (docs/parameters.md)."""

    translation: float = spec(1.0, "length", lo=0.0, lo_open=True)
    rotation: float = spec(math.radians(45.0), "angle", lo=0.0, lo_open=True, hi=math.pi / 2)
    velocity: float = spec(1.0, "velocity", lo=0.0, lo_open=True)
    angular_velocity: float = spec(math.radians(30.0), "angular_velocity", lo=0.0, lo_open=True)
    acceleration: float = spec(9.8, "acceleration", lo=0.0, lo_open=True)
    angular_acceleration: float = spec(
        math.radians(400.0), "angular_acceleration", lo=0.0, lo_open=True
    )
    jerk: float = spec(500.0, "jerk", lo=0.0, lo_open=True)
    angular_jerk: float = spec(math.radians(20000.0), "angular_jerk", lo=0.0, lo_open=True)


@dataclass(frozen=True, slots=True)
class LimitsConfig:
    """Limits and timings of docs/parameters.md (the in-loop and watchdog checks read them)."""

    condition_clamp: float = spec(30.0, None, lo=1.0, doc="cond(J) where commands are clamped")
    stroke_margin: float = spec(
        0.030,
        "length",
        lo=0.0,
        doc="commands keep this clear of each stroke end (cushions, limit switches)",
    )
    condition_trip: float = spec(60.0, None, lo=1.0, doc="cond(J) that trips")
    transducer_margin: float = spec(0.010, "length", lo=0.0, doc="beyond the length limits")
    transducer_rate_max: float = spec(2.0, "velocity", lo=0.0, lo_open=True)
    transducer_stale_cycles: int = spec(3, None, lo=1, kind="int")
    spool_tolerance: float = spec(0.10, None, lo=0.0, lo_open=True, hi=1.0, doc="of full stroke")
    spool_tolerance_time: float = spec(0.020, "time", lo=0.0)
    supply_pressure_low: float = spec(1600 * PSI, "pressure", lo=0.0, doc="park below")
    supply_pressure_high: float = spec(2600 * PSI, "pressure", lo=0.0, doc="isolation off above")
    command_stale_time: float = spec(0.100, "time", lo=0.0, lo_open=True, hi=10.0)
    holding_time: float = spec(2.0, "time", lo=0.0, doc="holding -> parking")
    filter_reaction: str = spec(
        "warning", None, kind="str", doc="warning | park: what a filter switch does"
    )
    pressure_diff_plausible: float = spec(
        3000 * PSI, "pressure", lo=0.0, lo_open=True, doc="|blind - rod end| beyond: broken"
    )
    supply_pressure_plausible_min: float = spec(
        -50 * PSI, "pressure", doc="supply reading below: broken transducer"
    )
    supply_pressure_plausible_max: float = spec(
        5000 * PSI, "pressure", lo=0.0, lo_open=True, doc="supply reading above: broken"
    )
    fluid_temperature_plausible_min_c: float = spec(-30.0, None, doc="°C, below: broken")
    fluid_temperature_plausible_max_c: float = spec(130.0, None, doc="°C, above: broken")
    tracking_tolerance: float = spec(
        0.040, "length", lo=0.0, lo_open=True, doc="|length setpoint - length| that trips ..."
    )
    tracking_time: float = spec(0.050, "time", lo=0.0, doc="... held this long, valves on")
    stop_acceleration: float = spec(
        3.0, "acceleration", lo=0.0, lo_open=True, doc="a stop (holding) brakes at most this"
    )


@dataclass(frozen=True, slots=True)
class TimingConfig:
    """The timing profile (docs/watchdog.md): deadlines on wall time (``time.monotonic()``), s.

    ``heartbeat_timeout``: the watchdog drops the isolation enable when the loop's heartbeat
    has not advanced for this long (and the loop trips ``watchdog_lost`` when the watchdog's
    status is this old). ``deadman_timeout``: the DAQ drops the isolation valves when the
    enable is not refreshed within this. ``output_timeout``: a loop that produced no fresh
    valve output for this long isolates (``output_stale``). The embedded default is
    100 / 200 / 50 ms; the simulator PC and the HIL bench run 10 / 20 / 5 ms.
    """

    heartbeat_timeout: float = spec(0.100, "time", lo=0.0, lo_open=True, doc="loop -> watchdog")
    deadman_timeout: float = spec(
        0.200, "time", lo=0.0, lo_open=True, hi=1.0, doc="DAQ enable dead-man (<= 1 s)"
    )
    output_timeout: float = spec(0.050, "time", lo=0.0, lo_open=True, doc="no fresh output")


@dataclass(frozen=True, slots=True)
class WatchdogConfig:
    """The watchdog process (docs/watchdog.md)."""

    start: bool = spec(
        True,
        None,
        kind="bool",
        doc="the daemon starts it; false: a unit of its own runs `motiond watchdog`",
    )
    rate_hz: float = spec(1000.0, "frequency", lo=100.0, hi=10000.0, doc="its fixed rate")


@dataclass(frozen=True, slots=True)
class ParkConfig:
    """Park / boarding pose and the reduced limits that reach it (docs/parameters.md)."""

    heave: float = spec(-0.5, "length", doc="z from neutral, level attitude")
    speed: float = spec(0.1, "velocity", lo=0.0, lo_open=True)
    acceleration: float = spec(0.5, "acceleration", lo=0.0, lo_open=True)


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """The fixed-rate control loop (docs/control.md)."""

    rate_hz: float = spec(1000.0, "frequency", lo=250.0, hi=2000.0)
    fifo_priority: int = spec(0, None, lo=0, hi=99, kind="int", doc="SCHED_FIFO priority, 0 = off")
    cpu: int = spec(-1, None, lo=-1, kind="int", doc="pin the loop to this CPU, -1 = any")
    lock_memory: bool = spec(False, None, kind="bool", doc="mlockall")
    cpu_dma_latency: bool = spec(True, None, kind="bool", doc="hold /dev/cpu_dma_latency at 0")


@dataclass(frozen=True, slots=True)
class ZenohConfig:
    """Zenoh bridge (docs/zenoh.md); ``session`` passes through to zenoh.Config unchanged."""

    prefix: str = spec("motiond", None, kind="str")
    listen: str = spec("tcp/127.0.0.1:7447", None, kind="str")
    state_rate_hz: float = spec(100.0, "frequency", lo=0.0, lo_open=True, hi=2000.0)
    bridge_process: bool = spec(True, None, kind="bool", doc="run the bridge in its own process")
    session: dict[str, Any] = spec({}, None, kind="mapping")
    client_session: dict[str, Any] = spec(
        {}, None, kind="mapping", doc="Zenoh config merged into `motiond client`'s session"
    )
    park_by_any_peer: bool = spec(
        False,
        None,
        kind="bool",
        doc="true only where Zenoh's access control admits only operators to srv/park",
    )


@dataclass(frozen=True, slots=True)
class DriverConfig:
    """Which driver (by name, docs/architecture.md) and its options (passed to it)."""

    name: str = spec("sim", None, kind="str")
    options: dict[str, Any] = spec({}, None, kind="mapping")


@dataclass(frozen=True, slots=True)
class ControlConfig:
    """The per-actuator valve law (docs/control.md step 7): ``law`` is ``full`` or ``thesis``.

    ``thesis``: the thesis controller, x = Kp (l_d - l) with fixed ``proportional_gain``
    (m of spool per m of error, eq. 4.105), raw setpoints, nothing else. ``full``: the
    position gain scheduled on length and load (a ``gain_margin`` fraction of the
    Routh-Hurwitz bound 4.109, capped by ``position_gain_max``), plus each switchable term.
    """

    law: str = spec("full", None, kind="str", doc="full | thesis")
    proportional_gain: float = spec(0.025, None, lo=0.0, doc="thesis Kp, m spool / m error")
    gain_margin: float = spec(0.2, None, lo=0.0, lo_open=True, hi=1.0)
    position_gain_max: float = spec(60.0, None, lo=0.0, lo_open=True, doc="1/s")
    target_damping: float = spec(
        0.7, None, lo=0.0, hi=2.0, doc="xi_h reached with pressure feedback"
    )
    velocity_feedforward: bool = spec(True, None, kind="bool")
    flow_feedforward: bool = spec(True, None, kind="bool", doc="Q = A l̇_d + (V/β) Ṗ_d")
    force_feedforward: bool = spec(True, None, kind="bool", doc="inverse dynamics, eq. 4.78")
    load_pressure_compensation: bool = spec(True, None, kind="bool")
    pressure_feedback: bool = spec(True, None, kind="bool")
    trajectory: bool = spec(True, None, kind="bool", doc="false: raw setpoints, as the thesis")
    # load identification and robustness (issue #13, docs/control.md)
    identification: bool = spec(True, None, kind="bool", doc="estimate the load online")
    identified_load: bool = spec(
        True, None, kind="bool", doc="accepted estimate -> force feed-forward and gain schedule"
    )
    friction_feedforward: bool = spec(
        False, None, kind="bool", doc="identified Coulomb friction in the force feed-forward"
    )
    position_integral: float = spec(
        0.0, None, lo=0.0, hi=1.0, doc="PI zero as a fraction of K_v: K_i = this K_v^2; 0 = off"
    )
    valve_adaptation: bool = spec(
        False, None, kind="bool", doc="fit each valve's flow gain and offset online"
    )
    adaptation_time: float = spec(
        5.0, "time", lo=0.0, lo_open=True, doc="forgetting time of the valve fit"
    )
    adaptation_filter_hz: float = spec(
        2.0, "frequency", lo=0.0, lo_open=True, doc="low-pass on both sides of the valve fit"
    )
    design_bulk_modulus: float = spec(
        0.0, "pressure", lo=0.0, doc="schedule K_v and G on this beta (the lowest); 0 = fluid's"
    )
    flow_observer: bool = spec(
        False, None, kind="bool", doc="flow disturbance observer on continuity (eq. 4.84)"
    )
    observer_filter_hz: float = spec(
        10.0, "frequency", lo=0.0, lo_open=True, doc="low-pass on both sides of the observer"
    )


@dataclass(frozen=True, slots=True)
class RecorderConfig:
    """The flight recorder (docs/recorder.md): full-rate state kept in memory, written to MCAP."""

    seconds: float = spec(10.0, "time", lo=0.1, hi=600.0, doc="history kept before a trigger")
    after_trip: float = spec(1.0, "time", lo=0.0, hi=60.0, doc="kept recording after a trip")
    directory: str = spec("recordings", None, kind="str", doc="where files go (relative: to cwd)")
    on_trip: bool = spec(True, None, kind="bool", doc="write a recording on every trip")
    keep: int = spec(
        200, None, lo=0, kind="int", doc="recordings kept in directory, oldest deleted (0: all)"
    )


@dataclass(frozen=True, slots=True)
class CueingConfig:
    """Motion cueing (docs/cueing.md): vehicle specific force and angular velocity -> poses.

    Arrays of three are per axis (x, y, z of the vehicle frame: surge, sway, heave; or roll,
    pitch, yaw). Filter frequencies are angular (rad/s). The defaults are the TU Delft set
    (docs/cueing.md); ``scale`` and the limits apply to the classical washout, the box limits
    (``translation_limit``, ``rotation_limit``, ``velocity_limit``, ``tilt_*``) to both;
    ``angular_velocity_limit`` bounds the optimal option's rotation rate too.
    """

    algorithm: str = spec("classical", None, kind="str", doc="classical | optimal")
    # vehicle_reference_point: where the cue is wanted, from the point the trace is given at
    vehicle_reference_point: Array = spec(
        np.zeros(3), "length", kind="array", shape=(3,), doc="vehicle frame"
    )
    platform_reference_point: Array = spec(
        np.zeros(3), "length", kind="array", shape=(3,), doc="the head from the platform origin"
    )
    scale: Array = spec(
        np.array([0.5, 0.5, 0.5, 0.5, 0.5, 0.5]), None, kind="array", shape=(6,), doc="f, omega"
    )
    specific_force_limit: Array = spec(
        np.array([3.0, 3.0, 3.0]), "acceleration", kind="array", shape=(3,), doc="after scaling"
    )
    angular_velocity_limit: Array = spec(
        np.radians([20.0, 20.0, 20.0]), "angular_velocity", kind="array", shape=(3,)
    )
    translation_frequency: Array = spec(
        np.array([1.0, 1.0, 0.8]), "angular_frequency", kind="array", shape=(3,), doc="2nd-order HP"
    )
    translation_damping: Array = spec(np.ones(3), None, kind="array", shape=(3,))
    translation_third_order_frequency: Array = spec(
        np.array([0.5, 0.5, 0.5]), "angular_frequency", kind="array", shape=(3,), doc="1st-order HP"
    )
    rotation_frequency: Array = spec(
        np.array([1.0, 1.0, 1.0]), "angular_frequency", kind="array", shape=(3,), doc="2nd-order HP"
    )
    rotation_damping: Array = spec(np.ones(3), None, kind="array", shape=(3,))
    tilt_frequency: float = spec(2.0, "angular_frequency", lo=0.0, lo_open=True, doc="2nd-order LP")
    tilt_damping: float = spec(1.0, None, lo=0.0, lo_open=True)
    tilt_rate_limit: float = spec(math.radians(3.0), "angular_velocity", lo=0.0, lo_open=True)
    tilt_limit: float = spec(math.radians(10.0), "angle", lo=0.0, hi=math.radians(30.0))
    translation_limit: Array = spec(
        np.array([0.3, 0.3, 0.2]), "length", kind="array", shape=(3,), doc="box, both options"
    )
    rotation_limit: Array = spec(
        np.radians([10.0, 10.0, 15.0]), "angle", kind="array", shape=(3,), doc="box, both options"
    )
    velocity_limit: Array = spec(
        np.array([0.5, 0.5, 0.5]), "velocity", kind="array", shape=(3,), doc="optimal option"
    )
    acceleration_limit: Array = spec(
        np.array([4.0, 4.0, 4.0]), "acceleration", kind="array", shape=(3,), doc="optimal option"
    )
    optimal_horizon: int = spec(20, None, lo=2, hi=200, kind="int", doc="intervals")
    optimal_step: float = spec(0.1, "time", lo=0.0, lo_open=True, hi=1.0, doc="s, after the first")
    optimal_split_time: float = spec(
        1.0, "time", lo=0.0, hi=60.0, doc="s, low-pass of the held vehicle prediction (0: all held)"
    )
    optimal_decay_time: float = spec(
        0.3, "time", lo=0.0, hi=60.0, doc="s, decay of the rest of the prediction (0: held)"
    )
    optimal_weights: Array = spec(
        np.array([1.0, 30.0, 2.0, 1.0, 2.0, 0.01, 0.01, 1.0, 0.0]),
        None,
        kind="array",
        shape=(9,),
        doc="perceived f, perceived omega, position, velocity, rotation, acceleration, rate, "
        "direct f, direct omega",
    )


@dataclass(frozen=True, slots=True)
class HostsConfig:
    """Live inputs through the cueing (docs/hosts.md): ``{prefix}/cmd/vehicle/<NAME>`` (cueing in
    the bridge's process) and the two UDP host adapters (``motiond host moog|telemetry``, each a
    client of the daemon in a process of its own). ``*_listen`` is ``ADDR:PORT`` (an IP literal:
    loopback unless configured); ``*_allowed_hosts`` the source addresses whose packets are read
    (others are dropped and counted); ``*_name`` the client name the adapter engages with;
    ``*_rate_hz`` the host's packet rate, the cueing's sample period.
    """

    vehicle_input: bool = spec(True, None, kind="bool", doc="accept cmd/vehicle/<NAME>")
    vehicle_rate_hz: float = spec(100.0, "frequency", lo=10.0, hi=1000.0, doc="cmd/vehicle rate")
    moog_enabled: bool = spec(True, None, kind="bool", doc="`motiond host moog` may run")
    moog_listen: str = spec("127.0.0.1:9991", None, kind="str", doc="ADDR:PORT")
    moog_allowed_hosts: list[str] = spec(["127.0.0.1"], None, kind="strings", doc="IP addresses")
    moog_name: str = spec("moog", None, kind="str", doc="client name")
    moog_rate_hz: float = spec(60.0, "frequency", lo=10.0, hi=1000.0, doc="the host's rate")
    telemetry_enabled: bool = spec(True, None, kind="bool", doc="`motiond host telemetry` may run")
    telemetry_listen: str = spec("127.0.0.1:4123", None, kind="str", doc="ADDR:PORT")
    telemetry_allowed_hosts: list[str] = spec(
        ["127.0.0.1"], None, kind="strings", doc="IP addresses"
    )
    telemetry_name: str = spec("telemetry", None, kind="str", doc="client name")
    telemetry_rate_hz: float = spec(100.0, "frequency", lo=10.0, hi=1000.0, doc="sender's rate")


@dataclass(frozen=True, slots=True)
class Config:
    """The whole effective configuration."""

    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    platform: PlatformConfig = field(default_factory=PlatformConfig)
    actuators: ActuatorConfig = field(default_factory=ActuatorConfig)
    fluid: FluidConfig = field(default_factory=FluidConfig)
    valve: ValveConfig = field(default_factory=ValveConfig)
    power_unit: PowerUnitConfig = field(default_factory=PowerUnitConfig)
    envelope: EnvelopeConfig = field(default_factory=EnvelopeConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    park: ParkConfig = field(default_factory=ParkConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    driver: DriverConfig = field(default_factory=DriverConfig)
    sensors: SensorsConfig = field(default_factory=SensorsConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    recorder: RecorderConfig = field(default_factory=RecorderConfig)
    cueing: CueingConfig = field(default_factory=CueingConfig)
    hosts: HostsConfig = field(default_factory=HostsConfig)

    def rigid_body(self) -> RigidBody:
        """Mass properties for the dynamics (§3.2): platform, its inertia and the actuators."""
        return RigidBody(
            mass=self.platform.mass,
            inertia=self.platform.principal_inertia(self.geometry.platform_radius),
            moving_mass=self.actuators.moving_mass,
            actuator_mass=self.actuators.mass,
            com_offset=np.zeros(3)
            if self.platform.com_offset is None
            else np.asarray(self.platform.com_offset, dtype=np.float64),
        )

    def valve_cylinder(self) -> ValveCylinder:
        """The controller's model of one valve + cylinder (Table 4.7, docs/parameters.md)."""
        act, valve = self.actuators, self.valve
        return ValveCylinder(
            discharge_coefficient=valve.discharge_coefficient,
            port_width=valve.port_width,
            underlap=valve.underlap,
            spool_stroke=valve.spool_stroke,
            density=self.fluid.density,
            bulk_modulus=self.fluid.bulk_modulus,
            piston_area=act.piston_area,
            annulus_area=act.annulus_area,
            length_min=act.length_min,
            dead_volume=act.dead_volume,
            viscous_damping=act.viscous_damping,
        )

    def workspace_limits(self) -> WorkspaceLimits:
        """Workspace limits (docs/parameters.md): length range, Table 1.2 envelope, joints, cond(J) margins."""
        t, r = self.envelope.translation, self.envelope.rotation
        return WorkspaceLimits.for_geometry(
            self.geometry.geometry(),
            length_min=self.actuators.length_min + self.limits.stroke_margin,
            length_max=self.actuators.length_max - self.limits.stroke_margin,
            envelope=np.array([t, t, t, r, r, r]),
            joint_angle_max=self.geometry.joint_angle_max,
            base_mount_tilt=self.geometry.base_mount_tilt,
            platform_mount_tilt=self.geometry.platform_mount_tilt,
            condition_clamp=self.limits.condition_clamp,
            condition_trip=self.limits.condition_trip,
        )
