"""The HIL bench's signal tests, each on a bench of its own: ``motiond run`` (``can`` driver)
and ``motiond sim daq`` in two processes on a udp_multicast bus, as tests/test_hil.py. In a
module of their own so that test_hil.py's module bench (a second daemon and DAQ at 1 kHz on
the same two cores) is closed before they start."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import Any

import pytest
from _processes import Bench, engage, reset_until_ok
from test_daemon import Streamer, mode_of, wait_for

from motiond.edge.client import Client

pytestmark = pytest.mark.timeout(180)


def test_sigterm_parks_then_exits_zero(tmp_path: Path) -> None:
    """Engaged over the bus, SIGTERM parks the platform and the daemon exits 0."""
    b = Bench(tmp_path)
    try:
        with Client(b.endpoint) as c:
            engage(c)
            with Streamer(c, [0.0] * 6):
                b.daemon.send_signal(signal.SIGTERM)
                code = b.daemon.wait(timeout=60)
    finally:
        b.close()
    assert code == 0
    modes = [e.get("to") for e in b.events() if e.get("event") == "mode"]
    trips = [e.get("reason") for e in b.events() if e.get("event") == "trip"]
    assert modes[-2:] == ["parking", "safe"], trips


def test_sigkill_of_the_daq_trips_within_three_missed_frames(tmp_path: Path) -> None:
    """With the strict 3-sample frame timeout and staleness, SIGKILL of the DAQ process trips
    the daemon on the third missed sample (the rules' own count), isolation off. A trip from a
    VM stall before the kill, or a first trip after it that is not the missing frames (a late
    or lost frame as the DAQ died), is reset and the kill taken again on a fresh DAQ (at most
    12 attempts, 0.1 s healthy before each kill: the VM's stalls trip the 3-sample rules
    often)."""
    b = Bench(
        tmp_path,
        {"limits": {"transducer_stale_cycles": 3}, "driver_options": {"missed_frames": 3}},
    )
    try:
        with Client(b.endpoint) as c:
            events: list[dict[str, Any]] = []
            c.subscribe_events(events.append)

            def from_the_kill(trip: dict[str, Any]) -> bool:
                if trip["name"] == "transducer_stale":
                    return True
                return trip["name"] == "bad_frame" and any(
                    "no good frame" in f for f in trip["faults"]
                )

            trips: list[dict[str, Any]] = []
            for _attempt in range(12):
                if b.daq.poll() is not None:
                    b.start_daq()
                if mode_of(c) == "fault":
                    reset_until_ok(c, 10.0)
                events.clear()
                time.sleep(0.1)
                if mode_of(c) == "fault" or any(e.get("kind") == "trip" for e in events):
                    continue  # a stall tripped it (its event may have come before the clear)
                os.kill(b.daq.pid, signal.SIGKILL)
                b.daq.wait(timeout=10)
                wait_for(lambda: any(e.get("kind") == "trip" for e in events), 5.0, "a trip")
                trips = [e for e in events if e.get("kind") == "trip"]
                if from_the_kill(trips[0]):
                    break
            assert trips, "the daemon never stayed healthy long enough to kill the DAQ"
            first = trips[0]
            assert first["name"] in ("transducer_stale", "bad_frame"), first
            if first["name"] == "transducer_stale":
                assert max(first["cycles"]) == 3, trips
            else:
                assert any("no good frame" in f for f in first["faults"]), first
            wait_for(lambda: mode_of(c) == "fault", 2.0, "fault in the state (100 Hz)")
            assert c.status()["isolation"] is False
    finally:
        b.close()
