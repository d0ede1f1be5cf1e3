"""The daemon as a subprocess (sim driver, Zenoh peer on a free loopback port) and real clients.

Waits are polls against deadlines on what the daemon publishes, never fixed sleeps.
"""

from __future__ import annotations

import contextlib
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
from pathlib import Path
from typing import Any

import pytest
import zenoh

from motiond.edge.client import Client, client_config

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "tests" / "configs" / "daemon.yaml"

pytestmark = pytest.mark.timeout(120)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Daemon:
    """``motiond run`` in a subprocess, with its log (``config``: tests/configs/daemon.yaml)."""

    def __init__(self, tmp: Path, config: Path = CONFIG) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.log = tmp / "daemon.log"
        self._log = self.log.open("wb")
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "motiond.cli",
                "run",
                "--config",
                str(config),
                "--listen",
                self.endpoint,
            ],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            cwd=ROOT,
        )

    def events(self) -> list[dict[str, Any]]:
        out = []
        for line in self.log.read_text().splitlines():
            with contextlib.suppress(json.JSONDecodeError):
                out.append(json.loads(line))
        return out

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=60)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            self._log.close()


def wait_for(predicate: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def wait_until_up(d: Daemon, timeout: float = 30.0) -> None:
    """Poll until the daemon answers ``status`` (connecting fails until it listens)."""

    def up() -> bool:
        assert d.proc.poll() is None, d.log.read_text()
        try:
            with Client(d.endpoint, timeout=1.0) as c:
                return bool(c.status().get("ok"))
        except Exception:
            return False

    wait_for(up, timeout, "the daemon to answer status")


@pytest.fixture
def daemon(tmp_path: Path) -> Iterator[Daemon]:
    d = Daemon(tmp_path)
    try:
        wait_until_up(d)
        yield d
    finally:
        code = d.stop()
        assert code == 0, d.log.read_text()[-3000:]


def mode_of(client: Client) -> str:
    return str(client.status()["mode"])


class Streamer:
    """Streams a pose at a rate from a thread, like `motiond client pose`."""

    def __init__(self, client: Client, pose: list[float], rate: float = 100.0) -> None:
        self.client, self.pose, self.period = client, pose, 1.0 / rate
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.client.send_pose(self.pose)
            next_t += self.period
            self._stop.wait(max(next_t - time.monotonic(), 0.0))

    def __enter__(self) -> Streamer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def test_comes_up_safe_and_parks_on_request(daemon: Daemon) -> None:
    """Up ``safe`` with the valves off; engaged and streamed, the platform reaches the
    commanded pose within 2 mm / 2 mrad, and the status counts the cycles the plan shaped
    the move; on ``park`` it ends ``safe`` at the park pose. A
    stall of this shared VM that stales the stream (the daemon holds, then parks) is waited
    out and the approach taken again, at most three times; a failure names the modes and
    trips the daemon reported."""
    target = [0.05, 0.0, -0.02, 0.0, 0.0, math.radians(2.0)]
    with Client(daemon.endpoint) as c:
        status = c.status()
        assert status["mode"] == "safe"
        assert status["isolation"] is False
        for _attempt in range(3):
            wait_for(lambda: mode_of(c) in ("safe", "fault"), 60.0, "safe or fault")
            if mode_of(c) == "fault":
                c.reset()
            c.engage("pytest")
            wait_for(lambda: mode_of(c) == "engaged", 20.0, "engaged")
            with Streamer(c, target):
                deadline = time.monotonic() + 10.0
                while time.monotonic() < deadline:
                    status = c.status()
                    if status["mode"] != "engaged" or all(
                        abs(p - q) < 0.002 for p, q in zip(status["pose"], target, strict=True)
                    ):
                        break
                    time.sleep(0.02)
            if status["mode"] == "engaged":
                break
        seen = [(e.get("event"), e.get("to") or e.get("name")) for e in daemon.events()]
        assert status["mode"] == "engaged", (status, seen)
        assert all(abs(p - q) < 0.002 for p, q in zip(status["pose"], target, strict=True)), (
            status,
            seen,
        )
        # the command path's regimes are counted in the status (refreshed once a second)
        wait_for(
            lambda: c.status()["loop"]["command_shaped_cycles"] > 0, 3.0, "shaped cycles counted"
        )
        loop = c.status()["loop"]
        assert all(
            isinstance(loop[k], int) and loop[k] >= 0
            for k in ("command_tracked_cycles", "command_shaped_cycles", "command_boxed_cycles")
        ), loop
        c.park()
        wait_for(lambda: mode_of(c) == "safe", 30.0, "parked and safe")
        pose = c.status()["pose"]
        assert pose[2] == pytest.approx(-0.5, abs=0.005)


def test_hostile_commands_are_rejected_and_never_move_the_platform(daemon: Daemon) -> None:
    events: list[dict[str, Any]] = []
    with Client(daemon.endpoint) as c:
        c.subscribe_events(events.append)
        c.engage("pytest")
        wait_for(lambda: mode_of(c) == "engaged", 20.0, "engaged")
        before = c.status()["pose"]
        session = zenoh.open(zenoh.Config.from_json5(json.dumps(client_config(daemon.endpoint))))
        try:
            hostile = [
                b"not json",
                b"{}",
                b'{"pose": [0, 0, 0]}',
                b'{"pose": [0.5, 0, 0, 0, 0, "x"]}',
                b'{"pose": [NaN, 0, 0, 0, 0, 0]}',
                b'{"pose": [5, 0, 0, 0, 0, 0]}',
                b'{"pose": [0, 0, 0, 2.0, 0, 0]}',
                b'{"pose": [0.1, 0, 0, 0, 0, 0], "velocity": [9, 0, 0, 0, 0, 0]}',
                b'{"pose": [0.1, 0, 0, 0, 0, 0], "posee": 1}',
                b"\xff\xfe" * 100,
            ]
            token = (c.token or "").encode()
            for payload in hostile:  # with the session's token: only the parser stands in the way
                if payload.startswith(b"{"):
                    payload = b'{"token": "' + token + b'", ' + payload[1:].lstrip()
                    payload = payload.replace(b", }", b"}")
                session.put("motiond/cmd/pose/pytest", payload)
            wait_for(
                lambda: sum(e.get("kind") == "reject" for e in events) >= len(hostile),
                5.0,
                "rejections",
            )
        finally:
            session.close()
        reasons = [e["reason"] for e in events if e.get("kind") == "reject"]
        assert any("JSON" in r for r in reasons)
        assert any("envelope" in r for r in reasons)
        after = c.status()
        assert after["mode"] in ("engaged", "holding")  # the loop goes on; staleness may hold it
        assert all(abs(a - b) < 0.002 for a, b in zip(after["pose"], before, strict=True))
        c.park()
        wait_for(lambda: mode_of(c) == "safe", 30.0, "safe")


def test_stale_stream_holds_then_parks(daemon: Daemon) -> None:
    with Client(daemon.endpoint) as c:
        c.engage("pytest")
        wait_for(lambda: mode_of(c) == "engaged", 20.0, "engaged")
        c.send_pose([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        wait_for(lambda: mode_of(c) == "holding", 2.0, "holding after the stream stopped")
        wait_for(lambda: mode_of(c) == "parking", 5.0, "parking after 2 s of holding")
        wait_for(lambda: mode_of(c) == "safe", 30.0, "safe")
        assert c.status()["trips"] == []


CLIENT_SCRIPT = """
import sys, time
from motiond.edge.client import Client
with Client(sys.argv[1]) as c:
    c.engage("doomed")
    print("engaged", flush=True)
    while True:
        c.send_pose([0.0] * 6)
        time.sleep(0.01)
"""


def test_lost_client_makes_it_hold_then_park(daemon: Daemon) -> None:
    events: list[dict[str, Any]] = []
    with Client(daemon.endpoint) as c:
        c.subscribe_events(events.append)
        proc = subprocess.Popen(
            [sys.executable, "-c", CLIENT_SCRIPT, daemon.endpoint], stdout=subprocess.PIPE, cwd=ROOT
        )
        try:
            assert proc.stdout is not None
            assert proc.stdout.readline().strip() == b"engaged"
            wait_for(lambda: mode_of(c) == "engaged", 20.0, "engaged by the other client")
            os.kill(proc.pid, signal.SIGKILL)
        finally:
            proc.wait(timeout=10)
        wait_for(lambda: any(e.get("kind") == "client_lost" for e in events), 3.0, "client_lost")
        wait_for(lambda: mode_of(c) in ("holding", "parking"), 2.0, "holding")
        wait_for(lambda: mode_of(c) == "safe", 40.0, "parked")


def test_sigterm_parks_then_exits_zero(tmp_path: Path) -> None:
    d = Daemon(tmp_path)
    try:
        wait_until_up(d)
        with Client(d.endpoint) as c:
            c.engage("pytest")
            wait_for(lambda: mode_of(c) == "engaged", 20.0, "engaged")
            with Streamer(c, [0.0] * 6):
                d.proc.send_signal(signal.SIGTERM)
                code = d.proc.wait(timeout=60)
    finally:
        code = d.stop()
    assert code == 0
    modes = [e.get("to") for e in d.events() if e.get("event") == "mode"]
    assert modes[-2:] == ["parking", "safe"]


def test_sim_fault_through_zenoh_trips_and_resets(daemon: Daemon) -> None:
    """docs/zenoh.md sim/fault: a chicken switch injected by name latches fault; reset needs it cleared."""
    with Client(daemon.endpoint) as c:
        reply = c.inject_fault("switch", name="chicken_switch_1", state=True)
        assert reply["ok"] and reply["injected"]["name"] == "chicken_switch_1"
        wait_for(lambda: mode_of(c) == "fault", 2.0, "fault")
        assert "chicken_switch" in c.status()["trips"]
        with pytest.raises(Exception, match="chicken switch"):
            c.reset()
        c.clear_faults()

        def reset_ok() -> bool:
            try:
                return bool(c.reset()["ok"])
            except Exception:
                return False

        wait_for(reset_ok, 2.0, "reset once the switch is released")
        wait_for(lambda: mode_of(c) == "safe", 1.0, "safe in the state (published at 100 Hz)")
        assert c.status()["trips"] == []
        with pytest.raises(Exception, match="unknown fault"):
            c.inject_fault("no_such_fault")


def test_identify_over_zenoh_and_from_the_command_line(daemon: Daemon) -> None:
    """``srv/identify`` on the running daemon: refused for a peer without the holder's token;
    the holder's runs the maneuver, and its verdict (``applied``, 250 kg within 5 %) comes as
    an ``identification`` event and in the state's ``identification``. Then, parked again,
    ``motiond client identify`` engages, identifies and prints the estimate."""
    events: list[dict[str, Any]] = []
    with Client(daemon.endpoint) as c, Client(daemon.endpoint) as other:
        c.subscribe_events(events.append)
        c.engage("pytest")
        with Streamer(c, [0.0] * 6):  # keeps it engaged (ignored during the maneuver)
            wait_for(lambda: mode_of(c) == "engaged", 20.0, "engaged")
            with pytest.raises(Exception, match="identify refused: the platform is held by"):
                other.identify()
            reply = c.identify()
            assert reply["ok"] and reply["duration"] == pytest.approx(4.0)

            def verdict() -> dict[str, Any] | None:
                for e in events:
                    if e.get("kind") == "identification" and e.get("maneuver") in (
                        "done",
                        "interrupted",
                    ):
                        return e
                return None

            wait_for(lambda: verdict() is not None, 30.0, "the maneuver's verdict")
            end = verdict()
            assert end is not None and end["maneuver"] == "done", end
            assert end["status"] == "applied", end
            assert end["mass"] == pytest.approx(250.0, rel=0.05)
            wait_for(  # the event is sent at once, the state at its own rate
                lambda: c.status()["identification"]["maneuver"] is False, 2.0, "a state after"
            )
            load = c.status()["identification"]
            assert load["status"] == "applied"
            assert load["mass"] == pytest.approx(250.0, rel=0.05) and load["mass_std"] > 0.0
            assert len(load["com"]) == 3 and len(load["inertia_std"]) == 3
        c.park()
        wait_for(lambda: mode_of(c) == "safe", 30.0, "safe")
    cli = subprocess.run(
        [sys.executable, "-m", "motiond.cli", "client", "identify", "--name", "cli", "--json",
         "--connect", daemon.endpoint, "--timeout", "40"],
        capture_output=True, cwd=ROOT, timeout=90, check=False,
    )  # fmt: skip
    assert cli.returncode == 0, cli.stderr.decode()[-2000:]
    last = json.loads(cli.stdout.decode().strip().splitlines()[-1])
    assert last["event"]["maneuver"] == "done"
    assert last["identification"]["status"] in ("applied", "estimating") or last["identification"][
        "status"
    ].startswith("rejected")
    assert last["event"]["status"] == "applied"
    assert last["event"]["mass"] == pytest.approx(250.0, rel=0.05)
