"""The daemon's Zenoh edge (docs/zenoh.md): commands in through a non-blocking inbox, state out.

Threads: zenoh runs its callbacks on its own Python threads (one per subscriber or queryable);
the bridge adds one publisher thread. The control loop never waits on any of them:

- ``{prefix}/cmd/pose/<NAME>`` is checked in the subscriber callback by the bridge's mirror of
  the loop's :class:`~motiond.edge.authority.Authority` (holder, token, the session's ``seq``)
  and parsed (~10 µs); an accepted command replaces :meth:`CommandInbox.latest_pose` (a
  reference swap), a rejected one becomes a ``reject`` event and is counted. The bare
  ``{prefix}/cmd/pose`` answers every command with a rejection naming the new key.
- ``{prefix}/cmd/vehicle/<NAME>`` (vehicle specific force and angular velocity) passes the same
  authority and checks, then the cueing (:class:`motiond.cueing.stream.VehicleCueing`, in this
  callback, in sample order) turns it into a pose command delivered like one (docs/hosts.md);
  only where the bridge has a process of its own, so that the loop's process never runs it.
- every service runs only for a query on its exact key: a wildcard query gets a reply that
  names the service and executes nothing.
- ``{prefix}/srv/{engage,park,stop,reset,record,identify}`` and ``{prefix}/sim/{fault,clear}`` become
  :class:`Request` objects in a deque; the loop pops them (:meth:`CommandInbox.pop_request`)
  and answers with ``request.reply({...})``; the queryable's thread waits for that answer
  (``reply_timeout``, 1 s) and sends it as the query's reply.
- ``{prefix}/srv/status`` and ``{prefix}/srv/config`` are answered here from the latest
  :class:`StateSnapshot` and the effective config, without the loop.
- the loop hands over state and events with :meth:`Bridge.offer_state` (store the latest) and
  :meth:`Bridge.offer_event` (append to a deque); the publisher thread publishes the latest
  state at ``state_rate_hz`` on ``{prefix}/state`` and every event on ``{prefix}/events``.
"""

from __future__ import annotations

import contextlib
import copy
import json
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import zenoh

from motiond.config import Config, config_to_mapping
from motiond.config.schema import ZenohConfig
from motiond.edge.authority import Authority
from motiond.edge.protocol import (
    CLIENT_NAME,
    Event,
    PoseCommand,
    Rejection,
    StateSnapshot,
    VehicleCommand,
    event_to_json,
    parse_service_request,
    rejection_event,
    state_to_dict,
    state_to_json,
    to_json,
)

log = logging.getLogger(__name__)

#: how long a queryable waits for the loop's answer (s)
REPLY_TIMEOUT = 1.0
#: how long ``engage`` with a client name waits for that client's liveliness token (s)
TOKEN_WAIT = 0.5
#: ``reject`` events published per second at most; the rest are counted as suppressed
REJECT_EVENTS_PER_S = 20
#: events waiting for the publisher thread at most (the oldest are dropped beyond)
EVENT_QUEUE = 1000
#: denied peers counted by name in ``status`` at most (the rest are counted under "other")
DENIED_PEERS = 64
#: the loop's services (queryables under ``srv/``) and, with the simulated plant, under ``sim/``
LOOP_SERVICES = ("engage", "park", "stop", "reset", "record", "identify")
SIM_SERVICES = {"fault": "sim_fault", "clear": "sim_clear"}
JSON = zenoh.Encoding.APPLICATION_JSON


def _source_id(info: Any) -> str | None:
    """The sender's Zenoh id from a sample's or query's source info, if it gave one (zids are
    not authenticated: for the log, never for a decision)."""
    source = getattr(info, "source_id", None) if info is not None else None
    zid = getattr(source, "zid", None) if source is not None else None
    return str(zid) if zid is not None else None


class BridgeError(RuntimeError):
    """The Zenoh session cannot be opened or declared (bad config, port in use)."""


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    """``top`` merged into a copy of ``base``, recursively for mappings."""
    out = copy.deepcopy(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def session_config(zcfg: ZenohConfig, listen: str | None = None) -> dict[str, Any]:
    """The daemon's Zenoh session config as a mapping (see :func:`zenoh_config`)."""
    embedded = {
        "mode": "peer",
        "listen": {"endpoints": [zcfg.listen]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    merged = _merge(embedded, zcfg.session)
    if listen is not None:
        merged = _merge(merged, {"listen": {"endpoints": [listen]}})
    return merged


def zenoh_config(zcfg: ZenohConfig, listen: str | None = None) -> zenoh.Config:
    """The daemon's Zenoh session config (docs/zenoh.md).

    Embedded default: peer mode, multicast and gossip scouting off, listening on
    ``zcfg.listen``; ``zcfg.session`` (Zenoh's own config keys) is merged on top, for a lab
    network; ``listen`` (the command line's ``--listen``) has the last word on the endpoint.
    """
    try:
        return zenoh.Config.from_json5(json.dumps(session_config(zcfg, listen)))
    except zenoh.ZError as exc:
        raise BridgeError(f"zenoh.session: {exc}") from None


@dataclass(frozen=True, slots=True)
class Request:
    """A service request for the loop: ``kind`` is ``engage``, ``park``, ``stop``, ``reset``,
    ``record``, ``identify``, ``sim_fault`` or ``sim_clear``; ``payload`` its parameters (``{"client": NAME}`` or ``{}``
    for engage, ``{"fault": NAME, ...params}`` for sim_fault, else ``{}``).

    Answer with ``reply({"ok": True, ...})`` or ``reply({"ok": False, "error": "..."})``;
    only the first answer counts and it never blocks. ``deadline`` (``time.monotonic()``, s):
    after it the client has been told that the daemon did not answer, and
    :meth:`CommandInbox.pop_request` discards the request unexecuted.
    """

    kind: str
    payload: dict[str, Any]
    reply: Callable[[dict[str, Any]], None]
    deadline: float = float("inf")


class _Answer:
    """The slot a :class:`Request`'s reply fills; the queryable's thread waits on it."""

    __slots__ = ("answer", "done")

    def __init__(self) -> None:
        self.answer: dict[str, Any] | None = None
        self.done = threading.Event()

    def __call__(self, answer: dict[str, Any]) -> None:
        if self.answer is None:
            self.answer = answer
            self.done.set()


class CommandInbox:
    """What the loop reads each cycle, never blocking.

    The bridge feeds it from zenoh's threads (:meth:`deliver_pose`, :meth:`submit`,
    :meth:`client_appeared`, :meth:`client_vanished`); a loop test can feed it directly.
    """

    __slots__ = ("_clients", "_clients_changed", "_latest", "_requests")

    def __init__(self) -> None:
        self._latest: PoseCommand | None = None
        self._requests: deque[Request] = deque()
        self._clients: set[str] = set()
        self._clients_changed = threading.Condition()

    def latest_pose(self) -> PoseCommand | None:
        """The newest accepted pose command, or None before the first (a reference read)."""
        return self._latest

    def pop_request(self) -> Request | None:
        """The oldest pending request, or None; requests past their deadline are dropped."""
        while True:
            try:
                request = self._requests.popleft()
            except IndexError:
                return None
            if request.deadline == float("inf") or time.monotonic() <= request.deadline:
                return request

    def client_alive(self, name: str) -> bool:
        """Whether the liveliness token ``{prefix}/clients/<name>`` is present now."""
        return name in self._clients

    def clients(self) -> list[str]:
        """Names of the clients whose liveliness token is present, sorted."""
        return sorted(self._clients)

    def deliver_pose(self, command: PoseCommand) -> None:
        """Make ``command`` the latest pose command."""
        self._latest = command

    def submit(self, request: Request) -> None:
        """Queue a request for the loop."""
        self._requests.append(request)

    def client_appeared(self, name: str) -> None:
        """A client's liveliness token appeared."""
        with self._clients_changed:
            self._clients.add(name)
            self._clients_changed.notify_all()

    def client_vanished(self, name: str) -> None:
        """A client's liveliness token disappeared (undeclared, or its session was lost)."""
        with self._clients_changed:
            self._clients.discard(name)
            self._clients_changed.notify_all()

    def wait_for_client(self, name: str, timeout: float) -> bool:
        """Wait up to ``timeout`` (s) for the client's token; True when it is present."""
        with self._clients_changed:
            return self._clients_changed.wait_for(lambda: name in self._clients, timeout)


class Bridge:
    """The daemon's Zenoh session and its entities (docs/zenoh.md); a context manager.

    ``config``: the effective config (``zenoh`` section, the ``envelope`` poses are checked
    against, and what ``srv/config`` replies). ``listen`` overrides the endpoint.
    ``sim_faults``: declare ``sim/fault`` and ``sim/clear`` (the simulated plant only).
    ``t0``: the daemon's start on the ``time.monotonic()`` clock, for the ``t`` of the
    events the bridge makes itself (default: now). ``reply_timeout``: s the loop has to
    answer a request. ``inbox``: where commands and requests go (default: a new
    :class:`CommandInbox`). ``config_mapping``: what ``srv/config`` replies (default:
    ``config_to_mapping(config)``). ``vehicle_cueing``: run ``cmd/vehicle``'s cueing here (only a
    bridge in a process of its own, not the loop's; else vehicle commands are rejected). The
    session is open once the constructor returns; ``close()`` (or
    leaving the ``with`` block, also on an exception) undeclares everything and closes it.
    """

    def __init__(
        self,
        config: Config,
        listen: str | None = None,
        sim_faults: bool = False,
        *,
        t0: float | None = None,
        reply_timeout: float = REPLY_TIMEOUT,
        config_mapping: Mapping[str, Any] | None = None,
        inbox: CommandInbox | None = None,
        vehicle_cueing: bool = False,
    ) -> None:
        self.config = config
        self.prefix = config.zenoh.prefix
        self.endpoints: list[str] = list(
            session_config(config.zenoh, listen).get("listen", {}).get("endpoints", [])
        )
        self.inbox = CommandInbox() if inbox is None else inbox
        self.t0 = time.monotonic() if t0 is None else t0
        self.reply_timeout = reply_timeout
        self._envelope = config.envelope
        self._period = 1.0 / config.zenoh.state_rate_hz
        self._state: StateSnapshot | None = None
        self._events: deque[Event] = deque(maxlen=EVENT_QUEUE)
        self._wake = threading.Event()
        self._stopping = False
        self._closed = False
        self._authority_lock = threading.Lock()
        self.authority = Authority(park_by_any_peer=config.zenoh.park_by_any_peer)
        self._denied_by: dict[str, int] = {}
        self._reject_lock = threading.Lock()
        self._reject_window = 0.0
        self._reject_budget = 0
        self._pending: set[_Answer] = set()
        mapping = config_to_mapping(config) if config_mapping is None else config_mapping
        self._config_reply = to_json({"ok": True, "config": mapping})
        self.counters = {
            "accepted": 0,
            "rejected": 0,
            "suppressed_events": 0,
            "dropped_events": 0,
            "states_published": 0,
            "events_published": 0,
            "requests": 0,
            "timeouts": 0,
            "errors": 0,
            "denied_commands": 0,
            "denied_requests": 0,
            "wildcard_queries": 0,
            "vehicle_accepted": 0,
        }
        self._vehicle: Any = None  # motiond.cueing.stream.VehicleCueing once made
        self._vehicle_lock = threading.Lock()
        self._vehicle_made = threading.Event()  # set once the cueing is made (or failed)
        self._vehicle_off = self._vehicle_refusal(config, vehicle_cueing)
        if self._vehicle_off is not None:
            self._vehicle_made.set()
        else:  # made on a thread of its own, alongside Zenoh's start: imports and warm-up take s
            threading.Thread(
                target=self._make_vehicle_cueing, name="motiond-bridge-cueing", daemon=True
            ).start()
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []
        self._thread: threading.Thread | None = None
        try:
            self._open(zenoh_config(config.zenoh, listen), sim_faults)
        except BaseException:
            self.close()
            raise

    # -- set-up and tear-down ----------------------------------------------------------------

    def _open(self, zconf: zenoh.Config, sim_faults: bool) -> None:
        try:
            self._session = session = zenoh.open(zconf)
        except zenoh.ZError as exc:
            raise BridgeError(f"cannot open Zenoh on {', '.join(self.endpoints)}: {exc}") from None
        p = self.prefix
        try:
            self._state_pub = session.declare_publisher(
                f"{p}/state",
                encoding=JSON,
                express=True,
                congestion_control=zenoh.CongestionControl.DROP,
            )
            self._event_pub = session.declare_publisher(
                f"{p}/events",
                encoding=JSON,
                express=True,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            self._entities += [self._state_pub, self._event_pub]
            self._entities.append(
                session.liveliness().declare_subscriber(
                    f"{p}/clients/*", self._on_client, history=True
                )
            )
            self._entities.append(session.declare_subscriber(f"{p}/cmd/pose/*", self._on_pose))
            self._entities.append(session.declare_subscriber(f"{p}/cmd/pose", self._on_bare_pose))
            self._entities.append(
                session.declare_subscriber(f"{p}/cmd/vehicle/*", self._on_vehicle)
            )
            services = [(f"srv/{name}", name) for name in LOOP_SERVICES]
            if sim_faults:
                services += [(f"sim/{name}", kind) for name, kind in SIM_SERVICES.items()]
            for suffix, kind in services:
                key = f"{p}/{suffix}"
                self._entities.append(
                    session.declare_queryable(key, self._request_handler(kind, key))
                )
            for kind, answer in (("status", self._status), ("config", self._config)):
                self._entities.append(
                    session.declare_queryable(
                        f"{p}/srv/{kind}", self._read_only_handler(kind, answer)
                    )
                )
            # declared last: a client that sees the daemon alive finds every service
            self._entities.append(session.liveliness().declare_token(f"{p}/alive"))
        except zenoh.ZError as exc:
            raise BridgeError(f"cannot declare the motiond keys under {p!r}: {exc}") from None
        self._thread = threading.Thread(
            target=self._publish_loop, name="motiond-bridge-publisher", daemon=True
        )
        self._thread.start()

    def close(self) -> None:
        """Answer pending requests, stop the publisher, undeclare everything, close the session."""
        if self._closed:
            return
        self._closed = True
        for answer in list(self._pending):
            answer({"ok": False, "error": "the daemon is shutting down"})
        self._stopping = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for entity in reversed(self._entities):
            with contextlib.suppress(zenoh.ZError):  # already gone with its session
                entity.undeclare()
        self._entities.clear()
        if self._session is not None:
            try:
                self._session.close()  # type: ignore[no-untyped-call]
            except zenoh.ZError:  # pragma: no cover
                log.exception("motiond bridge: closing the Zenoh session")

    def __enter__(self) -> Bridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the loop's side: non-blocking ------------------------------------------------------

    def offer_state(self, state: StateSnapshot) -> None:
        """Make ``state`` the latest state (published now, and ``status``)."""
        self._state = state
        self._wake.set()

    def offer_event(self, event: Event) -> None:
        """Queue ``event`` for ``{prefix}/events`` (the oldest is dropped beyond EVENT_QUEUE)."""
        if len(self._events) == EVENT_QUEUE:
            self.counters["dropped_events"] += 1
        self._events.append(event)
        self._wake.set()

    def offer_authority(self, session: int, client: str | None, token: str | None) -> None:
        """The loop's word on who holds the platform: ``session`` granted to ``client`` with
        ``token``, or ended (``token`` None). A lock held for a few attribute writes."""
        with self._authority_lock:
            self.authority.update(session, client, token)

    def now(self) -> float:
        """The daemon's clock: s since ``t0`` on ``time.monotonic()``."""
        return time.monotonic() - self.t0

    # -- zenoh's threads ----------------------------------------------------------------------

    def _on_pose(self, sample: zenoh.Sample) -> None:
        received = time.monotonic()
        try:
            key = str(sample.key_expr)
            name = key[len(self.prefix) + len("/cmd/pose/") :]
            payload = sample.payload.to_bytes()
            if CLIENT_NAME.fullmatch(name) is None:
                rejection = Rejection(
                    f"{name[:64]!r} is not a client name: commands go to "
                    f"{self.prefix}/cmd/pose/<NAME>",
                    {"client": name[:64]},
                    denied=True,
                )
            else:
                with self._authority_lock:
                    result = self.authority.decide(name, payload, received, self._envelope)
                    if isinstance(result, PoseCommand):
                        self.inbox.deliver_pose(result)
                        self.counters["accepted"] += 1
                        return
                rejection = result
            self._reject(rejection, key, peer=name[:64] or "?", source_info=sample.source_info)
        except Exception:  # never let a message kill the subscriber
            self._error("pose command")

    @staticmethod
    def _vehicle_refusal(config: Config, vehicle_cueing: bool) -> str | None:
        """Why ``cmd/vehicle`` is refused here, or None when this bridge runs its cueing
        (``vehicle_cueing``: the bridge has a process of its own, :mod:`motiond.edge.process`)."""
        if not config.hosts.vehicle_input:
            return "vehicle commands are off (hosts.vehicle_input: false)"
        if not vehicle_cueing:
            return (
                "vehicle commands need zenoh.bridge_process: true (their cueing runs in the "
                "bridge's process, never in the loop's)"
            )
        return None

    def _make_vehicle_cueing(self) -> None:
        try:
            from motiond.cueing.stream import VehicleCueing  # scipy, osqp: only when on

            self._vehicle = VehicleCueing(self.config)
        except Exception:
            self._vehicle_off = "the cueing could not be made (see the daemon's log)"
            self._error("making the cueing")
        finally:
            self._vehicle_made.set()

    def wait_for_cueing(self, timeout: float) -> bool:
        """Wait until ``cmd/vehicle``'s cueing is made (or failed, or is not run here), at most
        ``timeout`` s; True when it is settled. The bridge process reports itself started
        only then, so that a daemon that answers accepts vehicle commands (docs/hosts.md)."""
        return self._vehicle_made.wait(timeout)

    def _on_vehicle(self, sample: zenoh.Sample) -> None:
        """``{prefix}/cmd/vehicle/<NAME>``: authority and checks as for a pose command, then
        the cueing; the pose command carries the vehicle sample's receive time (staleness)."""
        received = time.monotonic()
        try:
            key = str(sample.key_expr)
            name = key[len(self.prefix) + len("/cmd/vehicle/") :]
            rejection: Rejection
            if CLIENT_NAME.fullmatch(name) is None:
                rejection = Rejection(
                    f"{name[:64]!r} is not a client name: vehicle commands go to "
                    f"{self.prefix}/cmd/vehicle/<NAME>",
                    {"client": name[:64]},
                    denied=True,
                )
            elif self._vehicle is None:
                reason = self._vehicle_off or "the cueing is still starting: try again shortly"
                rejection = Rejection(reason, {})
            else:
                payload = sample.payload.to_bytes()
                with self._vehicle_lock:  # one sample after the other through the cueing
                    with self._authority_lock:
                        result = self.authority.decide_vehicle(name, payload, received)
                    if isinstance(result, VehicleCommand):
                        command = self._vehicle.pose_command(result)
                        if isinstance(command, PoseCommand):
                            self.inbox.deliver_pose(command)
                            self.counters["accepted"] += 1
                            self.counters["vehicle_accepted"] += 1
                            return
                        result = command
                rejection = result
            self._reject(rejection, key, peer=name[:64] or "?", source_info=sample.source_info)
        except Exception:  # never let a message kill the subscriber
            self._error("vehicle command")

    def _on_bare_pose(self, sample: zenoh.Sample) -> None:
        """The old command key: every command on it is rejected, naming the new one."""
        try:
            rejection = Rejection(
                f"commands go to {self.prefix}/cmd/pose/<NAME> (the name the client engaged "
                "with) and carry its session token; this key executes nothing",
                {},
                denied=True,
            )
            self._reject(
                rejection, f"{self.prefix}/cmd/pose", peer="?", source_info=sample.source_info
            )
        except Exception:
            self._error("pose command")

    def _reject(
        self,
        rejection: Rejection,
        source: str,
        peer: str | None = None,
        source_info: Any = None,
    ) -> None:
        """Count a rejection and publish it as a ``reject`` event, at most
        REJECT_EVENTS_PER_S per second (the next one published says how many were not).
        A ``denied`` one is also counted by ``peer`` (the client name it used, or "?") and
        logged, within the same rate limit, with the sender's Zenoh id where it gave one."""
        now = time.monotonic()
        zid = _source_id(source_info)
        with self._reject_lock:
            self.counters["rejected"] += 1
            if rejection.denied:
                kind = "denied_commands" if "/cmd/" in source else "denied_requests"
                self.counters[kind] += 1
                who = peer or "?"
                if who not in self._denied_by and len(self._denied_by) >= DENIED_PEERS:
                    who = "other"
                self._denied_by[who] = self._denied_by.get(who, 0) + 1
            if now - self._reject_window >= 1.0:
                self._reject_window = now
                self._reject_budget = REJECT_EVENTS_PER_S
            if self._reject_budget <= 0:
                self.counters["suppressed_events"] += 1
                return
            self._reject_budget -= 1
            suppressed = self.counters["suppressed_events"]
        if rejection.denied:
            log.warning(
                "motiond bridge: denied %s from peer %s%s: %s",
                source,
                peer or "?",
                f" (zid {zid})" if zid else "",
                rejection.reason,
            )
        event = rejection_event(now - self.t0, rejection, source, suppressed)
        if rejection.denied:
            event.values["denied"] = True
            event.values.setdefault("peer", peer or "?")
            if zid:
                event.values["zid"] = zid
        self.offer_event(event)

    def _exact(self, query: zenoh.Query, key: str) -> bool:
        """Whether ``query`` is for exactly ``key``; else it is answered with what exists and
        nothing runs (a wildcard reaches every queryable it matches, in no fixed order)."""
        asked = str(query.key_expr)
        if asked == key:
            return True
        self.counters["wildcard_queries"] += 1
        self._reply(
            query,
            key,
            {
                "ok": False,
                "error": f"{key} runs only for a query on its exact key; the query {asked!r} "
                "executed nothing",
                "service": key,
            },
        )
        return False

    def _request_handler(self, kind: str, key: str) -> Callable[[zenoh.Query], None]:
        def handle(query: zenoh.Query) -> None:
            try:
                if self._exact(query, key):
                    self._reply(query, key, self._serve(kind, key, query))
            except Exception:
                self._error(key)
                self._reply(query, key, {"ok": False, "error": "internal error in the bridge"})

        return handle

    def _serve(self, kind: str, key: str, query: zenoh.Query) -> dict[str, Any]:
        """Parse a request, hand it to the loop and wait for its answer (on zenoh's thread)."""
        payload = query.payload.to_bytes() if query.payload is not None else None
        params = parse_service_request(kind, payload)
        if isinstance(params, Rejection):
            self._reject(params, key, peer="?", source_info=query.source_info)
            return {"ok": False, "error": params.reason}
        name = params.get("client")
        if name is not None and not self.inbox.wait_for_client(name, TOKEN_WAIT):
            return {
                "ok": False,
                "error": f"client {name!r} has no liveliness token {self.prefix}/clients/{name}: "
                "declare it before engaging",
            }
        answer = _Answer()
        self._pending.add(answer)  # before the check: close() answers every pending request
        self.counters["requests"] += 1
        try:
            if self._closed:
                return {"ok": False, "error": "the daemon is shutting down"}
            deadline = time.monotonic() + self.reply_timeout
            self.inbox.submit(Request(kind, params, answer, deadline))
            if not answer.done.wait(self.reply_timeout):
                self.counters["timeouts"] += 1
                return {"ok": False, "error": "daemon did not answer"}
        finally:
            self._pending.discard(answer)
        result = answer.answer
        if not isinstance(result, dict) or not isinstance(result.get("ok"), bool):
            return {"ok": False, "error": f"the daemon's answer is malformed: {result!r:.80}"}
        if kind == "engage" and result["ok"]:
            session, token = result.get("session"), result.get("token")
            if isinstance(session, int) and isinstance(token, str):
                with self._authority_lock:  # before the client hears of it: its first command
                    self.authority.update(session, name, token)  # finds the grant here
        elif result.get("denied") is True:
            denied = Rejection(str(result.get("error", "denied")), {}, denied=True)
            self._reject(denied, key, peer=name or "?", source_info=query.source_info)
        return result

    def _reply(self, query: zenoh.Query, key: str, answer: dict[str, Any] | bytes) -> None:
        payload = answer if isinstance(answer, bytes) else to_json(answer)
        try:
            query.reply(key, payload, encoding=JSON)
        except zenoh.ZError:  # the querier is gone, or the session is closing
            self.counters["errors"] += 1

    def _read_only_handler(
        self, kind: str, answer: Callable[[], dict[str, Any] | bytes]
    ) -> Callable[[zenoh.Query], None]:
        """``srv/status`` and ``srv/config``: answered here, without the loop."""
        key = f"{self.prefix}/srv/{kind}"

        def handle(query: zenoh.Query) -> None:
            try:
                if not self._exact(query, key):
                    return
                payload = query.payload.to_bytes() if query.payload is not None else None
                params = parse_service_request(kind, payload)
                if isinstance(params, Rejection):
                    self._reject(params, key)
                    self._reply(query, key, {"ok": False, "error": params.reason})
                else:
                    self._reply(query, key, answer())
            except Exception:
                self._error(key)
                self._reply(query, key, {"ok": False, "error": "internal error in the bridge"})

        return handle

    def _status(self) -> dict[str, Any]:
        state = self._state
        if state is None:
            return {"ok": False, "error": "no state yet: the control loop has not started"}
        # a frozen loop leaves its last snapshot behind: one older than ten state periods
        # and 1 s (the development VM stalls up to 50 ms; a loaded one takes 0.3 s from a
        # state to a CLI's status) is no answer for the loop.
        # The stamp is the daemon's wall clock, on this host.
        age = time.time() - state.stamp
        if not age <= max(10.0 * self._period, 1.0):
            return {
                "ok": False,
                "error": f"loop not responding (last state {age * 1e3:.0f} ms ago)",
                "mode": state.mode,
            }
        return {"ok": True, **state_to_dict(state), "bridge": self.statistics()}

    def _config(self) -> bytes:
        return self._config_reply

    def _on_client(self, sample: zenoh.Sample) -> None:
        try:
            name = str(sample.key_expr).rsplit("/", 1)[-1]
            if sample.kind == zenoh.SampleKind.PUT:
                self.inbox.client_appeared(name)
            else:
                self.inbox.client_vanished(name)
        except Exception:
            self._error("client liveliness")

    def _error(self, where: str) -> None:
        self.counters["errors"] += 1
        log.exception("motiond bridge: error in %s", where)

    def statistics(self) -> dict[str, Any]:
        """The bridge's counters, the denied peers by name, the holder and the clients
        present (the ``bridge`` field of status)."""
        with self._reject_lock:
            denied_by = dict(self._denied_by)
        with self._authority_lock:
            authority = self.authority.snapshot()
        return {
            **self.counters,
            "denied_by": denied_by,
            "authority": authority,
            "clients": self.inbox.clients(),
        }

    # -- the publisher thread -----------------------------------------------------------------

    def _publish_loop(self) -> None:
        """A state as soon as it is offered (the loop offers at ``state_rate_hz``; an
        offer within 0.9 of a period of the last publication waits, to keep that rate), events as soon as offered."""
        min_interval = 0.9 * self._period
        last = -math.inf
        published: StateSnapshot | None = None
        while not self._stopping:
            self._wake.wait(self._period)
            self._wake.clear()
            try:
                self._flush_events()
                state = self._state
                if state is not None and state is not published:
                    hold = last + min_interval - time.monotonic()
                    if hold > 0.0:
                        time.sleep(hold)
                        state = self._state
                    if state is not None:
                        self._state_pub.put(state_to_json(state))
                        self.counters["states_published"] += 1
                        published = state
                        last = time.monotonic()
            except Exception:
                self._error("publisher")
        try:
            self._flush_events()
        except Exception:  # pragma: no cover - session trouble at shutdown
            self._error("publisher")

    def _flush_events(self) -> None:
        while True:
            try:
                event = self._events.popleft()
            except IndexError:
                return
            self._event_pub.put(event_to_json(event))
            self.counters["events_published"] += 1
