"""Vehicle traces shipped as code (docs/cueing.md): specific force and angular velocity.

Each scenario is a vehicle's attitude (roll, pitch, yaw) and its acceleration in its level
frame (x forward, y left, z up, yawed with the vehicle), sampled at ``rate_hz``; the trace is
what a vehicle simulator would send: the specific force ``f = R^T (a + [0, 0, g])`` and the
angular velocity ``w = R^T B(angles) angles'`` in the vehicle frame (eqs. 2.4, 2.8), so that
gravity seen through the vehicle's own tilt is in it, as a person in the vehicle feels it.

A trace file (CSV) has a header ``t,f_x,f_y,f_z,w_x,w_y,w_z`` and one row per sample at a
constant period, SI units (s, m/s^2, rad/s), vehicle frame. A trace in MCAP has one JSON message
per sample on the topic ``vehicle`` (:data:`MCAP_TOPIC`): ``{"t": s, "specific_force": [3],
"angular_velocity": [3]}``, the fields of a ``cmd/vehicle`` sample plus its time.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from motiond.cueing.common import GRAVITY
from motiond.kinematics.rotation import euler_rate_matrix, rotation_matrix

Array = NDArray[np.float64]

COLUMNS = ("t", "f_x", "f_y", "f_z", "w_x", "w_y", "w_z")
#: the topic of a vehicle trace in MCAP, one JSON message per sample
MCAP_TOPIC = "vehicle"


class TraceError(ValueError):
    """A trace file that cannot be used; the message says what is wrong and where."""


@dataclass(frozen=True, slots=True)
class VehicleTrace:
    """Samples at a constant period: ``t`` (s), specific force and angular velocity (N, 3)."""

    name: str
    t: Array
    specific_force: Array
    angular_velocity: Array

    @property
    def period(self) -> float:
        """Sample period (s)."""
        return float(self.t[1] - self.t[0])

    def head(self, duration: float) -> VehicleTrace:
        """The first ``duration`` s."""
        n = int(np.searchsorted(self.t, self.t[0] + duration - 1e-9)) + 1
        n = max(2, min(n, self.t.size))
        return VehicleTrace(
            self.name, self.t[:n], self.specific_force[:n], self.angular_velocity[:n]
        )


def smoothstep(t: Array, start: float, duration: float) -> Array:
    """0 before ``start``, 1 after ``start + duration``, a raised cosine between."""
    s = np.clip((t - start) / duration, 0.0, 1.0)
    return np.asarray(0.5 - 0.5 * np.cos(math.pi * s), dtype=np.float64)


def pulse(t: Array, start: float, rise: float, hold: float) -> Array:
    """Raised-cosine up over ``rise``, hold, down over ``rise``."""
    return smoothstep(t, start, rise) - smoothstep(t, start + rise + hold, rise)


def from_motion(name: str, t: Array, angles: Array, level_acceleration: Array) -> VehicleTrace:
    """The trace of a vehicle with these angles (N, 3) and level-frame accelerations (N, 3)."""
    rates = np.gradient(angles, t, axis=0)
    f = np.empty_like(level_acceleration)
    w = np.empty_like(level_acceleration)
    up = np.array([0.0, 0.0, GRAVITY])
    for i in range(t.size):
        roll, pitch, yaw = (float(v) for v in angles[i])
        R = rotation_matrix(roll, pitch, yaw)
        a_world = rotation_matrix(0.0, 0.0, yaw) @ level_acceleration[i]
        f[i] = R.T @ (a_world + up)
        w[i] = R.T @ (euler_rate_matrix(roll, pitch, yaw) @ rates[i])
    return VehicleTrace(name, t, f, w)


def _time(duration: float, rate_hz: float) -> Array:
    return np.arange(round(duration * rate_hz) + 1) / rate_hz


def car_braking(rate_hz: float = 100.0) -> VehicleTrace:
    """A car braking from 25 m/s at 6 m/s^2 (jerk-limited onset, 0.3 s), diving 1.5° nose down, to rest."""
    t = _time(12.0, rate_hz)
    stop = 2.0 + 0.3 + 25.0 / 6.0 - 0.3  # the speed lost in the ramps is made up at the end
    decel = smoothstep(t, 2.0, 0.3) - smoothstep(t, stop, 0.15)
    acc = np.zeros((t.size, 3))
    acc[:, 0] = -6.0 * decel
    angles = np.zeros((t.size, 3))
    angles[:, 1] = math.radians(1.5) * decel  # positive pitch: nose down (eq. 2.4)
    return from_motion("car-braking", t, angles, acc)


def lane_change(rate_hz: float = 100.0) -> VehicleTrace:
    """A lane change at 25 m/s: one 3 s sine of lateral acceleration (3 m/s^2), yaw and body roll."""
    t = _time(10.0, rate_hz)
    speed = 25.0
    phase = np.clip((t - 2.0) / 3.0, 0.0, 1.0)
    a_y = 3.0 * np.sin(2.0 * math.pi * phase) * ((t >= 2.0) & (t <= 5.0))
    acc = np.zeros((t.size, 3))
    acc[:, 1] = a_y
    angles = np.zeros((t.size, 3))
    yaw_rate = a_y / speed
    angles[:, 2] = np.concatenate(
        [[0.0], np.cumsum(0.5 * (yaw_rate[1:] + yaw_rate[:-1]) * np.diff(t))]
    )
    angles[:, 0] = (
        math.radians(0.8) * a_y / 3.0
    )  # the body rolls out of the turn (right side down in a left turn)
    return from_motion("lane-change", t, angles, acc)


def takeoff_roll(rate_hz: float = 100.0) -> VehicleTrace:
    """An aircraft take-off roll: 2.5 m/s^2 thrust onset, runway rumble, rotation to 10° at 3°/s, lift-off."""
    t = _time(30.0, rate_hz)
    acc = np.zeros((t.size, 3))
    thrust = smoothstep(t, 1.0, 3.0)
    acc[:, 0] = 2.5 * thrust - 0.5 * smoothstep(t, 24.0, 2.0)
    rumble = 0.25 * np.sin(2.0 * math.pi * 7.3 * t) + 0.15 * np.sin(2.0 * math.pi * 11.1 * t + 1.0)
    on_runway = thrust * (1.0 - smoothstep(t, 24.0, 1.5))
    acc[:, 2] = rumble * on_runway + 1.5 * pulse(t, 24.0, 1.0, 1.5)
    angles = np.zeros((t.size, 3))
    angles[:, 1] = -math.radians(10.0) * smoothstep(t, 21.0, 10.0 / 3.0 * 1.5)  # nose up
    return from_motion("takeoff-roll", t, angles, acc)


def coordinated_turn(rate_hz: float = 100.0) -> VehicleTrace:
    """A coordinated turn at 120 m/s: roll to 25° right bank in 4 s, hold 12 s, roll out."""
    t = _time(26.0, rate_hz)
    speed = 120.0
    bank = math.radians(25.0) * (smoothstep(t, 2.0, 4.0) - smoothstep(t, 18.0, 4.0))
    acc = np.zeros((t.size, 3))
    acc[:, 1] = -GRAVITY * np.tan(bank)  # centripetal, toward the right
    angles = np.zeros((t.size, 3))
    angles[:, 0] = bank
    yaw_rate = -GRAVITY * np.tan(bank) / speed
    angles[:, 2] = np.concatenate(
        [[0.0], np.cumsum(0.5 * (yaw_rate[1:] + yaw_rate[:-1]) * np.diff(t))]
    )
    return from_motion("coordinated-turn", t, angles, acc)


def excavator_cycle(rate_hz: float = 100.0) -> VehicleTrace:
    """Two excavator bucket cycles (the thesis's context): dig, swing 90° to dump, swing back.

    Digging: the cab jolts fore-aft at 1.5 Hz (1.2 m/s^2) and pitches 1.5° nose down as the
    bucket bites; swing: 90° each way with a trapezoidal yaw rate of 30°/s peak.
    """
    t = _time(28.0, rate_hz)
    acc = np.zeros((t.size, 3))
    angles = np.zeros((t.size, 3))
    yaw_rate = np.zeros(t.size)
    for start in (1.0, 15.0):
        dig = pulse(t, start, 0.5, 2.5)
        acc[:, 0] += 1.2 * np.sin(2.0 * math.pi * 1.5 * (t - start)) * dig
        acc[:, 2] += 0.6 * np.sin(2.0 * math.pi * 2.3 * (t - start)) * dig
        angles[:, 1] += math.radians(1.5) * dig
        swing = math.radians(30.0)
        hold = math.radians(90.0) / swing - 1.0  # a 1 s ramp each end: area = peak x (hold + 1)
        yaw_rate += swing * pulse(t, start + 4.0, 1.0, hold)
        yaw_rate -= swing * pulse(t, start + 9.5, 1.0, hold)
        acc[:, 0] += -1.0 * pulse(t, start + 7.8, 0.2, 0.4)  # the dump's jolt
    angles[:, 2] = np.concatenate(
        [[0.0], np.cumsum(0.5 * (yaw_rate[1:] + yaw_rate[:-1]) * np.diff(t))]
    )
    return from_motion("excavator-cycle", t, angles, acc)


def specific_force_step(rate_hz: float = 100.0) -> VehicleTrace:
    """A sustained 1 m/s^2 step of forward specific force at t = 1 s, held for 29 s."""
    t = _time(30.0, rate_hz)
    f = np.zeros((t.size, 3))
    f[:, 2] = GRAVITY
    f[t >= 1.0, 0] = 1.0
    return VehicleTrace("step", t, f, np.zeros((t.size, 3)))


SCENARIOS: dict[str, Callable[[float], VehicleTrace]] = {
    "car-braking": car_braking,
    "lane-change": lane_change,
    "takeoff-roll": takeoff_roll,
    "coordinated-turn": coordinated_turn,
    "excavator-cycle": excavator_cycle,
    "step": specific_force_step,
}


def scenario(name: str, rate_hz: float = 100.0) -> VehicleTrace:
    """A shipped scenario by name (:data:`SCENARIOS`)."""
    try:
        make = SCENARIOS[name]
    except KeyError:
        raise TraceError(
            f"unknown scenario {name!r}; expected one of: {', '.join(SCENARIOS)}"
        ) from None
    return make(rate_hz)


def write_csv(trace: VehicleTrace, path: str | Path) -> None:
    """The trace as CSV (:data:`COLUMNS`)."""
    table = np.column_stack([trace.t, trace.specific_force, trace.angular_velocity])
    np.savetxt(path, table, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")


def read_csv(path: str | Path) -> VehicleTrace:
    """A trace from CSV; :class:`TraceError` names the file, row and column of a bad value."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise TraceError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not lines:
        raise TraceError(f"{path}: empty")
    header = tuple(h.strip() for h in lines[0].split(","))
    if header != COLUMNS:
        raise TraceError(f"{path}: header must be {','.join(COLUMNS)}, got {lines[0]!r}")
    rows: list[list[float]] = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != len(COLUMNS):
            raise TraceError(f"{path}:{number}: expected {len(COLUMNS)} values, got {len(cells)}")
        row = []
        for name, cell in zip(COLUMNS, cells, strict=True):
            try:
                value = float(cell)
            except ValueError:
                raise TraceError(
                    f"{path}:{number}: {name} = {cell.strip()!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise TraceError(f"{path}:{number}: {name} = {cell.strip()!r} is not finite")
            row.append(value)
        rows.append(row)
    return _trace_from_rows(path, rows)


def write_mcap(trace: VehicleTrace, path: str | Path) -> None:
    """The trace as MCAP: one JSON message per sample on :data:`MCAP_TOPIC`."""
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import Writer

    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="motiond")
        schema = writer.register_schema(
            name="motiond.VehicleSample", encoding=SchemaEncoding.JSONSchema, data=b"{}"
        )
        channel = writer.register_channel(
            topic=MCAP_TOPIC, message_encoding=MessageEncoding.JSON, schema_id=schema
        )
        for k in range(trace.t.size):
            sample = {
                "t": float(trace.t[k]),
                "specific_force": trace.specific_force[k].tolist(),
                "angular_velocity": trace.angular_velocity[k].tolist(),
            }
            stamp = round(trace.t[k] * 1e9)
            writer.add_message(
                channel, log_time=stamp, publish_time=stamp, data=json.dumps(sample).encode()
            )
        writer.finish()  # type: ignore[no-untyped-call]


def read_mcap(path: str | Path) -> VehicleTrace:
    """A trace from MCAP (:data:`MCAP_TOPIC`); :class:`TraceError` names the file, the
    message (1-based, in log order) and the field of a bad value."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    rows: list[list[float]] = []
    try:
        with path.open("rb") as stream:
            reader = make_reader(stream)
            for number, (_schema, _channel, message) in enumerate(
                reader.iter_messages(topics=[MCAP_TOPIC], log_time_order=True), start=1
            ):
                rows.append(_mcap_sample(path, number, message.data))
    except OSError as exc:
        raise TraceError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except (McapError, ValueError, KeyError, EOFError, struct.error) as exc:  # the container
        raise TraceError(f"{path}: not a readable MCAP file: {exc}") from None
    return _trace_from_rows(path, rows)


def _mcap_sample(path: Path, number: int, data: bytes) -> list[float]:
    """One message's ``[t, f_x, f_y, f_z, w_x, w_y, w_z]``, checked."""
    where = f"{path}: message {number}"
    try:
        sample = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TraceError(f"{where}: not JSON: {exc}") from None
    if not isinstance(sample, dict):
        raise TraceError(f"{where}: expected a JSON object")
    row = [_finite(where, "t", sample.get("t"))]
    for key in ("specific_force", "angular_velocity"):
        values = sample.get(key)
        if not isinstance(values, list) or len(values) != 3:
            raise TraceError(f"{where}: {key}: expected 3 numbers")
        row.extend(_finite(where, f"{key}[{i}]", v) for i, v in enumerate(values))
    return row


def _finite(where: str, name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TraceError(f"{where}: {name}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise TraceError(f"{where}: {name} = {value!r} is not finite")
    return float(value)


def _trace_from_rows(path: Path, rows: list[list[float]]) -> VehicleTrace:
    """Rows ``[t, f, w]`` at a constant period of 1-100 ms as a trace, or :class:`TraceError`."""
    if len(rows) < 2:
        raise TraceError(f"{path}: expected at least 2 samples, got {len(rows)}")
    table = np.array(rows)
    dt = np.diff(table[:, 0])
    period = float(np.median(dt))
    if not (period > 0.0) or np.abs(dt - period).max() > 1e-3 * period + 1e-9:
        raise TraceError(f"{path}: t must increase at a constant period")
    if not 1.0 / period <= 1000.0 + 1e-6 or 1.0 / period < 10.0 - 1e-6:
        raise TraceError(f"{path}: sample rate {1.0 / period:.4g} Hz outside 10..1000 Hz")
    return VehicleTrace(path.stem, table[:, 0], table[:, 1:4], table[:, 4:7])
