"""Process helpers for the bench tests: the simulated CAN DAQ and the daemon (with its watchdog
and bridge) in their own processes on a udp_multicast bus (tests/test_hil.py,
tests/test_process_faults.py), a bus capture on its own handle, and the daemon's children.

The timing is tests/configs/hil.yaml's, widened beyond the CI profile (500 / 1000 / 500 ms)
because the loaded VM stalls; a test may override it (``Bench(tmp, overrides)``).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import yaml
import zenoh
from test_daemon import free_port, mode_of, wait_for

from drivers.can import bus_options, validate_options
from drivers.can_codec import DAQ_SAMPLE, ISOLATION_ENABLE, SPOOL_COMMAND, load_dbc
from motiond.edge.client import Client, ClientError, client_config

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "tests" / "configs" / "hil.yaml"
DBC = ROOT / "config" / "daq.dbc"


def free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
        s.bind(("::1", 0))
        return int(s.getsockname()[1])


class Bench:
    """The simulated DAQ and the daemon (with its watchdog); :meth:`fault` reaches the DAQ."""

    def __init__(self, tmp: Path, overrides: dict[str, Any] | None = None) -> None:
        data = yaml.safe_load(CONFIG.read_text())
        data["driver"]["options"]["port"] = free_udp_port()
        for section, values in (overrides or {}).items():
            if section == "driver_options":
                data["driver"]["options"].update(values)
            else:
                data.setdefault(section, {}).update(values)
        self.config = tmp / "hil.yaml"
        self.config.write_text(yaml.safe_dump(data))
        self.options = bus_options(validate_options(data["driver"]["options"]))
        self.daq_endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.daq_log = tmp / "daq.log"
        self._tmp = tmp
        self._files = [self.daq_log.open("wb")]
        self.procs: list[subprocess.Popen[bytes]] = []
        self.daq_starts = 0
        self.start_daq()
        self.starts = 0
        self.start_daemon()
        self._fault_session = zenoh.open(
            zenoh.Config.from_json5(json.dumps(client_config(self.daq_endpoint)))
        )

    def start_daq(self) -> None:
        """Start a simulated DAQ (a new log file after the first: :attr:`daq_log`) and wait
        until it has started."""
        self.daq_starts += 1
        if self.daq_starts > 1:
            self.daq_log = self._tmp / f"daq{self.daq_starts}.log"
            self._files.append(self.daq_log.open("wb"))
        self.daq = self._spawn(
            ["sim", "daq", "--config", str(self.config), "--listen", self.daq_endpoint],
            self._files[-1] if self.daq_starts > 1 else self._files[0],
        )
        log = self.daq_log
        wait_for(lambda: b'"started"' in log.read_bytes(), 60.0, "the simulated DAQ")

    def start_daemon(self) -> None:
        """Start a daemon (a new log file each time: :attr:`log`) and wait until it answers."""
        self.starts += 1
        self.log = self._tmp / f"daemon{self.starts}.log"
        self._files.append(self.log.open("wb"))
        self.daemon = self._spawn(
            ["run", "--config", str(self.config), "--listen", self.endpoint], self._files[-1]
        )
        self._wait_up()

    def children(self) -> dict[str, int]:
        """The daemon's helper processes by role: ``watchdog`` (``-m safety.watchdog``) and
        ``bridge`` (the child that holds the socket listening on :attr:`endpoint`; the flight
        recorder's writer is a spawned child too)."""
        out: dict[str, int] = {}
        pid = self.daemon.pid
        listening = _listening_inodes(int(self.endpoint.rsplit(":", 1)[1]))
        with contextlib.suppress(OSError):
            for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
                cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
                if b"safety.watchdog" in cmdline:
                    out["watchdog"] = int(child)
                elif listening & _socket_inodes(int(child)):
                    out["bridge"] = int(child)
        return out

    def _spawn(self, args: list[str], out: Any) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen(
            [sys.executable, "-m", "motiond.cli", *args],
            stdout=out,
            stderr=subprocess.STDOUT,
            cwd=ROOT,
        )
        self.procs.append(proc)
        return proc

    def _wait_up(self) -> None:
        def up() -> bool:
            assert self.daemon.poll() is None, self.log.read_text()[-3000:]
            try:
                with Client(self.endpoint, timeout=1.0) as c:
                    return bool(c.status().get("ok"))
            except Exception:
                return False

        wait_for(up, 60.0, "the daemon to answer status")

    def fault(self, key: str, payload: dict[str, Any] | None = None) -> dict[str, Any]:
        """Query the DAQ's ``motiond/sim/<key>`` and return its JSON reply."""
        data = json.dumps(payload).encode() if payload is not None else None
        for reply in self._fault_session.get(f"motiond/sim/{key}", payload=data, timeout=3.0):
            if reply.ok is not None:
                answer: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
                return answer
        raise AssertionError(f"no reply from the DAQ's sim/{key}")

    def events(self) -> list[dict[str, Any]]:
        out = []
        for line in self.log.read_text().splitlines():
            with contextlib.suppress(json.JSONDecodeError):
                out.append(json.loads(line))
        return out

    def close(self) -> list[int | None]:
        with contextlib.suppress(Exception):
            self._fault_session.close()
        codes: list[int | None] = []
        for proc in reversed(self.procs):  # the daemon first (it parks), then the DAQ
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
            codes.append(proc.returncode)
        for f in self._files:
            f.close()
        return codes


def reset_until_ok(c: Client, timeout: float = 5.0) -> None:
    """Reset until it succeeds (the inputs must be healthy again); the last refusal on failure."""
    last: list[str] = []

    def ok() -> bool:
        try:
            return bool(c.reset()["ok"])
        except Exception as exc:
            last[:] = [str(exc)]
            return False

    try:
        wait_for(ok, timeout, "reset")
    except AssertionError as exc:
        raise AssertionError(f"{exc}: {last}") from None


def recover(c: Client, timeout: float = 10.0) -> None:
    """After a cleared fault: reset until the daemon stays ``safe`` (the bus's recovery, e.g.
    the counter gap after a cleared delay, may trip once more right after a reset)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        reset_until_ok(c, max(deadline - time.monotonic(), 0.1))
        time.sleep(0.2)
        if mode_of(c) == "safe":
            return
    raise AssertionError(f"not safe after reset within {timeout} s: {c.status()['trips']}")


def engage(c: Client, timeout: float = 40.0, attempts: int = 3) -> None:
    """Engage and wait for ``engaged``. A trip on the way (the VM stalls past the widened
    profile at times) is waited out (its stop or park), reset and the engage retried, at most
    ``attempts`` times; the last trip's names fail the test.

    ``srv/status`` answers from the bridge's latest state, which lags the controller by a
    state period or more when the VM stalls: a status saying ``fault`` may be the previous
    trip's. Whether the daemon is in fault is therefore asked of the controller itself, with
    a reset (refused outside fault, granted in fault once the inputs are healthy)."""
    trips: list[str] = []
    for _ in range(attempts):
        # safe, or a fault reset once healthy; a trip's stop or park (reset refused) ends first
        reset_until_ok(c, 60.0)
        try:
            c.engage("hil")
        except ClientError as exc:  # tripped between the reset and the engage
            trips = [str(exc)]
            continue
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            status = c.status()
            if status["mode"] == "engaged":
                return
            if status["mode"] == "fault" and in_fault(c):
                trips = status["trips"]
                break
            time.sleep(0.05)
        else:
            raise AssertionError(f"not engaged within {timeout} s: {c.status()['mode']}")
    raise AssertionError(f"tripped while engaging, {attempts} times: {trips}")


def in_fault(c: Client) -> bool:
    """The controller is in ``fault`` (a reset is granted, or refused for an active
    condition), not in another mode that a lagging status has not shown yet."""
    try:
        c.reset()
    except ClientError as exc:  # refused: in fault with a condition active, or another mode
        return "reset only from fault" not in str(exc) and "no reply" not in str(exc)
    return True


def _listening_inodes(port: int) -> set[str]:
    """Inodes of the TCP sockets listening on ``port`` (``/proc/net/tcp``, state 0A)."""
    inodes = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[3] == "0A" and int(fields[1].rsplit(":", 1)[1], 16) == port:
            inodes.add(fields[9])
    return inodes


def _socket_inodes(pid: int) -> set[str]:
    """Inodes of the sockets process ``pid`` holds open."""
    out = set()
    with contextlib.suppress(OSError):
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            with contextlib.suppress(OSError):
                target = os.readlink(fd)
                if target.startswith("socket:["):
                    out.add(target[8:-1])
    return out


def pid_gone(pid: int) -> bool:
    """The process has exited (a zombie of another parent counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] in ("Z", "X")


@dataclass(slots=True)
class Frame:
    """One frame of the capture: the receive time (s, ``time.monotonic``), id and payload."""

    t: float
    frame_id: int
    data: bytes


@dataclass(slots=True)
class Capture:
    """A python-can handle of its own on the bench bus, in a thread: every DAQ_Sample,
    CTL_SpoolCommand and WDG_IsolationEnable frame with its receive time; decoded with
    cantools against the DBC on demand (:meth:`decoded`)."""

    options: dict[str, Any]
    frames: list[Frame] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _db: Any = None
    _bus: Any = None

    def __enter__(self) -> Capture:
        self._db = load_dbc(DBC)
        self._bus = can.Bus(**self.options)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        with contextlib.suppress(Exception):
            self._bus.shutdown()

    def _run(self) -> None:
        frames, bus = self.frames, self._bus
        while not self._stop.is_set():
            try:
                msg = bus.recv(timeout=0.05)
            except (can.CanError, OSError):
                continue
            if msg is not None and not msg.is_error_frame:
                frames.append(Frame(time.monotonic(), msg.arbitration_id, bytes(msg.data)))

    def decoded(self, name: str, t0: float = 0.0, t1: float = float("inf")) -> list[Any]:
        """``(t, signals)`` of every frame of message ``name`` received in ``[t0, t1]``."""
        m = self._db.get_message_by_name(name)
        out = []
        for f in list(self.frames):
            if f.frame_id == m.frame_id and t0 <= f.t <= t1:
                with contextlib.suppress(Exception):  # a frame that does not decode: skipped
                    out.append((f.t, m.decode(f.data, decode_choices=False)))
        return out

    def first(self, name: str, signal: str, value: float, t0: float) -> float | None:
        """Receive time of the first frame ``name`` after ``t0`` whose ``signal`` is ``value``."""
        for t, sig in self.decoded(name, t0):
            if sig[signal] == value:
                return float(t)
        return None

    def wait_first(self, name: str, signal: str, value: float, t0: float, timeout: float) -> float:
        """Poll :meth:`first` up to ``timeout`` s; its time, or an AssertionError."""
        found: list[float] = []

        def seen() -> bool:
            t = self.first(name, signal, value, t0)
            if t is not None:
                found.append(t)
            return t is not None

        wait_for(seen, timeout, f"{name}.{signal} == {value} on the bus")
        return found[0]


#: names for :meth:`Capture.decoded`
SAMPLE, COMMAND, ENABLE = DAQ_SAMPLE, SPOOL_COMMAND, ISOLATION_ENABLE
