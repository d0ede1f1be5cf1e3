"""A Python client of the daemon's Zenoh interface (docs/zenoh.md).

Connects in peer mode to the daemon's endpoint (no router, no scouting, listening nowhere),
calls its services, streams pose commands and subscribes to its state and events. Poses are
neutral-relative ``[x, y, z, roll, pitch, yaw]`` (m, rad); payloads are JSON in SI units.
:meth:`Client.engage` stores the session token the daemon hands out; pose commands go to
``{prefix}/cmd/pose/<NAME>`` with it, and :meth:`Client.park` sends it too.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import zenoh

from motiond.edge.bridge import _merge
from motiond.edge.protocol import CLIENT_NAME

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
#: s to wait for a service's reply; above the daemon's own 1 s wait for the loop (+0.5 s for
#: the client token at engage)
DEFAULT_TIMEOUT = 3.0
JSON = zenoh.Encoding.APPLICATION_JSON


class ClientError(Exception):
    """A request that failed: the daemon's error text, a timeout, or no daemon at all."""


def client_config(endpoint: str, session: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The client's Zenoh session config: peer mode, connect to ``endpoint`` only.

    ``exit_on_failure`` makes opening fail at once when nobody listens there; a 1 s lease
    lets the daemon see a frozen (SIGSTOPped) client lose its liveliness token within ~1 s
    instead of Zenoh's default 10 s. ``session`` (Zenoh's own keys: a lab network's
    certificates and user/password) is merged on top.
    """
    base = {
        "mode": "peer",
        "connect": {"endpoints": [endpoint], "exit_on_failure": True, "timeout_ms": 1000},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": 1000}}},
    }
    return _merge(base, dict(session or {}))


def _decode(payload: bytes) -> Any:
    try:
        return json.loads(payload)
    except ValueError:
        return None


class Client:
    """A connection to one daemon; a context manager (the session closes on leaving it).

    ``endpoint``: the daemon's Zenoh endpoint; ``prefix``: its key prefix; ``name``: the
    client name :meth:`engage` uses when given none (1-64 of ``A-Z a-z 0-9 _ -``);
    ``timeout``: s to wait for a reply; ``session``: Zenoh config merged into the client's
    (a lab network's certificates and credentials). Raises :class:`ClientError` when nothing
    listens at ``endpoint`` or no daemon with this prefix is alive there.
    """

    def __init__(
        self,
        endpoint: str = DEFAULT_ENDPOINT,
        prefix: str = "motiond",
        name: str | None = None,
        *,
        timeout: float = DEFAULT_TIMEOUT,
        session: Mapping[str, Any] | None = None,
    ) -> None:
        if name is not None:
            _check_name(name)
        self.endpoint = endpoint
        self.prefix = prefix
        self.name = name
        self.timeout = timeout
        self._token: Any = None
        self._token_name: str | None = None
        self._subscribers: list[Any] = []
        self._seq = time.time_ns() // 1000  # µs: a restarted client starts above its last seq
        self.token: str | None = None  # the session token of the last engage
        self._pose_pub: Any = None
        self._pose_key: str | None = None
        self._vehicle_pub: Any = None
        self._vehicle_key: str | None = None
        try:
            config = zenoh.Config.from_json5(json.dumps(client_config(endpoint, session)))
            self._session = zenoh.open(config)
        except zenoh.ZError as exc:
            raise ClientError(
                f"cannot connect to {endpoint} (is motiond running there?): {_first_line(exc)}"
            ) from None
        try:
            alive = [
                reply
                for key in (f"{prefix}/alive", f"{prefix}/sim/alive")  # the daemon, or the
                for reply in self._session.liveliness().get(key, timeout=timeout)  # sim DAQ
                if reply.ok is not None
            ]
            if not alive:
                raise ClientError(f"no motiond with prefix {prefix!r} is alive at {endpoint}")
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Undeclare the token and subscribers and close the session (idempotent)."""
        session = getattr(self, "_session", None)
        if session is None:
            return
        self._session = None  # type: ignore[assignment]
        for entity in [*self._subscribers, self._token, self._pose_pub, self._vehicle_pub]:
            if entity is not None:
                with contextlib.suppress(zenoh.ZError):  # gone with the session
                    entity.undeclare()
        self._subscribers.clear()
        self._token = None
        self._pose_pub = None
        self._vehicle_pub = None
        session.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- services ---------------------------------------------------------------------------

    def call(self, key: str, payload: dict[str, Any] | None = None) -> dict[str, Any]:
        """Query ``{prefix}/{key}`` and return its reply; ClientError unless ``ok`` is true."""
        data = None if payload is None else json.dumps(payload).encode()
        selector = f"{self.prefix}/{key}"
        try:
            replies = list(
                self._session.get(selector, payload=data, encoding=JSON, timeout=self.timeout)
            )
        except zenoh.ZError as exc:
            raise ClientError(f"{selector}: {_first_line(exc)}") from None
        for reply in replies:
            if reply.ok is None:
                error = reply.err.payload.to_string() if reply.err is not None else "error"
                raise ClientError(f"{selector}: {error}")
            answer = _decode(reply.ok.payload.to_bytes())
            if not isinstance(answer, dict):
                raise ClientError(f"{selector}: the reply is not a JSON object")
            if answer.get("ok") is not True:
                raise ClientError(str(answer.get("error", f"{selector} failed")))
            return answer
        hint = (
            " (sim/ services exist only on the simulated plant)" if key.startswith("sim/") else ""
        )
        raise ClientError(f"no reply from {selector} within {self.timeout:g} s{hint}")

    def engage(self, name: str | None = None, *, identify: bool = False) -> dict[str, Any]:
        """Engage as ``name`` (or the client's name): declare the liveliness token
        ``{prefix}/clients/<name>`` that the daemon watches, ask for the platform (with the
        session token when resuming) and keep the token the reply carries; pose commands
        then go to ``{prefix}/cmd/pose/<name>``. ``identify``: run the identification
        maneuver on reaching neutral (see :meth:`identify`)."""
        name = name if name is not None else self.name
        if name is None:
            raise ClientError(
                "engage needs a client name (Client(name=...) or engage(name)): a client "
                "that cannot be watched cannot hold the platform"
            )
        _check_name(name)
        if self._token_name != name:
            if self._token is not None:
                self._token.undeclare()
            self._token = self._session.liveliness().declare_token(f"{self.prefix}/clients/{name}")
            self._token_name = name
            self.token = None
        request: dict[str, Any] = {"client": name}
        if self.token is not None:
            request["token"] = self.token
        if identify:
            request["identify"] = True
        reply = self.call("srv/engage", request)
        token = reply.get("token")
        if not isinstance(token, str):
            raise ClientError("the daemon's engage reply carries no session token")
        self.name, self.token = name, token
        key = f"{self.prefix}/cmd/pose/{name}"
        if self._pose_key != key:
            if self._pose_pub is not None:
                self._pose_pub.undeclare()
            self._pose_pub = self._session.declare_publisher(key, encoding=JSON, express=True)
            self._pose_key = key
        return reply

    def park(self) -> dict[str, Any]:
        """Move to the park (boarding) pose, then ``safe`` (with the session token, if any:
        while a client holds the platform, only it or an operator may park it)."""
        return self.call("srv/park", {"token": self.token} if self.token else None)

    def identify(self) -> dict[str, Any]:
        """Run the load identification maneuver (a few seconds of sines from neutral, back to
        neutral; only the engaged client, with its session token): the reply comes at its
        start (``duration`` s), the verdict as an ``identification`` event with
        ``"maneuver": "done"`` and in the state's ``identification``."""
        return self.call("srv/identify", {"token": self.token} if self.token else None)

    def stop(self) -> dict[str, Any]:
        """Stop in place (``holding``)."""
        return self.call("srv/stop")

    def reset(self) -> dict[str, Any]:
        """Clear latched trips (succeeds only with every input healthy)."""
        return self.call("srv/reset")

    def status(self) -> dict[str, Any]:
        """The latest state object (docs/zenoh.md) plus ``ok`` and the bridge's counters."""
        return self.call("srv/status")

    def config(self) -> dict[str, Any]:
        """The daemon's effective config, SI units: ``reply["config"]``."""
        return self.call("srv/config")

    def inject_fault(self, fault: str, /, **params: Any) -> dict[str, Any]:
        """Inject a fault of the simulated plant by name (``sim/fault``); ``params`` may
        include a parameter called ``name`` (the ``switch`` fault's)."""
        return self.call("sim/fault", {"fault": fault, **params})

    def clear_faults(self) -> dict[str, Any]:
        """Clear the simulated plant's faults (``sim/clear``)."""
        return self.call("sim/clear")

    # -- streams ----------------------------------------------------------------------------

    def send_pose(
        self,
        pose: Sequence[float],
        velocity: Sequence[float] | None = None,
        stamp: float | None = None,
    ) -> int:
        """Send a neutral-relative pose (m, rad) and optionally its time derivative (m/s,
        rad/s); with the next ``seq``, the session token and ``stamp``: the time the pose is
        for (s, ``time.time()``'s clock; default now). A client that computes its pose for a
        time should pass that time: the daemon's hold differentiates the poses against their
        stamps (docs/trajectory.md). Returns the seq. ClientError before a successful
        :meth:`engage`, ValueError for a stamp that is not a finite number."""
        if self.token is None or self._pose_pub is None:
            raise ClientError("not engaged: call engage() first (commands carry its token)")
        if stamp is not None and not math.isfinite(stamp):
            raise ValueError(f"stamp must be a finite time in s, got {stamp!r}")
        message: dict[str, Any] = {"pose": _six(pose, "pose")}
        if velocity is not None:
            message["velocity"] = _six(velocity, "velocity")
        self._seq += 1
        message["seq"] = self._seq
        message["stamp"] = time.time() if stamp is None else float(stamp)
        message["token"] = self.token
        self._pose_pub.put(json.dumps(message).encode())
        return self._seq

    def send_vehicle(
        self,
        specific_force: Sequence[float],
        angular_velocity: Sequence[float],
        attitude: Sequence[float] | None = None,
    ) -> int:
        """Send a vehicle sample to ``{prefix}/cmd/vehicle/<NAME>`` (the daemon's cueing turns
        it into a pose, docs/hosts.md): specific force (m/s^2) and angular velocity (rad/s),
        vehicle frame, optionally the vehicle's roll, pitch, yaw (rad); with the next ``seq``
        (one sequence with :meth:`send_pose`), ``stamp`` and the session token. Returns the
        seq. ClientError before a successful :meth:`engage`."""
        if self.token is None or self.name is None:
            raise ClientError("not engaged: call engage() first (commands carry its token)")
        key = f"{self.prefix}/cmd/vehicle/{self.name}"
        if self._vehicle_key != key:
            if self._vehicle_pub is not None:
                self._vehicle_pub.undeclare()
            self._vehicle_pub = self._session.declare_publisher(key, encoding=JSON, express=True)
            self._vehicle_key = key
        message: dict[str, Any] = {
            "specific_force": _finite_list(specific_force, 3, "specific_force"),
            "angular_velocity": _finite_list(angular_velocity, 3, "angular_velocity"),
        }
        if attitude is not None:
            message["attitude"] = _finite_list(attitude, 3, "attitude")
        self._seq += 1
        message["seq"] = self._seq
        message["stamp"] = time.time()
        message["token"] = self.token
        self._vehicle_pub.put(json.dumps(message).encode())
        return self._seq

    def subscribe_state(self, callback: Callable[[dict[str, Any]], None]) -> None:
        """Call ``callback(state)`` with each ``{prefix}/state`` object (on a zenoh thread)."""
        self._subscribe(f"{self.prefix}/state", callback)

    def subscribe_events(self, callback: Callable[[dict[str, Any]], None]) -> None:
        """Call ``callback(event)`` with each ``{prefix}/events`` object (on a zenoh thread)."""
        self._subscribe(f"{self.prefix}/events", callback)

    def _subscribe(self, key: str, callback: Callable[[dict[str, Any]], None]) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            data = _decode(sample.payload.to_bytes())
            if isinstance(data, dict):
                callback(data)

        self._subscribers.append(self._session.declare_subscriber(key, on_sample))


def _check_name(name: str) -> None:
    if not isinstance(name, str) or CLIENT_NAME.fullmatch(name) is None:
        raise ValueError(f"client name {name!r}: use 1-64 characters of A-Z a-z 0-9 _ -")


def _six(values: Sequence[float], what: str) -> list[float]:
    return _finite_list(values, 6, what)


def _finite_list(values: Sequence[float], n: int, what: str) -> list[float]:
    out = [float(v) for v in values]
    if len(out) != n:
        raise ValueError(f"{what}: expected {n} numbers, got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{what}: every number must be finite")
    return out


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    line = text[0] if text else type(exc).__name__
    return line.split(" at /")[0]  # zenoh appends the Rust source location
