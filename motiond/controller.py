"""One control cycle, sans I/O (docs/control.md): driver inputs in, driver outputs out.

:class:`Controller` owns the forward kinematics, the velocity estimate, the safety rules and
mode machine, the trajectory generator and the valve law. The loop runner calls
:meth:`Controller.cycle` once per period with the driver's latest inputs and the time; new
pose commands and operator requests come in through :meth:`command` and :meth:`request`.
Nothing here reads a clock, sleeps, logs or touches the network: events are appended to
:attr:`Controller.events` for the caller to publish. Poses a client sees are neutral-relative
(m, rad); the kinematics work in the base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from drivers.base import DriverInputs, DriverOutputs
from motiond._jit import KernelLoader
from motiond.config.schema import Config
from motiond.control import ValveLaw
from motiond.edge.authority import Authority
from motiond.estimator import VelocityEstimator
from motiond.identification import (
    FRICTION_VELOCITY,
    MANEUVER_DURATION,
    LoadEstimate,
    LoadIdentifier,
    friction_text,
    maneuver,
)
from motiond.kinematics import _feasible, _setpoint
from motiond.kinematics.forward import ForwardKinematics
from motiond.kinematics.stewart import inverse_kinematics
from motiond.kinematics.workspace import CLAMP_SAMPLES, clamp_pose, is_feasible
from motiond.trajectory import (
    StreamShaper,
    StreamTracker,
    TrajectoryGenerator,
    braking_distance,
)
from safety import _legs
from safety.modes import Mode, ModeMachine, Transition
from safety.rules import InputMonitor, Reaction, SafetyLimits, Trip
from safety.watchdog import WatchdogStatus

Array = NDArray[np.float64]

#: how close to the target pose counts as arrived (m, rad) when engaging or parking
ARRIVED_TRANSLATION = 0.002
ARRIVED_ROTATION = math.radians(0.2)
#: s beyond distance / park speed after which a slow engage or park is reported
MOVE_SLACK = 10.0
#: longest time (s) between evaluations of cond(J) at the measured pose (an SVD: ~40 µs):
#: every max(1, floor(CHECK_BUDGET / period)) cycles, so <= 10 ms at every rate (250-2000 Hz)
CHECK_BUDGET = 0.010
#: longest interval (s) between raw commands over which their velocities are differenced
RAW_ACCELERATION_GAP = 0.1
#: a client's send time more than this (s) before its receipt, or after it, is not trusted
#: (another host's clock, a stall): the receive time stands in for it
SENT_AGE_MAX = 0.05
#: s between two commands of the identification maneuver (as a 100 Hz client streams)
MANEUVER_COMMAND_PERIOD = 0.01
#: the trajectory is re-planned on a new command at most this often (s); the commands in
#: between still feed the stream's hold, and the plan extrapolates each command by its age
REPLAN_INTERVAL = 0.002
#: a park from a setpoint faster than this fraction of a Table 1.2 limit stops first
PARK_FROM_REST = 0.01
#: a stop that would leave the workspace brakes this much harder than the boundary needs
STOP_MARGIN = 1.25


_IDENTIFICATION_OFF = "identification is off (control.identification: false)"


def safety_limits(config: Config) -> SafetyLimits:
    """The safety chain's thresholds, from the config."""
    lim, act = config.limits, config.actuators
    return SafetyLimits(
        length_min=act.length_min,
        length_max=act.length_max,
        transducer_margin=lim.transducer_margin,
        transducer_rate_max=lim.transducer_rate_max,
        transducer_stale_cycles=lim.transducer_stale_cycles,
        spool_tolerance=lim.spool_tolerance,
        spool_tolerance_time=lim.spool_tolerance_time,
        supply_pressure_low=lim.supply_pressure_low,
        supply_pressure_high=lim.supply_pressure_high,
        condition_trip=lim.condition_trip,
        filter_reaction=Reaction(lim.filter_reaction),
        pressure_diff_plausible=lim.pressure_diff_plausible,
        supply_pressure_plausible_min=lim.supply_pressure_plausible_min,
        supply_pressure_plausible_max=lim.supply_pressure_plausible_max,
        fluid_temperature_plausible_min=lim.fluid_temperature_plausible_min_c,
        fluid_temperature_plausible_max=lim.fluid_temperature_plausible_max_c,
        tracking_tolerance=lim.tracking_tolerance,
        tracking_time=lim.tracking_time,
        output_timeout=config.timing.output_timeout,
    )


def check_every(period: float, budget: float = CHECK_BUDGET) -> int:
    """Cycles between two runs of a check that must run at least every ``budget`` s."""
    return max(1, int(budget / period + 1e-9))


#: the per-leg safety rules (:mod:`safety._legs`) compiled for the loop (plain without numba)
_LEG_KERNELS = tuple(
    KernelLoader(vars(_legs), (), f"{name}_kernel") for name in _legs.LegKernels._fields
)


def load_leg_kernels() -> _legs.LegKernels:
    """The compiled :class:`safety._legs.LegKernels` (compiled on the first call)."""
    return _legs.LegKernels(*(load() for load in _LEG_KERNELS))


@dataclass(slots=True)
class ControllerState:
    """What the last cycle computed, for the state object of docs/zenoh.md (SI, rad)."""

    t: float = 0.0
    pose: Array = field(default_factory=lambda: np.zeros(6))  # neutral-relative
    setpoint: Array = field(default_factory=lambda: np.zeros(6))  # neutral-relative
    twist: Array = field(default_factory=lambda: np.zeros(6))
    lengths: Array = field(default_factory=lambda: np.zeros(6))
    length_setpoints: Array = field(default_factory=lambda: np.zeros(6))
    force_setpoints: Array = field(default_factory=lambda: np.zeros(6))
    pressure_diff: Array = field(default_factory=lambda: np.zeros(6))
    spool_command: Array = field(default_factory=lambda: np.zeros(6))
    spool_feedback: Array = field(default_factory=lambda: np.zeros(6))
    supply_pressure: float = 0.0
    fluid_temperature_c: float = 0.0
    isolation: bool = False
    fk_iterations: int = 0
    fk_residual: float = 0.0
    condition: float = 0.0
    # load identification (motiond/identification.py): off, collecting, accepted, rejected
    identification: str = "off"
    identification_reason: str = ""
    identified_mass: float = math.nan  # kg, latest solution
    identified_mass_std: float = math.nan
    identified_com: Array = field(default_factory=lambda: np.full(3, math.nan))  # m, platform
    identified_com_std: Array = field(default_factory=lambda: np.full(3, math.nan))
    identified_friction: float = math.nan  # N per actuator
    identified_friction_std: float = math.nan
    identification_residual: float = math.nan  # N RMS
    applied_mass: float = math.nan  # kg in the feed-forward and gain schedule now
    applied_com: Array = field(default_factory=lambda: np.zeros(3))  # m, platform frame
    applied_friction: float = 0.0  # N in the force feed-forward now
    # what the state object reports (docs/zenoh.md; motiond.edge.protocol.LOAD_STATUSES):
    # nominal, estimating, applied, accepted (identified_load off) or "rejected: <reason>"
    identification_status: str = "nominal"
    identification_reason_code: int = 1  # motiond.identification.REASONS
    identification_reason_value: float = math.nan
    identified_inertia: Array = field(default_factory=lambda: np.full(3, math.nan))  # kg m²
    identified_inertia_std: Array = field(default_factory=lambda: np.full(3, math.nan))
    applied_inertia: Array = field(default_factory=lambda: np.zeros(3))  # about the CoM
    identification_maneuver: bool = False  # the identify maneuver is running
    # motiond.identification.FRICTION_STATUSES, and the legs' excitation behind it
    identification_friction_status: str = "none"
    identification_leg_speed: Array = field(default_factory=lambda: np.full(6, math.nan))  # m/s
    identification_leg_stroke: Array = field(default_factory=lambda: np.full(6, math.nan))  # m


@dataclass(slots=True)
class _Command:
    """The latest accepted pose command (neutral-relative)."""

    pose: Array = field(default_factory=lambda: np.zeros(6))
    velocity: Array = field(default_factory=lambda: np.zeros(6))
    has_velocity: bool = False
    received: float = -math.inf
    sent: float = -math.inf  # the client's send time on the loop's clock (or the receipt)
    fresh: bool = False


class Controller:
    """The control cycle of docs/control.md with the reactions of docs/safety.md."""

    def __init__(self, config: Config, *, watchdog: bool = False) -> None:
        """``watchdog``: an isolated watchdog process owns the isolation enable (the daemon);
        each :meth:`cycle` then gets its status, and the loop trips ``watchdog_lost`` when it
        is stale and refuses ``engage`` while it is not alive. False: none (lockstep runs)."""
        self.config = config
        self.watchdog_required = watchdog
        self.timing = config.timing
        self.period = 1.0 / config.loop.rate_hz
        self.geometry = config.geometry.geometry()
        self.neutral = self.geometry.neutral
        self.body = config.rigid_body()
        self.workspace = config.workspace_limits()
        self.fk = ForwardKinematics(self.geometry)
        self.estimator = VelocityEstimator()
        self.monitor = InputMonitor(safety_limits(config), self.period, load_leg_kernels())
        self.condition_every = check_every(self.period)
        self.modes = ModeMachine()
        self.trajectory = TrajectoryGenerator(config.envelope, self.period)
        self.stream = StreamShaper(config.envelope)
        self.tracker = StreamTracker(self.trajectory)
        c = config.control
        self.use_trajectory = c.trajectory
        self.force_feedforward = c.force_feedforward
        self.valve = config.valve_cylinder()
        self.law = ValveLaw(
            self.valve,
            law=c.law,
            proportional_gain=c.proportional_gain,
            gain_margin=c.gain_margin,
            position_gain_max=c.position_gain_max,
            target_damping=c.target_damping,
            velocity_feedforward=c.velocity_feedforward,
            flow_feedforward=c.flow_feedforward,
            load_pressure_compensation=c.load_pressure_compensation,
            pressure_feedback=c.pressure_feedback,
            position_integral=c.position_integral,
            valve_adaptation=c.valve_adaptation,
            adaptation_time=c.adaptation_time,
            adaptation_filter_hz=c.adaptation_filter_hz,
            design_bulk_modulus=c.design_bulk_modulus,
            flow_observer=c.flow_observer,
            observer_filter_hz=c.observer_filter_hz,
        )
        self.state = ControllerState()
        self.outputs = DriverOutputs()
        self.events: list[tuple[str, str, dict[str, Any]]] = []
        self.active_trips: list[Trip] = []
        if watchdog:  # no engage before a cycle has read the watchdog's status
            self.active_trips.append(
                Trip("watchdog_lost", Reaction.ISOLATE, "watchdog status not read yet")
            )
        self._warnings: set[str] = set()
        self._command = _Command()
        self._unwritten: list[tuple[dict[str, Any], float]] = []  # trip values, sample stamp
        self._engaged_since = 0.0
        self._hold_expires = False
        self._client: str | None = None
        #: who holds the platform (docs/zenoh.md "Authority"): the loop is the source of truth
        self.authority = Authority(park_by_any_peer=config.zenoh.park_by_any_peer)
        self._cycle = 0
        self._setpoint_b = self.neutral.copy()  # base frame
        self._setpoint_vel = np.zeros(6)  # pose rates
        self._setpoint_acc = np.zeros(6)
        self._raw_pose = np.zeros(6)
        self._raw_stamp = -math.inf  # when the last raw command with a velocity was applied
        self._last_plan = -math.inf  # when a command was last planned
        self._last_clamped = False
        self._zero6 = np.zeros(6)
        self._velocity_work = np.zeros(6)
        self._in_cycle = False
        self._pending_entry = False
        self._isolation_asked_at = math.nan  # when the isolation output last went on (s)
        self._isolation_granted = False  # the feedback has shown it on since then
        self._target_rel = np.zeros(6)  # where engaging, holding or parking is going
        self._trajectory_failed = False
        self._move_deadline = math.inf
        # a park's leg under way: "stop" (braking first), "neutral" (the way through it), ""
        self._park_stage = ""
        self._stop_work = np.zeros(6)
        self._move_warned = False
        self._measured_b = self.neutral.copy()
        self._base = np.ascontiguousarray(self.geometry.base_joints)
        self._platform = np.ascontiguousarray(self.geometry.platform_joints)
        b = self.body
        self._body_params = np.array(
            [b.mass, *b.inertia, b.moving_mass, b.gravity, self.valve.viscous_damping,
             *b.com_offset]
        )  # fmt: skip
        self._setpoint_kernel = _setpoint.load_kernel()
        self._l_dot_d = np.zeros(6)
        self._load_mass = np.zeros(6)
        self._work = np.zeros(200)
        self._condition_kernel = _feasible.load_condition_kernel()
        self._joints = (
            np.ascontiguousarray(self.geometry.base_joints),
            np.ascontiguousarray(self.geometry.platform_joints),
        )
        self._condition_work = np.zeros(81)
        # a writable pose, as the loop's (numba compiles a read-only array as another type)
        self._condition = self._condition_kernel(
            *self._joints, self.neutral.copy(), self._condition_work
        )
        self._configured_inertia = self._body_params[1:4].copy()
        self.identifier: LoadIdentifier | None = None
        if c.identification:
            self.identifier = LoadIdentifier(
                self.geometry, self.body, self.valve.viscous_damping, self.period,
                platform_radius=config.geometry.platform_radius,
            )  # fmt: skip
        self.apply_identified = c.identified_load and self.identifier is not None
        self.friction_feedforward = c.friction_feedforward and self.identifier is not None
        self._hydraulic = np.zeros(6)
        self._friction_force = np.zeros(6)
        self._applied_friction = 0.0
        self.state.identification = "collecting" if self.identifier is not None else "off"
        self.state.applied_mass = self.body.mass
        self.state.applied_com[:] = self.body.com_offset
        self.state.applied_inertia[:] = self._configured_inertia
        self._maneuver_start = math.nan  # when the identify maneuver started (s), nan: none
        self._maneuver_next = 0.0  # when its next command is due
        self._maneuver_pending = False  # engage with identify: start it on reaching neutral
        self._warm_up()

    def _warm_up(self) -> None:
        """Run every compiled kernel and lazy path once on scratch objects: numba compiles (or
        loads from its cache) on the first call, which must not happen inside the loop."""
        neutral = self.neutral.copy()  # writable, like the loop's arrays (numba types differ)
        lengths = inverse_kinematics(self.geometry, neutral)
        ForwardKinematics(self.geometry).solve(lengths)
        out = [np.zeros(6) for _ in range(4)]
        zero = np.zeros(6)
        self._setpoint_kernel(
            self._base,
            self._platform,
            neutral,
            zero,
            zero,
            self._body_params,
            True,
            *out,
            np.zeros(200),
        )
        ValveLaw(
            self.valve,
            law=self.law.law,
            position_integral=0.1,
            valve_adaptation=True,
            flow_observer=True,
        ).command(
            lengths, lengths, zero, np.full(6, -500.0), np.full(6, -6.5e6), 1.38e7, self.period
        )
        monitor = InputMonitor(self.monitor.limits, self.period, self.monitor.kernels)
        fresh = np.ones(6, dtype=bool)
        for k in range(2):  # the leg rules' kernels, with the loop's array types
            monitor.check_transducers(lengths, fresh, self.period, [])
            monitor.check_spools(zero, zero, 0.001 * k, True)
            monitor.check_tracking(lengths, lengths, 0.001 * k, True)
            monitor.check_analog(zero, 40.0)
            VelocityEstimator().update(neutral, self.period)
        far = neutral.copy()
        far[2] -= 0.95  # beyond the longest leg: the clamping search runs
        clamp_pose(self.geometry, self.workspace, neutral, far)
        scratch = TrajectoryGenerator(self.config.envelope, self.period)
        scratch.set_target(np.full(6, 0.01), np.full(6, 0.01), age=0.001)
        scratch.step()
        tracker = StreamTracker(scratch)
        for k in range(4):
            sample = StreamShaper(self.config.envelope).update(zero, zero, 0.0)
            sample.time = 0.001 * k
            tracker.follow(sample)
            tracker.step(0.001 * k)
        shaper = StreamShaper(self.config.envelope)
        for k in range(4):
            shaper.update(zero, None if k % 2 else zero, 0.01 * k)
        if self.identifier is not None:  # its kernels, every branch (sample, solve)
            ident = LoadIdentifier(
                self.geometry, self.body, self.valve.viscous_damping, self.period,
                decimation=1, platform_radius=self.config.geometry.platform_radius,
            )  # fmt: skip
            forces = np.full(6, -500.0)
            for _ in range(int(1.0 / self.period) + 20):
                ident.update(neutral, forces, self.period, True)

    # --- inputs from the edges ---------------------------------------------------------

    @property
    def mode(self) -> Mode:
        """The current mode."""
        return self.modes.mode

    @property
    def client(self) -> str | None:
        """Name of the client that engaged (watched through its liveliness token)."""
        return self._client

    def command_path_cycles(self) -> dict[str, int]:
        """Cycles of each regime of the stream tracker since start (docs/trajectory.md):
        ``command_tracked_cycles`` (the law follows the stream's hold),
        ``command_shaped_cycles`` (the receding-horizon plan shapes it) and
        ``command_boxed_cycles`` (the generator stops inside the box)."""
        t = self.tracker
        return {
            "command_tracked_cycles": t.tracked_cycles,
            "command_shaped_cycles": t.shaped_cycles,
            "command_boxed_cycles": t.boxed_cycles,
        }

    def command(
        self,
        pose: Array,
        velocity: Array | None,
        received: float,
        sent: float | None = None,
        session: int | None = None,
    ) -> bool:
        """A new accepted pose command (neutral-relative, already inside the envelope).

        ``received``: when it arrived (s, the loop's clock); ``sent``: when the client sent it,
        on the same clock (from its ``stamp``), if known. The send times space the stream's
        samples (arrival jitter does not enter its derivatives) and date the command for the
        latency compensation; one not within ``SENT_AGE_MAX`` before the receipt is ignored.
        ``session``: the engagement the bridge accepted it for; a command of any other
        session than the current holder's is ignored (returns False). None: an in-process
        caller (a demo, a lockstep test), trusted.
        """
        if session is not None and not self.authority.accepts_session(session):
            return False
        if not math.isnan(self._maneuver_start):
            return False  # the identification maneuver commands the platform meanwhile
        cmd = self._command
        cmd.pose[:] = pose
        cmd.has_velocity = velocity is not None
        cmd.velocity[:] = velocity if velocity is not None else 0.0
        cmd.received = received
        trusted = sent is not None and 0.0 <= received - sent <= SENT_AGE_MAX
        cmd.sent = sent if trusted and sent is not None else received
        cmd.fresh = True
        return True

    def request(
        self, kind: str, payload: dict[str, Any], now: float, *, remote: bool = False
    ) -> dict[str, Any]:
        """An operator request (engage, park, stop, reset, identify); returns the reply object.

        ``remote``: it came over Zenoh, so the authority rules apply (docs/zenoh.md
        "Authority"); in-process callers (the daemon's shutdown park, demos) are trusted."""
        m = self.modes
        auth = self.authority
        if kind == "engage":
            client = payload.get("client")
            client = client if isinstance(client, str) else None
            denied = auth.engage_denied(client, payload.get("token"), remote)
            if denied is not None:
                return {"ok": False, "error": denied.reason, "denied": True}
            identify = payload.get("identify") is True
            if identify and self.identifier is None:
                return {"ok": False, "error": _IDENTIFICATION_OFF}
            blocking = [t for t in self.active_trips if t.reaction != Reaction.WARNING]
            change, error = m.engage(now, blocking)
            if error is not None:
                return {"ok": False, "error": error}
            if not (auth.held and auth.holder == client):
                auth.issue(client)  # a new session; resuming keeps the holder's
            self._client = client
            self._maneuver_pending = identify
            self._transition(change, now)
            if identify and m.mode == Mode.ENGAGED and math.isnan(self._maneuver_start):
                self._start_maneuver(now)  # engaged already (the mode did not change)
            reply: dict[str, Any] = {
                "ok": True,
                "mode": m.mode.value,
                "client": client,
                "token": auth.token,
                "session": auth.session,
            }
            if identify:
                reply["identify_duration"] = MANEUVER_DURATION
            return reply
        if kind == "identify":
            return self._identify_request(payload, now, remote)
        if kind == "park":
            denied = auth.park_denied(payload.get("token"), remote)
            if denied is not None:
                return {"ok": False, "error": denied.reason, "denied": True}
            self._transition(m.park(now, "park requested"), now)
            return {"ok": True, "mode": m.mode.value}
        if kind == "stop":
            change, error = m.stop(now, "stop requested")
            if error is not None:
                return {"ok": False, "error": error, "mode": m.mode.value}
            if change is not None:
                self._hold_expires = False
            self._transition(change, now)
            return {"ok": True, "mode": m.mode.value}
        if kind == "reset":
            change, error = m.reset(now, self.active_trips)
            if error is not None:
                return {"ok": False, "error": error}
            if change is not None:
                self.monitor.reset()
                self.events.append(("reset", "reset", {}))
            self._transition(change, now)
            return {"ok": True, "mode": m.mode.value}
        return {"ok": False, "error": f"unknown request {kind!r}"}

    def _identify_request(
        self, payload: dict[str, Any], now: float, remote: bool
    ) -> dict[str, Any]:
        """``identify``: run the identification maneuver (only the holder, with its token)."""
        if self.identifier is None:
            return {"ok": False, "error": _IDENTIFICATION_OFF}
        denied = self.authority.identify_denied(payload.get("token"), remote)
        if denied is not None:
            return {"ok": False, "error": denied.reason, "denied": True}
        mode = self.modes.mode
        if mode == Mode.ENGAGING:
            self._maneuver_pending = True  # starts on reaching neutral
        elif mode == Mode.ENGAGED:
            if math.isnan(self._maneuver_start):
                self._start_maneuver(now)
        else:
            return {
                "ok": False,
                "error": f"identify needs the platform engaged (mode {mode.value}): engage first",
                "mode": mode.value,
            }
        return {"ok": True, "mode": mode.value, "duration": MANEUVER_DURATION}

    def _start_maneuver(self, now: float) -> None:
        self._maneuver_pending = False
        self._maneuver_start = now
        self._maneuver_next = now
        self.state.identification_maneuver = True
        self.events.append(
            (
                "identification",
                f"identification maneuver started ({MANEUVER_DURATION:g} s of sines from "
                "neutral; pose commands are not executed meanwhile)",
                {"status": self.state.identification_status, "maneuver": "started"},
            )
        )

    def _end_maneuver(self, reason: str) -> None:
        """The maneuver is over (or interrupted: ``reason``): its verdict as an event."""
        self._maneuver_start = math.nan
        self._maneuver_pending = False
        self.state.identification_maneuver = False
        text = reason or f"identification maneuver done: {self.state.identification_status}"
        values = self._identification_values()
        values["maneuver"] = "interrupted" if reason else "done"
        self.events.append(("identification", text, values))

    def _maneuver_step(self, now: float) -> None:
        """The maneuver's next command (every MANEUVER_COMMAND_PERIOD), as a client's."""
        if now < self._maneuver_next - 1e-9:
            return
        self._maneuver_next += MANEUVER_COMMAND_PERIOD
        run = now - self._maneuver_start
        pose, rate = maneuver(run)
        cmd = self._command
        cmd.pose[:] = pose
        cmd.velocity[:] = rate
        cmd.has_velocity = True
        cmd.received = cmd.sent = now
        cmd.fresh = True
        if run >= MANEUVER_DURATION:
            self._end_maneuver("")

    def client_lost(self, now: float) -> None:
        """The engaging client's liveliness token disappeared: hold, then park."""
        name = self._client
        self._client = None
        self.authority.release()
        self.events.append(("client_lost", f"client {name!r} lost", {"client": name}))
        change = self.modes.command_stale(now, f"client {name!r} lost")
        if change is not None:
            self._hold_expires = True
        self._transition(change, now)

    def helper_lost(self, now: float, name: str, detail: str) -> None:
        """One of the daemon's helper processes (the network bridge) is gone: as a lost
        client, hold, then park (docs/safety.md); in ``holding`` the hold now expires too."""
        self.events.append(
            (
                "warning",
                f"{name} lost: {detail}: holding, then parking",
                {"name": "helper_lost", "helper": name},
            )
        )
        m = self.modes
        if m.mode == Mode.ENGAGING:  # a move to neutral nobody can follow any more: park
            self._transition(m.park(now, f"{name} lost: parking"), now)
            return
        change = m.command_stale(now, f"{name} lost")
        if change is not None or m.mode == Mode.HOLDING:
            self._hold_expires = True
        self._transition(change, now)

    def written(self, now: float) -> None:
        """The caller wrote this cycle's outputs to the driver at ``now`` (s, the inputs'
        clock): the trips of the cycle get their latency, sample stamp -> output written
        (reported as measured, negative too: a negative value is a clock fault to see)."""
        for values, stamp in self._unwritten:
            values["latency_s"] = now - stamp
        self._unwritten.clear()

    # --- the cycle -----------------------------------------------------------------------

    def cycle(
        self,
        inputs: DriverInputs,
        now: float,
        overran: bool = False,
        watchdog: WatchdogStatus | None = None,
    ) -> DriverOutputs:
        """One control cycle at time ``now`` (s, time.monotonic()) on the driver's latest inputs.

        ``overran``: the previous cycle missed its deadline (counted by the loop's statistics;
        the deadline that trips is ``timing.output_timeout``). ``watchdog``: the watchdog
        process's latest status (see :class:`Controller`)."""
        self._cycle += 1
        st = self.state
        lengths = inputs.actuator_lengths
        mon = self.monitor
        trips = mon.check_stamp(inputs.stamp, bool(inputs.lengths_fresh.any()))
        dt = mon.interval  # the last good interval when this stamp is bad
        trips += mon.check_transducers(lengths, inputs.lengths_fresh, dt, inputs.frame_faults)
        sample_time = mon.sample_time  # physical responses are timed on the DAQ's clock
        trips += mon.check_spools(
            self.outputs.spool_command,
            inputs.spool_feedback,
            sample_time,
            self.modes.isolation and inputs.isolation_feedback,
        )
        trips += mon.check_tracking(
            st.length_setpoints,  # the previous cycle's
            lengths,
            sample_time,
            self.outputs.isolation and inputs.isolation_feedback,
        )
        sw = inputs.switches
        trips += mon.check_switches(
            sw.chicken,
            sw.actuator_limit,
            sw.platform_limit,
            sw.pressure_filter,
            sw.pilot_filter,
            sw.fluid_temperature,
            sw.fluid_level,
        )
        trips += mon.check_supply(inputs.supply_pressure)
        trips += mon.check_analog(inputs.pressure_diff, inputs.fluid_temperature_c)
        trips += mon.check_isolation(self.outputs.isolation, self._isolation_energised(inputs, now))
        trips += mon.check_bus(inputs.bus_state)
        blocking = self._check_watchdog(watchdog, now, trips) if self.watchdog_required else None
        # forward kinematics, warm-started (docs/control.md step 3)
        if np.all(np.isfinite(lengths)):
            sol = self.fk.solve(lengths)
            fk_ok, residual, iterations = sol.converged, sol.residual, sol.iterations
        else:
            fk_ok, residual, iterations = False, math.inf, 0
        pose_b = self.fk.last_pose  # the solution, or the last good pose when it failed
        twist = self.estimator.update(pose_b, dt)
        if self._cycle % self.condition_every == 0:
            self._condition = self._condition_kernel(*self._joints, pose_b, self._condition_work)
        cond = self._condition
        if self.identifier is not None:
            self._identify(pose_b, inputs, dt, fk_ok)
        trips += mon.check_motion(fk_ok, residual, cond)
        trips += mon.check_output_gap(now, self.outputs.isolation, self.period)
        self.active_trips = trips if blocking is None else [*trips, blocking]
        self._in_cycle = True
        self._measured_b[:] = pose_b
        if self._pending_entry:
            self._pending_entry = False
            self._enter(self.modes.mode, now)
        self._apply_trips(trips, now, inputs.stamp)

        # setpoints (docs/control.md steps 5-6)
        if not math.isnan(self._maneuver_start) and self.modes.mode == Mode.ENGAGED:
            self._maneuver_step(now)
        self._advance_mode(pose_b, now)
        self._setpoint_kinematics()
        if self.friction_feedforward and self._applied_friction > 0.0:
            np.divide(self._l_dot_d, FRICTION_VELOCITY, out=self._friction_force)
            np.tanh(self._friction_force, out=self._friction_force)
            self._friction_force *= self._applied_friction
            st.force_setpoints += self._friction_force

        # valve commands (step 7)
        out = self.outputs
        out.isolation = self.modes.isolation
        if out.isolation:
            spool = self.law.command(
                lengths,
                st.length_setpoints,
                self._l_dot_d,
                st.force_setpoints,
                inputs.pressure_diff,
                inputs.supply_pressure,
                dt,
            )
            out.spool_command[:] = spool
            if not np.all(np.isfinite(spool)):  # never a NaN to a valve: 0, and a trip
                invalid = mon.check_spool_command(spool)
                self.active_trips = trips + invalid
                self._latch(invalid, now, inputs.stamp)
                out.spool_command[:] = 0.0
                out.isolation = self.modes.isolation
                if not out.isolation:
                    self.law.reset()
        else:
            out.spool_command[:] = 0.0
            self.law.reset()
        out.power_unit_shutdown = self.modes.shutdown_requested and self.modes.mode == Mode.FAULT
        if out.isolation and not self.state.isolation:
            self._isolation_asked_at = now
            self._isolation_granted = False

        st.t = now
        np.subtract(pose_b, self.neutral, out=st.pose)
        st.twist[:] = twist
        st.lengths[:] = lengths
        st.pressure_diff[:] = inputs.pressure_diff
        st.spool_command[:] = out.spool_command
        st.spool_feedback[:] = inputs.spool_feedback
        st.supply_pressure = inputs.supply_pressure
        st.fluid_temperature_c = inputs.fluid_temperature_c
        st.isolation = out.isolation
        st.fk_iterations = iterations
        st.fk_residual = residual
        st.condition = cond
        self._in_cycle = False
        return out

    # --- pieces of the cycle -------------------------------------------------------------

    def _isolation_energised(self, inputs: DriverInputs, now: float) -> bool:
        """The isolation feedback, except while the enable is first being granted: the
        watchdog sees the loop's request a cycle or two later, so for up to
        ``timing.heartbeat_timeout`` after the output went on an off feedback is not a loss.
        Once it has shown on, any drop is ``isolation_lost`` at once."""
        if inputs.isolation_feedback:
            self._isolation_granted = True
            return True
        return (
            self.outputs.isolation
            and not self._isolation_granted
            and now - self._isolation_asked_at <= self.timing.heartbeat_timeout
        )

    def _check_watchdog(
        self, watchdog: WatchdogStatus | None, now: float, trips: list[Trip]
    ) -> Trip | None:
        """The watchdog not alive (status older than ``timing.heartbeat_timeout``) ->
        ``watchdog_lost``; the watchdog tripped -> ``watchdog_trip`` with its trip names.
        While isolation is on they join this cycle's trips (isolate, fault); with the valves
        off the condition is returned instead: it only blocks ``engage`` and ``reset``."""
        timeout = self.timing.heartbeat_timeout
        age = now - watchdog.stamp if watchdog is not None else math.inf
        trip: Trip | None = None
        if not (age <= timeout):
            trip = Trip(
                "watchdog_lost",
                Reaction.ISOLATE,
                f"watchdog process not alive: its status is {age * 1e3:.0f} ms old "
                f"(> {timeout * 1e3:.0f} ms)",
                {"age_s": age, "heartbeat_timeout_s": timeout},
            )
        elif watchdog is not None and watchdog.trips:
            trip = Trip(
                "watchdog_trip",
                Reaction.ISOLATE,
                "watchdog dropped the isolation enable: " + ", ".join(watchdog.trips),
                {"watchdog_trips": list(watchdog.trips)},
            )
        if trip is None:
            return None
        if self.modes.isolation:
            trips.append(trip)
            return None
        return trip

    def _transition(self, change: Transition | None, now: float) -> None:
        if change is None:
            return
        self.events.append(
            ("mode", change.reason, {"from": change.previous.value, "to": change.mode.value})
        )
        if self._in_cycle:
            self._enter(change.mode, now)
        else:  # a request between cycles: set up once the next cycle has measured the pose
            self._pending_entry = True

    def _apply_trips(self, trips: list[Trip], now: float, stamp: float) -> None:
        warnings = {t.name for t in trips if t.reaction == Reaction.WARNING}
        for t in trips:
            if t.name in warnings and t.name not in self._warnings:
                self.events.append(("warning", t.reason, dict(t.values, name=t.name)))
        self._warnings = warnings
        if not trips:
            return
        self._latch(trips, now, stamp)

    def _latch(self, trips: list[Trip], now: float, stamp: float) -> None:
        change, new = self.modes.trip(now, trips)
        for t in new:
            values = dict(t.values, name=t.name, reaction=t.reaction.value)
            values["latency_s"] = math.nan  # filled in by written() once the output is out
            values["sample_stamp"] = stamp
            self._unwritten.append((values, stamp))
            self.events.append(("trip", t.reason, values))
        if change is not None:
            self._hold_expires = False
        self._transition(change, now)

    def _enter(self, mode: Mode, now: float) -> None:
        """Set the trajectory up for a new mode."""
        traj = self.trajectory
        self.tracker.reset()  # the generator holds the state from here
        current = self._setpoint_b - self.neutral
        if mode != Mode.ENGAGED and not math.isnan(self._maneuver_start):
            self._end_maneuver(f"identification maneuver interrupted: {mode.value}")
        if mode not in (Mode.ENGAGING, Mode.ENGAGED):
            self._maneuver_pending = False
        if mode in (Mode.SAFE, Mode.FAULT):
            self._client = None
            self.authority.release()
            if mode == Mode.SAFE and self.identifier is not None:
                self.identifier.reset()  # parked: the next engage may carry someone else
                self._body_params[0] = self.body.mass
                self._body_params[1:4] = self._configured_inertia
                self._body_params[7:10] = self.body.com_offset
                self._applied_friction = 0.0
                st = self.state
                st.applied_mass = self.body.mass
                st.applied_com[:] = self.body.com_offset
                st.applied_inertia[:] = self._configured_inertia
                st.applied_friction = 0.0
                self._publish_estimate(self.identifier.estimate)
            return
        if mode == Mode.ENGAGING:
            measured = self._measured_b - self.neutral
            traj.reset(measured)
            self._setpoint_b[:] = self._measured_b
            traj.set_limits_park(self.config.park.speed, self.config.park.acceleration)
            traj.set_target(self._zero6)
        elif mode == Mode.ENGAGED:
            self.stream.reset()
            traj.set_limits()
            self._engaged_since = now
            self._command.received = now  # staleness counts from here
            self._command.fresh = False
            traj.set_target(current)
            if self._maneuver_pending:
                self._start_maneuver(now)
        elif mode in (Mode.HOLDING, Mode.PARKING):
            if not self.use_trajectory:  # raw setpoints: the generator starts where they are
                traj.reset(current, self._setpoint_vel)
            self._park_stage = ""
            if mode == Mode.HOLDING:
                self._plan_stop()
            elif self._moving():  # a park from a moving state stops first, as a stop does
                self._park_stage = "stop"
                self._plan_stop()
                self._move_deadline = now + MOVE_SLACK  # the park's own once it is at rest
                self._move_warned = False
            else:
                self._plan_park(now)
        if mode == Mode.ENGAGING:
            self._target_rel[:] = 0.0
            distance = float(np.max(np.abs(self._measured_b[:3] - self.neutral[:3])))
            self._move_deadline = now + distance / self.config.park.speed + MOVE_SLACK
            self._move_warned = False

    def _moving(self) -> bool:
        """Whether the setpoint moves (faster than PARK_FROM_REST of the Table 1.2 limits on
        some axis, or accelerates): a park from there brakes at the stop's rate first."""
        env = self.config.envelope
        v, a = self._setpoint_vel, self._setpoint_acc
        return bool(
            np.any(np.abs(v[:3]) > PARK_FROM_REST * env.velocity)
            or np.any(np.abs(v[3:]) > PARK_FROM_REST * env.angular_velocity)
            or np.any(np.abs(a[:3]) > PARK_FROM_REST * env.acceleration)
            or np.any(np.abs(a[3:]) > PARK_FROM_REST * env.angular_acceleration)
        )

    def _stop_distance(self, fraction: float) -> Array:
        """Per axis, how far (m, rad, signed) the setpoint runs on before it is at rest when
        it brakes at ``fraction`` of the Table 1.2 accelerations with the trajectory jerk:
        its acceleration ramped to zero at the jerk (``v t + a t^2 / 3``, t = |a| / j), then
        :func:`~motiond.trajectory.braking_distance` from the speed it has then."""
        env = self.config.envelope
        out = self._stop_work
        for i in range(6):
            rotation = i >= 3
            limit = env.angular_acceleration if rotation else env.acceleration
            jerk = env.angular_jerk if rotation else env.jerk
            v, a = float(self._setpoint_vel[i]), float(self._setpoint_acc[i])
            t = abs(a) / jerk
            v_end = v + a * t / 2.0
            out[i] = (
                v * t
                + a * t * t / 3.0
                + math.copysign(braking_distance(v_end, fraction * limit, jerk), v_end)
            )
        return out

    def _plan_stop(self) -> None:
        """Brake to rest where that takes the setpoint (docs/safety.md "Stop and park"): at
        ``limits.stop_acceleration`` (< 0.5 g; rotations at the same fraction of theirs) when
        that stop is inside the workspace, else harder, up to the Table 1.2 accelerations, so
        that it comes to rest at the workspace's boundary along its way."""
        env = self.config.envelope
        fraction = min(self.config.limits.stop_acceleration / env.acceleration, 1.0)
        run = self._stop_distance(fraction)
        stop_b = self._setpoint_b + run
        clamped = clamp_pose(self.geometry, self.workspace, self._setpoint_b, stop_b)
        if clamped.clamped and fraction < 1.0:
            ahead = float(np.max(np.abs(run)))
            reach = float(np.max(np.abs(clamped.pose - self._setpoint_b))) / ahead if ahead else 0.0
            fraction = min(fraction * STOP_MARGIN / max(reach, 1e-3), 1.0)
            stop_b = self._setpoint_b + self._stop_distance(fraction)
            clamped = clamp_pose(self.geometry, self.workspace, self._setpoint_b, stop_b)
        traj = self.trajectory
        traj.set_limits_park(env.velocity, fraction * env.acceleration)
        np.subtract(clamped.pose, self.neutral, out=self._target_rel)  # inside the workspace
        traj.set_target(self._target_rel)

    def _plan_park(self, now: float, direct: bool = False) -> None:
        """From rest to the park pose at the park's limits; through neutral first when the
        straight way leaves the workspace (the park pose is engage's start, below neutral)."""
        park = self.config.park
        traj = self.trajectory
        traj.set_limits_park(park.speed, park.acceleration)
        self._target_rel[:] = 0.0
        self._target_rel[2] = park.heave
        if not direct and not self._segment_feasible(
            self._setpoint_b, self._target_rel + self.neutral
        ):
            self._park_stage = "neutral"  # then, from neutral, the park pose (direct)
            self._target_rel[2] = 0.0
        traj.set_target(self._target_rel)
        distance = float(
            np.max(np.abs(self._target_rel[:3] - self._measured_b[:3] + self.neutral[:3]))
        )
        self._move_deadline = now + distance / park.speed + MOVE_SLACK
        self._move_warned = False

    def _segment_feasible(self, start_b: Array, end_b: Array) -> bool:
        """Whether the straight way from ``start_b`` to ``end_b`` (base frame) stays inside the
        workspace, at CLAMP_SAMPLES points and the end."""
        step = end_b - start_b
        return all(
            is_feasible(self.geometry, self.workspace, start_b + (k / CLAMP_SAMPLES) * step)
            for k in range(1, CLAMP_SAMPLES + 1)
        )

    def _identify(self, pose_b: Array, inputs: DriverInputs, dt: float, fk_ok: bool) -> None:
        """Feed the load identifier the measured pose and leg forces ``(P_c - P_s) A + P_s (A -
        a)`` (eq. 3.63); with ``identified_load``, move the feed-forward's and gain schedule's
        mass, centre of mass and inertia (the identified one, or the configured shape scaled
        with the mass until one is) toward the accepted estimate over ~0.3 s, and the
        friction feed-forward likewise."""
        ident = self.identifier
        assert ident is not None
        v = self.valve
        np.multiply(inputs.pressure_diff, v.piston_area, out=self._hydraulic)
        self._hydraulic += inputs.supply_pressure * (v.piston_area - v.annulus_area)
        moving = self.outputs.isolation and fk_ok
        if not ident.update(pose_b, self._hydraulic, dt, moving):
            return
        est, st = ident.estimate, self.state
        self._publish_estimate(est)
        if est.status == "collecting" and est.samples == 0:
            return
        k = min(ident.solve_period / 0.3, 1.0)
        bp = self._body_params
        if self.apply_identified:
            bp[0] += k * (est.accepted_mass - bp[0])
            if np.all(np.isfinite(est.accepted_inertia)):
                bp[1:4] += k * (est.accepted_inertia - bp[1:4])
            else:
                bp[1:4] = self._configured_inertia * (bp[0] / self.body.mass)
            bp[7:10] += k * (est.accepted_com - bp[7:10])
            st.applied_mass = float(bp[0])
            st.applied_com[:] = bp[7:10]
            st.applied_inertia[:] = bp[1:4]
        if self.friction_feedforward:
            self._applied_friction += k * (est.accepted_friction - self._applied_friction)
            st.applied_friction = self._applied_friction

    def _publish_estimate(self, est: LoadEstimate) -> None:
        """The identifier's latest solution into the state; an ``identification`` event
        when the status becomes applied (accepted) or rejected."""
        st = self.state
        st.identification = est.status
        st.identification_reason = est.reason
        st.identification_reason_code = est.reason_code
        st.identification_reason_value = est.reason_value
        st.identified_mass = est.mass
        st.identified_mass_std = est.mass_std
        st.identified_com[:] = est.com
        st.identified_com_std[:] = est.com_std
        st.identified_friction = est.friction
        st.identified_friction_std = est.friction_std
        st.identification_friction_status = est.friction_status
        st.identification_leg_speed[:] = est.leg_speed
        st.identification_leg_stroke[:] = est.leg_stroke
        st.identification_residual = est.residual
        st.identified_inertia[:] = est.inertia
        st.identified_inertia_std[:] = est.inertia_std
        if est.status == "accepted":
            status = "applied" if self.apply_identified else "accepted"
        elif est.status == "rejected":
            status = "rejected"
        else:
            status = "estimating" if est.samples > 0 else "nominal"
        previous = st.identification_status.partition(":")[0]
        st.identification_status = f"rejected: {est.reason}" if status == "rejected" else status
        maneuver = not math.isnan(self._maneuver_start)
        if (
            status != previous
            and status in ("applied", "accepted", "rejected")
            and not (
                maneuver and status == "rejected"  # the maneuver's own end reports its verdict
            )
        ):
            self.events.append(
                ("identification", f"identification {st.identification_status}",
                 self._identification_values())
            )  # fmt: skip

    def _identification_values(self) -> dict[str, Any]:
        """The estimate for an ``identification`` event (SI, platform frame)."""
        st = self.state
        return {
            "status": st.identification_status,
            "mass": st.identified_mass,
            "mass_std": st.identified_mass_std,
            "com": st.identified_com.tolist(),
            "com_std": st.identified_com_std.tolist(),
            "inertia": st.identified_inertia.tolist(),
            "inertia_std": st.identified_inertia_std.tolist(),
            "residual": st.identification_residual,
            "friction": st.identified_friction,
            "friction_std": st.identified_friction_std,
            "friction_status": friction_text(
                st.identification_friction_status,
                st.identified_friction_std,
                st.identification_leg_speed,
                st.identification_leg_stroke,
            ),
            "applied_mass": st.applied_mass,
            "applied_com": st.applied_com.tolist(),
            "applied_inertia": st.applied_inertia.tolist(),
        }

    def _arrived(self, target_rel: Array, pose_b: Array) -> bool:
        err = pose_b - self.neutral - target_rel
        return bool(
            np.all(np.abs(err[:3]) < ARRIVED_TRANSLATION)
            and np.all(np.abs(err[3:]) < ARRIVED_ROTATION)
        )

    def _advance_mode(self, pose_b: Array, now: float) -> None:
        m = self.modes
        mode = m.mode
        limits = self.config.limits
        if mode in (Mode.SAFE, Mode.FAULT):
            self._setpoint_b[:] = pose_b
            self._setpoint_vel[:] = 0.0
            self._setpoint_acc[:] = 0.0
            return
        cmd = self._command
        if mode == Mode.ENGAGED:
            due = not self.use_trajectory or now - self._last_plan >= REPLAN_INTERVAL - 1e-9
            if cmd.fresh and due:
                cmd.fresh = False
                self._last_plan = now
                self._new_target(cmd, now)
            elif cmd.fresh:
                pass  # planned at the next cycle that may (REPLAN_INTERVAL)
            elif now - cmd.received > limits.command_stale_time:
                change = m.command_stale(now, "command stream stale")
                if change is not None:
                    self._hold_expires = True
                self._transition(change, now)
        elif mode == Mode.HOLDING and self._hold_expires and now - m.since > limits.holding_time:
            self._transition(m.holding_expired(now), now)
        if self.use_trajectory or m.mode != Mode.ENGAGED:
            sample = self.tracker.step(now) if m.mode == Mode.ENGAGED else self.trajectory.step()
            if sample.error and not self._trajectory_failed:  # re-plan from where it is
                self._trajectory_failed = True
                self.events.append(
                    (
                        "warning",
                        "trajectory generator failed: re-planning from the measured pose",
                        {},
                    )
                )
                self.tracker.reset()
                self.trajectory.reset(pose_b - self.neutral)
                if m.mode != Mode.ENGAGED:
                    self.trajectory.set_target(self._target_rel)
                sample = self.trajectory.step()
            elif not sample.error:
                self._trajectory_failed = False
            np.add(sample.pose, self.neutral, out=self._setpoint_b)
            self._setpoint_vel[:] = sample.velocity
            self._setpoint_acc[:] = sample.acceleration
            done = sample.done
        else:
            done = True
        mode = m.mode
        if (
            mode in (Mode.ENGAGING, Mode.PARKING)
            and now > self._move_deadline
            and not self._move_warned
        ):
            self._move_warned = True
            self.events.append(
                (
                    "warning",
                    f"{mode.value} is taking longer than expected",
                    {
                        "trajectory_done": bool(done),
                        "pose": (pose_b - self.neutral).tolist(),
                        "setpoint": (self._setpoint_b - self.neutral).tolist(),
                        "target": self._target_rel.tolist(),
                    },
                )
            )
        if done and mode == Mode.PARKING and self._park_stage:  # a leg of the park is done
            stage, self._park_stage = self._park_stage, ""
            self._plan_park(now, direct=stage == "neutral")
            done = False
        if done and mode == Mode.ENGAGING and self._arrived(self._zero6, pose_b):
            self._transition(m.reached_neutral(now), now)
        elif done and mode == Mode.PARKING and self._arrived(self._target_rel, pose_b):
            self._transition(m.reached_park(now), now)
        elif done and mode == Mode.HOLDING:
            self._transition(m.stopped(now), now)

    def _new_target(self, cmd: _Command, now: float) -> None:
        """A new command for the setpoint (docs/trajectory.md, "Streamed commands").

        The stream's hold (:class:`~motiond.trajectory.StreamShaper`: pose, velocity given or
        estimated, acceleration, jerk at the send time; scaled where beyond the envelope) goes
        to the :class:`~motiond.trajectory.StreamTracker`, which carries it forward to each
        cycle (the transport delay compensated) and follows it, or lets the generator shape
        it. A pose outside the workspace is clamped to its boundary and approached at rest.
        """
        if self.use_trajectory and not self.stream.spaced(cmd.sent):
            return  # too soon after the last sample taken: the hold goes on from that one
        shaped = self.stream.update(cmd.pose, cmd.velocity if cmd.has_velocity else None, cmd.sent)
        velocity: Array | None = None
        if not self.use_trajectory:  # raw setpoints, as the thesis did: neither scaled nor held
            if not shaped.step:
                velocity = self._velocity_work
                if cmd.has_velocity:
                    velocity[:] = cmd.velocity
                else:
                    np.divide(shaped.velocity, shaped.scale, out=velocity)
            self._raw_setpoint(cmd, velocity, now)
            return
        if not self._workspace_allows(cmd, shaped.pose):
            return  # clamped: the generator comes to rest on the boundary
        self.tracker.follow(shaped)

    def _workspace_allows(self, cmd: _Command, pose: Array) -> bool:
        """True when ``pose`` (neutral-relative) is inside the workspace; otherwise the clamp
        is reported and the generator aimed at the clamped pose, at rest."""
        target_b = pose + self.neutral
        result = clamp_pose(self.geometry, self.workspace, self._setpoint_b, target_b)
        if not result.clamped:
            self._last_clamped = False
            return True
        self._report_clamp(cmd, result)
        self.tracker.reset()
        self.trajectory.set_target(result.pose - self.neutral)
        return False

    def _raw_setpoint(self, cmd: _Command, velocity: Array | None, now: float) -> None:
        """Raw setpoints, as the thesis did: the command itself, clamped to the workspace."""
        target_b = cmd.pose + self.neutral
        result = clamp_pose(self.geometry, self.workspace, self._setpoint_b, target_b)
        self._report_clamp(cmd, result)
        if result.clamped:
            velocity = None  # on the boundary: come to rest there
        self._setpoint_b[:] = result.pose
        self._raw_setpoint_rates(velocity, now)

    def _report_clamp(self, cmd: _Command, result: Any) -> None:
        """A clamp event when the commands start being clamped."""
        if result.clamped and not self._last_clamped:
            self.events.append(
                (
                    "clamp",
                    "command outside the workspace: "
                    + "; ".join(v.describe() for v in result.violations[:3]),
                    {
                        "pose": cmd.pose.tolist(),
                        "executed": (result.pose - self.neutral).tolist(),
                        "limits": sorted({v.limit for v in result.violations}),
                    },
                )
            )
        self._last_clamped = result.clamped

    def _raw_setpoint_rates(self, velocity: Array | None, now: float) -> None:
        """Raw setpoints: the command's velocity, and an acceleration estimated from two
        successive command velocities (pose rates, m/s^2, rad/s^2) for the force and flow
        feed-forward; zero without a velocity or after a gap of RAW_ACCELERATION_GAP."""
        interval = now - self._raw_stamp
        if velocity is None:
            self._setpoint_vel[:] = 0.0
            self._setpoint_acc[:] = 0.0
            self._raw_stamp = -math.inf
            return
        if 0.0 < interval <= RAW_ACCELERATION_GAP:
            np.subtract(velocity, self._setpoint_vel, out=self._setpoint_acc)
            self._setpoint_acc /= interval
        else:
            self._setpoint_acc[:] = 0.0
        self._setpoint_vel[:] = velocity
        self._raw_stamp = now

    def _setpoint_kinematics(self) -> None:
        """IK of the setpoint (eq. 2.5), l̇_d (eq. 2.26), the forces it needs (eq. 4.78) and the
        load mass each actuator sees (the compiled kernel of :mod:`motiond.kinematics._setpoint`)."""
        st = self.state
        ok = self._setpoint_kernel(
            self._base,
            self._platform,
            self._setpoint_b,
            self._setpoint_vel,
            self._setpoint_acc,
            self._body_params,
            self.force_feedforward,
            st.length_setpoints,
            self._l_dot_d,
            st.force_setpoints,
            self._load_mass,
            self._work,
        )
        if ok:
            self.law.schedule(self._load_mass)
        np.subtract(self._setpoint_b, self.neutral, out=st.setpoint)
