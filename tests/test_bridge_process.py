"""The bridge in its own process: the seqlock hand-off and the forwarding, with real sessions."""

from __future__ import annotations

import math
import multiprocessing as mp
import socket
import threading
import time
from collections.abc import Callable

import numpy as np
import pytest
from numpy.typing import NDArray

from motiond.config import load_config
from motiond.edge.client import Client
from motiond.edge.process import BridgeProcess
from motiond.edge.protocol import (
    LOAD_SIZE,
    Event,
    LoadSnapshot,
    StateSnapshot,
    load_to_dict,
    pack_load,
    unpack_load,
)
from safety.shm import Seqlock

pytestmark = pytest.mark.timeout(60)


def _writer(name: str, size: int, count: int) -> None:
    slot = Seqlock(size, name)
    v = np.zeros(size)
    for k in range(1, count + 1):
        v[:] = k  # every element of one write is the same number
        slot.write(v)
    slot.close()


def test_seqlock_never_returns_a_torn_read() -> None:
    size = 64
    slot = Seqlock(size)
    ctx = mp.get_context("spawn")
    proc = ctx.Process(target=_writer, args=(slot.name, size, 200_000))
    proc.start()
    out = np.zeros(size)
    accepted = torn = 0
    last = 0.0
    try:
        while proc.is_alive() or accepted == 0:
            seq = slot.read(out)
            if seq < 0:
                torn += 1
                continue
            accepted += 1
            assert np.all(out == out[0]), "a read mixed two writes"
            assert out[0] >= last  # never older than what was seen before
            last = out[0]
    finally:
        proc.join(timeout=30)
        slot.close()
    assert accepted > 100
    assert last == 200_000


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _snapshot(seq: int) -> StateSnapshot:
    z = np.zeros(6)
    return StateSnapshot(
        t=1.0, stamp=time.time(), seq=seq, mode="engaged", pose=np.full(6, 0.01), setpoint=z,
        twist=z, lengths=np.full(6, 2.6), length_setpoints=z, pressure_diff=z, spool_command=z,
        spool_feedback=z, supply_pressure=1.3e7, fluid_temperature_c=40.0, isolation=True,
        trips=["chicken_switch"], fk_iterations=1, fk_residual=1e-12, condition=7.3,
        loop={"rate_hz": 1000.0, "period_error_p99_s": 1e-4, "compute_p50_s": 5e-5, "overruns": 0},
        identification=LoadSnapshot(status="applied", mass=350.0, mass_std=0.5),
    )  # fmt: skip


def wait_until(predicate: Callable[[], bool], what: str, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)


def test_commands_requests_state_and_liveliness_cross_the_process() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = load_config(None)
    with BridgeProcess(config, listen=endpoint) as bridge, Client(endpoint) as client:
        states: list[dict[str, object]] = []
        client.subscribe_state(states.append)
        stop = threading.Event()

        def loop() -> None:  # this thread plays the loop: it grants session 1 at engage
            while not stop.is_set():
                request = bridge.inbox.pop_request()
                if request is not None:
                    grant = {"client": "tester", "token": "tok-" + "x" * 20, "session": 1}
                    request.reply({"ok": True, "mode": "engaged", "kind": request.kind, **grant})
                bridge.offer_state(_snapshot(1))
                time.sleep(0.001)

        player = threading.Thread(target=loop, daemon=True)
        player.start()
        try:
            assert client.engage("tester")["mode"] == "engaged"
            assert bridge.inbox.client_alive("tester")
            # a pose command reaches the loop's side, tagged with its session
            client.send_pose([0.1, 0, 0, 0, 0, 0.2], [0.5, 0, 0, 0, 0, 0])
            wait_until(lambda: bridge.inbox.latest_pose() is not None, "the pose command")
            cmd = bridge.inbox.latest_pose()
            assert cmd is not None and cmd.session == 1
            assert cmd.pose[0] == pytest.approx(0.1) and cmd.pose[5] == pytest.approx(0.2)
            assert cmd.velocity is not None and cmd.velocity[0] == pytest.approx(0.5)
            assert bridge.inbox.latest_pose() is cmd  # the same object until a new one arrives
            # the loop ends the session: the child drops the client's next commands
            bridge.offer_authority(1, None, None)
            events: list[dict[str, object]] = []
            client.subscribe_events(events.append)

            def rejected() -> bool:
                client.send_pose([0.2, 0, 0, 0, 0, 0])
                time.sleep(0.02)
                return any("nobody holds" in str(e.get("reason")) for e in events)

            wait_until(rejected, "a rejection once the session ended")
            # (a command sent while the word was in flight may have passed the child: the
            # loop drops those by their session; from the first rejection on, none passes)
            ended = bridge.inbox.latest_pose()
            count = len(events)
            client.send_pose([0.3, 0, 0, 0, 0, 0])
            wait_until(lambda: len(events) > count, "the next rejection")
            assert bridge.inbox.latest_pose() is ended
            wait_until(lambda: bool(states), "a state")
            assert states[-1]["mode"] == "engaged"
            assert states[-1]["trips"] == ["chicken_switch"]
            load = states[-1]["identification"]
            assert isinstance(load, dict)
            assert (load["status"], load["mass"], load["mass_std"]) == ("applied", 350.0, 0.5)
            status = client.status()
            assert status["isolation"] is True
            assert status["bridge"]["authority"] == {"holder": None, "held": False, "session": 1}
            bridge.offer_event(
                Event(
                    t=2.0,
                    kind="warning",
                    reason="pilot filter clogged",
                    values={"name": "pilot_filter"},
                )
            )
            wait_until(lambda: any(e.get("kind") == "warning" for e in events), "the event")
            warning = next(e for e in events if e.get("kind") == "warning")
            assert warning["reason"] == "pilot filter clogged"
            assert warning["name"] == "pilot_filter"
        finally:
            stop.set()
            player.join(timeout=2)


def test_vehicle_commands_are_accepted_once_the_process_has_started() -> None:
    """Right after the bridge process reports started, a client engages (a thread plays the
    loop and grants the session) and sends one vehicle sample: it reaches the loop's side as
    a pose command of that session, not a "cueing is still starting" rejection."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with BridgeProcess(load_config(None), listen=endpoint) as bridge, Client(endpoint) as client:
        events: list[dict[str, object]] = []
        client.subscribe_events(events.append)
        stop = threading.Event()

        def loop() -> None:
            while not stop.is_set():
                request = bridge.inbox.pop_request()
                if request is not None:
                    grant = {"client": "tester", "token": "tok-" + "v" * 20, "session": 1}
                    request.reply({"ok": True, "mode": "engaged", **grant})
                time.sleep(0.001)

        player = threading.Thread(target=loop, daemon=True)
        player.start()
        try:
            client.engage("tester")
            client.send_vehicle([1.0, 0.0, 9.81], [0.0, 0.0, 0.0])
            wait_until(
                lambda: bridge.inbox.latest_pose() is not None or bool(events), "the pose command"
            )
            assert not events, events
            cmd = bridge.inbox.latest_pose()
            assert cmd is not None and cmd.session == 1 and cmd.velocity is not None
        finally:
            stop.set()
            player.join(timeout=2)


def test_a_port_in_use_is_a_clear_error() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with (
        BridgeProcess(load_config(None), listen=endpoint),
        pytest.raises(Exception, match=r"(?i)address|bind|listen|in use"),
    ):
        BridgeProcess(load_config(None), listen=endpoint)


def test_the_state_slot_carries_the_identification() -> None:
    """The identification part of a snapshot through the state slot's floats and back:
    status, the reason's words, values, uncertainties, the maneuver flag and the friction's
    status with the legs' excitation unchanged."""
    values = np.zeros(LOAD_SIZE)
    load = LoadSnapshot(
        status="rejected", reason_code=3, reason_value=412.0, mass=260.0, mass_std=2.0,
        com=np.array([0.05, -0.01, 0.2]), com_std=np.array([0.001, 0.002, 0.01]),
        inertia=np.array([30.0, 31.0, 40.0]), inertia_std=np.full(3, 0.2), friction=120.0,
        friction_std=90.0, residual=412.0, applied_mass=250.0, applied_com=np.zeros(3),
        applied_inertia=np.array([29.0, 30.0, 39.0]), maneuver=True, friction_status="held",
        leg_speed=np.array([0.05, 0.04, 0.03, 0.0077, 0.03, 0.04]),
        leg_stroke=np.array([0.01, 0.01, 0.01, 0.0004, 0.01, 0.01]),
    )  # fmt: skip
    pack_load(load, values)
    back = unpack_load(values)
    assert back.status_text == load.status_text
    assert back.status_text.startswith("rejected: residual too large: 412 N RMS")
    assert (
        back.friction_text
        == load.friction_text
        == (
            "held: friction ±90 N > ±60 N; legs 4 below 20 mm/s or 2 mm RMS over 1 s "
            "(leg 4: 7.7 mm/s, 0.4 mm)"
        )
    )
    assert load_to_dict(back) == load_to_dict(load)
    nominal = unpack_load(_packed(LoadSnapshot()))
    assert nominal.status_text == "nominal" and math.isnan(nominal.mass) and not nominal.maneuver


def _packed(load: LoadSnapshot) -> NDArray[np.float64]:
    values = np.zeros(LOAD_SIZE)
    pack_load(load, values)
    return values
