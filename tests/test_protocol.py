"""The wire protocol (motiond.edge.protocol, docs/zenoh.md): parsing never raises, rejections name the fault."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motiond.config import load_config
from motiond.edge.protocol import (
    Event,
    LoadSnapshot,
    PoseCommand,
    Rejection,
    StateSnapshot,
    event_to_json,
    load_to_dict,
    parse_engage_request,
    parse_fault_request,
    parse_park_request,
    parse_pose_command,
    parse_service_request,
    state_to_json,
)

ENVELOPE = load_config(None).envelope
# Table 1.2, written out here rather than read from the config
TRANSLATION, ROTATION = 1.0, math.radians(45.0)
VELOCITY, ANGULAR_VELOCITY = 1.0, math.radians(30.0)
# docs/zenoh.md, the state object's fields
STATE_FIELDS = {
    "t", "stamp", "seq", "mode", "pose", "setpoint", "twist", "lengths", "length_setpoints",
    "pressure_diff", "spool_command", "spool_feedback", "supply_pressure",
    "fluid_temperature_c", "isolation", "trips", "fk_iterations", "fk_residual", "condition",
    "loop", "identification",
}  # fmt: skip
LOOP_FIELDS = {
    "rate_hz", "period_error_p99_s", "compute_p50_s", "overruns", "command_tracked_cycles",
    "command_shaped_cycles", "command_boxed_cycles",
}  # fmt: skip
IDENTIFICATION_FIELDS = {
    "status", "mass", "mass_std", "com", "com_std", "inertia", "inertia_std", "friction",
    "friction_std", "residual", "applied_mass", "applied_com", "applied_inertia", "maneuver",
    "friction_status", "leg_speed_rms", "leg_stroke_rms",
}  # fmt: skip


def parse(message: Any, last_seq: int | None = None) -> PoseCommand | Rejection:
    payload = message if isinstance(message, bytes) else json.dumps(message).encode()
    return parse_pose_command(payload, 12.5, ENVELOPE, last_seq)


def reason(message: Any, last_seq: int | None = None) -> str:
    result = parse(message, last_seq)
    assert isinstance(result, Rejection), f"accepted: {result}"
    json.dumps(result.values, allow_nan=False)  # travels in a reject event as it is
    return result.reason


def test_accepted_command_carries_every_field() -> None:
    pose = [0.1, -0.2, 0.3, 0.1, -0.05, 0.2]
    velocity = [0.5, 0.0, -0.5, 0.1, 0.0, -0.1]
    result = parse({"pose": pose, "velocity": velocity, "seq": 7, "stamp": 1.7e9})
    assert isinstance(result, PoseCommand)
    assert result.pose.tolist() == pose and result.pose.dtype == np.float64
    assert result.velocity is not None and result.velocity.tolist() == velocity
    assert (result.seq, result.stamp, result.received) == (7, 1.7e9, 12.5)
    with pytest.raises(ValueError):
        result.pose[0] = 1.0  # read-only: the loop cannot corrupt what the bridge holds


def test_optional_fields_may_be_absent_or_null() -> None:
    for message in ({"pose": [0] * 6}, {"pose": [0] * 6, "velocity": None, "seq": None}):
        result = parse(message)
        assert isinstance(result, PoseCommand)
        assert (result.velocity, result.seq, result.stamp) == (None, None, None)


def test_the_envelope_boundary_is_inside() -> None:
    limits = [TRANSLATION] * 3 + [ROTATION] * 3
    rates = [VELOCITY] * 3 + [ANGULAR_VELOCITY] * 3
    for sign in (1.0, -1.0):
        edge = {"pose": [sign * v for v in limits], "velocity": [sign * v for v in rates]}
        assert isinstance(parse(edge), PoseCommand)
    for i in range(6):
        pose = [0.0] * 6
        pose[i] = float(np.nextafter(limits[i], np.inf))
        assert f"pose[{i}]" in reason({"pose": pose})
        velocity = [0.0] * 6
        velocity[i] = -float(np.nextafter(rates[i], np.inf))
        assert f"velocity[{i}]" in reason({"pose": [0] * 6, "velocity": velocity})


@pytest.mark.parametrize(
    ("message", "expected"),
    [
        ({"pose": [0, 0, 0, 0, 0]}, "pose: expected 6 numbers, got 5"),
        ({"pose": [0] * 7}, "pose: expected 6 numbers, got 7"),
        ({"pose": "0 0 0 0 0 0"}, "pose: expected a list of 6 numbers, got a string"),
        (
            {"pose": [0, 0, 0, 0.9, 0, 0]},
            "pose[3] (roll): 0.9 rad is outside the envelope ±0.785 rad",
        ),
        ({"pose": [1.2, 0, 0, 0, 0, 0]}, "pose[0] (x): 1.2 m is outside the envelope ±1 m"),
        ({"pose": [0, 0, True, 0, 0, 0]}, "pose[2] (z): expected a number, got a boolean"),
        ({"pose": [0, 0, 0, 0, None, 0]}, "pose[4] (pitch): expected a number, got null"),
        ({"pose": [0, 0, 0, 0, 0, [0]]}, "pose[5] (yaw): expected a number, got a list"),
        (b'{"pose": [0, 1e999, 0, 0, 0, 0]}', "pose[1] (y): not finite"),
        (b'{"pose": [0, 0, 0, 0, 0, -Infinity]}', "pose[5] (yaw): not finite"),
        (b'{"pose": [0, 0, ' + b"9" * 400 + b", 0, 0, 0]}", "pose[2] (z): not finite"),
        (b'{"pose": [0,0,0,0,0,0], "velocity": [NaN,0,0,0,0,0]}', "velocity[0] (x): not finite"),
        (
            {"pose": [0] * 6, "velocity": [0, 1.5, 0, 0, 0, 0]},
            "velocity[1] (y): 1.5 m/s is outside",
        ),
        (
            {"pose": [0] * 6, "velocity": [0, 0, 0, 0, 0, 0.6]},
            "velocity[5] (yaw): 0.6 rad/s is outside",
        ),
        ({"pose": [0] * 6, "velocity": [0] * 5}, "velocity: expected 6 numbers, got 5"),
        ({"pose": [0] * 6, "seq": 12}, "seq 12 is not newer than 15"),
        ({"pose": [0] * 6, "seq": 15}, "seq 15 is not newer than 15"),
        ({"pose": [0] * 6, "seq": 16.0}, "seq: expected an integer, got a number"),
        ({"pose": [0] * 6, "seq": True}, "seq: expected an integer, got a boolean"),
        ({"pose": [0] * 6, "seq": -1}, "seq -1 is outside"),
        ({"pose": [0] * 6, "seq": 2**63}, "is outside 0 .. 2**63-1"),
        ({"pose": [0] * 6, "stamp": "now"}, "stamp: expected a number (s), got a string"),
        (b'{"pose": [0,0,0,0,0,0], "stamp": NaN}', "stamp: not finite"),
        ({"posee": [0] * 6}, "unknown field 'posee'"),
        ({"pose": [0] * 6, "extra": 1}, "unknown field 'extra'"),
        ({"velocity": [0] * 6}, "pose: missing"),
        ([0, 0, 0, 0, 0, 0], "payload: expected a JSON object, got a list"),
        (b"42", "payload: expected a JSON object, got an integer"),
        (b"", "payload is empty"),
        (b"{pose: [0]}", "payload is not JSON: "),
        (b"\xff\xfe\x00garbage", "payload is not JSON: "),
        (b"[" * 3000 + b"]" * 3000, "payload is 6000 bytes, more than the 4096 accepted"),
        (b"[" * 2000, "payload is not JSON: "),
    ],
)
def test_rejections_name_the_fault(message: Any, expected: str) -> None:
    assert expected in reason(message, last_seq=15)


def test_seq_must_increase_strictly() -> None:
    first = parse({"pose": [0] * 6, "seq": 10})
    assert isinstance(first, PoseCommand) and first.seq == 10
    assert "not newer" in reason({"pose": [0] * 6, "seq": 10}, last_seq=10)
    assert "not newer" in reason({"pose": [0] * 6, "seq": 9}, last_seq=10)
    newer = parse({"pose": [0] * 6, "seq": 11}, last_seq=10)
    assert isinstance(newer, PoseCommand) and newer.seq == 11
    unordered = parse({"pose": [0] * 6}, last_seq=10)  # a command without seq is not ordered
    assert isinstance(unordered, PoseCommand) and unordered.seq is None


@settings(deadline=None, max_examples=300)
@given(st.binary(max_size=600))
def test_arbitrary_bytes_never_raise(payload: bytes) -> None:
    result = parse_pose_command(payload, 0.0, ENVELOPE, 3)
    assert isinstance(result, (PoseCommand, Rejection))
    for service in ("engage", "park", "sim_fault", "status"):
        assert isinstance(parse_service_request(service, payload), (dict, Rejection))


JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=8) | st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=30,
)
NUMBER = st.floats(allow_nan=True, allow_infinity=True) | st.integers() | st.booleans() | st.none()
COMMAND_LIKE = st.fixed_dictionaries(
    {"pose": st.lists(NUMBER, min_size=5, max_size=7)},
    optional={
        "velocity": st.lists(NUMBER, min_size=5, max_size=7) | st.none(),
        "seq": st.integers(min_value=-2, max_value=2**64) | st.floats() | st.booleans(),
        "stamp": NUMBER,
    },
)


def _independently_acceptable(message: Any, last_seq: int | None) -> bool:
    """docs/zenoh.md and Table 1.2, checked again without the parser."""

    def magnitude(v: int | float) -> float:
        try:
            return abs(float(v))
        except OverflowError:
            return math.inf

    def six(values: Any, limits: tuple[float, float]) -> bool:
        return (
            isinstance(values, list)
            and len(values) == 6
            and all(type(v) in (int, float) for v in values)
            and all(magnitude(v) <= limits[1 if i >= 3 else 0] for i, v in enumerate(values))
        )

    if not isinstance(message, dict) or set(message) - {
        "pose",
        "velocity",
        "seq",
        "stamp",
        "token",
    }:
        return False
    if not six(message.get("pose"), (TRANSLATION, ROTATION)):
        return False
    velocity = message.get("velocity")
    if velocity is not None and not six(velocity, (VELOCITY, ANGULAR_VELOCITY)):
        return False
    stamp = message.get("stamp")
    if stamp is not None and not (type(stamp) in (int, float) and math.isfinite(stamp)):
        return False
    seq = message.get("seq")
    return seq is None or (
        type(seq) is int and 0 <= seq < 2**63 and (last_seq is None or seq > last_seq)
    )


@settings(deadline=None, max_examples=300)
@given(st.one_of(JSON_VALUES, COMMAND_LIKE), st.none() | st.integers(0, 10))
def test_arbitrary_json_is_accepted_exactly_when_valid(message: Any, last_seq: int | None) -> None:
    try:
        payload = json.dumps(message).encode()
    except (ValueError, OverflowError):
        return
    result = parse_pose_command(payload, 0.0, ENVELOPE, last_seq)
    assert isinstance(result, (PoseCommand, Rejection))
    decoded = json.loads(payload)  # what the wire carries (1e400 and NaN as JSON sees them)
    assert isinstance(result, PoseCommand) == _independently_acceptable(decoded, last_seq)
    if isinstance(result, Rejection):
        json.dumps(result.values, allow_nan=False)
    else:
        assert result.pose.shape == (6,) and np.all(np.isfinite(result.pose))
        assert np.array_equal(result.pose, np.array(decoded["pose"], dtype=float))


@settings(deadline=None, max_examples=200)
@given(
    st.lists(st.floats(-TRANSLATION, TRANSLATION), min_size=3, max_size=3),
    st.lists(st.floats(-ROTATION, ROTATION), min_size=3, max_size=3),
)
def test_poses_inside_the_envelope_round_trip_exactly(xyz: list[float], rpy: list[float]) -> None:
    result = parse({"pose": xyz + rpy})
    assert isinstance(result, PoseCommand)
    assert result.pose.tolist() == xyz + rpy


@pytest.mark.parametrize(
    ("payload", "expected"),
    [
        (b'{"client": "seat-1_A"}', {"client": "seat-1_A"}),
        (json.dumps({"client": "a" * 64}).encode(), {"client": "a" * 64}),
        (b'{"client": "a", "token": "t0k"}', {"client": "a", "token": "t0k"}),
    ],
)
def test_engage_accepts(payload: bytes | None, expected: dict[str, str]) -> None:
    assert parse_engage_request(payload) == expected


@pytest.mark.parametrize("payload", [b"", None, b"{}", b'{"client": null}', b'{"token": "x"}'])
def test_engage_without_a_name_is_denied(payload: bytes | None) -> None:
    result = parse_engage_request(payload)
    assert isinstance(result, Rejection) and result.denied
    assert result.reason.startswith("client: missing")


def test_engage_and_park_check_the_token_field() -> None:
    for token in (3, "", "x" * 65, ["t"]):
        engage = parse_engage_request(json.dumps({"client": "a", "token": token}).encode())
        park = parse_park_request(json.dumps({"token": token}).encode())
        for result in (engage, park):
            assert isinstance(result, Rejection) and result.reason.startswith("token: ")
    assert parse_park_request(b"") == {} and parse_park_request(b'{"token": null}') == {}
    assert parse_service_request("park", b'{"token": "abc"}') == {"token": "abc"}
    extra = parse_park_request(b'{"now": true}')
    assert isinstance(extra, Rejection) and "unknown field 'now'" in extra.reason


@pytest.mark.parametrize(
    "client", ["", "a b", "a/b", "a*", "**", "$x", "é", "a" * 65, 3, True, ["a"]]
)
def test_engage_rejects_names_that_are_not_key_chunks(client: Any) -> None:
    result = parse_engage_request(json.dumps({"client": client}).encode())
    assert isinstance(result, Rejection) and result.reason.startswith("client: ")
    assert "not a valid name" in result.reason


def test_engage_rejects_unknown_fields_and_non_objects() -> None:
    unknown = parse_engage_request(b'{"clinet": "a"}')
    assert isinstance(unknown, Rejection) and "unknown field 'clinet'" in unknown.reason
    listed = parse_engage_request(b'["a"]')
    assert isinstance(listed, Rejection) and "expected a JSON object" in listed.reason


def test_services_without_parameters() -> None:
    for service in ("stop", "reset", "sim_clear", "status", "config"):
        assert parse_service_request(service, b"") == {}
        assert parse_service_request(service, b" {} ") == {}
        extra = parse_service_request(service, b'{"now": true}')
        assert isinstance(extra, Rejection)
        assert extra.reason == f"{service} takes no parameters, got field 'now'"


@pytest.mark.parametrize(
    ("payload", "key"),
    [
        (b'{"pose": [0,0,0,0,0,0], "pose": [0.5,0,0,0,0,0]}', "pose"),
        (b'{"pose": [0,0,0,0,0,0], "seq": 1, "seq": 2}', "seq"),
        (b'{"pose": [0,0,0,0,0,0], "x": {"a": 1, "a": 2}}', "a"),
    ],
)
def test_duplicate_keys_are_rejected_naming_the_key(payload: bytes, key: str) -> None:
    result = parse_pose_command(payload, 0.0, ENVELOPE, None)
    assert isinstance(result, Rejection)
    assert result.reason == f"payload: key {key!r} appears twice in one object"
    engage = parse_engage_request(b'{"client": "a", "client": "b"}')
    assert isinstance(engage, Rejection) and "'client' appears twice" in engage.reason


def test_a_stream_that_uses_seq_must_keep_using_it() -> None:
    for message in ({"pose": [0] * 6}, {"pose": [0] * 6, "seq": None}):
        payload = json.dumps(message).encode()
        result = parse_pose_command(payload, 0.0, ENVELOPE, 7, seq_required=True)
        assert isinstance(result, Rejection)
        assert "but this stream uses seq (last 7)" in result.reason
        assert isinstance(parse_pose_command(payload, 0.0, ENVELOPE, 7), PoseCommand)
    ordered = parse_pose_command(
        b'{"pose": [0,0,0,0,0,0], "seq": 8}', 0.0, ENVELOPE, 7, seq_required=True
    )
    assert isinstance(ordered, PoseCommand) and ordered.seq == 8


def test_fault_request() -> None:
    fault = parse_fault_request(b'{"fault": "leak", "actuator": 3, "rate": 1e-5}')
    assert not isinstance(fault, Rejection)
    assert (fault.name, fault.params) == ("leak", {"actuator": 3, "rate": 1e-5})
    request = parse_service_request("sim_fault", b'{"fault": "leak", "actuator": 3}')
    assert request == {"fault": "leak", "actuator": 3}
    for bad in (b'{"actuator": 3}', b'{"fault": ""}', b'{"fault": 7}', b""):
        result = parse_fault_request(bad)
        assert isinstance(result, Rejection)
    missing = parse_fault_request(b'{"actuator": 3}')
    assert isinstance(missing, Rejection) and missing.reason.startswith("fault: ")


def snapshot(**changes: Any) -> StateSnapshot:
    six = np.arange(6, dtype=float)
    fields: dict[str, Any] = {
        "t": 1.25,
        "stamp": 1.7e9,
        "seq": 42,
        "mode": "engaged",
        "pose": six * 0.01,
        "setpoint": six * 0.02,
        "twist": six * 0.03,
        "lengths": 2.5 + six * 0.001,
        "length_setpoints": 2.5 + six * 0.002,
        "pressure_diff": -6.5e6 + six,
        "spool_command": six / 10.0,
        "spool_feedback": six / 11.0,
        "supply_pressure": 13.79e6,
        "fluid_temperature_c": 41.5,
        "isolation": True,
        "trips": ["chicken_switch"],
        "fk_iterations": 2,
        "fk_residual": 1e-10,
        "condition": 7.6,
        "loop": {
            "rate_hz": 1000.0,
            "period_error_p99_s": 3e-5,
            "compute_p50_s": 1e-4,
            "overruns": 0,
            "command_tracked_cycles": 1200,
            "command_shaped_cycles": 30,
            "command_boxed_cycles": 0,
        },
    }
    fields.update(changes)
    return StateSnapshot(**fields)


def strict_loads(payload: bytes) -> Any:
    def no_constants(name: str) -> None:
        raise AssertionError(f"{name} is not JSON")

    return json.loads(payload, parse_constant=no_constants)


def test_state_json_has_exactly_the_spec_fields() -> None:
    state = snapshot()
    data = strict_loads(state_to_json(state))
    assert set(data) == STATE_FIELDS
    assert set(data["loop"]) == LOOP_FIELDS
    for name in ("pose", "setpoint", "twist", "lengths", "length_setpoints", "pressure_diff",
                 "spool_command", "spool_feedback"):  # fmt: skip
        assert data[name] == getattr(state, name).tolist()
    assert (data["mode"], data["seq"], data["isolation"], data["trips"]) == (
        "engaged",
        42,
        True,
        ["chicken_switch"],
    )
    assert data["supply_pressure"] == 13.79e6 and data["fk_iterations"] == 2
    assert set(data["identification"]) == IDENTIFICATION_FIELDS
    assert data["identification"]["status"] == "nominal"
    assert data["identification"]["mass"] is None  # NaN before the first solution


def test_state_identification_object_names_a_rejection() -> None:
    """A rejected estimate: the status carries the reason in words; values and their
    uncertainties as numbers and lists (SI, platform frame)."""
    load = LoadSnapshot(
        status="rejected", reason_code=5, reason_value=8.64, mass=251.0, mass_std=8.64,
        com=np.array([0.01, 0.0, 0.0]), com_std=np.full(3, 0.02), inertia=np.ones(3),
        inertia_std=np.full(3, 0.03), friction=10.0, friction_std=5.0, residual=40.0,
        applied_mass=250.0, applied_com=np.zeros(3), applied_inertia=np.ones(3), maneuver=True,
    )  # fmt: skip
    data = strict_loads(state_to_json(snapshot(identification=load)))["identification"]
    assert data["status"] == "rejected: excitation too low: mass ±8.6 kg"
    assert data["mass"] == 251.0 and data["mass_std"] == 8.64
    assert data["com"] == [0.01, 0.0, 0.0] and data["inertia_std"] == [0.03] * 3
    assert data["maneuver"] is True and data["applied_mass"] == 250.0
    applied = LoadSnapshot(status="applied", reason_code=0, mass=350.0)
    assert load_to_dict(applied)["status"] == "applied"


@given(
    st.one_of(
        st.none(), st.booleans(), st.integers(), st.floats(), st.text(), st.lists(st.booleans())
    )
)
@settings(deadline=None, max_examples=200)
def test_engage_identify_is_accepted_exactly_when_a_boolean(value: Any) -> None:
    """Any JSON value for ``identify``: accepted exactly when true, false or null (absent)."""
    result = parse_engage_request(json.dumps({"client": "a", "identify": value}).encode())
    if isinstance(value, bool) or value is None:
        assert result == ({"client": "a", "identify": True} if value else {"client": "a"})
    else:
        assert isinstance(result, Rejection) and result.reason.startswith("identify: expected")


def test_engage_identify_option_and_the_identify_service() -> None:
    """``identify: true`` on engage passes; anything but a boolean is named; ``identify``
    takes the token like park, and nothing else."""
    assert parse_engage_request(b'{"client": "a", "identify": true}') == {
        "client": "a",
        "identify": True,
    }
    assert parse_engage_request(b'{"client": "a", "identify": false}') == {"client": "a"}
    bad = parse_engage_request(b'{"client": "a", "identify": 1}')
    assert (
        isinstance(bad, Rejection)
        and bad.reason == "identify: expected true or false, got an integer"
    )
    assert parse_service_request("identify", b'{"token": "abc"}') == {"token": "abc"}
    assert parse_service_request("identify", b"") == {}
    extra = parse_service_request("identify", b'{"now": true}')
    assert isinstance(extra, Rejection) and "unknown field 'now'" in extra.reason


def test_state_json_is_strict_json_with_numpy_scalars_and_non_finite_values() -> None:
    state = snapshot(
        seq=np.int64(3),
        isolation=np.bool_(False),
        fk_iterations=np.int32(5),
        condition=math.inf,
        fk_residual=float("nan"),
        supply_pressure=np.float64(1.0e7),
        pose=np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0]),
    )
    data = strict_loads(state_to_json(state))
    assert (data["seq"], data["isolation"], data["fk_iterations"]) == (3, False, 5)
    assert data["condition"] is None and data["fk_residual"] is None
    assert data["pose"][1] is None and data["supply_pressure"] == 1.0e7


def test_events() -> None:
    event = Event(2.5, "trip", "actuator 3 limit switch", {"actuator": 3, "lengths": np.ones(6)})
    data = strict_loads(event_to_json(event))
    assert data == {
        "t": 2.5,
        "kind": "trip",
        "reason": "actuator 3 limit switch",
        "actuator": 3,
        "lengths": [1.0] * 6,
    }
    clash = strict_loads(
        event_to_json(Event(1.0, "mode", "engaged", {"kind": "x", "to": "engaged"}))
    )
    assert clash["kind"] == "mode" and clash["to"] == "engaged"
    assert strict_loads(event_to_json(Event(1.0, "warning", "w", {"v": math.nan})))["v"] is None
    for kind in ("mode", "trip", "reset", "clamp", "reject", "client_lost", "warning",
                 "identification"):  # fmt: skip
        Event(0.0, kind, "")
    with pytest.raises(ValueError, match="event kind"):
        Event(0.0, "oops", "")
