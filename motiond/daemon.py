"""``motiond run``: the daemon (docs/control.md, §5, §7): driver, controller, loop and Zenoh bridge.

The loop thread runs :class:`~motiond.controller.Controller` on absolute deadlines; the
Zenoh bridge runs on its own threads and meets the loop only through non-blocking hand-offs
(the inbox's latest command and request deque, the latest state snapshot, the event deque).
A side thread logs events and keeps the TTY status line, so the loop never waits on the
network or on logging. SIGINT/SIGTERM park the platform, then the daemon exits 0.
"""

from __future__ import annotations

import collections
import faulthandler
import math
import os
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from types import FrameType
from typing import Any

import numpy as np
import structlog
from numpy.typing import NDArray

from drivers import DriverInputs, DriverOutputs, FaultInjector, open_driver
from motiond.config import Config, config_to_mapping
from motiond.controller import Controller, safety_limits
from motiond.demos import Demo, demo_named
from motiond.edge.protocol import Event, LoadSnapshot, StateSnapshot
from motiond.loop import LoopStats, RealtimeOptions, RealtimeSetup, run_fixed_rate
from motiond.recorder import FlightRecorder
from safety.modes import Mode
from safety.shm import slot_name
from safety.watchdog import INPUT_SIZE, WatchdogLink, WatchdogStatus, pack_inputs

#: how long another thread may hold the GIL once the loop asks for it (s)
GIL_SWITCH_INTERVAL = 0.0001
#: longest a shutdown park may take before the daemon gives up and drops isolation (s);
#: systemd's TimeoutStopSec (systemd/motiond.service) must be longer
SHUTDOWN_PARK_TIMEOUT = 120.0
#: cycles between two checks that the helper processes (the bridge) are alive
HELPER_CHECK_EVERY = 10


@dataclass(slots=True)
class RunOptions:
    """Command-line options of ``motiond run``."""

    listen: str | None = None
    duration: float | None = None
    demo: str | None = None
    status_line: bool = True


def configure_logging(tty: bool) -> Any:
    """structlog: readable console lines on a TTY, JSON lines otherwise (journald)."""
    processors: list[Any] = [
        structlog.processors.add_log_level,
        structlog.processors.TimeStamper(fmt="iso"),
    ]
    renderer: Any = structlog.dev.ConsoleRenderer() if tty else structlog.processors.JSONRenderer()
    structlog.configure(
        processors=[*processors, renderer],
        wrapper_class=structlog.make_filtering_bound_logger(20),
        logger_factory=structlog.PrintLoggerFactory(sys.stderr),
        cache_logger_on_first_use=True,
    )
    return structlog.get_logger("motiond")


def watchdog_inputs(
    values: NDArray[np.float64], heartbeat: float, isolation_request: bool, inputs: DriverInputs
) -> NDArray[np.float64]:
    """Fill ``values`` (the watchdog's inputs slot, :data:`safety.watchdog.INPUT_SIZE`) with the
    heartbeat, the loop's isolation request and this cycle's driver inputs; returns it."""
    sw = inputs.switches
    return pack_inputs(
        values,
        heartbeat,
        isolation_request,
        inputs.stamp,
        inputs.actuator_lengths,
        inputs.pressure_diff,
        inputs.supply_pressure,
        inputs.fluid_temperature_c,
        sw.chicken,
        sw.actuator_limit,
        sw.platform_limit,
        len(inputs.frame_faults),
    )


class CommandLatency:
    """Times from a pose command to the valve command it changes (s), kept for the summary.

    ``received``: from its arrival at the bridge (monotonic); ``sent``: from the client's own
    ``stamp`` (wall clock, meaningful for a client on the same host).
    """

    SIZE = 200_000

    def __init__(self) -> None:
        self.received = np.zeros(self.SIZE)
        self.sent = np.full(self.SIZE, np.nan)
        self.count = 0

    def record(self, command: Any, out_monotonic: float, out_wall: float) -> None:
        i = self.count % self.SIZE
        self.received[i] = out_monotonic - command.received
        self.sent[i] = out_wall - command.stamp if command.stamp is not None else np.nan
        self.count += 1

    def summary(self) -> dict[str, float | int]:
        n = min(self.count, self.SIZE)
        if n == 0:
            return {"commands": 0}
        out: dict[str, float | int] = {"commands": self.count}
        for name, data in (("received", self.received[:n]), ("sent", self.sent[:n])):
            data = data[np.isfinite(data)]
            if data.size:
                p50, p99 = np.percentile(data, [50, 99])
                out[f"command_latency_{name}_p50_s"] = float(p50)
                out[f"command_latency_{name}_p99_s"] = float(p99)
                out[f"command_latency_{name}_max_s"] = float(data.max())
        return out


class _Notifier:
    """systemd notifications (READY, WATCHDOG, STOPPING); silent outside systemd."""

    def __init__(self) -> None:
        try:
            import sdnotify

            self._n: Any = sdnotify.SystemdNotifier()
        except ImportError:  # pragma: no cover - declared dependency
            self._n = None
        usec = os.environ.get("WATCHDOG_USEC")
        self.watchdog_interval = int(usec) / 2e6 if usec and usec.isdigit() else math.inf

    def notify(self, state: str) -> None:
        if self._n is not None:
            self._n.notify(state)


class Daemon:
    """Everything ``motiond run`` wires together."""

    def __init__(self, config: Config, options: RunOptions) -> None:
        self.config = config
        self.options = options
        self.log = configure_logging(sys.stderr.isatty())
        self.controller = Controller(config, watchdog=True)
        self.driver = open_driver(config.driver.name, config, **config.driver.options)
        # the isolation enable the watchdog process owns (docs/watchdog.md)
        self.enable_sink = self.driver.enable_sink()
        self.watchdog: WatchdogLink | None = None
        self._watchdog_status = WatchdogStatus()
        self._watchdog_values = np.zeros(INPUT_SIZE)
        # the last 70 s of cycles, so a 60 s benchmark run is summarised whole
        self.stats = LoopStats(size=max(int(config.loop.rate_hz * 70), 1000))
        self.demo: Demo | None = demo_named(options.demo, config) if options.demo else None
        self.notifier = _Notifier()
        self._stop_requested = threading.Event()
        self._side_events: collections.deque[Event] = collections.deque(maxlen=10_000)
        self._latest_state: StateSnapshot | None = None
        self._last_command: object | None = None
        self._authority_offered: tuple[int, bool] = (0, False)
        self._state_every = max(round(config.loop.rate_hz / config.zenoh.state_rate_hz), 1)
        self._cycle = 0
        self._seq = 0
        self._start = 0.0
        self._wall_offset = 0.0
        self._deadline: float | None = None
        self._shutdown_started: float | None = None
        self._last_watchdog = 0.0
        self._bridge_lost = False
        self._loop_summary: dict[str, Any] = {}
        self.latency = CommandLatency()
        self.recorder = FlightRecorder.from_config(config, self.log, config_to_mapping(config))

    # --- signal handling -----------------------------------------------------------------

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        del frame
        self._stop_requested.set()

    # --- the cycle -----------------------------------------------------------------------

    def _snapshot(self, now: float) -> StateSnapshot:
        st = self.controller.state
        self._seq += 1
        return StateSnapshot(
            t=now - self._start,
            stamp=now + self._wall_offset,
            seq=self._seq,
            mode=self.controller.mode.value,
            pose=st.pose.copy(),
            setpoint=st.setpoint.copy(),
            twist=st.twist.copy(),
            lengths=st.lengths.copy(),
            length_setpoints=st.length_setpoints.copy(),
            pressure_diff=st.pressure_diff.copy(),
            spool_command=st.spool_command.copy(),
            spool_feedback=st.spool_feedback.copy(),
            supply_pressure=st.supply_pressure,
            fluid_temperature_c=st.fluid_temperature_c,
            isolation=st.isolation,
            trips=sorted(self.controller.modes.latched),
            fk_iterations=st.fk_iterations,
            fk_residual=st.fk_residual,
            condition=st.condition,
            loop=self._loop_summary,
            identification=LoadSnapshot(
                status=st.identification_status.partition(":")[0],
                reason_code=st.identification_reason_code,
                reason_value=st.identification_reason_value,
                mass=st.identified_mass,
                mass_std=st.identified_mass_std,
                com=st.identified_com.copy(),
                com_std=st.identified_com_std.copy(),
                inertia=st.identified_inertia.copy(),
                inertia_std=st.identified_inertia_std.copy(),
                friction=st.identified_friction,
                friction_std=st.identified_friction_std,
                residual=st.identification_residual,
                applied_mass=st.applied_mass,
                applied_com=st.applied_com.copy(),
                applied_inertia=st.applied_inertia.copy(),
                maneuver=st.identification_maneuver,
                friction_status=st.identification_friction_status,
                leg_speed=st.identification_leg_speed.copy(),
                leg_stroke=st.identification_leg_stroke.copy(),
            ),
        )

    def _cycle_once(self, now: float, overran: bool, bridge: Any) -> float | None:
        ctl = self.controller
        t0 = time.monotonic()
        inputs = self.driver.read()
        io_time = time.monotonic() - t0
        if (
            bridge is not None
            and not self._bridge_lost
            and self._cycle % HELPER_CHECK_EVERY == 0
            and not getattr(bridge, "alive", True)
        ):
            self._bridge_lost = True  # nobody can reach the daemon: as a lost client
            code = getattr(bridge, "exitcode", None)
            ctl.helper_lost(now, "network bridge", f"its process exited (code {code})")
        if self._bridge_lost:
            bridge = None
        inbox = bridge.inbox if bridge is not None else None
        new_command = None
        if inbox is not None:
            cmd = inbox.latest_pose()
            if cmd is not None and cmd is not self._last_command:
                self._last_command = cmd
                sent = None if cmd.stamp is None else cmd.stamp - self._wall_offset
                # the loop verifies the holder: only the current session's commands count
                if ctl.command(cmd.pose, cmd.velocity, cmd.received, sent, cmd.session):
                    new_command = cmd
            request = inbox.pop_request()
            if request is not None:
                self._answer(request, now, bridge)
            if (
                ctl.client is not None
                and self._cycle % 10 == 0
                and not inbox.client_alive(ctl.client)
            ):
                ctl.client_lost(now)
        if self.demo is not None:
            self.demo.tick(ctl, now - self._start, now)
        if self._stop_requested.is_set() and self._shutdown_started is None:
            self._shutdown_started = now
            ctl.request("park", {}, now)
        watchdog = self.watchdog
        status = watchdog.read_status(self._watchdog_status) if watchdog is not None else None
        outputs = ctl.cycle(inputs, now, overran, status)
        if watchdog is not None:  # heartbeat, isolation request and inputs: a copy, no waiting
            watchdog.offer(
                watchdog_inputs(
                    self._watchdog_values, float(self._cycle + 1), outputs.isolation, inputs
                )
            )
        t1 = time.monotonic()
        self.driver.write(outputs)
        t2 = time.monotonic()
        ctl.written(t2)  # the trips' latency: sample stamp -> output written
        io_time += t2 - t1
        if (
            new_command is not None
        ):  # docs/benchmarks.md: a pose command to the first valve command it changes
            self.latency.record(new_command, t2, t2 + self._wall_offset)
        self.recorder.capture(now - self._start, now + self._wall_offset, ctl, overran)
        for kind, reason, values in ctl.events:
            event = Event(t=now - self._start, kind=kind, reason=reason, values=values)
            self._side_events.append(event)
            self.recorder.event(event)  # a trip starts a recording (docs/recorder.md)
            if bridge is not None:
                bridge.offer_event(event)
        ctl.events.clear()
        auth = ctl.authority
        if bridge is not None and (auth.session, auth.held) != self._authority_offered:
            self._authority_offered = (auth.session, auth.held)  # granted or ended: tell the edge
            bridge.offer_authority(auth.session, auth.holder, auth.token)
        self._cycle += 1
        if self._cycle % self._state_every == 0:
            snap = self._snapshot(now)
            self._latest_state = snap
            if bridge is not None:
                bridge.offer_state(snap)
        if now - self._last_watchdog >= self.notifier.watchdog_interval:
            self._last_watchdog = now
            self.notifier.notify("WATCHDOG=1")
        return None if self._finished(now) else io_time

    def _answer(self, request: Any, now: float, bridge: Any) -> None:
        """Serve one request; whatever it raises becomes its ``ok: false`` reply, the
        traceback goes to the log through the side thread, and the loop goes on."""
        try:
            reply = self._serve(request.kind, request.payload, now)
        except Exception as exc:
            line = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
            reply = {"ok": False, "error": f"internal error in {request.kind}: {line}"}
            event = Event(
                t=now - self._start,
                kind="warning",
                reason=reply["error"],
                values={"name": "request_error", "request": request.kind},
            )
            if bridge is not None:
                bridge.offer_event(event)
            self._side_events.append(
                Event(
                    event.t,
                    event.kind,
                    event.reason,
                    {**event.values, "traceback": traceback.format_exc()},
                )
            )
        try:
            request.reply(reply)
        except Exception:
            self._side_events.append(
                Event(
                    t=now - self._start,
                    kind="warning",
                    reason=f"internal error replying to {request.kind}",
                    values={"name": "request_error", "traceback": traceback.format_exc()},
                )
            )

    def _serve(self, kind: str, payload: dict[str, Any], now: float) -> dict[str, Any]:
        if kind == "record":
            return self.recorder.request()
        if kind in ("sim_fault", "sim_clear"):
            if not isinstance(self.driver, FaultInjector):
                return {"ok": False, "error": f"driver {self.driver.name!r} cannot inject faults"}
            try:
                if kind == "sim_clear":
                    self.driver.clear_faults()
                    return {"ok": True}
                name = payload.get("fault")
                params = {k: v for k, v in payload.items() if k != "fault"}
                return {"ok": True, "injected": self.driver.inject_fault(str(name), params)}
            except ValueError as exc:
                return {"ok": False, "error": str(exc)}
        return self.controller.request(kind, payload, now, remote=True)

    def _finished(self, now: float) -> bool:
        mode = self.controller.mode
        if self._shutdown_started is not None:
            if mode in (Mode.SAFE, Mode.FAULT):
                return True
            if now - self._shutdown_started > SHUTDOWN_PARK_TIMEOUT:
                self._give_up_park(now)
                return True
            return False
        if self._deadline is not None and now >= self._deadline:
            self._stop_requested.set()
        return bool(
            self.demo is not None and self.demo.finished and mode in (Mode.SAFE, Mode.FAULT)
        )

    def _give_up_park(self, now: float) -> None:
        """The shutdown park did not finish in time: isolation off and spools 0, written by
        the daemon itself (the platform locks where it is), and said so in the log."""
        self.driver.write(DriverOutputs())
        self._side_events.append(
            Event(
                t=now - self._start,
                kind="warning",
                reason=f"shutdown park not finished after {SHUTDOWN_PARK_TIMEOUT:g} s: "
                "isolation off",
                values={"name": "shutdown_park_timeout", "mode": self.controller.mode.value},
            )
        )

    # --- the side thread -----------------------------------------------------------------

    def _loop_figures(self, last: int | None = None) -> dict[str, Any]:
        """The loop's timing (over the ``last`` cycles, or all buffered) and the command path's
        regime counts: the status's ``loop`` and the stop line (docs/zenoh.md)."""
        return {
            **self.stats.summary(self.config.loop.rate_hz, last=last),
            **self.controller.command_path_cycles(),
        }

    def _side(self, done: threading.Event) -> None:
        tty = self.options.status_line and sys.stdout.isatty()
        last_status = 0.0
        last_summary = 0.0
        while not done.wait(0.05):
            now = time.monotonic()
            if now - last_summary >= 1.0:  # percentiles here, off the loop's thread
                last_summary = now
                rate = self.config.loop.rate_hz
                self._loop_summary = self._loop_figures(last=int(rate * 10))
            while self._side_events:
                ev = self._side_events.popleft()
                self.log.info(ev.kind, reason=ev.reason, t=round(ev.t, 4), **ev.values)
            snap = self._latest_state
            if tty and snap is not None and now - last_status > 0.2:
                last_status = now
                p = snap.pose
                loop = snap.loop
                sys.stdout.write(
                    f"\r{snap.mode:9s} x {p[0]:+.3f} y {p[1]:+.3f} z {p[2]:+.3f} m "
                    f"r {math.degrees(p[3]):+6.2f} p {math.degrees(p[4]):+6.2f} "
                    f"y {math.degrees(p[5]):+6.2f} deg | err p99 "
                    f"{loop.get('period_error_p99_s', 0) * 1e6:5.0f} us compute p50 "
                    f"{loop.get('compute_p50_s', 0) * 1e6:4.0f} us overruns {loop.get('overruns', 0)}  "
                )
                sys.stdout.flush()
        while self._side_events:  # what the last cycles left
            ev = self._side_events.popleft()
            self.log.info(ev.kind, reason=ev.reason, t=round(ev.t, 4), **ev.values)
        if tty:
            sys.stdout.write("\n")

    # --- run -------------------------------------------------------------------------------

    def run(self) -> int:
        from motiond.edge.bridge import Bridge
        from motiond.edge.process import BridgeProcess

        bridge_class: Any = BridgeProcess if self.config.zenoh.bridge_process else Bridge
        cfg = self.config
        period = 1.0 / cfg.loop.rate_hz
        self._loop_summary = self._loop_figures()
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        # `kill -USR1 PID` writes every thread's stack to the log: for a daemon that seems stuck
        faulthandler.register(signal.SIGUSR1, all_threads=True)
        done = threading.Event()
        side = threading.Thread(target=self._side, args=(done,), name="motiond-side", daemon=True)
        try:
            self._start = time.monotonic()
            self._wall_offset = time.time() - self._start
            with bridge_class(
                cfg,
                listen=self.options.listen,
                sim_faults=isinstance(self.driver, FaultInjector),
                config_mapping=config_to_mapping(cfg),
                t0=self._start,
            ) as bridge:
                # after the bridge: a bad endpoint or a port in use is the one line the user sees
                self.watchdog = self._start_watchdog()
                self.recorder.start_writer()  # before SCHED_FIFO: the writer process stays out
                self._helper_threads_priority()
                side.start()
                self.recorder.start()
                if self.options.duration is not None:
                    self._deadline = self._start + self.options.duration
                self.log.info(
                    "started",
                    mode=self.controller.mode.value,
                    driver=self.driver.describe(),
                    listen=self.options.listen or cfg.zenoh.listen,
                    rate_hz=cfg.loop.rate_hz,
                )
                self.notifier.notify("READY=1")
                # the loop waits for the GIL when it wakes: make other threads hand it over
                # within GIL_SWITCH_INTERVAL instead of Python's default 5 ms
                previous_switch = sys.getswitchinterval()
                sys.setswitchinterval(GIL_SWITCH_INTERVAL)
                with RealtimeSetup(self._realtime_options()) as rt:
                    for warning in rt.warnings:
                        self.log.warning("realtime", reason=warning)

                    def cycle(now: float, overran: bool) -> float | None:
                        return self._cycle_once(now, overran, bridge)

                    run_fixed_rate(cycle, period, self.stats)
                sys.setswitchinterval(previous_switch)
                self.notifier.notify("STOPPING=1")
        finally:
            done.set()
            self.recorder.close(timeout=10.0)
            if side.is_alive():
                side.join(timeout=2.0)
            if self.watchdog is not None:  # it writes the enable False as it stops
                self.watchdog.close()
            self.driver.close()
            for s, handler in previous.items():
                signal.signal(s, handler)
        summary = self._loop_figures()
        self.log.info(
            "stopped", mode=self.controller.mode.value, **summary, **self.latency.summary()
        )
        return 0

    def _start_watchdog(self) -> WatchdogLink:
        """The watchdog process (or, with ``watchdog.start: false``, the slots a unit of its
        own attaches to, named from the Zenoh prefix); logs its pid and enable output."""
        cfg = self.config
        sink, options = self.enable_sink
        fifo = min(cfg.loop.fifo_priority + 1, 99) if cfg.loop.fifo_priority > 0 else 0
        prefix = cfg.zenoh.prefix
        link = WatchdogLink(
            sink,
            options,
            safety_limits(cfg),
            cfg.timing.heartbeat_timeout,
            cfg.watchdog.rate_hz,
            fifo_priority=fifo,
            names=None
            if cfg.watchdog.start
            else (slot_name(prefix, "inputs"), slot_name(prefix, "status")),
        )
        self.log.info(
            "watchdog",
            pid=link.pid,
            sink=sink,
            sink_options=options,
            inputs=link.inputs.name,
            status=link.status_slot.name,
            heartbeat_timeout_s=cfg.timing.heartbeat_timeout,
            deadman_timeout_s=cfg.timing.deadman_timeout,
            output_timeout_s=cfg.timing.output_timeout,
        )
        return link

    def _helper_threads_priority(self) -> None:
        """With SCHED_FIFO for the loop, the daemon's other threads (created from here on,
        they inherit it) run at FIFO just below it: the loop waits for the GIL whenever one of
        them holds it, and a holder preempted by ordinary processes would keep the loop waiting
        (priority inversion through the GIL; measured: stalls past the DAQ's 20 ms dead-man).
        The bridge's process, started before this, stays SCHED_OTHER."""
        priority = self.config.loop.fifo_priority
        if priority > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(max(priority - 10, 1)))
            except OSError as exc:
                self.log.warning("realtime", reason=f"helper threads SCHED_FIFO: {exc.strerror}")

    def _realtime_options(self) -> RealtimeOptions:
        lp = self.config.loop
        return RealtimeOptions(
            fifo_priority=lp.fifo_priority,
            cpu_affinity=(lp.cpu,) if lp.cpu >= 0 else (),
            lock_memory=lp.lock_memory,
            cpu_dma_latency=lp.cpu_dma_latency,
        )
