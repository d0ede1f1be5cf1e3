"""The hardware-in-the-loop bench: ``motiond run`` with the ``can`` driver and ``motiond sim
daq`` in two processes on a udp_multicast bus (interface-local group, hop limit 0, a free
port per bench), with Zenoh test clients (free loopback ports, every session closed, every
child killed in a finally).

The timing is tests/configs/hil.yaml's, widened beyond the CI profile (500 / 1000 / 500 ms,
100 missed samples) because the loaded VM stalls. The daemon starts its watchdog process,
which sends the isolation enable on its own bus handle. The signal tests, each on a bench of
its own, are in tests/test_hil_signals.py.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest
import zenoh
from _processes import DBC, Bench, engage, recover, reset_until_ok
from test_daemon import Streamer, mode_of, wait_for

from drivers.can_codec import DAQ_SAMPLE, SPOOL_COMMAND, crc_ok, load_dbc
from motiond.edge.client import Client, client_config

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Bench]:
    b = Bench(tmp_path_factory.mktemp("hil"))
    try:
        yield b
    finally:
        b.close()


def test_engage_reach_a_pose_and_park_over_the_bus(bench: Bench) -> None:
    """Through the CAN bus: engage, stream a pose until the platform is there, park, safe."""
    with Client(bench.endpoint) as c:
        assert mode_of(c) in ("safe", "fault")
        if mode_of(c) == "fault":
            reset_until_ok(c)
        engage(c)
        target = [0.04, -0.02, 0.03, 0.0, math.radians(1.5), 0.0]
        with Streamer(c, target):

            def reached() -> bool:
                pose = c.status()["pose"]
                return all(abs(p - q) < 0.002 for p, q in zip(pose, target, strict=True))

            wait_for(reached, 15.0, "the commanded pose")
            assert c.status()["isolation"] is True
        c.park()
        wait_for(lambda: mode_of(c) == "safe", 40.0, "parked and safe")
        assert c.status()["pose"][2] == pytest.approx(-0.5, abs=0.005)
        assert c.status()["trips"] == []


def test_stale_stream_holds_then_parks(bench: Bench) -> None:
    """Engaged over the bus, a stream that stops: holding, then parking, then safe, no trip."""
    with Client(bench.endpoint) as c:
        engage(c)
        c.send_pose([0.0] * 6)
        wait_for(lambda: mode_of(c) == "holding", 3.0, "holding")
        wait_for(lambda: mode_of(c) == "parking", 5.0, "parking")
        wait_for(lambda: mode_of(c) == "safe", 40.0, "safe")
        assert c.status()["trips"] == []


#: bus fault, its parameters, the trip it must cause (the reaction: isolation off, fault)
BUS_FAULTS = [
    ("corrupt", {"count": 3}, "bad_frame"),
    ("duplicate", {"count": 3}, "bad_frame"),
    ("freeze_counter", {"duration": 0.3}, "bad_frame"),
    ("drop", {"count": 2}, "bad_frame"),
    ("delay", {"delay": 0.7, "duration": 1.2}, "bad_frame"),  # beyond the bench's 500 ms timeout
    ("silent", {"duration": 0.8}, "bad_frame"),  # beyond the 500 ms timeout
    ("babble", {"rate": 60, "duration": 0.3}, "bad_frame"),
    ("bus_off", {"duration": 0.3}, "bus_off"),
]
#: detection deadline (s) on this VM: the bench's 500 ms frame timeout plus the stalls' margin
DETECTION_DEADLINE = 1.0


def test_each_bus_fault_is_detected_and_isolates(bench: Bench) -> None:
    """Each bus fault injected at the DAQ trips the daemon with its trip (fault latched,
    isolation off) within the deadline; once cleared, reset brings it back to safe. Detection
    times are printed (docs/can.md has the table from benchmarks/can_daq.py)."""
    times: dict[str, float] = {}
    with Client(bench.endpoint) as c:
        events: list[tuple[float, dict[str, Any]]] = []
        c.subscribe_events(lambda e: events.append((time.monotonic(), e)))
        for name, params, trip in BUS_FAULTS:
            if mode_of(c) == "fault":  # healthy first (a VM stall may have tripped it)
                reset_until_ok(c, 10.0)
            if name == "corrupt":  # once while engaged: the valves must drop
                engage(c)
            events.clear()
            t0 = time.monotonic()
            reply = bench.fault("fault", {"fault": name, **params})
            assert reply["ok"], reply

            def tripped(trip: str = trip) -> bool:
                return any(e.get("kind") == "trip" and e.get("name") == trip for _, e in events)

            wait_for(tripped, 5.0, f"trip {trip} after bus fault {name}")
            t_trip = next(t for t, e in events if e.get("kind") == "trip" and e.get("name") == trip)
            times[name] = t_trip - t0
            wait_for(lambda: mode_of(c) == "fault", 2.0, "fault in the state (100 Hz)")
            status = c.status()
            assert status["isolation"] is False and trip in status["trips"]
            assert bench.fault("clear")["ok"]
            recover(c)
    print("bus fault detection (s, client's clock):", json.dumps(times))
    slow = {k: v for k, v in times.items() if not v < DETECTION_DEADLINE}
    assert not slow, slow


def test_wildcard_fault_query_executes_nothing(bench: Bench) -> None:
    """A wildcard query to the DAQ's services injects nothing and clears nothing."""
    session = zenoh.open(zenoh.Config.from_json5(json.dumps(client_config(bench.daq_endpoint))))
    try:
        payload = json.dumps({"fault": "switch", "name": "chicken_switch_1"}).encode()
        replies = [r for r in session.get("motiond/sim/*", payload=payload, timeout=3.0) if r.ok]
        assert replies and all(
            "exact key" in json.loads(r.ok.payload.to_bytes())["error"] for r in replies
        )
    finally:
        session.close()
    with Client(bench.endpoint) as c:
        time.sleep(0.2)
        assert "chicken_switch" not in c.status()["trips"]


def test_a_bus_capture_decodes_against_the_dbc(bench: Bench, tmp_path: Path) -> None:
    """python-can's logger on its own handle writes a .blf of the bench bus; every frame in
    it decodes with cantools against the DBC and passes its CRC."""
    capture = tmp_path / "bench.blf"
    bus = can.Bus(**bench.options)
    try:
        with can.Logger(str(capture)) as logger:
            deadline = time.monotonic() + 0.5
            while time.monotonic() < deadline:
                msg = bus.recv(timeout=0.05)
                if msg is not None:
                    logger(msg)
    finally:
        bus.shutdown()
    db = load_dbc(DBC)
    names: dict[str, int] = {}
    for msg in can.LogReader(str(capture)):
        if msg.is_error_frame:
            continue
        m = db.get_message_by_frame_id(msg.arbitration_id)
        decoded = m.decode(msg.data)
        assert crc_ok(msg.data, msg.arbitration_id)
        names[m.name] = names.get(m.name, 0) + 1
        if m.name == DAQ_SAMPLE:
            assert 1.7 < decoded["DAQ_Length1"] < 3.2
    assert names.get(DAQ_SAMPLE, 0) > 100 and names.get(SPOOL_COMMAND, 0) > 100, names
