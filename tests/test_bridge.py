"""The Zenoh bridge and client (docs/zenoh.md) over real Zenoh sessions on loopback.

Every session listens or connects on 127.0.0.1 only, on a free port; every test closes its
sessions (a callback-holding session left open hangs the interpreter at exit).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
import zenoh
from test_protocol import STATE_FIELDS

import motiond.cli as cli
from motiond.config import load_config
from motiond.config.schema import ZenohConfig
from motiond.edge.authority import Authority
from motiond.edge.bridge import (
    LOOP_SERVICES,
    SIM_SERVICES,
    Bridge,
    BridgeError,
    Request,
    session_config,
    zenoh_config,
)
from motiond.edge.client import Client, ClientError
from motiond.edge.protocol import Event, StateSnapshot

pytestmark = pytest.mark.timeout(30)

CONFIG = load_config(None)


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def wait_for(predicate: Callable[[], bool], timeout: float = 3.0, what: str = "") -> float:
    """Poll ``predicate`` until it holds; returns the time it took (s)."""
    start = time.monotonic()
    while not predicate():
        if time.monotonic() - start > timeout:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.001)
    return time.monotonic() - start


def snapshot(seq: int = 1, mode: str = "safe") -> StateSnapshot:
    six = np.linspace(0.0, 0.05, 6)
    return StateSnapshot(
        t=seq * 1e-3, stamp=time.time(), seq=seq, mode=mode, pose=six.copy(),
        setpoint=six * 2.0, twist=np.zeros(6), lengths=np.full(6, 2.6),
        length_setpoints=np.full(6, 2.61), pressure_diff=np.full(6, -6.5e6),
        spool_command=np.full(6, 0.01), spool_feedback=np.full(6, 0.009),
        supply_pressure=13.79e6, fluid_temperature_c=40.0, isolation=mode != "safe", trips=[],
        fk_iterations=2, fk_residual=1e-11, condition=7.6,
        loop={"rate_hz": 1000.0, "period_error_p99_s": 4e-5, "compute_p50_s": 1e-4, "overruns": 0},
    )  # fmt: skip


class FakeLoop:
    """A test thread in the loop's seat: pops requests and answers them (echoing them); an
    engage is granted or refused by an :class:`Authority`, as the loop's controller does."""

    def __init__(self, bridge: Bridge, answer: Callable[[Request], dict[str, Any]] | None = None):
        self.bridge = bridge
        self.authority = Authority()
        self.answer = answer or self.echo
        self.requests: list[Request] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def echo(self, r: Request) -> dict[str, Any]:
        if r.kind != "engage":
            return {"ok": True, "kind": r.kind, "payload": r.payload}
        auth, client = self.authority, r.payload.get("client")
        denied = auth.engage_denied(client, r.payload.get("token"), remote=True)
        if denied is not None:
            return {"ok": False, "error": denied.reason, "denied": True}
        if not (auth.held and auth.holder == client):
            auth.issue(client)
        grant = {"client": client, "token": auth.token, "session": auth.session}
        return {"ok": True, "kind": r.kind, "payload": r.payload, **grant}

    def _run(self) -> None:
        while not self._stop.wait(0.0005):
            request = self.bridge.inbox.pop_request()
            if request is not None:
                self.requests.append(request)
                request.reply(self.answer(request))

    def __enter__(self) -> FakeLoop:
        if not self._thread.is_alive():
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


@pytest.fixture
def endpoint() -> str:
    return free_endpoint()


@pytest.fixture
def bridge(endpoint: str) -> Iterator[Bridge]:
    with Bridge(CONFIG, listen=endpoint, sim_faults=True, reply_timeout=0.5) as b:
        yield b


@pytest.fixture
def client(bridge: Bridge, endpoint: str) -> Iterator[Client]:
    with Client(endpoint) as c:
        yield c


@pytest.fixture
def raw(bridge: Bridge, endpoint: str) -> Iterator[zenoh.Session]:
    """A plain Zenoh session, to send what the Client never would."""
    conf = {
        "mode": "peer",
        "connect": {"endpoints": [endpoint], "exit_on_failure": True},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
    try:
        yield session
    finally:
        session.close()  # type: ignore[no-untyped-call]


def subscribed_events(bridge: Bridge, client: Client) -> list[dict[str, Any]]:
    """Subscribe to events and wait until the bridge's events reach the subscriber."""
    events: list[dict[str, Any]] = []
    client.subscribe_events(events.append)

    def probe_arrived() -> bool:
        bridge.offer_event(Event(bridge.now(), "warning", "probe"))
        return any(e["reason"] == "probe" for e in events)

    wait_for(probe_arrived, what="the events subscription")
    bridge.offer_event(Event(bridge.now(), "warning", "last probe"))  # events keep their order
    wait_for(lambda: events[-1]["reason"] == "last probe", what="the last probe")
    events.clear()
    return events


def get(session: zenoh.Session, key: str, payload: bytes | None) -> dict[str, Any]:
    replies = list(session.get(key, payload=payload, timeout=3.0))
    assert len(replies) == 1 and replies[0].ok is not None
    answer: dict[str, Any] = json.loads(replies[0].ok.payload.to_bytes())
    return answer


# -- pose commands --------------------------------------------------------------------------


def engaged(bridge: Bridge, client: Client, name: str = "alice") -> FakeLoop:
    """Engage ``client`` as ``name`` through a FakeLoop (left running: leave it with ``with``)."""
    loop = FakeLoop(bridge).__enter__()
    try:
        client.engage(name)
    except BaseException:
        loop.__exit__()
        raise
    return loop


def with_token(payload: bytes, token: str) -> bytes:
    """``payload`` with ``"token"`` added, if it is a JSON object (text starting with ``{``)."""
    if not payload.startswith(b"{"):
        return payload
    return b'{"token": "' + token.encode() + b'", ' + payload[1:]


def test_accepted_pose_reaches_the_inbox(bridge: Bridge, client: Client) -> None:
    assert bridge.inbox.latest_pose() is None
    with pytest.raises(ClientError, match="not engaged"):
        client.send_pose([0.0] * 6)
    engaged(bridge, client).__exit__()
    pose = [0.1, -0.05, 0.2, math.radians(5), math.radians(-3), math.radians(10)]
    velocity = [0.01, 0.0, -0.02, 0.0, 0.001, 0.0]
    before = time.monotonic()
    seq = client.send_pose(pose, velocity)
    wait_for(lambda: bridge.inbox.latest_pose() is not None, what="the pose command")
    command = bridge.inbox.latest_pose()
    assert command is not None
    assert command.pose.tolist() == pose  # JSON floats round-trip exactly
    assert command.velocity is not None and command.velocity.tolist() == velocity
    assert command.seq == seq and command.session == 1
    assert command.stamp is not None and abs(command.stamp - time.time()) < 1.0
    assert before <= command.received <= time.monotonic()
    assert bridge.counters["accepted"] == 1 and bridge.counters["rejected"] == 0
    # the time the pose is for, given: it travels as the stamp; a non-finite one never leaves
    stamp = time.time() - 0.004
    seq = client.send_pose(pose, stamp=stamp)
    wait_for(lambda: bridge.inbox.latest_pose().seq == seq, what="the stamped pose")  # type: ignore[union-attr]
    assert bridge.inbox.latest_pose().stamp == stamp  # type: ignore[union-attr]
    with pytest.raises(ValueError, match="stamp must be a finite time"):
        client.send_pose(pose, stamp=math.nan)
    assert bridge.counters["accepted"] == 2 and bridge.counters["rejected"] == 0


HOSTILE = [
    (b'{"pose": [0, 0, 0, 0, 0]}', "pose: expected 6 numbers, got 5"),
    (
        b'{"pose": [0, 0, 0, 0.9, 0, 0]}',
        "pose[3] (roll): 0.9 rad is outside the envelope ±0.785 rad",
    ),
    (b'{"pose": [0,0,0,0,0,0], "velocity": [NaN,0,0,0,0,0]}', "velocity[0] (x): not finite"),
    (b'{"posee": [0, 0, 0, 0, 0, 0]}', "unknown field 'posee'"),
    (b"\x00\xff not json", "payload is not JSON"),
    (b'{"pose": [0, 0, false, 0, 0, 0]}', "pose[2] (z): expected a number, got a boolean"),
    (b'{"pose": [2, 0, 0, 0, 0, 0]}', "pose[0] (x): 2 m is outside the envelope ±1 m"),
    (b"[" * 5000, "payload is 5000 bytes"),
]


def test_hostile_payloads_are_rejected_with_an_event_and_never_reach_the_inbox(
    bridge: Bridge, client: Client, raw: zenoh.Session
) -> None:
    engaged(bridge, client).__exit__()
    assert client.token is not None
    events = subscribed_events(bridge, client)
    for payload, _ in HOSTILE:  # with the holder's token: only the parser stands in the way
        raw.put("motiond/cmd/pose/alice", with_token(payload, client.token))
    wait_for(lambda: len(events) == len(HOSTILE), what="one reject event per payload")
    assert bridge.inbox.latest_pose() is None
    assert bridge.counters["rejected"] == len(HOSTILE) and bridge.counters["accepted"] == 0
    assert bridge.counters["denied_commands"] == 0  # malformed, not unauthorised
    for event, (_, expected) in zip(events, HOSTILE, strict=True):  # one publisher: in order
        assert event["kind"] == "reject" and event["source"] == "motiond/cmd/pose/alice"
        assert expected in event["reason"], event["reason"]
    raw.put("motiond/cmd/pose/alice", with_token(b'{"pose": [0, 0, 0.1, 0, 0, 0]}', client.token))
    wait_for(lambda: bridge.inbox.latest_pose() is not None, what="the valid command")
    command = bridge.inbox.latest_pose()
    assert command is not None and command.pose.tolist() == [0, 0, 0.1, 0, 0, 0]


def test_a_reject_flood_is_counted_but_its_events_are_rate_limited(
    bridge: Bridge, client: Client, raw: zenoh.Session
) -> None:
    events = subscribed_events(bridge, client)
    for _ in range(60):
        raw.put("motiond/cmd/pose", b'{"pose": []}')
    wait_for(lambda: bridge.counters["rejected"] == 60, what="60 rejections")
    bridge.offer_event(Event(bridge.now(), "warning", "last"))  # events are published in order
    wait_for(lambda: any(e["reason"] == "last" for e in events), what="the marker event")
    rejects = [e for e in events if e["kind"] == "reject"]
    assert len(rejects) + bridge.counters["suppressed_events"] == 60
    assert 1 <= len(rejects) <= 2 * 20  # 20 per second, and the flood may straddle a second


def test_seq_orders_the_stream(bridge: Bridge, client: Client, raw: zenoh.Session) -> None:
    engaged(bridge, client).__exit__()
    events = subscribed_events(bridge, client)
    for seq in (10, 5, 10, 11):
        message = {"pose": [0.0] * 6, "seq": seq, "token": client.token}
        raw.put("motiond/cmd/pose/alice", json.dumps(message).encode())
    wait_for(lambda: bridge.counters["accepted"] == 2 and len(events) == 2, what="4 commands")
    command = bridge.inbox.latest_pose()
    assert command is not None and command.seq == 11
    assert "seq 5 is not newer than 10" in events[0]["reason"]
    assert "seq 10 is not newer than 10" in events[1]["reason"]


def test_bare_command_key_rejects_everything_naming_the_new_key(
    bridge: Bridge, client: Client, raw: zenoh.Session
) -> None:
    engaged(bridge, client).__exit__()
    assert client.token is not None
    events = subscribed_events(bridge, client)
    raw.put("motiond/cmd/pose", with_token(b'{"pose": [0, 0, 0.1, 0, 0, 0]}', client.token))
    wait_for(lambda: len(events) == 1, what="the reject event")
    assert "commands go to motiond/cmd/pose/<NAME>" in events[0]["reason"]
    assert events[0]["denied"] is True and bridge.inbox.latest_pose() is None


def test_an_outsider_cannot_command_nor_disturb_the_holders_sequence(
    bridge: Bridge, client: Client, raw: zenoh.Session
) -> None:
    engaged(bridge, client).__exit__()
    assert client.token is not None
    events = subscribed_events(bridge, client)
    client.send_pose([0.0] * 6)
    wait_for(lambda: bridge.counters["accepted"] == 1, what="the holder's command")
    outsider = [
        ("motiond/cmd/pose/mallory", {"pose": [0.3] + [0.0] * 5, "seq": 2**63 - 1}),
        ("motiond/cmd/pose/alice", {"pose": [0.3] + [0.0] * 5, "seq": 2**63 - 1}),
        ("motiond/cmd/pose/alice", {"pose": [0.3] + [0.0] * 5, "token": "guessed"}),
        ("motiond/cmd/pose/*", {"pose": [0.3] + [0.0] * 5, "token": client.token}),
    ]
    for key, message in outsider:
        raw.put(key, json.dumps(message).encode())
    wait_for(lambda: len(events) == len(outsider), what="one reject event each")
    assert all(e["denied"] is True for e in events)
    assert "client 'mallory' does not hold the platform" in events[0]["reason"]
    assert "token missing" in events[1]["reason"]
    assert "token does not match" in events[2]["reason"]
    assert "is not a client name" in events[3]["reason"]
    command = bridge.inbox.latest_pose()
    assert command is not None and command.pose[0] == 0.0  # still the holder's
    seq = client.send_pose([0.01] + [0.0] * 5)  # its next seq is accepted
    wait_for(lambda: bridge.counters["accepted"] == 2, what="the holder's next command")
    command = bridge.inbox.latest_pose()
    assert command is not None and command.seq == seq
    assert bridge.counters["denied_commands"] == 4
    assert bridge.statistics()["denied_by"] == {"mallory": 1, "alice": 2, "*": 1}


def test_the_loops_word_grants_and_ends_sessions_in_the_bridge(
    bridge: Bridge, client: Client, raw: zenoh.Session
) -> None:
    with pytest.raises(ClientError, match="needs a client name"):
        client.engage()
    events = subscribed_events(bridge, client)
    message = {"pose": [0.1, 0.0, 0.0, 0.0, 0.0, 0.0], "token": "t" * 22}
    bridge.offer_authority(3, "demo", "t" * 22)  # e.g. granted by the loop, not via a reply
    raw.put("motiond/cmd/pose/demo", json.dumps(message).encode())
    wait_for(lambda: bridge.counters["accepted"] == 1, what="the granted session's command")
    command = bridge.inbox.latest_pose()
    assert command is not None and command.session == 3
    bridge.offer_authority(2, "old", "o" * 22)  # an older session's word changes nothing
    bridge.offer_authority(3, None, None)  # session 3 ended
    raw.put("motiond/cmd/pose/demo", json.dumps(message).encode())
    wait_for(lambda: len(events) == 1, what="the rejection")
    assert "nobody holds the platform" in events[0]["reason"]
    assert bridge.statistics()["authority"] == {"holder": None, "held": False, "session": 3}


def test_a_second_engage_under_another_or_the_same_name_is_refused(
    bridge: Bridge, endpoint: str, client: Client
) -> None:
    with engaged(bridge, client) as loop, Client(endpoint) as other:
        with pytest.raises(ClientError, match="held by client 'alice'"):
            other.engage("bob")
        with pytest.raises(ClientError, match="engage again with that session's token"):
            other.engage("alice")  # the same name, without the token
        assert other.token is None and bridge.authority.holder == "alice"
        assert client.engage()["session"] == 1  # the holder resumes its own session
        assert len(loop.requests) == 4
    assert bridge.counters["denied_requests"] == 2
    assert bridge.statistics()["denied_by"] == {"bob": 1, "alice": 1}


@pytest.mark.parametrize("selector", ["motiond/**", "**", "motiond/srv/*", "motiond/sim/*"])
def test_a_wildcard_query_executes_nothing(
    bridge: Bridge, raw: zenoh.Session, selector: str
) -> None:
    with FakeLoop(bridge) as loop:
        replies = list(raw.get(selector, payload=b'{"client": "x"}', timeout=3.0))
    answers = [json.loads(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
    assert answers and all(a["ok"] is False and "executed nothing" in a["error"] for a in answers)
    services = sorted(a["service"] for a in answers)
    srv = len(LOOP_SERVICES) + 2  # and status, config (answered by the bridge)
    sim = len(SIM_SERVICES)
    expected = {
        "motiond/**": srv + sim, "**": srv + sim, "motiond/srv/*": srv, "motiond/sim/*": sim,
    }[selector]  # fmt: skip
    assert len(services) == expected and len(set(services)) == expected
    assert loop.requests == [] and bridge.inbox.pop_request() is None
    assert bridge.counters["wildcard_queries"] == expected and bridge.counters["requests"] == 0


# -- services -------------------------------------------------------------------------------


def test_request_round_trip_through_the_loop(bridge: Bridge, client: Client) -> None:
    with FakeLoop(bridge) as loop:
        reply = client.engage("seat-1")
        assert reply["payload"] == {"client": "seat-1"} and reply["session"] == 1
        assert client.token == reply["token"] and len(client.token) >= 22
        assert bridge.inbox.client_alive("seat-1")  # the token came before the request
        assert bridge.statistics()["authority"] == {"holder": "seat-1", "held": True, "session": 1}
        assert client.park()["payload"] == {"token": client.token}
        assert client.stop()["kind"] == "stop"
        assert client.reset()["kind"] == "reset"
        fault = client.inject_fault("leak", actuator=3, rate=1e-5)
        assert fault["payload"] == {"fault": "leak", "actuator": 3, "rate": 1e-5}
        assert client.clear_faults()["kind"] == "sim_clear"
    kinds = [r.kind for r in loop.requests]
    assert kinds == ["engage", "park", "stop", "reset", "sim_fault", "sim_clear"]


def test_the_loop_can_refuse(bridge: Bridge, client: Client) -> None:
    refuse = FakeLoop(bridge, lambda r: {"ok": False, "error": "latched trip: chicken_switch"})
    with refuse, pytest.raises(ClientError, match="latched trip: chicken_switch"):
        client.reset()
    malformed = FakeLoop(bridge, lambda r: {"answer": 42})  # not {"ok": ...}: not passed on
    with malformed, pytest.raises(ClientError, match="malformed"):
        client.park()


def test_a_request_nobody_answers_times_out_and_is_dropped(bridge: Bridge, client: Client) -> None:
    start = time.monotonic()
    with pytest.raises(ClientError, match="daemon did not answer"):
        client.park()
    assert time.monotonic() - start >= bridge.reply_timeout
    assert bridge.inbox.pop_request() is None  # expired: a late loop never executes it


def test_bad_service_payloads_are_rejected(
    bridge: Bridge, client: Client, raw: zenoh.Session
) -> None:
    events = subscribed_events(bridge, client)
    answer = get(raw, "motiond/srv/stop", b'{"now": true}')
    assert answer == {"ok": False, "error": "stop takes no parameters, got field 'now'"}
    answer = get(raw, "motiond/srv/engage", b'{"client": "a/b"}')
    assert answer["ok"] is False and "not a valid name" in answer["error"]
    wait_for(lambda: len(events) == 2, what="two reject events")
    assert [e["source"] for e in events] == ["motiond/srv/stop", "motiond/srv/engage"]
    assert bridge.inbox.pop_request() is None


def test_engage_with_a_name_needs_that_clients_token(bridge: Bridge, client: Client) -> None:
    loop = FakeLoop(bridge)
    with loop, pytest.raises(ClientError, match="no liveliness token motiond/clients/ghost"):
        client.call("srv/engage", {"client": "ghost"})
    assert loop.requests == []


def test_status_and_config_are_answered_without_the_loop(bridge: Bridge, client: Client) -> None:
    with pytest.raises(ClientError, match="no state yet"):
        client.status()
    state = snapshot(seq=7, mode="engaged")
    bridge.offer_state(state)
    status = client.status()
    assert status["ok"] is True and set(status) >= STATE_FIELDS
    assert (status["seq"], status["mode"], status["isolation"]) == (7, "engaged", True)
    assert status["pose"] == state.pose.tolist()
    assert status["bridge"]["clients"] == []
    config = client.config()["config"]
    assert config["zenoh"]["prefix"] == "motiond"
    assert config["envelope"]["rotation"] == pytest.approx(math.radians(45.0))
    assert config["power_unit"]["supply_pressure"] == pytest.approx(2000 * 6894.757, rel=1e-6)


# -- liveliness -----------------------------------------------------------------------------

CHILD = """
import sys
from motiond.edge.client import Client
with Client(sys.argv[1], name="kid") as client:
    client.engage()
    print("engaged", flush=True)
    sys.stdin.read()
"""


def test_a_killed_client_loses_its_token_within_a_second(bridge: Bridge, endpoint: str) -> None:
    with FakeLoop(bridge) as loop:
        child = subprocess.Popen(
            [sys.executable, "-c", CHILD, endpoint],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        try:
            assert child.stdout is not None
            line = child.stdout.readline()
            assert line == b"engaged\n", child.stderr.read() if child.stderr else line
            assert bridge.inbox.client_alive("kid")
            assert [(r.kind, r.payload) for r in loop.requests] == [("engage", {"client": "kid"})]
            assert bridge.authority.holder == "kid"
            os.kill(child.pid, signal.SIGKILL)
            lost = wait_for(lambda: not bridge.inbox.client_alive("kid"), 1.0, "the token to go")
        finally:
            child.kill()
            child.wait()
    assert lost < 1.0


def test_a_closed_client_loses_its_token(bridge: Bridge, endpoint: str) -> None:
    with FakeLoop(bridge), Client(endpoint, name="brief") as client:
        client.engage()
        assert bridge.inbox.client_alive("brief")
    wait_for(lambda: not bridge.inbox.client_alive("brief"), 1.0, "the token to go")


# -- state and events out -------------------------------------------------------------------


def test_state_is_published_at_the_configured_rate(endpoint: str) -> None:
    config = dataclasses.replace(
        CONFIG, zenoh=dataclasses.replace(CONFIG.zenoh, state_rate_hz=50.0)
    )
    received: list[tuple[float, dict[str, Any]]] = []
    stop = threading.Event()
    with Bridge(config, listen=endpoint) as bridge, Client(endpoint) as client:

        def feed() -> None:  # the loop offers a new snapshot every cycle (1 kHz here)
            seq = 0
            while not stop.wait(0.001):
                seq += 1
                bridge.offer_state(snapshot(seq))

        feeder = threading.Thread(target=feed, daemon=True)
        feeder.start()
        try:
            client.subscribe_state(lambda s: received.append((time.monotonic(), s)))
            wait_for(lambda: len(received) >= 2, what="the first states")
            del received[:]
            wait_for(lambda: len(received) >= 41, timeout=5.0, what="41 states")
        finally:
            stop.set()
            feeder.join()
    times = [t for t, _ in received[:41]]
    rate = 40 / (times[-1] - times[0])
    assert 40.0 < rate < 60.0, f"{rate:.1f} Hz"
    seqs = [s["seq"] for _, s in received]
    assert all(b > a for a, b in itertools.pairwise(seqs))  # only new states
    for _, state in received:
        assert set(state) == STATE_FIELDS
        assert len(state["pose"]) == 6 and isinstance(state["isolation"], bool)
        assert abs(state["stamp"] - time.time()) < 5.0


def test_events_are_published_with_their_values(bridge: Bridge, client: Client) -> None:
    events = subscribed_events(bridge, client)
    bridge.offer_event(
        Event(3.5, "trip", "actuator 2 limit switch", {"actuator": 2, "lengths": np.full(6, 2.5)})
    )
    wait_for(lambda: len(events) == 1, what="the trip event")
    assert events[0] == {
        "t": 3.5,
        "kind": "trip",
        "reason": "actuator 2 limit switch",
        "actuator": 2,
        "lengths": [2.5] * 6,
    }


# -- sessions, config -----------------------------------------------------------------------


def test_sessions_are_closed_on_exceptions_and_the_port_is_free_again(endpoint: str) -> None:
    with pytest.raises(RuntimeError, match="boom"), Bridge(CONFIG, listen=endpoint):
        raise RuntimeError("boom")
    with Bridge(CONFIG, listen=endpoint) as again:  # binds the same port
        with pytest.raises(BridgeError, match="cannot open Zenoh on"):
            Bridge(CONFIG, listen=endpoint)
        assert again.inbox.latest_pose() is None


def test_zenoh_config_layers() -> None:
    zcfg = ZenohConfig(
        listen="tcp/127.0.0.1:7000",
        session={"transport": {"link": {"tx": {"lease": 1000}}}, "listen": {"timeout_ms": 0}},
    )
    merged = session_config(zcfg)
    assert merged["mode"] == "peer" and merged["listen"]["endpoints"] == ["tcp/127.0.0.1:7000"]
    assert merged["listen"]["timeout_ms"] == 0  # merged, not replaced
    assert merged["transport"]["link"]["tx"]["lease"] == 1000
    assert session_config(zcfg, "tcp/127.0.0.1:7001")["listen"]["endpoints"] == [
        "tcp/127.0.0.1:7001"
    ]
    built = zenoh_config(zcfg, "tcp/127.0.0.1:7001")
    assert json.loads(built.get_json("scouting/multicast/enabled")) is False
    assert json.loads(built.get_json("scouting/gossip/enabled")) is False
    assert json.loads(built.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7001"]
    with pytest.raises(BridgeError, match="unknown field `trnasport`"):
        zenoh_config(ZenohConfig(session={"trnasport": {}}))


def test_a_client_with_nobody_to_talk_to_says_so(endpoint: str) -> None:
    with pytest.raises(ClientError, match="cannot connect to"):
        Client(endpoint)
    with Bridge(CONFIG, listen=endpoint), pytest.raises(ClientError, match="no motiond"):
        Client(endpoint, prefix="elsewhere")


# -- the command line -----------------------------------------------------------------------


def run_cli(monkeypatch: pytest.MonkeyPatch, *argv: str) -> int:
    monkeypatch.setattr(cli, "COMMAND_MODULES", ("motiond.commands.client_cmd",))
    return cli.main(["client", *argv])


def test_cli(
    bridge: Bridge,
    endpoint: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    with FakeLoop(bridge) as loop:
        argv = ["engage", "--name", "cli", "--duration", "0", "--connect", endpoint, "--json"]
        assert run_cli(monkeypatch, *argv) == 0
        assert json.loads(capsys.readouterr().out)["kind"] == "engage"
        argv = ["fault", "leak", "actuator=3", "where=rod", "--connect", endpoint]
        assert run_cli(monkeypatch, *argv) == 0
        assert capsys.readouterr().out == "fault leak: injected\n"
        loop.authority.release()  # as the loop does when the client that engaged is gone
        argv = ["pose", "0", "0", "0.1", "0", "0", "10", "--rate", "50", "--duration", "0.2"]
        assert run_cli(monkeypatch, *argv, "--name", "cli", "--connect", endpoint) == 0
        assert capsys.readouterr().out.endswith(" pose commands\n")
    assert loop.requests[1].payload == {"fault": "leak", "actuator": 3, "where": "rod"}
    command = bridge.inbox.latest_pose()
    assert command is not None
    assert np.allclose(command.pose, [0, 0, 0.1, 0, 0, math.radians(10)], rtol=0, atol=1e-12)
    assert 5 <= bridge.counters["accepted"] <= 12  # 0.2 s at 50 Hz
    bridge.offer_state(snapshot(seq=3, mode="holding"))
    assert run_cli(monkeypatch, "status", "--connect", endpoint, "--json") == 0
    assert json.loads(capsys.readouterr().out)["mode"] == "holding"
    assert run_cli(monkeypatch, "park", "--connect", free_endpoint()) == 2
    err = capsys.readouterr().err
    assert err.startswith("motiond client: error: cannot connect") and err.count("\n") == 1
