"""The configuration schema: one frozen dataclass per YAML section, every value in SI.

Each field's metadata says what the loader (:mod:`motiond.config.loader`) accepts for it:
its physical quantity (which decides the unit suffixes a YAML key may carry, SPEC §1), its
range and its array shape. Defaults are the thesis simulator (SPEC §2); ``config/default.yaml``
states them again so that people can read them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motiond.kinematics.dynamics import RigidBody
from motiond.kinematics.stewart import Geometry, circle_joints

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

    ``kind`` is ``float``, ``int``, ``bool``, ``str``, ``array`` (numeric, of ``shape``) or
    ``mapping`` (free-form, passed through). ``lo_open`` makes the lower bound exclusive.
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
    if isinstance(default, (dict, list)):
        value = default
        return field(default_factory=lambda: type(value)(value), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True, slots=True)
class GeometryConfig:
    """Joint layout (SPEC §9): the thesis parametrisation, or explicit joints (explicit wins)."""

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


@dataclass(frozen=True, slots=True)
class EnvelopeConfig:
    """Motion envelope per axis, neutral-relative (Table 1.2) and trajectory jerk (SPEC §2)."""

    translation: float = spec(1.0, "length", lo=0.0, lo_open=True)
    rotation: float = spec(math.radians(45.0), "angle", lo=0.0, lo_open=True, hi=math.pi / 2)
    velocity: float = spec(1.0, "velocity", lo=0.0, lo_open=True)
    angular_velocity: float = spec(math.radians(30.0), "angular_velocity", lo=0.0, lo_open=True)
    acceleration: float = spec(9.8, "acceleration", lo=0.0, lo_open=True)
    angular_acceleration: float = spec(
        math.radians(400.0), "angular_acceleration", lo=0.0, lo_open=True
    )
    jerk: float = spec(50.0, "jerk", lo=0.0, lo_open=True)
    angular_jerk: float = spec(math.radians(1000.0), "angular_jerk", lo=0.0, lo_open=True)


@dataclass(frozen=True, slots=True)
class LimitsConfig:
    """Limits and timings of SPEC §2 (the in-loop and watchdog checks read them)."""

    condition_clamp: float = spec(30.0, None, lo=1.0, doc="cond(J) where commands are clamped")
    condition_trip: float = spec(60.0, None, lo=1.0, doc="cond(J) that trips")
    transducer_margin: float = spec(0.010, "length", lo=0.0, doc="beyond the length limits")
    transducer_rate_max: float = spec(2.0, "velocity", lo=0.0, lo_open=True)
    transducer_stale_cycles: int = spec(3, None, lo=1, kind="int")
    spool_tolerance: float = spec(0.10, None, lo=0.0, lo_open=True, hi=1.0, doc="of full stroke")
    spool_tolerance_time: float = spec(0.020, "time", lo=0.0)
    supply_pressure_low: float = spec(1600 * PSI, "pressure", lo=0.0, doc="park below")
    supply_pressure_high: float = spec(2600 * PSI, "pressure", lo=0.0, doc="isolation off above")
    command_stale_time: float = spec(0.100, "time", lo=0.0, lo_open=True)
    holding_time: float = spec(2.0, "time", lo=0.0, doc="holding -> parking")
    heartbeat_timeout: float = spec(0.010, "time", lo=0.0, lo_open=True)


@dataclass(frozen=True, slots=True)
class ParkConfig:
    """Park / boarding pose and the reduced limits that reach it (SPEC §2)."""

    heave: float = spec(-0.5, "length", doc="z from neutral, level attitude")
    speed: float = spec(0.1, "velocity", lo=0.0, lo_open=True)
    acceleration: float = spec(0.5, "acceleration", lo=0.0, lo_open=True)


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """The fixed-rate control loop (SPEC §4)."""

    rate_hz: float = spec(1000.0, "frequency", lo=250.0, hi=2000.0)


@dataclass(frozen=True, slots=True)
class ZenohConfig:
    """Zenoh bridge (SPEC §5); ``session`` passes through to zenoh.Config unchanged."""

    prefix: str = spec("motiond", None, kind="str")
    listen: str = spec("tcp/127.0.0.1:7447", None, kind="str")
    state_rate_hz: float = spec(100.0, "frequency", lo=0.0, lo_open=True, hi=2000.0)
    session: dict[str, Any] = spec({}, None, kind="mapping")


@dataclass(frozen=True, slots=True)
class DriverConfig:
    """Which driver (by name, SPEC §3) and its options (passed to it)."""

    name: str = spec("sim", None, kind="str")
    options: dict[str, Any] = spec({}, None, kind="mapping")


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
    park: ParkConfig = field(default_factory=ParkConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    driver: DriverConfig = field(default_factory=DriverConfig)

    def rigid_body(self) -> RigidBody:
        """Mass properties for the dynamics (§3.2): platform, its inertia and the actuators."""
        return RigidBody(
            mass=self.platform.mass,
            inertia=self.platform.principal_inertia(self.geometry.platform_radius),
            moving_mass=self.actuators.moving_mass,
            actuator_mass=self.actuators.mass,
        )

    def workspace_limits(self) -> WorkspaceLimits:
        """Workspace limits (SPEC §2): length range, Table 1.2 envelope, joints, cond(J) margins."""
        from motiond.kinematics.workspace import WorkspaceLimits

        t, r = self.envelope.translation, self.envelope.rotation
        return WorkspaceLimits.for_geometry(
            self.geometry.geometry(),
            length_min=self.actuators.length_min,
            length_max=self.actuators.length_max,
            envelope=np.array([t, t, t, r, r, r]),
            joint_angle_max=self.geometry.joint_angle_max,
            base_mount_tilt=self.geometry.base_mount_tilt,
            platform_mount_tilt=self.geometry.platform_mount_tilt,
            condition_clamp=self.limits.condition_clamp,
            condition_trip=self.limits.condition_trip,
        )
