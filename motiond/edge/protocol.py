"""The Zenoh wire protocol of docs/zenoh.md, sans-I/O: payload bytes in, values or rejections out.

Nothing here touches the network or a clock: the bridge (:mod:`motiond.edge.bridge`) passes the
payload and the receive time in and gets a :class:`PoseCommand` (or service parameters) or a
:class:`Rejection` whose ``reason`` names the fault precisely. Parsers never raise, whatever
the bytes. Poses are neutral-relative ``[x, y, z, roll, pitch, yaw]`` (m, rad, R = Rz Ry Rx,
eq. 2.4); a pose velocity is the time derivative of that vector (m/s, rad/s of the angles).
State and events go the other way as JSON (encoding ``application/json``, SI units).
"""

from __future__ import annotations

import difflib
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motiond.config.schema import EnvelopeConfig
from motiond.identification import FRICTION_STATUSES, friction_text, reason_text

Array = NDArray[np.float64]

#: names of the pose vector's components, in order
AXES = ("x", "y", "z", "roll", "pitch", "yaw")
#: modes a state object may report (docs/zenoh.md)
MODES = ("safe", "engaging", "engaged", "holding", "parking", "fault")
#: what the state's ``identification.status`` may say (``rejected`` carries ": <reason>")
LOAD_STATUSES = ("nominal", "estimating", "applied", "accepted", "rejected")
#: event kinds (docs/zenoh.md)
EVENT_KINDS = frozenset(
    {"mode", "trip", "reset", "clamp", "reject", "client_lost", "warning", "identification"}
)
#: the services of ``{prefix}/srv/<name>`` and, on the simulated plant, ``{prefix}/sim/<name>``
SERVICES = ("engage", "park", "stop", "reset", "record", "identify", "status", "config")
SIM_SERVICES = ("fault", "clear")
#: largest pose-command payload accepted (bytes); a full command with 17-digit floats is ~400
MAX_PAYLOAD = 4096
#: a client name becomes the key expression ``{prefix}/clients/<NAME>``
CLIENT_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
#: seq is an integer in [0, 2**63) so that every client language can hold it
SEQ_LIMIT = 2**63
#: a session token is at most this many characters (the daemon's are 22)
TOKEN_MAX = 64

_POSE_FIELDS = ("pose", "velocity", "seq", "stamp", "token")
_TYPE_NAMES = {
    dict: "an object",
    list: "a list",
    str: "a string",
    bool: "a boolean",
    int: "an integer",
    float: "a number",
    type(None): "null",
}


@dataclass(frozen=True, slots=True)
class PoseCommand:
    """An accepted pose command (docs/zenoh.md).

    ``pose``: neutral-relative ``[x, y, z, roll, pitch, yaw]`` (m, rad), read-only, shape (6,).
    ``velocity``: its time derivative (m/s, rad/s), or None when the client gave none.
    ``seq``: the client's sequence number, or None. ``stamp``: the client's wall clock (s since
    the epoch), or None. ``received``: ``time.monotonic()`` when the bridge received it (s).
    ``session``: the engagement it was accepted for (docs/zenoh.md "Authority"; 0: none).
    """

    pose: Array
    velocity: Array | None
    seq: int | None
    stamp: float | None
    received: float
    session: int = 0


@dataclass(frozen=True, slots=True)
class Rejection:
    """A message that is not executed: ``reason`` names the fault, ``values`` what caused it.

    ``values`` holds JSON-safe values only (non-finite numbers become strings), so that it can
    travel in a ``reject`` event as it is. ``denied``: refused because the sender may not do
    this (docs/zenoh.md "Authority"), not because the message is malformed.
    """

    reason: str
    values: dict[str, Any] = field(default_factory=dict)
    denied: bool = False


@dataclass(frozen=True, slots=True)
class FaultRequest:
    """A ``sim/fault`` request: the fault's name and its parameters (checked by the plant)."""

    name: str
    params: dict[str, Any]


def _kind(value: Any) -> str:
    return _TYPE_NAMES.get(type(value), type(value).__name__)


def _short(value: Any, limit: int = 40) -> str:
    """``repr`` of a (possibly hostile) value, cut to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _safe_number(value: float) -> float | str:
    return value if math.isfinite(value) else str(value)


class _DuplicateKeyError(Exception):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``json.loads`` object hook: a key given twice is an error, not "the last one wins"."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKeyError(key)
        out[key] = value
    return out


def decode_object(
    payload: bytes | None, *, allow_empty: bool = False
) -> dict[str, Any] | Rejection:
    """A payload that must be one JSON object; empty (or None) is ``{}`` when ``allow_empty``.

    A key given twice in any object is rejected, naming the key (JSON parsers disagree on
    which one wins, so a checker and an executor could read different values)."""
    if payload is None or len(payload) == 0 or payload.isspace():
        if allow_empty:
            return {}
        return Rejection("payload is empty: expected a JSON object", {"size": 0})
    if len(payload) > MAX_PAYLOAD:
        return Rejection(
            f"payload is {len(payload)} bytes, more than the {MAX_PAYLOAD} accepted",
            {"size": len(payload), "limit": MAX_PAYLOAD},
        )
    try:
        data = json.loads(payload, object_pairs_hook=_no_duplicates)
    except _DuplicateKeyError as dup:
        return Rejection(
            f"payload: key {_short(dup.key)} appears twice in one object", {"field": dup.key[:64]}
        )
    except (ValueError, RecursionError) as exc:  # JSONDecodeError and UnicodeDecodeError
        return Rejection(f"payload is not JSON: {str(exc)[:120]}", {"size": len(payload)})
    if not isinstance(data, dict):
        return Rejection(f"payload: expected a JSON object, got {_kind(data)}", {})
    return data


def _unknown_fields(data: Mapping[str, Any], known: tuple[str, ...]) -> Rejection | None:
    for key in data:
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            return Rejection(
                f"unknown field {_short(key)}{hint}; expected {', '.join(known) or 'none'}",
                {"field": key[:64]},
            )
    return None


def _vector(
    data: Mapping[str, Any], name: str, limits: tuple[float, float], units: tuple[str, str]
) -> Array | Rejection:
    """Six finite numbers, the first three within ±limits[0], the last three within ±limits[1]."""
    raw = data[name]
    if not isinstance(raw, list):
        return Rejection(f"{name}: expected a list of 6 numbers, got {_kind(raw)}", {"field": name})
    if len(raw) != 6:
        return Rejection(
            f"{name}: expected 6 numbers, got {len(raw)}", {"field": name, "length": len(raw)}
        )
    values: list[float] = []
    for i, item in enumerate(raw):
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            return Rejection(
                f"{name}[{i}] ({AXES[i]}): expected a number, got {_kind(item)}",
                {"field": name, "index": i},
            )
        try:
            value = float(item)
        except OverflowError:  # an integer beyond the float range
            value = math.inf if item > 0 else -math.inf
        if not math.isfinite(value):
            return Rejection(
                f"{name}[{i}] ({AXES[i]}): not finite",
                {"field": name, "index": i, "value": str(value)},
            )
        limit = limits[1] if i >= 3 else limits[0]
        if abs(value) > limit:
            return _outside(name, i, value, limit, units[1] if i >= 3 else units[0])
        values.append(value)
    out = np.array(values)
    out.setflags(write=False)
    return out


def _outside(name: str, i: int, value: float, limit: float, unit: str) -> Rejection:
    degrees = ""
    if i >= 3:
        in_degrees = unit.replace("rad", "deg")
        degrees = f" ({math.degrees(value):.4g} {in_degrees}, limit {math.degrees(limit):.4g})"
    return Rejection(
        f"{name}[{i}] ({AXES[i]}): {value:.6g} {unit} is outside the envelope "
        f"±{limit:.3g} {unit}{degrees}",
        {"field": name, "index": i, "value": value, "limit": limit, "unit": unit},
    )


def parse_pose_command(
    payload: bytes,
    received: float,
    envelope: EnvelopeConfig,
    last_seq: int | None,
    *,
    seq_required: bool = False,
) -> PoseCommand | Rejection:
    """A ``{prefix}/cmd/pose/<NAME>`` payload (docs/zenoh.md): :func:`decode_object`, then
    :func:`parse_pose_fields` (the ``token`` field, if any, is the caller's to check)."""
    data = decode_object(payload)
    if isinstance(data, Rejection):
        return data
    return parse_pose_fields(data, received, envelope, last_seq, seq_required=seq_required)


def parse_pose_fields(
    data: Mapping[str, Any],
    received: float,
    envelope: EnvelopeConfig,
    last_seq: int | None,
    *,
    seq_required: bool = False,
    session: int = 0,
) -> PoseCommand | Rejection:
    """A decoded pose command checked against the Table 1.2 envelope.

    ``{"pose": [x, y, z, roll, pitch, yaw]}`` (neutral-relative, m and rad) with optional
    ``"velocity"`` (6, m/s and rad/s of the angles), ``"seq"`` (an integer, strictly greater
    than ``last_seq``, the last accepted one), ``"stamp"`` (the client's wall clock, s) and
    ``"token"`` (checked by :class:`motiond.edge.authority.Authority`, not here).
    Accepted when finite, of the right shape and types (booleans are not numbers) and inside
    the envelope: |x|, |y|, |z| <= ``translation``, |angles| <= ``rotation``, velocity within
    ``velocity`` / ``angular_velocity``. A command without ``seq`` is not ordered, and is
    rejected when ``seq_required`` (a stream that used ``seq`` must keep using it).
    ``received`` is the receiver's ``time.monotonic()`` (s); ``session`` goes into the
    command. Never raises.
    """
    unknown = _unknown_fields(data, _POSE_FIELDS)
    if unknown is not None:
        return unknown
    if "pose" not in data:
        return Rejection('pose: missing; expected {"pose": [x, y, z, roll, pitch, yaw]}', {})
    pose = _vector(data, "pose", (envelope.translation, envelope.rotation), ("m", "rad"))
    if isinstance(pose, Rejection):
        return pose
    velocity: Array | None = None
    if data.get("velocity") is not None:
        limits = (envelope.velocity, envelope.angular_velocity)
        checked = _vector(data, "velocity", limits, ("m/s", "rad/s"))
        if isinstance(checked, Rejection):
            return checked
        velocity = checked
    stamp: float | None = None
    raw_stamp = data.get("stamp")
    if raw_stamp is not None:
        if isinstance(raw_stamp, bool) or not isinstance(raw_stamp, (int, float)):
            return Rejection(f"stamp: expected a number (s), got {_kind(raw_stamp)}", {})
        try:
            stamp = float(raw_stamp)
        except OverflowError:
            stamp = math.inf
        if not math.isfinite(stamp):
            return Rejection("stamp: not finite", {"value": str(stamp)})
    seq: int | None = None
    raw_seq = data.get("seq")
    if raw_seq is None:
        if seq_required:
            return Rejection(
                f"seq: {'null' if 'seq' in data else 'missing'}, but this stream uses seq "
                f"(last {last_seq}): every command of it must carry one",
                {"last_seq": last_seq},
            )
    else:
        if isinstance(raw_seq, bool) or not isinstance(raw_seq, int):
            return Rejection(f"seq: expected an integer, got {_kind(raw_seq)}", {})
        if not 0 <= raw_seq < SEQ_LIMIT:
            return Rejection(
                f"seq {_short(raw_seq, 24)} is outside 0 .. 2**63-1", {"seq": str(raw_seq)[:24]}
            )
        if last_seq is not None and raw_seq <= last_seq:
            return Rejection(
                f"seq {raw_seq} is not newer than {last_seq}",
                {"seq": raw_seq, "last_seq": last_seq},
            )
        seq = raw_seq
    return PoseCommand(pose, velocity, seq, stamp, received, session)


def _no_parameters(data: Mapping[str, Any], service: str) -> Rejection | None:
    for key in data:
        return Rejection(
            f"{service} takes no parameters, got field {_short(key)}", {"field": str(key)[:64]}
        )
    return None


def _token_field(data: Mapping[str, Any]) -> str | Rejection | None:
    """The optional ``token`` field: a string of 1-TOKEN_MAX characters, or None."""
    token = data.get("token")
    if token is None:
        return None
    if not isinstance(token, str) or not 0 < len(token) <= TOKEN_MAX:
        return Rejection(
            f"token: expected the session token (a string of 1-{TOKEN_MAX} characters), "
            f"got {_kind(token)}",
            {"field": "token"},
        )
    return token


def parse_engage_request(payload: bytes | None) -> dict[str, Any] | Rejection:
    """``srv/engage``: ``{"client": NAME}`` with NAME 1-64 of [A-Za-z0-9_-] (required: a client
    that cannot be watched cannot hold the platform), ``"token"`` to resume its session and
    ``"identify": true`` to run the identification maneuver on reaching neutral."""
    data = decode_object(payload, allow_empty=True)
    if isinstance(data, Rejection):
        return data
    unknown = _unknown_fields(data, ("client", "token", "identify"))
    if unknown is not None:
        return unknown
    name = data.get("client")
    if name is None:
        return Rejection(
            'client: missing; engage takes {"client": NAME}: a client that cannot be watched '
            "(through its liveliness token) cannot hold the platform",
            {"field": "client"},
            denied=True,
        )
    if not isinstance(name, str) or CLIENT_NAME.fullmatch(name) is None:
        return Rejection(
            f"client: {_short(name)} is not a valid name: use 1-64 characters of A-Z a-z 0-9 _ -",
            {"field": "client"},
        )
    token = _token_field(data)
    if isinstance(token, Rejection):
        return token
    identify = data.get("identify")
    if identify is not None and not isinstance(identify, bool):
        return Rejection(
            f"identify: expected true or false, got {_kind(identify)}", {"field": "identify"}
        )
    out: dict[str, Any] = {"client": name}
    if token is not None:
        out["token"] = token
    if identify:
        out["identify"] = True
    return out


def parse_park_request(payload: bytes | None) -> dict[str, Any] | Rejection:
    """``srv/park`` and ``srv/identify``: empty, ``{}`` or ``{"token": TOKEN}`` (the engaged
    client's session)."""
    data = decode_object(payload, allow_empty=True)
    if isinstance(data, Rejection):
        return data
    unknown = _unknown_fields(data, ("token",))
    if unknown is not None:
        return unknown
    token = _token_field(data)
    if isinstance(token, Rejection):
        return token
    return {} if token is None else {"token": token}


def parse_fault_request(payload: bytes | None) -> FaultRequest | Rejection:
    """``sim/fault``: ``{"fault": NAME, ...params}``; the plant checks the name and parameters."""
    data = decode_object(payload)
    if isinstance(data, Rejection):
        return data
    name = data.get("fault")
    if not isinstance(name, str) or not 0 < len(name) <= 64:
        return Rejection(
            f"fault: expected the fault's name (a string of 1-64 characters), got {_short(name)}",
            {"field": "fault"},
        )
    params = {key: value for key, value in data.items() if key != "fault"}
    return FaultRequest(name, params)


def parse_service_request(service: str, payload: bytes | None) -> dict[str, Any] | Rejection:
    """The parameters of a request to one of the loop's services, as a Request payload.

    ``engage`` -> ``{"client": NAME}`` (+ ``"token"``, ``"identify": true``); ``park`` and
    ``identify`` -> ``{}`` or ``{"token": TOKEN}``; ``sim_fault`` -> ``{"fault": NAME, ...params}`` (as sent); ``stop``, ``reset``,
    ``sim_clear`` (and the bridge's own ``status`` and ``config``) take nothing: an empty
    payload or ``{}``.
    """
    if service == "engage":
        return parse_engage_request(payload)
    if service in ("park", "identify"):
        return parse_park_request(payload)
    if service == "sim_fault":
        fault = parse_fault_request(payload)
        if isinstance(fault, Rejection):
            return fault
        return {"fault": fault.name, **fault.params}
    data = decode_object(payload, allow_empty=True)
    if isinstance(data, Rejection):
        return data
    return _no_parameters(data, service) or {}


def _nan3() -> Array:
    return np.full(3, math.nan)


@dataclass(slots=True)
class LoadSnapshot:
    """The load identification's part of the state (docs/zenoh.md; docs/control.md).

    ``status``: one of :data:`LOAD_STATUSES`; when ``rejected``, ``reason_code`` and
    ``reason_value`` name why (:func:`motiond.identification.reason_text`). ``mass`` (kg),
    ``com`` (m, platform frame, from the platform origin), ``inertia`` (kg m², about the
    centre of mass, platform axes: the configured shape scaled with the mass), ``friction``
    (N per actuator), each with its one-sigma ``_std``; ``residual`` (N RMS); ``applied_*``:
    what the feed-forward and the gain schedule use now; ``maneuver``: the identify maneuver
    is running; ``friction_status``: one of
    :data:`motiond.identification.FRICTION_STATUSES`, with the legs' speed RMS (m/s) and stroke
    RMS (m) over the excitation window behind it (``leg_speed``, ``leg_stroke``). NaN until
    the first solution.
    """

    status: str = "nominal"
    reason_code: int = 0
    reason_value: float = math.nan
    mass: float = math.nan
    mass_std: float = math.nan
    com: Array = field(default_factory=_nan3)
    com_std: Array = field(default_factory=_nan3)
    inertia: Array = field(default_factory=_nan3)
    inertia_std: Array = field(default_factory=_nan3)
    friction: float = math.nan
    friction_std: float = math.nan
    residual: float = math.nan
    applied_mass: float = math.nan
    applied_com: Array = field(default_factory=_nan3)
    applied_inertia: Array = field(default_factory=_nan3)
    maneuver: bool = False
    friction_status: str = "none"
    leg_speed: Array = field(default_factory=lambda: np.full(6, math.nan))
    leg_stroke: Array = field(default_factory=lambda: np.full(6, math.nan))

    @property
    def status_text(self) -> str:
        """``status``, with ``: <reason>`` when rejected."""
        if self.status != "rejected":
            return self.status
        return f"rejected: {reason_text(self.reason_code, self.reason_value, self.mass, self.com)}"

    @property
    def friction_text(self) -> str:
        """``friction_status``, with why unless ``estimated``."""
        return friction_text(self.friction_status, self.friction_std, self.leg_speed,
                             self.leg_stroke)  # fmt: skip


#: the identification as floats (the bridge process's state slot, the flight recorder's
#: ring): status (LOAD_STATUSES index), reason code, reason value, maneuver, mass, mass_std,
#: friction, friction_std, residual, applied_mass, friction status (FRICTION_STATUSES index),
#: then com, com_std, inertia, inertia_std, applied_com, applied_inertia (3 each), leg speed
#: and leg stroke RMS (6 each)
LOAD_SCALARS = 11
LOAD_SIZE = LOAD_SCALARS + 6 * 3 + 2 * 6


def pack_load_values(
    v: Array,
    status: str,
    scalars: tuple[float, float, bool, float, float, float, float, float, float],
    friction_status: str,
    arrays: tuple[Array, Array, Array, Array, Array, Array, Array, Array],
) -> None:
    """Write the LOAD_SIZE floats: ``status`` (a LOAD_STATUSES name, or ``rejected: ...``),
    ``scalars`` (reason code, reason value, maneuver, mass, mass_std, friction, friction_std,
    residual, applied_mass), ``friction_status`` and ``arrays`` in the layout's order.
    Allocates nothing (the recorder packs every cycle)."""
    code = 0
    for k, name in enumerate(LOAD_STATUSES):
        if status.startswith(name):
            code = k
    v[0] = code
    v[1] = scalars[0]
    v[2] = scalars[1]
    v[3] = 1.0 if scalars[2] else 0.0
    for k in range(3, 9):
        v[1 + k] = scalars[k]
    code = 0
    for k, name in enumerate(FRICTION_STATUSES):
        if friction_status == name:
            code = k
    v[10] = code
    i = LOAD_SCALARS
    for arr in arrays:
        n = arr.shape[0]
        v[i : i + n] = arr
        i += n


def pack_load(load: LoadSnapshot, v: Array) -> None:
    """``load`` as the LOAD_SIZE floats of :func:`pack_load_values`."""
    pack_load_values(
        v,
        load.status,
        (load.reason_code, load.reason_value, load.maneuver, load.mass, load.mass_std,
         load.friction, load.friction_std, load.residual, load.applied_mass),
        load.friction_status,
        (load.com, load.com_std, load.inertia, load.inertia_std, load.applied_com,
         load.applied_inertia, load.leg_speed, load.leg_stroke),
    )  # fmt: skip


def unpack_load(v: Array) -> LoadSnapshot:
    """The :class:`LoadSnapshot` of LOAD_SIZE floats written by :func:`pack_load_values`."""
    arrays = [v[LOAD_SCALARS + 3 * k : LOAD_SCALARS + 3 * (k + 1)].copy() for k in range(6)]
    legs = LOAD_SCALARS + 18
    return LoadSnapshot(
        status=LOAD_STATUSES[int(v[0])],
        reason_code=int(v[1]),
        reason_value=float(v[2]),
        maneuver=bool(v[3] > 0.5),
        mass=float(v[4]),
        mass_std=float(v[5]),
        friction=float(v[6]),
        friction_std=float(v[7]),
        residual=float(v[8]),
        applied_mass=float(v[9]),
        friction_status=FRICTION_STATUSES[int(v[10])],
        com=arrays[0],
        com_std=arrays[1],
        inertia=arrays[2],
        inertia_std=arrays[3],
        applied_com=arrays[4],
        applied_inertia=arrays[5],
        leg_speed=v[legs : legs + 6].copy(),
        leg_stroke=v[legs + 6 : legs + 12].copy(),
    )


def load_to_dict(load: LoadSnapshot) -> dict[str, Any]:
    """The state object's ``identification`` member as plain Python values."""
    return {
        "status": load.status_text,
        "mass": float(load.mass),
        "mass_std": float(load.mass_std),
        "com": load.com.tolist(),
        "com_std": load.com_std.tolist(),
        "inertia": load.inertia.tolist(),
        "inertia_std": load.inertia_std.tolist(),
        "friction": float(load.friction),
        "friction_std": float(load.friction_std),
        "friction_status": load.friction_text,
        "leg_speed_rms": load.leg_speed.tolist(),
        "leg_stroke_rms": load.leg_stroke.tolist(),
        "residual": float(load.residual),
        "applied_mass": float(load.applied_mass),
        "applied_com": load.applied_com.tolist(),
        "applied_inertia": load.applied_inertia.tolist(),
        "maneuver": bool(load.maneuver),
    }


@dataclass(slots=True)
class StateSnapshot:
    """One cycle's state as published on ``{prefix}/state`` (docs/zenoh.md).

    Arrays of six are in actuator order 1-6 (SI units, angles in rad). ``t``: s, monotonic
    since the daemon started; ``stamp``: wall clock, s since the epoch; ``pose``, ``setpoint``:
    neutral-relative (m, rad); ``twist``: v then omega, base frame (m/s, rad/s); ``lengths``,
    ``length_setpoints``: joint to joint (m); ``pressure_diff``: blind end minus rod end (Pa);
    ``spool_command``, ``spool_feedback``: fraction of full stroke (-1..1); ``supply_pressure``
    (Pa); ``fluid_temperature_c`` (°C); ``isolation``: valves energised; ``trips``: active trip
    names; ``fk_iterations``; ``fk_residual`` (m); ``condition``: sigma_max / sigma_min;
    ``loop``: ``rate_hz``, ``period_error_p99_s``, ``compute_p50_s``, ``overruns``;
    ``identification``: the load estimate (:class:`LoadSnapshot`).

    Once offered to the bridge, a snapshot and its arrays are the bridge's: do not write into
    them afterwards (the publisher thread serialises them later).
    """

    t: float
    stamp: float
    seq: int
    mode: str
    pose: Array
    setpoint: Array
    twist: Array
    lengths: Array
    length_setpoints: Array
    pressure_diff: Array
    spool_command: Array
    spool_feedback: Array
    supply_pressure: float
    fluid_temperature_c: float
    isolation: bool
    trips: list[str]
    fk_iterations: int
    fk_residual: float
    condition: float
    loop: dict[str, float | int]
    identification: LoadSnapshot = field(default_factory=LoadSnapshot)


#: the state object's fields, in the order they are published
STATE_FIELDS = StateSnapshot.__match_args__


@dataclass(frozen=True, slots=True)
class Event:
    """One ``{prefix}/events`` message: ``t`` (s, the daemon's monotonic clock since start),
    ``kind`` (one of :data:`EVENT_KINDS`), ``reason`` (what happened, in words) and ``values``
    (the values involved; published beside ``t``, ``kind`` and ``reason``, which win on a
    clash of names)."""

    t: float
    kind: str
    reason: str
    values: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise ValueError(f"event kind {self.kind!r}: expected one of {sorted(EVENT_KINDS)}")


def _plain(value: Any) -> Any:
    """``json.dumps`` default: numpy arrays and scalars, tuples, sets and enums as plain JSON."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (set, frozenset)):
        return sorted(value, key=str)
    return str(value)


def _finite(value: Any) -> Any:
    """A copy of a JSON-like value with non-finite floats replaced by None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, (np.ndarray, np.generic, set, frozenset)):
        return _finite(_plain(value))
    return value


def to_json(data: Mapping[str, Any]) -> bytes:
    """Compact JSON bytes; numpy values become lists and numbers, NaN and inf become null."""
    try:
        text = json.dumps(data, separators=(",", ":"), allow_nan=False, default=_plain)
    except ValueError:  # a non-finite float somewhere: the slow path
        text = json.dumps(_finite(data), separators=(",", ":"), allow_nan=False, default=_plain)
    return text.encode()


def state_to_dict(state: StateSnapshot) -> dict[str, Any]:
    """The state object of docs/zenoh.md as plain Python values (lists for arrays)."""
    return {
        "t": float(state.t),
        "stamp": float(state.stamp),
        "seq": int(state.seq),
        "mode": str(state.mode),
        "pose": state.pose.tolist(),
        "setpoint": state.setpoint.tolist(),
        "twist": state.twist.tolist(),
        "lengths": state.lengths.tolist(),
        "length_setpoints": state.length_setpoints.tolist(),
        "pressure_diff": state.pressure_diff.tolist(),
        "spool_command": state.spool_command.tolist(),
        "spool_feedback": state.spool_feedback.tolist(),
        "supply_pressure": float(state.supply_pressure),
        "fluid_temperature_c": float(state.fluid_temperature_c),
        "isolation": bool(state.isolation),
        "trips": [str(name) for name in state.trips],
        "fk_iterations": int(state.fk_iterations),
        "fk_residual": float(state.fk_residual),
        "condition": float(state.condition),
        "loop": dict(state.loop),
        "identification": load_to_dict(state.identification),
    }


def state_to_json(state: StateSnapshot) -> bytes:
    """The ``{prefix}/state`` payload: compact JSON, non-finite numbers as null."""
    return to_json(state_to_dict(state))


def event_to_dict(event: Event) -> dict[str, Any]:
    """The ``{prefix}/events`` object: ``t``, ``kind``, ``reason``, then the values involved."""
    out: dict[str, Any] = {"t": float(event.t), "kind": event.kind, "reason": event.reason}
    for key, value in event.values.items():
        out.setdefault(key, value)
    return out


def event_to_json(event: Event) -> bytes:
    """The ``{prefix}/events`` payload of one event: compact JSON, non-finite numbers as null."""
    return to_json(event_to_dict(event))


def rejection_event(t: float, rejection: Rejection, source: str, suppressed: int = 0) -> Event:
    """The ``reject`` event of a message received on ``source`` (a key expression);
    ``suppressed``: reject events not published so far because of their rate limit."""
    values: dict[str, Any] = {"source": source, **rejection.values}
    if suppressed:
        values["suppressed_total"] = suppressed
    return Event(t, "reject", f"{source}: {rejection.reason}", values)


# --- vehicle commands (cmd/vehicle/<NAME>, docs/cueing.md "Live inputs") ---------------------

#: fields of a ``{prefix}/cmd/vehicle/<NAME>`` command
VEHICLE_FIELDS = ("specific_force", "angular_velocity", "attitude", "seq", "stamp", "token")
#: a vehicle sample beyond these is a fault, not motion (m/s^2, rad/s; the cueing's check too)
SPECIFIC_FORCE_MAX = 200.0
ANGULAR_VELOCITY_MAX = 20.0
_VEHICLE_AXES = {
    "specific_force": ("x", "y", "z"),
    "angular_velocity": ("roll", "pitch", "yaw"),
    "attitude": ("roll", "pitch", "yaw"),
}


@dataclass(frozen=True, slots=True)
class VehicleCommand:
    """An accepted vehicle sample (docs/cueing.md "Live inputs"), vehicle frame (x forward,
    y left, z up).

    ``specific_force``: ``R^T (a + [0, 0, g])`` (m/s^2, ``[0, 0, 9.81]`` at rest), shape (3,);
    ``angular_velocity``: rad/s, shape (3,); ``attitude``: the vehicle's roll, pitch, yaw (rad)
    or None; ``seq``, ``stamp``, ``received``, ``session``: as in :class:`PoseCommand`.
    """

    specific_force: Array
    angular_velocity: Array
    attitude: Array | None
    seq: int | None
    stamp: float | None
    received: float
    session: int = 0


def _triple(data: Mapping[str, Any], name: str, limit: float, unit: str) -> Array | Rejection:
    """Three finite numbers (not booleans) within ±limit."""
    raw = data[name]
    axes = _VEHICLE_AXES[name]
    if not isinstance(raw, list):
        return Rejection(f"{name}: expected a list of 3 numbers, got {_kind(raw)}", {"field": name})
    if len(raw) != 3:
        return Rejection(
            f"{name}: expected 3 numbers, got {len(raw)}", {"field": name, "length": len(raw)}
        )
    values: list[float] = []
    for i, item in enumerate(raw):
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            return Rejection(
                f"{name}[{i}] ({axes[i]}): expected a number, got {_kind(item)}",
                {"field": name, "index": i},
            )
        try:
            value = float(item)
        except OverflowError:
            value = math.inf if item > 0 else -math.inf
        if not math.isfinite(value):
            return Rejection(
                f"{name}[{i}] ({axes[i]}): not finite",
                {"field": name, "index": i, "value": str(value)},
            )
        if not abs(value) <= limit:
            return Rejection(
                f"{name}[{i}] ({axes[i]}): {value:.6g} {unit} is outside ±{limit:.4g} {unit}",
                {"field": name, "index": i, "value": value, "limit": limit, "unit": unit},
            )
        values.append(value)
    out = np.array(values)
    out.setflags(write=False)
    return out


def parse_vehicle_fields(
    data: Mapping[str, Any],
    received: float,
    last_seq: int | None,
    *,
    seq_required: bool = False,
    session: int = 0,
) -> VehicleCommand | Rejection:
    """A decoded ``{prefix}/cmd/vehicle/<NAME>`` command: ``{"specific_force": [fx, fy, fz],
    "angular_velocity": [wx, wy, wz]}`` (vehicle frame; m/s^2 within ±200, rad/s within ±20)
    with optional ``"attitude"`` (roll, pitch, yaw in rad, within ±pi), ``"seq"``, ``"stamp"``
    and ``"token"`` (the authority's), under the rules of :func:`parse_pose_fields`. Never
    raises."""
    unknown = _unknown_fields(data, VEHICLE_FIELDS)
    if unknown is not None:
        return unknown
    vectors: dict[str, Array | None] = {}
    for name, limit, unit, required in (
        ("specific_force", SPECIFIC_FORCE_MAX, "m/s^2", True),
        ("angular_velocity", ANGULAR_VELOCITY_MAX, "rad/s", True),
        ("attitude", math.pi, "rad", False),
    ):
        if data.get(name) is None:
            if required:
                return Rejection(
                    f"{name}: missing; expected "
                    '{"specific_force": [fx, fy, fz], "angular_velocity": [wx, wy, wz]}',
                    {"field": name},
                )
            vectors[name] = None
            continue
        checked = _triple(data, name, limit, unit)
        if isinstance(checked, Rejection):
            return checked
        vectors[name] = checked
    # stamp and seq exactly as a pose command's: one set of rules for both streams
    rest = {key: data[key] for key in ("seq", "stamp") if key in data}
    timing = parse_pose_fields(
        {"pose": [0.0] * 6, **rest},
        received,
        _ANY_ENVELOPE,
        last_seq,
        seq_required=seq_required,
        session=session,
    )
    if isinstance(timing, Rejection):
        return timing
    f, w = vectors["specific_force"], vectors["angular_velocity"]
    assert f is not None and w is not None
    return VehicleCommand(f, w, vectors["attitude"], timing.seq, timing.stamp, received, session)


#: parse_vehicle_fields checks seq and stamp through parse_pose_fields with a neutral pose
_ANY_ENVELOPE = EnvelopeConfig()
