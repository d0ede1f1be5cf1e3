"""What both UDP host adapters share (docs/hosts.md): the socket, the allowed-host list, the
counters, and the daemon client behind them.

An adapter is one named client of the daemon (:class:`motiond.edge.client.Client`): its
engage, park, reset and stop go through the daemon's services and its poses through
``{prefix}/cmd/pose/<NAME>``, so the daemon enforces the authority rules as for any client.
Service calls run on a worker thread (the receive loop never waits on the network); poses are
sent from the receive loop (a Zenoh put, which does not wait). One pose per accepted packet: a
host that stops sending makes the pose stream stale, and the daemon holds, then parks.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import queue
import socket
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motiond.config.loader import parse_udp_endpoint
from motiond.edge.client import Client, ClientError

Array = NDArray[np.float64]

log = logging.getLogger(__name__)

#: largest datagram read (bytes); a longer one is truncated and malformed
MAX_DATAGRAM = 2048
#: the receive loop checks for close() this often (s)
POLL = 0.1
#: malformed-packet log lines per second at most (the rest are counted)
REPORTS_PER_S = 1.0
#: a daemon state older than this (s) is no state: the daemon is gone or frozen
STATE_MAX_AGE = 1.0
#: s between engage attempts after a refusal (a host repeats ENGAGE every packet)
ENGAGE_RETRY = 1.0
#: the daemon's modes in which a session of ours goes on
SESSION_MODES = ("engaging", "engaged", "holding")


def normalise_host(address: str) -> str:
    """An IP literal in its canonical text (``::ffff:127.0.0.1`` -> ``127.0.0.1``)."""
    ip = ipaddress.ip_address(address.split("%", 1)[0])
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        return str(ip.ipv4_mapped)
    return str(ip)


def bind_udp(listen: str) -> socket.socket:
    """A UDP socket bound to ``ADDR:PORT`` (an IP literal; ValueError when it is not)."""
    host, port = parse_udp_endpoint(listen)
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    sock.settimeout(POLL)
    return sock


class DaemonLink:
    """The adapter's client of the daemon: services on a worker thread, the latest state, and
    whether the adapter holds a session now.

    ``client``: a connected :class:`Client` with its name set. ``active``: our engage was
    granted and the daemon has not ended the session since (park, a trip, staleness).
    ``last_error``: the daemon's last refusal or failure, in words.
    """

    def __init__(self, client: Client) -> None:
        self.client = client
        self.active = False
        self.refused = False  # the last engage was refused (someone else holds the platform)
        self.last_error = ""
        self.state: dict[str, Any] | None = None
        self._state_at = -float("inf")
        self._active_since = float("inf")
        self._retry_at = -float("inf")  # no engage before this after a refusal (monotonic s)
        self._requests: queue.Queue[str | None] = queue.Queue(maxsize=8)
        self._pending: set[str] = set()
        self._lock = threading.Lock()
        self.on_engaged: Callable[[], None] | None = None
        client.subscribe_state(self._on_state)
        self._worker = threading.Thread(target=self._serve, name="motiond-host-link", daemon=True)
        self._worker.start()

    def _on_state(self, state: dict[str, Any]) -> None:
        self.state = state
        self._state_at = time.monotonic()
        stamp = state.get("stamp")
        mode = state.get("mode")
        if (
            self.active
            and mode not in SESSION_MODES
            and isinstance(stamp, float)
            and stamp > self._active_since
        ):
            self.active = False  # the daemon ended the session (park, trip, staleness)

    def fresh_state(self) -> dict[str, Any] | None:
        """The daemon's latest state, or None when there is none younger than STATE_MAX_AGE."""
        if time.monotonic() - self._state_at > STATE_MAX_AGE:
            return None
        return self.state

    def request(self, kind: str) -> bool:
        """Queue ``engage``, ``park``, ``reset`` or ``stop`` unless one of that kind is pending
        (a host repeats its command word every packet); ``engage`` also not while our session
        goes on (but from a stop's hold: a resume) nor within ENGAGE_RETRY of a refusal.
        False when not queued."""
        if kind == "engage":
            holding = self.state is not None and self.state.get("mode") == "holding"
            if (self.active and not holding) or time.monotonic() < self._retry_at:
                return False  # engaged (a stop's hold may be resumed), or refused < 1 s ago
        with self._lock:
            if kind in self._pending:
                return False
            self._pending.add(kind)
        if kind in ("park", "stop"):
            self.active = False if kind == "park" else self.active
        try:
            self._requests.put_nowait(kind)
        except queue.Full:
            with self._lock:
                self._pending.discard(kind)
            return False
        return True

    def _serve(self) -> None:
        while True:
            kind = self._requests.get()
            if kind is None:
                return
            try:
                self._call(kind)
            except ClientError as exc:
                self.last_error = f"{kind}: {exc}"
                if kind == "engage":
                    self.refused = "held by" in str(exc)
                    self._retry_at = time.monotonic() + ENGAGE_RETRY
                log.warning("motiond host: %s refused: %s", kind, exc)
            except Exception as exc:  # never let the worker die
                self.last_error = f"{kind}: {exc}"
                log.exception("motiond host: %s failed", kind)
            finally:
                with self._lock:
                    self._pending.discard(kind)

    def _call(self, kind: str) -> None:
        c = self.client
        if kind == "engage":
            c.engage()
            self._active_since = time.time()
            self.refused = False
            if self.on_engaged is not None:
                self.on_engaged()
            self.active = True
        elif kind == "park":
            self.active = False
            c.park()
        elif kind == "reset":
            c.reset()
        elif kind == "stop":
            c.stop()

    def idle(self) -> bool:
        """No service call pending."""
        with self._lock:
            return not self._pending

    def close(self) -> None:
        """Stop the worker (after the call it is in) and close the client."""
        with contextlib.suppress(queue.Full):
            self._requests.put(None, timeout=1.0)
        self._worker.join(timeout=5.0)
        self.client.close()


class UdpInput:
    """The receive loop of one adapter: packets from ``allowed`` hosts go to ``handle(data,
    address)``; everything else is dropped and counted.

    Counters (``counters``): ``received`` (every datagram), ``disallowed`` (from a host not in
    the list: dropped, never answered), ``malformed`` (failed to decode or check: never moves
    the platform), ``accepted`` (samples or commands acted on), ``ignored`` (well-formed but
    not acted on: no session, a repeated command word), ``poses_sent``, ``responses_sent``,
    ``send_errors``. ``last_malformed``: the reason of the last malformed packet.
    """

    def __init__(self, kind: str, listen: str, allowed: Iterable[str]) -> None:
        self.kind = kind
        self.allowed = frozenset(normalise_host(a) for a in allowed)
        self.sock = bind_udp(listen)
        host, port = self.sock.getsockname()[:2]
        self.address = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
        self.counters = {
            "received": 0,
            "disallowed": 0,
            "malformed": 0,
            "accepted": 0,
            "ignored": 0,
            "poses_sent": 0,
            "responses_sent": 0,
            "send_errors": 0,
        }
        self.last_malformed = ""
        self._report_at = -float("inf")
        self._unreported = 0
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    def handle(self, data: bytes, address: tuple[Any, ...]) -> None:
        """One datagram from an allowed host (the adapter's)."""
        raise NotImplementedError

    def malformed(self, reason: str, address: tuple[Any, ...]) -> None:
        """Count a malformed packet and report it (logged at most REPORTS_PER_S a second)."""
        self.counters["malformed"] += 1
        self.last_malformed = reason
        now = time.monotonic()
        if now - self._report_at >= 1.0 / REPORTS_PER_S:
            more = f" (+{self._unreported} more since the last report)" if self._unreported else ""
            log.warning(
                "motiond host %s: malformed packet from %s: %s%s",
                self.kind,
                address[0],
                reason,
                more,
            )
            self._report_at = now
            self._unreported = 0
        else:
            self._unreported += 1

    def receive_one(self) -> bool:
        """Read and dispatch one datagram; False on the poll timeout."""
        try:
            data, address = self.sock.recvfrom(MAX_DATAGRAM)
        except TimeoutError:
            return False
        self.counters["received"] += 1
        try:
            host = normalise_host(str(address[0]))
        except ValueError:
            host = ""
        if host not in self.allowed:
            self.counters["disallowed"] += 1
            return True
        try:
            self.handle(data, address)
        except Exception as exc:  # a packet never kills the loop
            self.malformed(f"internal error: {exc}", address)
            log.exception("motiond host %s: handling a packet", self.kind)
        return True

    def serve_forever(self) -> None:
        """Receive until :meth:`stop`."""
        while not self._stopping.is_set():
            try:
                self.receive_one()
            except OSError:
                if self._stopping.is_set():
                    return
                raise

    def start(self) -> None:
        """Serve on a thread of its own."""
        self._thread = threading.Thread(
            target=self.serve_forever, name=f"motiond-host-{self.kind}", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        """Stop receiving and close the socket."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.sock.close()

    def reply(self, data: bytes, address: tuple[Any, ...]) -> None:
        """Send ``data`` back to ``address`` (counted)."""
        try:
            self.sock.sendto(data, address)
            self.counters["responses_sent"] += 1
        except OSError:
            self.counters["send_errors"] += 1

    def statistics(self) -> dict[str, Any]:
        """The counters and the last malformed packet's reason."""
        return {"kind": self.kind, **self.counters, "last_malformed": self.last_malformed}


class HostAdapter(UdpInput):
    """A :class:`UdpInput` that is one client of the daemon (``link``), with the checks a pose
    gets before it is sent: finite, six numbers, inside the envelope (the daemon's own rules,
    :func:`motiond.edge.protocol.parse_pose_fields`), so that a host's bad command is counted
    here and never reaches the daemon."""

    def __init__(
        self, kind: str, listen: str, allowed: Iterable[str], link: DaemonLink, config: Any
    ) -> None:
        super().__init__(kind, listen, allowed)
        self.link = link
        self.config = config
        self.counters["out_of_range"] = 0

    def check_pose(self, pose: Array) -> str | None:
        """None when ``pose`` (neutral-relative, m and rad) may be sent, else the reason."""
        from motiond.edge.protocol import PoseCommand, parse_pose_fields

        checked = parse_pose_fields(
            {"pose": [float(v) for v in pose]}, 0.0, self.config.envelope, None
        )
        return None if isinstance(checked, PoseCommand) else checked.reason

    def send_pose(self, pose: Array, velocity: Array | None = None) -> bool:
        """Send a checked pose of our session; False (counted) when it is not sent."""
        reason = self.check_pose(pose)
        if reason is not None:
            self.counters["out_of_range"] += 1
            self.last_malformed = f"command out of range: {reason}"
            return False
        if not self.link.active:
            self.counters["ignored"] += 1
            return False
        try:
            self.link.client.send_pose(
                pose.tolist(), None if velocity is None else velocity.tolist()
            )
        except (ValueError, ClientError) as exc:
            self.counters["send_errors"] += 1
            self.last_malformed = str(exc)
            return False
        self.counters["poses_sent"] += 1
        return True

    def close(self) -> None:
        """Stop receiving, then close the daemon link."""
        self.stop()
        self.link.close()

    def statistics(self) -> dict[str, Any]:
        """The counters, the link's state and last error."""
        return {
            **super().statistics(),
            "active": self.link.active,
            "last_error": self.link.last_error,
        }
