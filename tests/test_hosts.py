"""Live inputs through the cueing (docs/hosts.md): cmd/vehicle over Zenoh, the Moog-compatible UDP
host interface and the UDP telemetry input, against a daemon on the simulated plant; their
parsers and the hosts config section."""

from __future__ import annotations

import json
import math
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from test_daemon import CONFIG, ROOT, Daemon, free_port, mode_of, wait_for, wait_until_up

from motiond.config import Config, ConfigError
from motiond.config.loader import config_from_mapping
from motiond.edge.authority import Authority
from motiond.edge.bridge import Bridge
from motiond.edge.client import Client
from motiond.edge.protocol import Rejection, VehicleCommand
from motiond.hosts import moog, telemetry
from motiond.hosts.common import DaemonLink
from motiond.hosts.moog import MCW, MachineState, MoogHost
from motiond.hosts.telemetry import TelemetryInput
from motiond.kinematics.stewart import inverse_kinematics

pytestmark = pytest.mark.timeout(120)

G = 9.80665


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# --- parsers ---------------------------------------------------------------------------------


def _decide(authority: Authority, text: str | bytes) -> VehicleCommand | Rejection:
    payload = text.encode() if isinstance(text, str) else text
    return authority.decide_vehicle("alice", payload, 1.0)


def _held() -> Authority:
    authority = Authority()
    authority.update(1, "alice", "tok")
    return authority


@pytest.mark.parametrize(
    ("payload", "names"),
    [
        ('{"specific_force": [0, 0, NaN], "angular_velocity": [0, 0, 0]', "payload is not JSON"),
        (
            '{"specific_force": [0, 0, NaN], "angular_velocity": [0, 0, 0], "token": "tok"}',
            "specific_force[2] (z): not finite",
        ),
        (
            '{"specific_force": [0, 0, 9.8], "angular_velocity": [Infinity, 0, 0], "token": "tok"}',
            "angular_velocity[0] (roll): not finite",
        ),
        (
            '{"specific_force": [0, 0], "angular_velocity": [0, 0, 0], "token": "tok"}',
            "specific_force: expected 3 numbers, got 2",
        ),
        (
            '{"specific_force": [0, 0, 9.8], "angular_velocity": [0, 0, 0, 0], "token": "tok"}',
            "angular_velocity: expected 3 numbers, got 4",
        ),
        (
            '{"specific_force": [0, 0, 9.8], "specific_force": [0, 0, 9.8], "angular_velocity": '
            '[0, 0, 0], "token": "tok"}',
            "key 'specific_force' appears twice",
        ),
        (
            '{"specific_force": [0, true, 9.8], "angular_velocity": [0, 0, 0], "token": "tok"}',
            "specific_force[1] (y): expected a number, got a boolean",
        ),
        (
            '{"specific_force": [0, 0, 900], "angular_velocity": [0, 0, 0], "token": "tok"}',
            "specific_force[2] (z): 900 m/s^2 is outside ±200",
        ),
        (
            '{"specific_force": [0, 0, 9.8], "angular_velocity": [0, 0, 0], "attitude": [0, 4, 0],'
            ' "token": "tok"}',
            "attitude[1] (pitch): 4 rad is outside",
        ),
        ('{"angular_velocity": [0, 0, 0], "token": "tok"}', "specific_force: missing"),
        (
            '{"specific_force": [0, 0, 9.8], "angular_velocity": [0, 0, 0], "pose": [0], '
            '"token": "tok"}',
            "unknown field 'pose'",
        ),
        (
            '{"specific_force": [0, 0, 9.8], "angular_velocity": [0, 0, 0], "stamp": "x", '
            '"token": "tok"}',
            "stamp: expected a number",
        ),
        ('{"specific_force": [0, 0, 9.8], "angular_velocity": [0, 0, 0]}', "token missing"),
        (
            '{"specific_force": [0, 0, 9.8], "angular_velocity": [0, 0, 0], "token": "no"}',
            "token does not match",
        ),
    ],
)
def test_vehicle_commands_are_rejected_naming_the_field(payload: str, names: str) -> None:
    """Each bad vehicle command is rejected by the authority's check with a reason naming the
    field and the fault."""
    result = _decide(_held(), payload)
    assert isinstance(result, Rejection)
    assert names in result.reason


def test_vehicle_commands_share_the_session_seq_rules() -> None:
    """A vehicle command is accepted with its seq; an older seq, a missing seq after one, and
    another client's command are rejected; nobody holding rejects all."""
    authority = _held()
    good = {"specific_force": [0.5, 0, G], "angular_velocity": [0, 0, 0.1], "token": "tok"}
    ok = _decide(authority, json.dumps({**good, "seq": 5, "attitude": [0.0, 0.1, 0.0]}))
    assert isinstance(ok, VehicleCommand) and ok.seq == 5 and ok.session == 1
    assert ok.attitude is not None and ok.attitude[1] == 0.1
    older = _decide(authority, json.dumps({**good, "seq": 5}))
    assert isinstance(older, Rejection) and "not newer than 5" in older.reason
    missing = _decide(authority, json.dumps(good))
    assert isinstance(missing, Rejection) and "seq: missing" in missing.reason
    other = authority.decide_vehicle("mallory", json.dumps({**good, "seq": 9}).encode(), 1.0)
    assert isinstance(other, Rejection) and other.denied
    assert "does not hold the platform" in other.reason
    authority.update(1, None, None)
    nobody = _decide(authority, json.dumps({**good, "seq": 10}))
    assert isinstance(nobody, Rejection) and "nobody holds" in nobody.reason


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_vehicle_parser_never_raises_on_bytes(payload: bytes) -> None:
    """Arbitrary bytes give a command or a rejection, never an exception."""
    assert isinstance(_decide(_held(), payload), (VehicleCommand, Rejection))


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=5),
    max_leaves=10,
)


@settings(max_examples=300, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(["specific_force", "angular_velocity", "attitude", "seq", "stamp", "x"]),
        _json_values,
    )
)
def test_vehicle_parser_accepts_only_finite_triples(data: dict[str, Any]) -> None:
    """Any object: accepted only with three finite numbers each for force and rate."""
    data["token"] = "tok"
    try:
        payload = json.dumps(data).encode()
    except ValueError:
        return
    result = _decide(_held(), payload)
    if isinstance(result, VehicleCommand):
        assert result.specific_force.shape == (3,) and result.angular_velocity.shape == (3,)
        assert np.all(np.isfinite(result.specific_force))
        assert np.all(np.isfinite(result.angular_velocity))


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=80))
def test_moog_and_telemetry_decoders_never_raise(data: bytes) -> None:
    """Arbitrary datagrams decode to a command, a sample or a reason."""
    assert isinstance(moog.decode_command(data), (moog.MoogCommand, str))
    assert isinstance(telemetry.decode(data), (telemetry.TelemetrySample, str))


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(list(MCW)), st.lists(st.floats(width=32), min_size=6, max_size=6))
def test_moog_command_round_trip(word: MCW, words: list[float]) -> None:
    """A command packet is 32 big-endian bytes; it decodes to its word and floats, or (a
    NEW_POSITION with a non-finite float) to a reason naming the word."""
    packet = moog.encode_command(word, words)
    assert len(packet) == 32 and struct.unpack(">I", packet[:4])[0] == int(word)
    decoded = moog.decode_command(packet)
    if word is MCW.NEW_POSITION and not all(math.isfinite(w) for w in words):
        assert isinstance(decoded, str) and "not finite" in decoded
    else:
        assert isinstance(decoded, moog.MoogCommand) and decoded.mcw is word
        assert all(
            a == b or (math.isnan(a) and math.isnan(b))
            for a, b in zip(decoded.words, words, strict=True)
        )


def test_moog_layout_and_malformed_packets() -> None:
    """The response is 40 bytes (faults, I/O, state word, six floats, spare); wrong sizes and
    unknown words are malformed; pose and word orders map onto each other."""
    packet = moog.encode_response(0x0100, 0x01, 0x3 | 0x20 | 0x80, [1, 2, 3, 4, 5, 6])
    assert len(packet) == 40
    fields = moog.decode_response(packet)
    assert fields["state"] is MachineState.ENGAGED and fields["mode"] == 0x20
    assert fields["feedback_dof"] and fields["faults"] == 0x0100
    assert moog.decode_command(b"\x00" * 31) == "packet is 31 bytes, expected 32"
    assert (
        moog.decode_command(moog.encode_command(999, [0] * 6)) == "unknown motion command word 999"
    )
    pose = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    words = moog.words_from_pose(pose)
    assert words == [0.4, 0.5, 0.3, 0.1, 0.6, 0.2]  # roll pitch heave surge yaw lateral
    assert moog.pose_from_words(tuple(words)).tolist() == pose


def test_telemetry_formats() -> None:
    """Binary 24/36-byte little-endian samples, text lines and command words decode; a bad
    number, a NaN and a wrong count are malformed, naming what is wrong."""
    sample = telemetry.decode(telemetry.encode_sample([1, 2, 3, 0.1, 0.2, 0.3]))
    assert isinstance(sample, telemetry.TelemetrySample)
    assert sample.acceleration.tolist() == [1, 2, 3] and sample.attitude is None
    with_attitude = telemetry.decode(telemetry.encode_sample([0] * 6 + [0.1, 0.2, 0.3]))
    assert isinstance(with_attitude, telemetry.TelemetrySample)
    assert with_attitude.attitude is not None
    text = telemetry.decode(b"1.5, 0; 0 0 0 0.25\n")
    assert isinstance(text, telemetry.TelemetrySample) and text.angular_velocity[2] == 0.25
    assert telemetry.decode(b"ENGAGE\n") == "engage"
    bad = telemetry.decode(b"1 2 3 4 5 x")
    assert isinstance(bad, str) and "yaw_rate: 'x' is not a number" in bad
    nan = telemetry.decode(telemetry.encode_sample([0, math.nan, 0, 0, 0, 0]))
    assert isinstance(nan, str) and "sway: not finite" in nan
    assert "expected 6 or 9 numbers" in str(telemetry.decode(b"1 2 3"))


@pytest.mark.parametrize(
    ("hosts", "message"),
    [
        (
            {"moog_listen": "localhost:99"},
            "hosts.moog_listen: 'localhost:99': 'localhost' is not an IP",
        ),
        ({"moog_listen": "127.0.0.1:0"}, "port '0' is not in 1..65535"),
        ({"telemetry_allowed_hosts": ["10.0.0.300"]}, "hosts.telemetry_allowed_hosts[0]"),
        ({"telemetry_allowed_hosts": []}, "empty while telemetry_enabled is true"),
        ({"moog_name": "a b"}, "hosts.moog_name: 'a b' is not a client name"),
        ({"moog_name": "x", "telemetry_name": "x"}, "both 'x'"),
        ({"moog_allowed_hosts": "127.0.0.1"}, "expected a list of non-empty strings"),
        ({"vehicle_rate_hz": 5}, "hosts.vehicle_rate_hz: 5 is out of range"),
    ],
)
def test_hosts_config_is_checked(hosts: dict[str, Any], message: str) -> None:
    """Bad keys of the hosts section are refused naming the key."""
    with pytest.raises(ConfigError, match=None) as info:
        config_from_mapping({"hosts": hosts})
    assert message in str(info.value)


def test_hosts_disabled_with_no_allowed_hosts_is_valid() -> None:
    """A disabled adapter may have no allowed hosts (the lab profile's way)."""
    config = config_from_mapping({"hosts": {"moog_enabled": False, "moog_allowed_hosts": []}})
    assert config.hosts.moog_allowed_hosts == []


def test_vehicle_input_refused_without_a_bridge_process() -> None:
    """The bridge runs the cueing only where it has a process of its own, and not when
    hosts.vehicle_input is off; the reasons say which key."""
    reason = Bridge._vehicle_refusal(Config(), False)  # a bridge in the loop's process
    assert reason is not None and "zenoh.bridge_process: true" in reason
    off = config_from_mapping({"hosts": {"vehicle_input": False}})
    assert "hosts.vehicle_input: false" in str(Bridge._vehicle_refusal(off, True))
    assert Bridge._vehicle_refusal(Config(), True) is None


# --- against the daemon ----------------------------------------------------------------------


class HostsDaemon(Daemon):
    """The test daemon (tests/configs/daemon.yaml) with a park pose 0.1 m below neutral (on the
    loaded VM a 0.5 m park took 30-55 s) and the command stream stale after 0.5 s, not 0.1 s
    (the niced test process, which streams, was measured silent for more than 0.1 s there), and
    cmd/vehicle on (tests/configs/daemon.yaml turns it off for the other daemon tests)."""

    def __init__(self, tmp: Path) -> None:
        data = yaml.safe_load(CONFIG.read_text())
        data["park"] = {"heave": -0.1}
        data.setdefault("limits", {})["command_stale_time"] = 0.5
        data.setdefault("hosts", {})["vehicle_input"] = True  # off in the other daemon tests
        config = tmp / "daemon.yaml"
        config.write_text(yaml.safe_dump(data))
        super().__init__(tmp, config)


@pytest.fixture
def daemon(tmp_path: Path) -> Iterator[Daemon]:
    d = HostsDaemon(tmp_path)
    try:
        wait_until_up(d, 90.0)  # a niced start on the loaded 2-core VM took 15-25 s
        yield d
    finally:
        code = d.stop()
        assert code == 0, d.log.read_text()[-3000:]


class Pacer:
    """Calls ``send()`` at ``rate`` Hz from a thread until stopped."""

    def __init__(self, send: Callable[[], None], rate: float) -> None:
        self.send, self.period = send, 1.0 / rate
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.send()
            self.sent += 1
            next_t += self.period
            self._stop.wait(max(next_t - time.monotonic(), 0.0))

    def __enter__(self) -> Pacer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def test_vehicle_commands_over_zenoh_move_the_platform(daemon: Daemon) -> None:
    """A client engages and streams a forward specific force on cmd/vehicle, then rest: the
    platform surges forward and pitches nose up (tilt coordination); a NaN sample is rejected
    naming the component, another client's vehicle commands are denied; the stream stopping
    makes the daemon hold as a pose stream does; the client parks."""
    events: list[dict[str, Any]] = []
    force = [2.0, 0.0, G]
    with Client(daemon.endpoint) as a:
        a.subscribe_events(events.append)
        a.engage("alice")
        with Pacer(lambda: a.send_vehicle(force, [0.0, 0.0, 0.0]), 100.0) as pacer:
            wait_for(lambda: mode_of(a) == "engaged", 20.0, "engaged")
            wait_for(lambda: a.status()["pose"][0] > 0.02, 10.0, "the surge")
            wait_for(lambda: a.status()["pose"][4] < -0.005, 10.0, "the tilt (nose up)")
            force[0] = 0.0  # at rest again: the washout brings it back
            bad = {
                "specific_force": [0.0, 0.0, float("nan")],
                "angular_velocity": [0.0, 0.0, 0.0],
                "token": a.token,
            }
            a._session.put("motiond/cmd/vehicle/alice", json.dumps(bad).encode())
            with Client(daemon.endpoint) as m:
                m._session.put(
                    "motiond/cmd/vehicle/mallory",
                    json.dumps({**bad, "specific_force": [0, 0, G]}).encode(),
                )
                wait_for(
                    lambda: any("cmd/vehicle/mallory" in e.get("reason", "") for e in events),
                    5.0,
                    "mallory's denial",
                )
            assert mode_of(a) == "engaged"
            wait_for(lambda: abs(a.status()["pose"][0]) < 0.05, 20.0, "the washout")
        reasons = [e.get("reason", "") for e in events if e.get("kind") == "reject"]
        assert any("cmd/vehicle/alice: specific_force[2] (z): not finite" in r for r in reasons), (
            reasons
        )
        assert any("does not hold the platform" in r for r in reasons), reasons
        bridge = a.status()["bridge"]
        # most of the stream accepted (the last few may still be in flight)
        assert bridge["vehicle_accepted"] >= max(20, pacer.sent // 2), (bridge, pacer.sent)
        assert bridge["denied_commands"] >= 1
        wait_for(lambda: mode_of(a) in ("holding", "parking"), 5.0, "the stale stream's hold")
        a.park()
        wait_for(lambda: mode_of(a) == "safe", 60.0, "safe after park")


@contextmanager
def host_link(d: Daemon, name: str) -> Iterator[DaemonLink]:
    link = DaemonLink(Client(d.endpoint, name=name))
    try:
        yield link
    finally:
        link.close()


class MoogTestHost:
    """A host that speaks the Moog layout: sends one command a period, keeps the responses."""

    def __init__(self, target: tuple[str, int], bind: str = "127.0.0.1") -> None:
        self.target = target
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((bind, 0))
        self.sock.settimeout(0.05)
        self.word: int = MCW.DOF_MODE
        self.words: list[float] = [0.0] * 6
        self.raw: bytes | None = None
        self.responses: list[dict[str, Any]] = []

    def send(self) -> None:
        packet = self.raw if self.raw is not None else moog.encode_command(self.word, self.words)
        self.sock.sendto(packet, self.target)
        self.sock.settimeout(0.05)
        while True:  # this packet's answer, and any late one before it (a backlog never grows)
            try:
                data, _ = self.sock.recvfrom(100)
            except (TimeoutError, BlockingIOError):
                return
            self.responses.append(moog.decode_response(data))
            self.sock.settimeout(0.0)

    def last(self) -> dict[str, Any]:
        if self.responses:
            return self.responses[-1]
        return {"state": None, "faults": 0, "mode": None, "feedback": [math.nan] * 6}

    def close(self) -> None:
        self.sock.close()


def test_moog_host_engages_moves_and_parks(daemon: Daemon) -> None:
    """A host speaking the Moog layout at 60 Hz engages (DOF mode), drives the platform to a
    pose, sees ENGAGED with DOF feedback near it, and parks back to IDLE; a host not on the
    allowed list is dropped and counted; malformed packets are counted, latch the invalid-frame
    bit and never move the platform; reset clears the bit."""
    port = free_udp_port()
    with host_link(daemon, "moog") as link:
        adapter = MoogHost(Config(), link, f"127.0.0.1:{port}")
        adapter.start()
        host = MoogTestHost(("127.0.0.1", port))
        outsider = MoogTestHost(("127.0.0.1", port), bind="127.0.0.2")
        try:
            with Pacer(host.send, 60.0):
                wait_for(lambda: host.last()["state"] is MachineState.IDLE, 10.0, "IDLE")
                assert host.last()["mode"] == moog.CMD_MODE["dof"] and host.last()["feedback_dof"]
                # the outsider's engage and position are dropped, unanswered
                outsider.word = MCW.ENGAGE
                for _ in range(20):
                    outsider.send()
                assert not outsider.responses and adapter.counters["disallowed"] >= 20
                assert mode_of(link.client) == "safe"
                # malformed: wrong size, unknown word, NaN position
                for raw in (
                    b"\x00" * 12,
                    moog.encode_command(77, [0] * 6),
                    moog.encode_command(MCW.NEW_POSITION, [0, math.nan, 0, 0, 0, 0]),
                ):
                    host.raw = raw
                    n = len(host.responses)
                    wait_for(lambda n=n: len(host.responses) > n + 1, 5.0, "answers")  # type: ignore[misc]
                host.raw = None
                assert adapter.counters["malformed"] >= 3
                assert host.last()["faults"] & moog.FAULT_INVALID_FRAME
                assert mode_of(link.client) == "safe"
                host.word = MCW.RESET
                wait_for(lambda: not host.last()["faults"] & moog.FAULT_INVALID_FRAME, 5.0, "reset")
                host.word = MCW.ENGAGE
                wait_for(lambda: host.last()["state"] is MachineState.ENGAGED, 30.0, "ENGAGED")
                target = [0.03, 0.0, 0.0, 0.0, 0.02, 0.0]  # m, rad
                host.words = moog.words_from_pose(target)
                host.word = MCW.NEW_POSITION

                def reached() -> bool:
                    fb = moog.pose_from_words(tuple(host.last()["feedback"]))
                    return bool(np.all(np.abs(fb - np.array(target)) < 0.003))

                wait_for(reached, 15.0, "the commanded pose in the feedback")
                assert link.client.status()["bridge"]["authority"]["holder"] == "moog"
                host.word = MCW.PARK
                wait_for(lambda: host.last()["state"] is MachineState.PARKING, 10.0, "PARKING")
                wait_for(lambda: host.last()["state"] is MachineState.IDLE, 30.0, "IDLE again")
            # the moves went through the adapter as poses (how many: the 60 Hz host's frames
            # while the platform moved, 10 in a slow CI run)
            assert adapter.counters["poses_sent"] >= 5
        finally:
            adapter.stop()
            host.close()
            outsider.close()


def test_moog_length_and_mda_modes(daemon: Daemon) -> None:
    """Length mode: six actuator lengths of a pose bring the platform there (length
    feedback); MDA mode: a surge acceleration through our cueing moves it forward; the mode
    word is ignored while engaged; a length out of range latches the range bit and moves
    nothing."""
    port = free_udp_port()
    config = Config()
    geometry = config.geometry.geometry()
    with host_link(daemon, "moog") as link:
        adapter = MoogHost(config, link, f"127.0.0.1:{port}")
        adapter.start()
        host = MoogTestHost(("127.0.0.1", port))
        try:
            with Pacer(host.send, 60.0):
                host.word = MCW.LENGTH_MODE
                wait_for(
                    lambda: host.last()["mode"] == moog.CMD_MODE["length"], 10.0, "length mode"
                )
                assert not host.last()["feedback_dof"]
                host.word = MCW.ENGAGE
                wait_for(lambda: host.last()["state"] is MachineState.ENGAGED, 30.0, "ENGAGED")
                target = np.array([0.0, 0.03, 0.0, 0.02, 0.0, 0.0])
                lengths = inverse_kinematics(geometry, geometry.to_base(target))
                host.words = [float(v) for v in lengths]
                host.word = MCW.NEW_POSITION
                wait_for(
                    lambda: bool(
                        np.all(np.abs(np.array(host.last()["feedback"]) - lengths) < 0.003)
                    ),
                    15.0,
                    "the lengths in the feedback",
                )
                assert np.allclose(link.client.status()["pose"], target, atol=0.01)
                host.words = [9.0] * 6
                wait_for(lambda: host.last()["faults"] & moog.FAULT_CMD_RANGE_ERR, 5.0, "range bit")
                assert np.allclose(link.client.status()["pose"], target, atol=0.01)
                host.word = MCW.MDA_MODE  # ignored while engaged
                time.sleep(0.2)
                assert host.last()["mode"] == moog.CMD_MODE["length"]
                host.word = MCW.PARK
                wait_for(lambda: host.last()["state"] is MachineState.IDLE, 40.0, "IDLE")
                host.word = MCW.MDA_MODE
                wait_for(lambda: host.last()["mode"] == moog.CMD_MODE["mda"], 5.0, "MDA mode")
                host.word = MCW.RESET
                wait_for(lambda: host.last()["faults"] == 0, 5.0, "reset")
                host.word = MCW.ENGAGE
                wait_for(lambda: host.last()["state"] is MachineState.ENGAGED, 30.0, "ENGAGED")
                # roll, pitch, heave, surge, yaw, lateral: 2 m/s^2 forward
                host.words = [0.0, 0.0, 0.0, 2.0, 0.0, 0.0]
                host.word = MCW.NEW_POSITION
                wait_for(lambda: host.last()["feedback"][3] > 0.02, 10.0, "the cued surge")
                host.word = MCW.PARK
                wait_for(lambda: host.last()["state"] is MachineState.PARKING, 10.0, "PARKING")
        finally:
            adapter.stop()
            host.close()


@pytest.mark.parametrize("algorithm", ["classical", "optimal"])
def test_telemetry_input_through_the_cueing(daemon: Daemon, algorithm: str) -> None:
    """With the cueing option named: a sender sends 'engage', then binary surge-acceleration
    samples at 100 Hz: the platform surges forward; malformed datagrams and a disallowed
    sender are counted and move nothing; 'park' parks."""
    port = free_udp_port()
    target = ("127.0.0.1", port)
    config = config_from_mapping({"cueing": {"algorithm": algorithm}})
    with host_link(daemon, "telemetry") as link:
        adapter = TelemetryInput(config, link, f"127.0.0.1:{port}")
        assert adapter.cueing.algorithm == algorithm
        adapter.start()
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        outsider = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        outsider.bind(("127.0.0.2", 0))
        try:
            for packet in (
                b"\xff" * 10,
                b"1 2 nope 4 5 6",
                telemetry.encode_sample([math.inf] + [0] * 5),
            ):
                sender.sendto(packet, target)
            for _ in range(10):
                outsider.sendto(b"engage", target)
            wait_for(lambda: adapter.counters["malformed"] == 3, 5.0, "malformed counted")
            wait_for(lambda: adapter.counters["disallowed"] == 10, 5.0, "outsider counted")
            assert mode_of(link.client) == "safe" and not link.active
            sample = telemetry.encode_sample([2.0, 0.0, 0.0, 0.0, 0.0, 0.0])
            with Pacer(lambda: sender.sendto(sample, target), 100.0):  # a rig streams always
                sender.sendto(b"engage\n", target)
                wait_for(lambda: mode_of(link.client) == "engaged", 30.0, "engaged")
                wait_for(lambda: link.client.status()["pose"][0] > 0.02, 10.0, "the cued surge")
                assert link.client.status()["bridge"]["authority"]["holder"] == "telemetry"
                sender.sendto(b"park", target)
                wait_for(lambda: mode_of(link.client) in ("parking", "safe"), 10.0, "parking")
            assert adapter.counters["poses_sent"] > 20
            assert adapter.statistics()["last_malformed"]
        finally:
            adapter.stop()
            sender.close()
            outsider.close()


def test_config_check_and_host_command_refusals(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`motiond config check` names a bad hosts key; `motiond host moog` refuses to start on the
    lab profile (disabled there), and without a daemon it says it cannot connect."""
    from motiond.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("hosts:\n  telemetry_listen: 127.0.0.1:99999\n")
    assert main(["config", "check", str(bad)]) == 2
    assert "hosts.telemetry_listen: '127.0.0.1:99999': port '99999'" in capsys.readouterr().err
    assert main(["host", "moog", "--config", str(ROOT / "config" / "lab.yaml")]) == 2
    assert "hosts.moog_enabled is false" in capsys.readouterr().err
    nobody = f"tcp/127.0.0.1:{free_port()}"
    assert main(["host", "telemetry", "--connect", nobody, "--duration", "0.1"]) == 2
    assert "cannot connect" in capsys.readouterr().err


class FakeClient:
    """A stand-in for motiond.edge.client.Client: records calls, refuses engage while
    ``holder`` is someone else, and feeds states to the link's callback."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self.poses: list[list[float]] = []
        self.holder: str | None = None
        self.on_state: Callable[[dict[str, Any]], None] | None = None

    def subscribe_state(self, callback: Callable[[dict[str, Any]], None]) -> None:
        self.on_state = callback

    def engage(self) -> dict[str, Any]:
        from motiond.edge.client import ClientError

        self.calls.append("engage")
        if self.holder not in (None, "moog"):
            raise ClientError(f"the platform is held by client {self.holder!r}: engage refused")
        return {"ok": True}

    def park(self) -> dict[str, Any]:
        self.calls.append("park")
        return {"ok": True}

    def reset(self) -> dict[str, Any]:
        self.calls.append("reset")
        return {"ok": True}

    def stop(self) -> dict[str, Any]:
        self.calls.append("stop")
        return {"ok": True}

    def send_pose(self, pose: list[float], velocity: list[float] | None = None) -> int:
        self.poses.append(pose)
        return len(self.poses)

    def close(self) -> None:
        self.calls.append("close")

    def state(self, mode: str, **values: Any) -> None:
        assert self.on_state is not None
        self.on_state(
            {
                "mode": mode,
                "stamp": time.time(),
                "trips": [],
                "isolation": True,
                "pose": [0.0] * 6,
                "lengths": [2.6] * 6,
                **values,
            }
        )


def test_moog_adapter_logic_without_a_daemon() -> None:
    """With a stand-in client: another client's session shows INHIBITED and a refused engage
    is retried at most once a second however often the host repeats ENGAGE; a granted engage
    holds neutral on repeated words; trips map onto latched bits; a stale daemon is FAULT2
    with the comms bit; an out-of-range DOF command is not sent and latches the range bit."""
    fake = FakeClient()
    link = DaemonLink(fake)  # type: ignore[arg-type]
    port = free_udp_port()
    adapter = MoogHost(Config(), link, f"127.0.0.1:{port}")
    address = ("127.0.0.1", 1)
    sent: list[bytes] = []
    adapter.reply = lambda data, _address: sent.append(data)  # type: ignore[method-assign]
    try:
        fake.holder = "alice"
        fake.state("engaged")
        for _ in range(50):
            adapter.handle(moog.encode_command(MCW.ENGAGE, [0] * 6), address)
        wait_for(lambda: link.idle() and link.refused, 5.0, "the refusal")
        for _ in range(50):
            adapter.handle(moog.encode_command(MCW.ENGAGE, [0] * 6), address)
        time.sleep(0.1)
        assert fake.calls.count("engage") == 1
        assert moog.decode_response(sent[-1])["state"] is MachineState.INHIBITED
        fake.holder = None
        fake.state("safe", trips=["chicken_switch", "tracking_error"])
        faults = moog.decode_response(adapter.response())["faults"]
        assert faults == moog.FAULT_ESTOP | moog.FAULT_ACT_RUNAWAY
        time.sleep(1.0)  # the retry delay after the refusal
        adapter.handle(moog.encode_command(MCW.ENGAGE, [0] * 6), address)
        wait_for(lambda: link.active, 5.0, "engaged")
        fake.state("engaged")
        adapter.handle(moog.encode_command(MCW.ENGAGE, [0] * 6), address)
        assert fake.poses[-1] == [0.0] * 6  # repeated words hold the last pose (neutral)
        adapter.handle(moog.encode_command(MCW.MDA_MODE, [0] * 6), address)
        assert adapter.mode == "dof"  # no mode change while engaged
        n = len(fake.poses)
        adapter.handle(moog.encode_command(MCW.NEW_POSITION, [0, 0, 0, 2.0, 0, 0]), address)
        assert len(fake.poses) == n and adapter.counters["out_of_range"] == 1
        assert moog.decode_response(sent[-1])["faults"] & moog.FAULT_CMD_RANGE_ERR
        link._state_at -= 5.0  # the daemon's last state is 5 s old
        response = moog.decode_response(adapter.response())
        assert response["state"] is MachineState.FAULT2
        assert response["faults"] & moog.FAULT_COMM
    finally:
        adapter.close()
