"""The flight recorder (docs/recorder.md): the last seconds of full-rate state, written to MCAP.

Every cycle the loop calls :meth:`FlightRecorder.capture`: one row of the state object
(docs/zenoh.md: every field, plus ``force_setpoints``, this cycle's ``active_trips`` and
``overran``) goes into preallocated numpy ring buffers (:class:`StateRing`); nothing is
allocated that outlives the call, nothing is logged. Events go into a bounded deque.

On a trip (``recorder.on_trip``) or a ``record`` request the loop only notes which cycles to
keep (a snapshot index): the writer thread copies those rows out of the ring and writes them
to an MCAP file, atomically (temp file, fsync, ``os.replace``). The ring holds
:data:`COPY_MARGIN` s more than a recording needs, so the loop can go on writing while the
copy runs; the writer checks afterwards that none of its rows were overwritten (and drops
those that were, saying so in the file's metadata).

File format (docs/recorder.md): JSON messages on JSON-schema channels that Foxglove opens:
``/motiond/state`` (one message per cycle, schema ``motiond.State``), ``/motiond/events``
(``motiond.Event``) and ``/motiond/log`` (the events as ``foxglove.Log``, for the Log panel);
metadata records ``motiond.recording`` (cause, rate, span) and ``motiond.config``.
"""

from __future__ import annotations

import collections
import contextlib
import json
import math
import os
import re
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
from numpy.typing import NDArray

from motiond import __version__
from motiond.edge.protocol import (
    LOAD_SIZE,
    Event,
    load_to_dict,
    pack_load_values,
    to_json,
    unpack_load,
)
from safety.modes import Mode
from safety.rules import TRIP_NAMES

if TYPE_CHECKING:
    from motiond.config import Config
    from motiond.controller import Controller

Array = NDArray[np.float64]

STATE_TOPIC = "/motiond/state"
EVENTS_TOPIC = "/motiond/events"
LOG_TOPIC = "/motiond/log"
STATE_SCHEMA = "motiond.State"
EVENT_SCHEMA = "motiond.Event"
LOG_SCHEMA = "foxglove.Log"
RECORDING_METADATA = "motiond.recording"
CONFIG_METADATA = "motiond.config"
#: s of extra ring rows: how long the writer may take to copy a snapshot out of the ring
COPY_MARGIN = 2.0
#: events kept (the oldest are dropped beyond)
EVENTS_KEPT = 2000
#: mode names in the order of the ring's mode codes
MODE_NAMES: tuple[str, ...] = tuple(m.value for m in Mode)
_MODE_CODE: dict[Mode, int] = {m: i for i, m in enumerate(Mode)}
#: a trip name the ring does not know (added to the rules later) is recorded as this bit
OTHER_TRIP = "other"
_TRIP_NAMES: tuple[str, ...] = (*TRIP_NAMES, OTHER_TRIP)
_TRIP_BIT: dict[str, int] = {name: 1 << i for i, name in enumerate(_TRIP_NAMES)}
_OTHER_BIT = _TRIP_BIT[OTHER_TRIP]
if len(_TRIP_NAMES) > 63:  # pragma: no cover - the masks are uint64
    raise RuntimeError("more trip names than the recorder's 63-bit masks hold")


@dataclass(frozen=True, slots=True)
class Field:
    """One recorded field: name, kind (``float``, ``int``, ``bool``, ``str``, ``vector``,
    ``names``) and what it is, with its unit and frame (the schema's description)."""

    name: str
    kind: str
    description: str


_ARR = "actuator order 1-6"
#: every field of a ``/motiond/state`` message, in order (docs/zenoh.md's state object, plus
#: ``force_setpoints``, ``active_trips`` and ``overran``; ``seq`` counts cycles here)
FIELDS: tuple[Field, ...] = (
    Field("t", "float", "s, the daemon's monotonic clock since it started"),
    Field("stamp", "float", "wall clock, s since the epoch (the message's log time)"),
    Field("seq", "int", "cycle number since the daemon started"),
    Field("mode", "str", "safe, engaging, engaged, holding, parking or fault"),
    Field("pose", "vector", "measured pose, neutral-relative: x y z (m), roll pitch yaw (rad)"),
    Field("setpoint", "vector", "setpoint pose, neutral-relative: x y z (m), roll pitch yaw (rad)"),
    Field("twist", "vector", "velocity, base frame: v (m/s) then omega (rad/s)"),
    Field("lengths", "vector", f"measured actuator lengths, joint to joint (m), {_ARR}"),
    Field("length_setpoints", "vector", f"actuator length setpoints (m), {_ARR}"),
    Field("force_setpoints", "vector", f"actuator force setpoints, eq. 4.78 (N), {_ARR}"),
    Field("pressure_diff", "vector", f"blind end minus rod end pressure (Pa), {_ARR}"),
    Field("spool_command", "vector", f"valve spool command, fraction of full stroke, {_ARR}"),
    Field("spool_feedback", "vector", f"valve spool position, fraction of full stroke, {_ARR}"),
    Field("supply_pressure", "float", "supply pressure (Pa)"),
    Field("fluid_temperature_c", "float", "fluid temperature (degrees C)"),
    Field("isolation", "bool", "isolation valves energised"),
    Field("trips", "names", "latched trip names"),
    Field("active_trips", "names", "trip conditions the rules reported this cycle"),
    Field("fk_iterations", "int", "forward-kinematics iterations this cycle"),
    Field("fk_residual", "float", "forward-kinematics residual (m)"),
    Field("condition", "float", "condition number of the Jacobian, sigma_max / sigma_min"),
    Field("overran", "bool", "the cycle started late (overran its period)"),
)
FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in FIELDS)
#: the state object's load identification (docs/zenoh.md), one more member of every message
#: after FIELDS; in the ring as the LOAD_SIZE floats of motiond.edge.protocol.pack_load_values
IDENTIFICATION = "identification"
VECTOR_FIELDS: tuple[str, ...] = tuple(f.name for f in FIELDS if f.kind == "vector")
_NON_FINITE = " Non-finite values (a fault) are written as null: JSON has no NaN."


def _schema_of(f: Field) -> dict[str, Any]:
    if f.kind == "vector":
        return {
            "type": "array",
            "items": {"type": "number"},
            "minItems": 6,
            "maxItems": 6,
            "description": f.description + "." + _NON_FINITE,
        }
    if f.kind == "names":
        return {"type": "array", "items": {"type": "string"}, "description": f.description}
    if f.kind == "float":
        return {"type": "number", "description": f.description + "." + _NON_FINITE}
    if f.kind == "int":
        return {"type": "integer", "description": f.description}
    if f.kind == "bool":
        return {"type": "boolean", "description": f.description}
    if f.name == "mode":
        return {"type": "string", "enum": list(MODE_NAMES), "description": f.description}
    return {"type": "string", "description": f.description}


def identification_schema() -> dict[str, Any]:
    """The JSON schema of the state object's ``identification`` member (docs/zenoh.md)."""
    number = {"type": "number", "description": _NON_FINITE.strip()}
    three = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
    six = {"type": "array", "items": {"type": "number"}, "minItems": 6, "maxItems": 6}
    scalars = ("mass", "mass_std", "applied_mass", "friction", "friction_std", "residual")
    arrays = ("com", "com_std", "inertia", "inertia_std", "applied_com", "applied_inertia")
    load: dict[str, Any] = {name: number for name in scalars}
    load.update({name: three for name in arrays})
    load["status"] = {
        "type": "string",
        "description": "nominal, estimating, applied, accepted or rejected: <reason>",
    }
    load["maneuver"] = {"type": "boolean", "description": "the identify maneuver is running"}
    load["friction_status"] = {
        "type": "string",
        "description": "none, estimated, or held: <why> (the last accepted friction stays)",
    }
    load["leg_speed_rms"] = {**six, "description": f"m/s over the excitation window, {_ARR}"}
    load["leg_stroke_rms"] = {**six, "description": f"m over the excitation window, {_ARR}"}
    return {
        "type": "object",
        "properties": load,
        "description": "the load identification (kg, m, kg m², N; docs/zenoh.md)",
    }


def state_schema() -> dict[str, Any]:
    """The JSON schema of a ``/motiond/state`` message (single types only: Foxglove's
    JSON-schema reader takes no type unions, so a null stands for a non-finite number)."""
    return {
        "title": STATE_SCHEMA,
        "description": "One control cycle of motiond (SI units, angles in rad).",
        "type": "object",
        "properties": {
            **{f.name: _schema_of(f) for f in FIELDS},
            IDENTIFICATION: identification_schema(),
        },
        "required": [*FIELD_NAMES, IDENTIFICATION],
    }


def event_schema() -> dict[str, Any]:
    """The JSON schema of a ``/motiond/events`` message (the ``{prefix}/events`` object)."""
    return {
        "title": EVENT_SCHEMA,
        "description": "A motiond event: a mode change, trip, reset, clamp, warning, ...",
        "type": "object",
        "properties": {
            "t": {"type": "number", "description": "s, the daemon's monotonic clock"},
            "kind": {"type": "string", "description": "mode, trip, reset, clamp, ..."},
            "reason": {"type": "string", "description": "what happened, in words"},
            "values": {
                "type": "object",
                "properties": {},
                "additionalProperties": True,
                "description": "the values involved (SI units)",
            },
        },
        "required": ["t", "kind", "reason", "values"],
    }


def log_schema() -> dict[str, Any]:
    """``foxglove.Log`` (Foxglove's well-known log message), for the Log panel."""
    time_schema = {
        "type": "object",
        "title": "time",
        "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
    }
    return {
        "title": LOG_SCHEMA,
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": time_schema,
            "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error"},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer"},
        },
    }


_LOG_LEVEL = {"trip": 4, "warning": 3, "reject": 3, "client_lost": 3}


# --- the ring -------------------------------------------------------------------------------


#: the ring's columns: dtype and, for the vectors, the row shape (the layout in memory)
_COLUMN_TYPES: dict[str, tuple[Any, tuple[int, ...]]] = {
    "t": (np.float64, ()),
    "stamp": (np.float64, ()),
    "seq": (np.int64, ()),
    "mode": (np.int8, ()),
    **{name: (np.float64, (6,)) for name in VECTOR_FIELDS},
    "supply_pressure": (np.float64, ()),
    "fluid_temperature_c": (np.float64, ()),
    "isolation": (np.bool_, ()),
    "trips": (np.uint64, ()),
    "active_trips": (np.uint64, ()),
    "fk_iterations": (np.int32, ()),
    "fk_residual": (np.float64, ()),
    "condition": (np.float64, ()),
    "overran": (np.bool_, ()),
    IDENTIFICATION: (np.float64, (LOAD_SIZE,)),
}


def _layout(capacity: int) -> tuple[dict[str, int], int]:
    """Byte offsets of the columns after an 8-byte header (the count), and the total size."""
    offsets: dict[str, int] = {}
    at = 8
    for name, (dtype, shape) in _COLUMN_TYPES.items():
        offsets[name] = at
        size = capacity * int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
        at += (size + 7) // 8 * 8
    return offsets, at


class StateRing:
    """Preallocated ring buffers, one row per cycle; :meth:`capture` writes the next row.

    ``count``: rows captured so far; the row of cycle ``k`` sits at ``k % capacity`` until
    cycle ``k + capacity`` overwrites it. Trips are stored as bitmasks over the rules'
    trip names (:func:`trip_names` decodes one), the mode as its index in :data:`MODE_NAMES`.
    All columns live in one buffer: private memory, or with ``shared`` (or a ``name`` to
    attach to) a shared-memory block the writer process reads from, with the count in its
    first 8 bytes.
    """

    __slots__ = (
        "_created",
        "_header",
        "_shm",
        "active_trips",
        "capacity",
        "condition",
        "count",
        "fk_iterations",
        "fk_residual",
        "fluid_temperature_c",
        "force_setpoints",
        "identification",
        "isolation",
        "length_setpoints",
        "lengths",
        "mode",
        "name",
        "overran",
        "pose",
        "pressure_diff",
        "seq",
        "setpoint",
        "spool_command",
        "spool_feedback",
        "stamp",
        "supply_pressure",
        "t",
        "trips",
        "twist",
    )

    # the columns, views into one buffer (set up in __init__ from _COLUMN_TYPES)
    t: NDArray[np.float64]
    stamp: NDArray[np.float64]
    seq: NDArray[np.int64]
    mode: NDArray[np.int8]
    pose: NDArray[np.float64]
    setpoint: NDArray[np.float64]
    twist: NDArray[np.float64]
    lengths: NDArray[np.float64]
    length_setpoints: NDArray[np.float64]
    force_setpoints: NDArray[np.float64]
    pressure_diff: NDArray[np.float64]
    spool_command: NDArray[np.float64]
    spool_feedback: NDArray[np.float64]
    supply_pressure: NDArray[np.float64]
    fluid_temperature_c: NDArray[np.float64]
    isolation: NDArray[np.bool_]
    trips: NDArray[np.uint64]
    active_trips: NDArray[np.uint64]
    fk_iterations: NDArray[np.int32]
    fk_residual: NDArray[np.float64]
    condition: NDArray[np.float64]
    overran: NDArray[np.bool_]
    identification: NDArray[np.float64]

    def __init__(self, capacity: int, *, shared: bool = False, name: str | None = None) -> None:
        if capacity < 1:
            raise ValueError(f"ring capacity: expected at least 1 row, got {capacity}")
        self.capacity = capacity
        offsets, size = _layout(capacity)
        buffer: Any
        self._shm: Any = None
        self._created = shared and name is None
        if shared or name is not None:
            from multiprocessing import shared_memory

            self._shm = shared_memory.SharedMemory(name=name, create=name is None, size=size)
            buffer = self._shm.buf
        else:
            buffer = np.zeros(size, dtype=np.uint8)
        self.name: str | None = self._shm.name if self._shm is not None else None
        self._header: Any = np.ndarray((1,), dtype=np.int64, buffer=buffer, offset=0)
        for column, (dtype, shape) in _COLUMN_TYPES.items():
            view = np.ndarray(
                (capacity, *shape), dtype=dtype, buffer=buffer, offset=offsets[column]
            )
            setattr(self, column, view)
        if name is None:  # a new ring: touch every page now, not in the loop
            np.ndarray((size,), dtype=np.uint8, buffer=buffer)[:] = 0
        self.count = int(self._header[0])

    def shared_copy(self) -> StateRing:
        """A copy of this ring in a new shared-memory block."""
        return self._copy_into(StateRing(self.capacity, shared=True))

    def private_copy(self) -> StateRing:
        """A copy of this ring in private memory."""
        return self._copy_into(StateRing(self.capacity))

    def _copy_into(self, other: StateRing) -> StateRing:
        for column in _COLUMN_TYPES:
            getattr(other, column)[:] = getattr(self, column)
        other.count = self.count
        other._header[0] = self.count
        return other

    def shared_count(self) -> int:
        """The count as the buffer has it (what another process sees)."""
        return int(self._header[0])

    def close(self) -> None:
        """Release the shared memory (and remove it, if this ring created it)."""
        shm = self._shm
        if shm is None:
            return
        self._shm = None
        for column in _COLUMN_TYPES:
            setattr(self, column, None)
        self._header = None
        with contextlib.suppress(BufferError):  # a view still held somewhere: unmapped at exit
            shm.close()
        if self._created:
            with contextlib.suppress(FileNotFoundError):
                shm.unlink()

    def capture(self, t: float, stamp: float, controller: Controller, overran: bool) -> None:
        """Copy the controller's state after a cycle into the next row (``t``: s since the
        start, ``stamp``: wall clock s). Allocates nothing that outlives the call."""
        i = self.count % self.capacity
        st = controller.state
        modes = controller.modes
        self.t[i] = t
        self.stamp[i] = stamp
        self.seq[i] = self.count
        self.mode[i] = _MODE_CODE[modes.mode]
        self.pose[i] = st.pose
        self.setpoint[i] = st.setpoint
        self.twist[i] = st.twist
        self.lengths[i] = st.lengths
        self.length_setpoints[i] = st.length_setpoints
        self.force_setpoints[i] = st.force_setpoints
        self.pressure_diff[i] = st.pressure_diff
        self.spool_command[i] = st.spool_command
        self.spool_feedback[i] = st.spool_feedback
        self.supply_pressure[i] = st.supply_pressure
        self.fluid_temperature_c[i] = st.fluid_temperature_c
        self.isolation[i] = st.isolation
        mask = 0
        for name in modes.latched:
            mask |= _TRIP_BIT.get(name, _OTHER_BIT)
        self.trips[i] = mask
        mask = 0
        for trip in controller.active_trips:
            mask |= _TRIP_BIT.get(trip.name, _OTHER_BIT)
        self.active_trips[i] = mask
        self.fk_iterations[i] = st.fk_iterations
        self.fk_residual[i] = st.fk_residual
        self.condition[i] = st.condition
        self.overran[i] = overran
        pack_load_values(
            self.identification[i],
            st.identification_status,
            (st.identification_reason_code, st.identification_reason_value,
             st.identification_maneuver, st.identified_mass, st.identified_mass_std,
             st.identified_friction, st.identified_friction_std, st.identification_residual,
             st.applied_mass),
            st.identification_friction_status,
            (st.identified_com, st.identified_com_std, st.identified_inertia,
             st.identified_inertia_std, st.applied_com, st.applied_inertia,
             st.identification_leg_speed, st.identification_leg_stroke),
        )  # fmt: skip
        self.count += 1  # last: a reader trusts the rows below count
        self._header[0] = self.count

    def copy_rows(self, first: int, end: int) -> Rows:
        """The rows of cycles ``first`` to ``end - 1`` as a :class:`Rows` copy, minus any the
        loop overwrote while they were being copied (``Rows.lost`` says how many)."""
        end = min(end, self.shared_count())
        first = max(first, 0, end - self.capacity)
        n = max(end - first, 0)
        a = first % self.capacity
        split = min(n, self.capacity - a)  # rows before the ring wraps: two plain copies
        columns: dict[str, NDArray[Any]] = {}
        for name in _RING_COLUMNS:
            source = getattr(self, name)
            column = np.empty((n, *source.shape[1:]), dtype=source.dtype)
            column[:split] = source[a : a + split]
            column[split:] = source[: n - split]
            columns[name] = column
        # rows of cycles below count_now + 1 - capacity may have been overwritten meanwhile
        # (the row being written when count was read is cycle count_now, at count_now - capacity)
        intact = self.shared_count() + 1 - self.capacity
        lost = max(0, min(intact, end) - first)
        if lost:
            columns = {name: np.ascontiguousarray(c[lost:]) for name, c in columns.items()}
        return Rows(columns, first + lost, lost)


_RING_COLUMNS: tuple[str, ...] = (*FIELD_NAMES, IDENTIFICATION)


def trip_names(mask: int) -> list[str]:
    """The trip names of a ring bitmask, in the rules' order."""
    return [name for name, bit in _TRIP_BIT.items() if mask & bit]


@dataclass(slots=True)
class Rows:
    """Rows copied out of the ring: ``columns`` (field name -> array, one row per cycle),
    the first row's cycle number, and how many wanted rows were lost to the loop."""

    columns: dict[str, NDArray[Any]]
    first: int
    lost: int = 0

    def __len__(self) -> int:
        return int(self.columns["t"].shape[0])


# --- writing MCAP ---------------------------------------------------------------------------


class RecordingError(RuntimeError):
    """A recording could not be written or read (the message says which file and why)."""


def _column(values: NDArray[Any]) -> list[Any]:
    """A float column as a list, non-finite values as None (JSON has no NaN)."""
    if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
        out = values.astype(object)
        out[~np.isfinite(values)] = None
        return list(out.tolist())
    return list(values.tolist())


def _nanoseconds(seconds: float) -> int:
    return max(round(seconds * 1e9), 0) if math.isfinite(seconds) else 0


def state_messages(rows: Rows) -> Iterable[tuple[int, int, dict[str, Any]]]:
    """``(log_time ns, seq, message)`` for every row: the ``/motiond/state`` objects."""
    cols = rows.columns
    lists: dict[str, list[Any]] = {}
    for f in FIELDS:
        data = cols[f.name]
        if f.kind == "names":
            cache: dict[int, list[str]] = {}
            lists[f.name] = [
                cache.setdefault(m, trip_names(m)) for m in (int(v) for v in data.tolist())
            ]
        elif f.name == "mode":
            lists[f.name] = [MODE_NAMES[int(code)] for code in data.tolist()]
        else:
            lists[f.name] = _column(data)
    names = FIELD_NAMES
    loads = cols[IDENTIFICATION]
    last_key, last_load = b"", {}
    for i, stamp in enumerate(lists["stamp"]):
        message = {name: lists[name][i] for name in names}
        key = loads[i].tobytes()  # the estimate changes every solve (50 ms), not every cycle
        if key != last_key:
            last_key, last_load = key, load_to_dict(unpack_load(loads[i]))
        message[IDENTIFICATION] = last_load
        yield _nanoseconds(stamp if stamp is not None else 0.0), int(message["seq"]), message


def _event_message(event: Event) -> dict[str, Any]:
    return {"t": float(event.t), "kind": event.kind, "reason": event.reason, "values": event.values}


def _log_message(event: Event, log_time: int) -> dict[str, Any]:
    text = f"{event.kind}: {event.reason}"
    if event.values:
        text += " " + to_json(event.values).decode()
    return {
        "timestamp": {"sec": log_time // 1_000_000_000, "nsec": log_time % 1_000_000_000},
        "level": _LOG_LEVEL.get(event.kind, 2),
        "message": text,
        "name": "motiond",
        "file": "",
        "line": 0,
    }


def write_mcap(
    stream: BinaryIO,
    rows: Rows,
    events: Iterable[Event],
    metadata: Mapping[str, str],
    config: Mapping[str, Any] | None = None,
) -> None:
    """Write a recording to ``stream``: states, events (also as ``foxglove.Log``) in time
    order, and the metadata records. Event times are put on the states' wall clock."""
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import Writer

    writer = Writer(stream)
    writer.start(profile="", library=f"motiond {__version__}")

    def channel(topic: str, name: str, schema: dict[str, Any]) -> int:
        schema_id = writer.register_schema(
            name=name, encoding=SchemaEncoding.JSONSchema, data=json.dumps(schema).encode()
        )
        return writer.register_channel(
            topic=topic, message_encoding=MessageEncoding.JSON, schema_id=schema_id
        )

    state_id = channel(STATE_TOPIC, STATE_SCHEMA, state_schema())
    event_id = channel(EVENTS_TOPIC, EVENT_SCHEMA, event_schema())
    log_id = channel(LOG_TOPIC, LOG_SCHEMA, log_schema())
    t, stamp = rows.columns["t"], rows.columns["stamp"]
    offset = float(stamp[0] - t[0]) if len(rows) else 0.0  # wall clock minus daemon clock
    pending = sorted(events, key=lambda e: e.t)
    k = 0
    event_seq = 0

    def add(channel_id: int, log_time: int, seq: int, message: Mapping[str, Any]) -> None:
        writer.add_message(
            channel_id=channel_id,
            log_time=log_time,
            publish_time=log_time,
            data=to_json(message),
            sequence=seq,
        )

    def flush_events(until: int | None) -> None:
        nonlocal k, event_seq
        while k < len(pending):
            event = pending[k]
            log_time = _nanoseconds(event.t + offset)
            if until is not None and log_time > until:
                return
            add(event_id, log_time, event_seq, _event_message(event))
            add(log_id, log_time, event_seq, _log_message(event, log_time))
            event_seq += 1
            k += 1

    for log_time, seq, message in state_messages(rows):
        flush_events(log_time)
        add(state_id, log_time, seq, message)
    flush_events(None)
    writer.add_metadata(RECORDING_METADATA, dict(metadata))
    if config is not None:
        writer.add_metadata(CONFIG_METADATA, {"json": to_json(config).decode()})
    writer.finish()  # type: ignore[no-untyped-call]


def write_atomic(path: Path, write: Callable[[BinaryIO], None]) -> int:
    """Write a file through ``write(stream)`` atomically: a temp file in the same directory,
    fsync, ``os.replace``, fsync of the directory. On any failure no file is left behind (not
    the temp file, not a partial ``path``). Returns the file's size in bytes."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        with open(tmp, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    with contextlib.suppress(OSError):  # the rename itself, durable (not on every filesystem)
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    return path.stat().st_size


#: the names the recorder gives its files (:func:`recording_name`)
RECORDING_GLOB = "motiond-*.mcap"


def prune_recordings(directory: Path, keep: int) -> list[Path]:
    """Delete the oldest of the recorder's files in ``directory`` (by name, which starts with
    the UTC time of the trigger) beyond the newest ``keep``; 0 keeps all. Other files are
    never touched. Returns the deleted paths."""
    if keep <= 0:
        return []
    files = sorted(directory.glob(RECORDING_GLOB), key=lambda p: p.name)
    deleted = []
    for path in files[: max(len(files) - keep, 0)]:
        with contextlib.suppress(OSError):
            path.unlink()
            deleted.append(path)
    return deleted


def write_rows(
    path: Path,
    rows: Rows,
    events: list[Event],
    metadata: Mapping[str, str],
    config: Mapping[str, Any] | None,
) -> int:
    """:func:`write_mcap` through :func:`write_atomic`; returns the file's size."""
    return write_atomic(path, lambda stream: write_mcap(stream, rows, events, metadata, config))


# --- the recorder ---------------------------------------------------------------------------


@dataclass(slots=True)
class _Job:
    """A recording to write: the cycles ``first`` to ``end - 1``, why, and where."""

    first: int
    end: int
    cause: str
    reasons: list[str]
    path: Path
    trigger_seq: int
    trigger_t: float
    trigger_stamp: float
    events: list[Event] = field(default_factory=list)


_UNSAFE = re.compile(r"[^A-Za-z0-9_.+-]+")


def recording_name(stamp: float, cause: str) -> str:
    """``motiond-YYYYmmddTHHMMSS.mmmZ-CAUSE.mcap`` (UTC wall clock of the trigger)."""
    try:
        whole = math.floor(stamp)
        text = time.strftime("%Y%m%dT%H%M%S", time.gmtime(whole))
        millis = min(int((stamp - whole) * 1000), 999)
    except (OverflowError, OSError, ValueError):  # NaN, inf, out of the calendar
        text, millis = "00000000T000000", 0
    safe = _UNSAFE.sub("_", cause)[:80] or "unknown"
    return f"motiond-{text}.{millis:03d}Z-{safe}.mcap"


def write_job(ring: StateRing, spec: Mapping[str, Any]) -> dict[str, Any]:
    """Copy the cycles ``spec["first"]`` to ``spec["end"] - 1`` out of ``ring`` and write
    them with the events of their time span to ``spec["path"]``; returns the file's size, the
    cycles written, the cycles lost to the loop meanwhile and the span (s)."""
    rows = ring.copy_rows(int(spec["first"]), int(spec["end"]))
    if len(rows) == 0:
        raise RecordingError("no cycles recorded yet")
    t = rows.columns["t"]
    first_t, last_t = float(t[0]), float(t[-1])
    events = [
        Event(et, kind, reason, values)
        for et, kind, reason, values in spec["events"]
        if first_t - 1e-9 <= et <= last_t + 1e-9
    ]
    metadata = {
        **spec["metadata"],
        "first_seq": str(rows.first),
        "cycles": str(len(rows)),
        "lost_cycles": str(rows.lost),
    }
    size = write_rows(Path(spec["path"]), rows, events, metadata, spec["config"])
    return {
        "bytes": size,
        "cycles": len(rows),
        "lost_cycles": rows.lost,
        "seconds": last_t - first_t,
    }


class _WriterLostError(RuntimeError):
    """The writer process died, hung or cannot be reached."""


#: s between checks that the writer process is still alive while it writes
WRITER_POLL = 1.0
#: s between the recorder thread's looks for work. It polls rather than being woken, so that
#: no thread asks the loop for the GIL in the cycle of a trip
THREAD_POLL = 0.05


class _WriterProcess:
    """A child process that writes recordings, reading the rows itself from the ring's
    shared memory: the loop's process only sends it a small request per recording."""

    def __init__(self, ring_name: str, capacity: int) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=_writer_main,
            args=(child, ring_name, capacity),
            name="motiond-recorder-writer",
            daemon=True,
        )
        self.process.start()
        child.close()

    def write(self, spec: Mapping[str, Any]) -> dict[str, Any]:
        try:
            self._conn.send(dict(spec))
            while not self._conn.poll(WRITER_POLL):  # as long as it takes, while it lives
                if not self.process.is_alive():
                    raise _WriterLostError(f"exit code {self.process.exitcode}")
            status, value = self._conn.recv()
        except (OSError, EOFError) as exc:
            raise _WriterLostError(f"{type(exc).__name__}: {exc}") from None
        if status != "ok":
            raise RecordingError(str(value))
        return dict(value)

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            self._conn.send(None)
        self.process.join(timeout=5.0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=5.0)
        self._conn.close()


def _writer_main(conn: Any, ring_name: str, capacity: int) -> None:
    """The writer process: below the loop's priority, deaf to Ctrl-C (the daemon decides
    when it stops), one recording per request until ``None`` or the pipe closes."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # terminated mid-file: SystemExit unwinds write_atomic, which removes its temp file
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    with contextlib.suppress(OSError):
        os.nice(19)  # a recording can wait; the loop and the bridge cannot
    ring = StateRing(capacity, name=ring_name)
    try:
        while True:
            try:
                spec = conn.recv()
            except (EOFError, OSError):
                return
            if spec is None:
                return
            try:
                answer: tuple[str, Any] = ("ok", write_job(ring, spec))
            except Exception as exc:
                answer = ("error", f"{type(exc).__name__}: {exc}")
            try:
                conn.send(answer)
            except OSError:
                return
    finally:
        ring.close()


class FlightRecorder:
    """The loop's flight recorder: ring, events, triggers, and the writer thread.

    ``rate_hz``: the loop's rate; ``seconds``: history kept before a trigger;
    ``after_trip``: s still recorded after a trip before the file is written (the reaction;
    trips in that time join the same file); ``directory``: where files go; ``on_trip``:
    write on trips; ``keep``: the recorder's files kept in ``directory`` (the oldest are
    deleted after each write; 0 keeps all); ``log``: a structlog-style logger (``info``/``error`` with key values);
    ``config``: the effective config mapping, stored in each file.

    The loop calls :meth:`capture` once per cycle, :meth:`event` for each event and
    :meth:`request` for a ``record`` request; :meth:`start` and :meth:`close` run the writer.
    """

    def __init__(
        self,
        rate_hz: float,
        seconds: float = 10.0,
        directory: str | Path = "recordings",
        *,
        on_trip: bool = True,
        after_trip: float = 1.0,
        keep: int = 0,
        log: Any = None,
        config: Mapping[str, Any] | None = None,
    ) -> None:
        if not (keep >= 0):
            raise ValueError(f"keep: expected a count >= 0, got {keep!r}")
        if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz: expected a positive number, got {rate_hz!r}")
        if not (seconds > 0.0 and math.isfinite(seconds)):
            raise ValueError(f"seconds: expected a positive number of s, got {seconds!r}")
        if not (after_trip >= 0.0 and math.isfinite(after_trip)):
            raise ValueError(f"after_trip: expected s >= 0, got {after_trip!r}")
        self.rate_hz = float(rate_hz)
        self.seconds = float(seconds)
        self.after_trip = float(after_trip)
        self.directory = Path(directory)
        self.on_trip = on_trip
        self.keep = int(keep)
        self.log = log
        self.config = config
        self.rows = max(round(seconds * rate_hz), 1)
        self.after_rows = round(after_trip * rate_hz)
        margin = max(round(COPY_MARGIN * rate_hz), 16)
        self.ring = StateRing(self.rows + self.after_rows + margin)
        self.events: collections.deque[Event] = collections.deque(maxlen=EVENTS_KEPT)
        self.written: list[Path] = []
        self.failures: list[str] = []
        self._pending: _Job | None = None
        self._jobs: collections.deque[_Job] = collections.deque()
        self._stop = threading.Event()
        self._busy = 0
        self._idle = threading.Condition()
        self._names: set[str] = set()
        self._thread: threading.Thread | None = None
        self._writer: _WriterProcess | None = None

    @classmethod
    def from_config(
        cls, config: Config, log: Any = None, mapping: Mapping[str, Any] | None = None
    ) -> FlightRecorder:
        """A recorder for ``config`` (its ``recorder`` section and the loop's rate)."""
        rc = config.recorder
        return cls(
            config.loop.rate_hz,
            rc.seconds,
            rc.directory,
            on_trip=rc.on_trip,
            after_trip=rc.after_trip,
            keep=rc.keep,
            log=log,
            config=mapping,
        )

    # --- the loop's side: cheap, never blocking ------------------------------------------

    def capture(self, t: float, stamp: float, controller: Controller, overran: bool) -> None:
        """Record this cycle (after ``controller.cycle``); hands a due trip recording over."""
        self.ring.capture(t, stamp, controller, overran)
        pending = self._pending
        if pending is not None and self.ring.count >= pending.end:
            self._dispatch()

    def event(self, event: Event) -> None:
        """Keep an event; a trip (with ``on_trip``) starts or joins a trip recording."""
        self.events.append(event)
        if event.kind != "trip" or not self.on_trip:
            return
        name = str(event.values.get("name", "trip"))
        pending = self._pending
        if pending is not None:
            if name not in pending.reasons:
                pending.reasons.append(name)
            return
        self._pending = self._job("trip", [name], self.after_rows)
        if self.after_rows == 0:
            self._dispatch()

    def request(self) -> dict[str, Any]:
        """A ``record`` request: the last ``seconds`` are written now; the reply names the
        file, which appears (complete) once the writer thread has written it."""
        if self.ring.count == 0:
            return {"ok": False, "error": "no cycles recorded yet: the loop has not run"}
        try:
            job = self._job("request", [], 0)
            self._submit(job)
            path = os.path.abspath(job.path)
        except Exception as exc:  # never into the loop
            return {"ok": False, "error": f"recording not started: {type(exc).__name__}: {exc}"}
        return {
            "ok": True,
            "path": path,
            "cycles": job.end - job.first,
            "seconds": (job.end - job.first) / self.rate_hz,
        }

    def _job(self, cause: str, reasons: list[str], after_rows: int) -> _Job:
        ring = self.ring
        last = ring.count - 1  # the cycle just captured
        i = max(last, 0) % ring.capacity
        stamp = float(ring.stamp[i]) if ring.count else time.time()
        t = float(ring.t[i]) if ring.count else 0.0
        end = ring.count + after_rows
        return _Job(
            first=max(ring.count - self.rows, 0),
            end=end,
            cause=cause,
            reasons=reasons,
            path=self.directory / "pending",  # named when dispatched: the cause may grow
            trigger_seq=max(last, 0),
            trigger_t=t,
            trigger_stamp=stamp,
        )

    def _dispatch(self) -> None:
        job = self._pending
        self._pending = None
        if job is not None:
            try:
                self._submit(job)
            except Exception as exc:  # never into the loop; the count tells the tests
                self.failures.append(f"trip recording not started: {type(exc).__name__}: {exc}")

    def _submit(self, job: _Job) -> None:
        cause = job.cause if not job.reasons else f"{job.cause}-{'+'.join(job.reasons)}"
        name = recording_name(job.trigger_stamp, cause)
        n = 2
        while name in self._names:
            name = recording_name(job.trigger_stamp, f"{cause}-{n}")
            n += 1
        self._names.add(name)
        job.path = self.directory / name
        job.events = list(self.events)
        with self._idle:
            self._busy += 1
        if self._thread is None:  # not started (a test, or a lockstep run): write inline
            self._work_one(job)
        else:
            self._jobs.append(job)  # the thread finds it within THREAD_POLL

    # --- the writer thread ----------------------------------------------------------------

    def start_writer(self) -> None:
        """Start the writer process (``motiond-recorder-writer``), which encodes the files
        (JSON, MCAP) from the ring moved to shared memory, so the encoding takes neither the
        loop's GIL nor its CPU. It inherits the caller's scheduling: start it before the
        daemon's threads go SCHED_FIFO."""
        if self._writer is not None:
            return
        try:
            shared = self.ring.shared_copy()
        except OSError as exc:  # no shared memory here: the thread encodes
            if self.log is not None:
                self.log.warning("recording", reason=f"no writer process: {exc}")
            return
        private, self.ring = self.ring, shared
        try:
            self._writer = _WriterProcess(str(shared.name), shared.capacity)
        except OSError as exc:
            self.ring = private
            shared.close()
            if self.log is not None:
                self.log.warning("recording", reason=f"no writer process: {exc}")

    def start(self, process: bool = True) -> None:
        """Start the writer thread (``motiond-recorder``) and, with ``process``, the writer
        process if :meth:`start_writer` has not (without it the thread encodes)."""
        if self._thread is not None:
            return
        if process:
            self.start_writer()
        self._stop.clear()
        self._thread = threading.Thread(target=self._work, name="motiond-recorder", daemon=True)
        self._thread.start()

    def close(self, timeout: float = 30.0) -> None:
        """Write a trip recording still collecting its after-trip rows with what there is,
        wait for the writer to finish (at most ``timeout`` s), stop it."""
        pending = self._pending
        if pending is not None:
            pending.end = min(pending.end, self.ring.count)
            self._dispatch()
        thread = self._thread
        if thread is not None:
            self._stop.set()
            thread.join(timeout)
            self._thread = None
            if thread.is_alive() and self.log is not None:
                self.log.warning(
                    "recording", reason=f"a recording was still being written after {timeout:g} s"
                )
        writer = self._writer
        if writer is not None:
            self._writer = None
            writer.close()
        if self.ring.name is not None:  # back to private memory: the shared block goes
            shared = self.ring
            self.ring = shared.private_copy()
            shared.close()

    def flush(self, timeout: float = 30.0) -> bool:
        """Wait until every submitted recording is written (or failed); True if so."""
        with self._idle:
            return self._idle.wait_for(lambda: self._busy == 0, timeout)

    def _work(self) -> None:
        while True:
            stopping = self._stop.wait(THREAD_POLL)
            while self._jobs:
                self._work_one(self._jobs.popleft())
            if stopping:
                return

    def _work_one(self, job: _Job) -> None:
        try:
            self._write(job)
        except Exception as exc:  # a recording never takes the daemon down
            message = f"{job.path}: {type(exc).__name__}: {exc}"
            self.failures.append(message)
            if self.log is not None:
                self.log.error("recording failed", path=str(job.path), error=message)
        finally:
            with self._idle:
                self._busy -= 1
                self._idle.notify_all()

    def _write(self, job: _Job) -> None:
        started = time.monotonic()
        spec = {
            "path": str(job.path),
            "first": job.first,
            "end": job.end,
            "events": [(e.t, e.kind, e.reason, dict(e.values)) for e in job.events],
            "metadata": {
                "cause": job.cause,
                "reasons": ",".join(job.reasons),
                "trigger_seq": str(job.trigger_seq),
                "trigger_t": repr(job.trigger_t),
                "trigger_stamp": repr(job.trigger_stamp),
                "rate_hz": repr(self.rate_hz),
                "seconds": repr(self.seconds),
                "after_trip": repr(self.after_trip),
                "motiond": __version__,
            },
            "config": dict(self.config) if self.config is not None else None,
        }
        result: dict[str, Any] | None = None
        writer = self._writer
        if writer is not None:
            try:
                result = writer.write(spec)
            except _WriterLostError as exc:  # write it here instead: a recording is worth the CPU
                self._writer = None
                writer.close()
                if self.log is not None:
                    self.log.warning(
                        "recording", reason=f"writer process lost ({exc}): writing in the daemon"
                    )
        if result is None:
            result = write_job(self.ring, spec)
        self.written.append(job.path)
        deleted = prune_recordings(job.path.parent, self.keep)
        if deleted and self.log is not None:
            self.log.info("recordings deleted", keep=self.keep, files=[p.name for p in deleted])
        if self.log is not None:
            self.log.info(
                "recording written",
                path=str(job.path),
                cause=job.cause,
                reasons=",".join(job.reasons),
                cycles=result["cycles"],
                lost_cycles=result["lost_cycles"],
                seconds=round(result["seconds"], 4),
                bytes=result["bytes"],
                write_s=round(time.monotonic() - started, 3),
            )


# --- reading ----------------------------------------------------------------------------------


@dataclass(slots=True)
class RecordingInfo:
    """What ``motiond recorder show`` prints about a file."""

    path: Path
    size: int
    channels: dict[str, int]  # topic -> message count
    schemas: dict[str, str]  # topic -> schema name
    start_ns: int
    end_ns: int
    metadata: dict[str, dict[str, str]]
    events: list[dict[str, Any]]

    @property
    def duration(self) -> float:
        """s between the first and the last message."""
        return max(self.end_ns - self.start_ns, 0) / 1e9

    @property
    def trips(self) -> list[dict[str, Any]]:
        """The trip events."""
        return [e for e in self.events if e.get("kind") == "trip"]

    def to_dict(self) -> dict[str, Any]:
        """As plain JSON values."""
        return {
            "path": str(self.path),
            "size": self.size,
            "channels": self.channels,
            "schemas": self.schemas,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration,
            "metadata": self.metadata,
            "events": self.events,
            "trips": self.trips,
        }


def _reader(stream: BinaryIO, path: Path) -> Any:
    from mcap.reader import make_reader

    try:
        return make_reader(stream)
    except Exception as exc:
        raise RecordingError(f"{path}: not an MCAP file ({exc})") from None


def read_info(path: str | Path, events: bool = True) -> RecordingInfo:
    """Channels, message counts, time span, metadata and (with ``events``) the events of a
    recording; a :class:`RecordingError` names the file when it cannot be read."""
    path = Path(path)
    try:
        stream = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecordingError(f"{path}: {exc.strerror}") from None
    with stream:
        try:
            reader = _reader(stream, path)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise RecordingError(f"{path}: no summary (an unfinished or foreign MCAP file)")
            counts = summary.statistics.channel_message_counts
            channels = {ch.topic: counts.get(cid, 0) for cid, ch in summary.channels.items()}
            schemas = {
                ch.topic: summary.schemas[ch.schema_id].name
                for ch in summary.channels.values()
                if ch.schema_id in summary.schemas
            }
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            decoded: list[dict[str, Any]] = []
            if events and EVENTS_TOPIC in channels:
                for _schema, _channel, message in reader.iter_messages(topics=[EVENTS_TOPIC]):
                    decoded.append(json.loads(message.data))
        except RecordingError:
            raise
        except Exception as exc:
            raise RecordingError(f"{path}: cannot read it: {type(exc).__name__}: {exc}") from None
    return RecordingInfo(
        path=path,
        size=path.stat().st_size,
        channels=channels,
        schemas=schemas,
        start_ns=int(summary.statistics.message_start_time),
        end_ns=int(summary.statistics.message_end_time),
        metadata=metadata,
        events=decoded,
    )


def read_states(path: str | Path) -> list[dict[str, Any]]:
    """Every ``/motiond/state`` message of a recording, decoded, in log-time order."""
    path = Path(path)
    try:
        stream = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecordingError(f"{path}: {exc.strerror}") from None
    with stream:
        try:
            reader = _reader(stream, path)
            return [
                json.loads(message.data)
                for _s, _c, message in reader.iter_messages(
                    topics=[STATE_TOPIC], log_time_order=True
                )
            ]
        except RecordingError:
            raise
        except Exception as exc:
            raise RecordingError(f"{path}: cannot read it: {type(exc).__name__}: {exc}") from None


def state_arrays(states: list[dict[str, Any]]) -> dict[str, NDArray[Any]]:
    """Decoded state messages as columns (null -> NaN for numbers; names, mode and the
    ``identification`` objects: objects)."""
    out: dict[str, NDArray[Any]] = {}
    for f in FIELDS:
        values: list[Any] = [s.get(f.name) for s in states]
        if f.kind == "vector":
            rows = [[math.nan if x is None else x for x in (v or [None] * 6)] for v in values]
            out[f.name] = np.asarray(rows, dtype=np.float64).reshape(len(values), 6)
        elif f.kind == "float":
            out[f.name] = np.asarray(
                [math.nan if v is None else v for v in values], dtype=np.float64
            )
        elif f.kind in ("int", "bool"):
            out[f.name] = np.asarray(values, dtype=np.int64 if f.kind == "int" else np.bool_)
        else:
            column = np.empty(len(values), dtype=object)
            for i, v in enumerate(values):
                column[i] = v
            out[f.name] = column
    loads = np.empty(len(states), dtype=object)
    for i, s in enumerate(states):
        loads[i] = s.get(IDENTIFICATION)
    out[IDENTIFICATION] = loads
    return out


# --- session recordings (``motiond record``, docs/view.md) -----------------------------------

SCENE_TOPIC = "/motiond/scene"
TRANSFORMS_TOPIC = "/motiond/transforms"
COMMANDS_TOPIC = "/motiond/commands"
PUBLISHED_STATE_SCHEMA = "motiond.PublishedState"
COMMAND_SCHEMA = "motiond.PoseCommand"
SESSION_METADATA = "motiond.session"
#: the fields of a recording's state that the published state object (docs/zenoh.md) lacks
FULL_RATE_ONLY: tuple[str, ...] = ("force_setpoints", "active_trips", "overran")


def published_state_schema() -> dict[str, Any]:
    """The JSON schema of the published ``{prefix}/state`` object (docs/zenoh.md): the
    recording's fields without :data:`FULL_RATE_ONLY`, plus ``loop`` (the loop's figures)."""
    fields = [f for f in FIELDS if f.name not in FULL_RATE_ONLY]
    properties = {f.name: _schema_of(f) for f in fields}
    properties["loop"] = {
        "type": "object",
        "properties": {
            "rate_hz": {"type": "number", "description": "loop rate (Hz)"},
            "period_error_p99_s": {"type": "number", "description": "period error p99 (s)"},
            "compute_p50_s": {"type": "number", "description": "compute time p50 (s)"},
            "overruns": {"type": "integer", "description": "overrun cycles since start"},
            "command_tracked_cycles": {
                "type": "integer",
                "description": "cycles the tracking law followed the stream since start",
            },
            "command_shaped_cycles": {
                "type": "integer",
                "description": "cycles the shaping plan moved the setpoint since start",
            },
            "command_boxed_cycles": {
                "type": "integer",
                "description": "cycles the generator stopped inside the box since start",
            },
        },
        "description": "the loop's timing figures",
    }
    properties[IDENTIFICATION] = identification_schema()
    return {
        "title": PUBLISHED_STATE_SCHEMA,
        "description": "The daemon's published state object (SI units, angles in rad).",
        "type": "object",
        "properties": properties,
        "required": [f.name for f in fields],
    }


def command_schema() -> dict[str, Any]:
    """The JSON schema of a recorded pose command (the token is never recorded)."""
    six = {"type": "array", "items": {"type": "number"}, "minItems": 6, "maxItems": 6}
    return {
        "title": COMMAND_SCHEMA,
        "description": "A pose command seen on {prefix}/cmd/pose/<NAME>, without its token.",
        "type": "object",
        "properties": {
            "client": {"type": "string", "description": "the NAME of the key"},
            "pose": {**six, "description": "x y z (m), roll pitch yaw (rad), neutral-relative"},
            "velocity": {**six, "description": "m/s, rad/s of roll pitch yaw"},
            "seq": {"type": "integer"},
            "stamp": {"type": "number", "description": "the client's wall clock (s)"},
        },
        "required": ["client"],
    }


def event_from_dict(data: Mapping[str, Any]) -> Event:
    """An :class:`Event` from a ``{prefix}/events`` object (values beside t, kind, reason);
    an unknown kind becomes a ``warning`` naming it, a missing ``t`` NaN-free 0."""
    values = {k: v for k, v in data.items() if k not in ("t", "kind", "reason")}
    kind = str(data.get("kind", ""))
    t = data.get("t")
    t = float(t) if isinstance(t, (int, float)) and math.isfinite(t) else 0.0
    try:
        return Event(t, kind, str(data.get("reason", "")), values)
    except ValueError:
        return Event(
            t, "warning", f"event of unknown kind {kind!r}: {data.get('reason', '')}", values
        )


class SessionWriter:
    """An MCAP recording of a running daemon, written as it comes (``motiond record``).

    The same file format as a flight recording (docs/recorder.md): ``/motiond/state`` (here
    the published state object at the daemon's state rate, schema ``motiond.PublishedState``),
    ``/motiond/events``, ``/motiond/log``; plus ``/motiond/commands`` and any channel added
    with :meth:`channel` (the view's scene and frame transforms, protobuf). Log times are the
    messages' wall-clock stamps (ns). Not thread-safe: one thread adds messages.
    """

    def __init__(self, stream: BinaryIO, config: Mapping[str, Any] | None = None) -> None:
        from mcap.writer import CompressionType, Writer

        self._writer = Writer(stream, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"motiond {__version__}")
        self._config = config
        self._seq: dict[int, int] = {}
        self.counts: dict[str, int] = {}
        self.first_ns: int | None = None
        self.last_ns = 0
        self._topics: dict[int, str] = {}
        self._state = self.json_channel(
            STATE_TOPIC, PUBLISHED_STATE_SCHEMA, published_state_schema()
        )
        self._event = self.json_channel(EVENTS_TOPIC, EVENT_SCHEMA, event_schema())
        self._log = self.json_channel(LOG_TOPIC, LOG_SCHEMA, log_schema())
        self._command = self.json_channel(COMMANDS_TOPIC, COMMAND_SCHEMA, command_schema())

    def json_channel(self, topic: str, name: str, schema: Mapping[str, Any]) -> int:
        """A JSON channel on a JSON-schema schema; returns its id."""
        return self.channel(topic, name, "jsonschema", json.dumps(schema).encode(), "json")

    def channel(
        self, topic: str, schema_name: str, schema_encoding: str, schema: bytes, encoding: str
    ) -> int:
        """A channel (e.g. protobuf ``foxglove.SceneUpdate``); returns its id."""
        schema_id = self._writer.register_schema(
            name=schema_name, encoding=schema_encoding, data=schema
        )
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding=encoding, schema_id=schema_id
        )
        self._topics[channel_id] = topic
        return channel_id

    def add(self, channel_id: int, log_time: int, data: bytes) -> None:
        """One encoded message at ``log_time`` (ns since the epoch)."""
        seq = self._seq.get(channel_id, 0)
        self._seq[channel_id] = seq + 1
        self._writer.add_message(
            channel_id=channel_id, log_time=log_time, publish_time=log_time, data=data, sequence=seq
        )
        topic = self._topics[channel_id]
        self.counts[topic] = self.counts.get(topic, 0) + 1
        if self.first_ns is None:
            self.first_ns = log_time
        self.last_ns = max(self.last_ns, log_time)

    def add_state(self, state: Mapping[str, Any]) -> int:
        """A published state object; its ``stamp`` is the log time, which is returned (ns)."""
        stamp = state.get("stamp")
        log_time = _nanoseconds(float(stamp)) if isinstance(stamp, (int, float)) else 0
        self.add(self._state, log_time, to_json(state))
        return log_time

    def add_event(self, data: Mapping[str, Any], log_time: int) -> None:
        """A ``{prefix}/events`` object, on ``/motiond/events`` and as a ``/motiond/log`` line."""
        event = event_from_dict(data)
        self.add(self._event, log_time, to_json(_event_message(event)))
        self.add(self._log, log_time, to_json(_log_message(event, log_time)))

    def add_command(self, client: str, command: Mapping[str, Any], log_time: int) -> None:
        """A pose command of ``client``; its ``token`` is dropped (never recorded)."""
        kept = {k: v for k, v in command.items() if k in ("pose", "velocity", "seq", "stamp")}
        self.add(self._command, log_time, to_json({"client": client, **kept}))

    def finish(self, metadata: Mapping[str, str]) -> None:
        """The metadata records (``motiond.session``, ``motiond.config``) and the summary."""
        self._writer.add_metadata(SESSION_METADATA, dict(metadata))
        if self._config is not None:
            self._writer.add_metadata(CONFIG_METADATA, {"json": to_json(self._config).decode()})
        self._writer.finish()  # type: ignore[no-untyped-call]
