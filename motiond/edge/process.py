"""The Zenoh bridge in a process of its own (issue #4): the loop shares no interpreter, and so
no GIL, with Zenoh's callbacks.

The same surface as :class:`motiond.edge.bridge.Bridge` for the daemon (``inbox.latest_pose()``,
``inbox.pop_request()``, ``inbox.client_alive()``, ``offer_state()``, ``offer_event()``,
``close()``), over hand-offs that never block the loop:

- the latest pose command and the latest state each sit in a shared-memory slot guarded by a
  sequence counter (a seqlock: one writer, readers retry a torn read and never wait);
- requests, their replies, events and client liveliness changes go through
  ``multiprocessing`` queues (rare; ``put`` hands the pickling to a feeder thread).

The child process runs the ordinary :class:`~motiond.edge.bridge.Bridge` with an inbox that forwards.
It exits when told to, or when the daemon's process disappears.
"""

from __future__ import annotations

import itertools
import logging
import math
import multiprocessing as mp
import os
import queue
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motiond.config import Config
from motiond.edge.bridge import Bridge, BridgeError, CommandInbox, Request
from motiond.edge.protocol import (
    LOAD_SIZE,
    Event,
    PoseCommand,
    StateSnapshot,
    pack_load,
    unpack_load,
)
from safety.rules import TRIP_NAMES
from safety.shm import Seqlock

Array = NDArray[np.float64]

MODES = ("safe", "engaging", "engaged", "holding", "parking", "fault")
LOOP_KEYS = (
    "rate_hz",
    "period_error_p99_s",
    "compute_p50_s",
    "overruns",
    "command_tracked_cycles",
    "command_shaped_cycles",
    "command_boxed_cycles",
)
LOOP_COUNTS = (
    "overruns",
    "command_tracked_cycles",
    "command_shaped_cycles",
    "command_boxed_cycles",
)
# pose slot: pose 6, velocity 6, has velocity, seq (nan: none), stamp (nan: none), received,
# session (the engagement it was accepted for; exact in a float up to 2**53)
POSE_SIZE = 17
# state slot: t, stamp, seq, mode, isolation, fk_iterations, fk_residual, condition, supply,
# temperature, trips (bit k: TRIP_NAMES[k]), 8 arrays of 6, loop 4, identification
STATE_SCALARS = 11
# identification: LOAD_SIZE floats (motiond.edge.protocol.pack_load)
STATE_SIZE = STATE_SCALARS + 8 * 6 + len(LOOP_KEYS) + LOAD_SIZE
#: s the child waits for cmd/vehicle's cueing (imports, warm-up) before it reports started
CUEING_STARTUP_TIMEOUT = 15.0
#: s the parent waits for the child's report: its start, Zenoh's and the cueing's wait
STARTUP_TIMEOUT = 30.0 + CUEING_STARTUP_TIMEOUT
#: s the child waits for a state or an event before it checks whether it should stop
FORWARD_WAIT = 0.05


# --- the loop's side -------------------------------------------------------------------------


class RemoteInbox:
    """The loop's view of the child's inbox: the same methods as :class:`CommandInbox`."""

    def __init__(self, pose: Seqlock, requests: Any, replies: Any, clients: Any) -> None:
        self._pose = pose
        self._requests = requests
        self._replies = replies
        self._clients_queue = clients
        self._buffer = np.zeros(POSE_SIZE)
        self._seq = 0.0
        self._latest: PoseCommand | None = None
        self._clients: set[str] = set()

    def latest_pose(self) -> PoseCommand | None:
        """The newest accepted pose command (a new object only when a new one arrived)."""
        seq = self._pose.sequence
        if seq == self._seq or int(seq) % 2:
            return self._latest
        got = self._pose.read(self._buffer)
        if got < 0:
            return self._latest
        self._seq = got
        b = self._buffer
        pose = b[0:6].copy()
        pose.setflags(write=False)
        velocity = None
        if b[12] > 0.5:
            velocity = b[6:12].copy()
            velocity.setflags(write=False)
        self._latest = PoseCommand(
            pose,
            velocity,
            None if math.isnan(b[13]) else int(b[13]),
            None if math.isnan(b[14]) else float(b[14]),
            float(b[15]),
            int(b[16]),
        )
        return self._latest

    def pop_request(self) -> Request | None:
        """The oldest pending request, or None (requests past their deadline are dropped)."""
        while True:
            try:
                ident, kind, payload, deadline = self._requests.get_nowait()
            except queue.Empty:
                return None
            if time.monotonic() <= deadline:
                return Request(kind, payload, self._answer(ident), deadline)

    def _answer(self, ident: int) -> Any:
        def reply(answer: dict[str, Any]) -> None:
            self._replies.put((ident, answer))

        return reply

    def client_alive(self, name: str) -> bool:
        """Whether the client's liveliness token is present (as the child last reported)."""
        while True:
            try:
                present, who = self._clients_queue.get_nowait()
            except queue.Empty:
                break
            if present:
                self._clients.add(who)
            else:
                self._clients.discard(who)
        return name in self._clients


class BridgeProcess:
    """:class:`~motiond.edge.bridge.Bridge` run in a child process; a context manager."""

    def __init__(
        self,
        config: Config,
        listen: str | None = None,
        sim_faults: bool = False,
        *,
        config_mapping: Mapping[str, Any] | None = None,
        t0: float | None = None,
    ) -> None:
        ctx = mp.get_context("spawn")
        self._pose = Seqlock(POSE_SIZE)
        self._state = Seqlock(STATE_SIZE)
        self._requests: Any = ctx.Queue()
        self._replies: Any = ctx.Queue()
        self._events: Any = ctx.Queue()
        self._clients: Any = ctx.Queue()
        self._status: Any = ctx.Queue()
        self._authority: Any = ctx.Queue()
        self._stop = ctx.Event()
        self._ready = ctx.Semaphore(0)  # released on every state and event: wakes the child
        self._values = np.zeros(STATE_SIZE)
        self._closed = False
        self.inbox = RemoteInbox(self._pose, self._requests, self._replies, self._clients)
        self.process = ctx.Process(
            target=_child_main,
            args=(
                config,
                listen,
                sim_faults,
                dict(config_mapping) if config_mapping is not None else None,
                time.monotonic() if t0 is None else t0,
                self._pose.name,
                self._state.name,
                (
                    self._requests,
                    self._replies,
                    self._events,
                    self._clients,
                    self._status,
                    self._authority,
                ),
                self._stop,
                self._ready,
                os.getpid(),
            ),
            name="motiond-bridge",
            daemon=True,
        )
        self.process.start()
        deadline = time.monotonic() + STARTUP_TIMEOUT
        status: Any = None
        while status is None:
            try:
                status = self._status.get(timeout=0.1)
            except queue.Empty:
                if not self.process.is_alive() or time.monotonic() > deadline:
                    code = self.process.exitcode
                    self.close()
                    raise BridgeError(
                        f"the bridge process did not start (exit code {code})"
                    ) from None
        if status != "ready":
            self.close()
            raise BridgeError(str(status))

    @property
    def alive(self) -> bool:
        """The child process is running (``is_alive`` reaps it without blocking)."""
        return not self._closed and self.process.is_alive()

    @property
    def exitcode(self) -> int | None:
        """The child's exit code (negative: killed by that signal), None while it runs."""
        return self.process.exitcode

    def offer_state(self, state: StateSnapshot) -> None:
        """Publish the latest state (a copy into shared memory: a few µs, never blocks)."""
        v = self._values
        v[0] = state.t
        v[1] = state.stamp
        v[2] = state.seq
        v[3] = MODES.index(state.mode)
        v[4] = 1.0 if state.isolation else 0.0
        v[5] = state.fk_iterations
        v[6] = state.fk_residual
        v[7] = state.condition
        v[8] = state.supply_pressure
        v[9] = state.fluid_temperature_c
        v[10] = float(
            sum(1 << TRIP_NAMES.index(name) for name in state.trips if name in TRIP_NAMES)
        )
        i = STATE_SCALARS
        for arr in (
            state.pose,
            state.setpoint,
            state.twist,
            state.lengths,
            state.length_setpoints,
            state.pressure_diff,
            state.spool_command,
            state.spool_feedback,
        ):
            v[i : i + 6] = arr
            i += 6
        for key in LOOP_KEYS:
            v[i] = float(state.loop.get(key, 0.0))
            i += 1
        pack_load(state.identification, v[i : i + LOAD_SIZE])
        self._state.write(v)
        self._ready.release()

    def offer_event(self, event: Event) -> None:
        """Queue an event for publication (never blocks)."""
        self._events.put((event.t, event.kind, event.reason, dict(event.values)))
        self._ready.release()

    def offer_authority(self, session: int, client: str | None, token: str | None) -> None:
        """The loop's word on who holds the platform (see :meth:`Bridge.offer_authority`);
        rare (at engage and when it ends), never blocks."""
        self._authority.put((session, client, token))
        self._ready.release()

    def close(self) -> None:
        """Stop the child (it closes its Zenoh session) and free the shared memory."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self.process.join(timeout=10.0)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=5.0)
        for q in (
            self._requests,
            self._replies,
            self._events,
            self._clients,
            self._status,
            self._authority,
        ):
            q.cancel_join_thread()
            q.close()
        self._pose.close()
        self._state.close()

    def __enter__(self) -> BridgeProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- the child's side ------------------------------------------------------------------------


class _ForwardingInbox(CommandInbox):
    """The child's inbox: everything the bridge delivers also goes to the loop's process."""

    def __init__(self, pose: Seqlock, requests: Any, clients: Any) -> None:
        super().__init__()
        self._slot = pose
        self._requests_out = requests
        self._clients_out = clients
        self._values = np.zeros(POSE_SIZE)
        self._ids = itertools.count(1)
        self.pending: dict[int, Request] = {}
        self._lock = threading.Lock()

    def deliver_pose(self, command: PoseCommand) -> None:
        super().deliver_pose(command)
        v = self._values
        v[0:6] = command.pose
        if command.velocity is not None:
            v[6:12] = command.velocity
            v[12] = 1.0
        else:
            v[6:12] = 0.0
            v[12] = 0.0
        v[13] = math.nan if command.seq is None else float(command.seq)
        v[14] = math.nan if command.stamp is None else command.stamp
        v[15] = command.received
        v[16] = float(command.session)
        self._slot.write(v)

    def submit(self, request: Request) -> None:
        ident = next(self._ids)
        with self._lock:
            self.pending[ident] = request
        self._requests_out.put((ident, request.kind, request.payload, request.deadline))

    def answer(self, ident: int, reply: dict[str, Any]) -> None:
        with self._lock:
            request = self.pending.pop(ident, None)
        if request is not None:
            request.reply(reply)

    def client_appeared(self, name: str) -> None:
        super().client_appeared(name)
        self._clients_out.put((True, name))

    def client_vanished(self, name: str) -> None:
        super().client_vanished(name)
        self._clients_out.put((False, name))


def _snapshot(v: Array) -> StateSnapshot:
    arrays = [v[STATE_SCALARS + 6 * k : STATE_SCALARS + 6 * (k + 1)].copy() for k in range(8)]
    i = STATE_SCALARS + 48
    loop: dict[str, float | int] = {k: float(v[i + j]) for j, k in enumerate(LOOP_KEYS)}
    for key in LOOP_COUNTS:
        loop[key] = int(loop[key])
    load = unpack_load(v[i + len(LOOP_KEYS) : i + len(LOOP_KEYS) + LOAD_SIZE])
    return StateSnapshot(
        t=float(v[0]),
        stamp=float(v[1]),
        seq=int(v[2]),
        mode=MODES[int(v[3])],
        pose=arrays[0],
        setpoint=arrays[1],
        twist=arrays[2],
        lengths=arrays[3],
        length_setpoints=arrays[4],
        pressure_diff=arrays[5],
        spool_command=arrays[6],
        spool_feedback=arrays[7],
        supply_pressure=float(v[8]),
        fluid_temperature_c=float(v[9]),
        isolation=bool(v[4] > 0.5),
        trips=[name for k, name in enumerate(TRIP_NAMES) if int(v[10]) >> k & 1],
        fk_iterations=int(v[5]),
        fk_residual=float(v[6]),
        condition=float(v[7]),
        loop=loop,
        identification=load,
    )


def _child_main(
    config: Config,
    listen: str | None,
    sim_faults: bool,
    config_mapping: dict[str, Any] | None,
    t0: float,
    pose_name: str,
    state_name: str,
    queues: tuple[Any, Any, Any, Any, Any, Any],
    stop: Any,
    ready: Any,
    parent: int,
) -> None:
    """The bridge process: run the Bridge, forward both ways until told to stop."""
    requests, replies, events, clients, status, authority = queues
    pose = Seqlock(POSE_SIZE, pose_name)
    state = Seqlock(STATE_SIZE, state_name)
    inbox = _ForwardingInbox(pose, requests, clients)
    try:
        bridge = Bridge(
            config,
            listen,
            sim_faults,
            t0=t0,
            config_mapping=config_mapping,
            inbox=inbox,
            vehicle_cueing=True,  # this process is not the loop's: cmd/vehicle's cueing runs here
        )
    except Exception as exc:  # the loop's process raises it
        status.put(str(exc))
        pose.close()
        state.close()
        return
    if not bridge.wait_for_cueing(CUEING_STARTUP_TIMEOUT):  # vehicle commands wait for it
        logging.getLogger(__name__).warning(
            "cmd/vehicle's cueing not ready after %.0f s: vehicle commands are rejected until "
            "it is",
            CUEING_STARTUP_TIMEOUT,
        )
    status.put("ready")

    def answer_replies() -> None:
        while not stop.is_set():
            try:
                ident, reply = replies.get(timeout=0.1)
            except queue.Empty:
                continue
            except (EOFError, OSError):
                return
            inbox.answer(ident, reply)

    answering = threading.Thread(target=answer_replies, name="bridge-replies", daemon=True)
    answering.start()
    buffer = np.zeros(STATE_SIZE)
    last_seq = -1.0
    try:
        with bridge:
            while not stop.is_set() and os.getppid() == parent:
                ready.acquire(timeout=FORWARD_WAIT)  # a state or an event was handed over
                try:
                    item = events.get_nowait()
                    while True:
                        t, kind, reason, values = item
                        bridge.offer_event(Event(t=t, kind=kind, reason=reason, values=values))
                        item = events.get_nowait()
                except queue.Empty:
                    pass
                except (EOFError, OSError):
                    break
                try:
                    while True:
                        bridge.offer_authority(*authority.get_nowait())
                except queue.Empty:
                    pass
                except (EOFError, OSError):
                    break
                seq = state.read(buffer)
                if seq > 0 and seq != last_seq:
                    last_seq = seq
                    bridge.offer_state(_snapshot(buffer))
    finally:
        stop.set()
        answering.join(timeout=1.0)
        pose.close()
        state.close()
