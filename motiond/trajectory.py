"""The pose trajectory generator of the control loop (docs/control.md step 5, §5 ``cmd/pose``).

Poses here are neutral-relative 6-vectors ``[x, y, z, roll, pitch, yaw]`` (m, rad, docs/interface.md);
each axis is planned in that space with ruckig's jerk-limited, time-optimal profiles under the
per-axis limits of Table 1.2 (velocity, acceleration) and the trajectory jerk of docs/parameters.md. The
generator is sans-I/O: the loop calls :meth:`TrajectoryGenerator.set_target` when a command
arrives and :meth:`TrajectoryGenerator.step` once per period; nothing here reads a clock or
logs. ``docs/trajectory.md`` has the reasoning and the measured figures.

Streamed targets. A target with a velocity is a point moving on a line (``pose + velocity t``,
a first-order hold of the stream), not a state to pass through: ruckig, asked to reach the
state ``(pose, velocity)``, backs away and loops to pass the point at that speed, and a stream
of such targets never settles. Each axis is therefore planned in its own frame, moving with
the target at its velocity, where following the target is coming to rest at the origin; the
velocity limits are shifted by the frame's velocity, acceleration and jerk are the same.
Point-to-point targets (engage, park, hold) have frames at rest.

The envelope box. The community edition of ruckig ignores position limits, so the box of
Table 1.2 displacements is kept here:

1. targets are clipped to the box, and a target velocity toward a face of the box is cut to
   what can still brake to rest inside it (:func:`braking_distance`, one period of margin);
2. every new plan is checked against the box (ruckig's position extrema, widened by the
   frame's drift); an axis whose plan leaves it comes to rest at its target instead, and if
   that too leaves the box, stops with the full Table 1.2 limits and returns to where the
   stop began (*braking*): the smallest excursion any trajectory can have;
3. a moving target whose line comes within braking distance of a face is stopped there.

:class:`StreamVelocityEstimator` estimates the velocity of a stream of poses that carries none.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import ruckig
from numpy.typing import ArrayLike, NDArray

from motiond import _tracking
from motiond._tracking import braking_distance as braking_distance  # the module's own
from motiond.config.schema import EnvelopeConfig
from motiond.loop import missed_periods

Array = NDArray[np.float64]

AXES = 6
#: how far (m or rad) a planned position may stray outside the box before the plan is refused
ENVELOPE_TOLERANCE = 1e-9
#: a moving target's frame drifts at most this fraction of the speed limit, so that the
#: state can still catch up with it
DRIFT_FRACTION = 0.98

_FINISHED = ruckig.Result.Finished


class Sync(enum.Enum):
    """How the six axes of one target are synchronised (ruckig's ``Synchronization``)."""

    INDEPENDENT = "independent"  # each axis as fast as it can: streaming
    TIME = "time"  # all axes arrive together
    PHASE = "phase"  # all axes arrive together on a straight line when the states allow it


_RUCKIG_SYNC: dict[Sync, Any] = {
    Sync.INDEPENDENT: ruckig.Synchronization.No,
    Sync.TIME: ruckig.Synchronization.Time,
    Sync.PHASE: ruckig.Synchronization.Phase,
}


def safe_speed(distance: float, acceleration: float, jerk: float) -> float:
    """Largest speed whose :func:`braking_distance` is ``distance`` (0 for ``distance <= 0``)."""
    if distance <= 0.0:
        return 0.0
    knee = acceleration * acceleration / jerk  # the speed at which the ramp reaches the limit
    triangular = math.cbrt(distance * distance * jerk)  # v^{3/2} / sqrt(j) = d
    if triangular <= knee:
        return triangular
    return 0.5 * (math.sqrt(knee * knee + 8.0 * acceleration * distance) - knee)


def _six(value: object) -> list[float] | None:
    """``value`` (an array, list or tuple) as six finite floats, or None when it is not that."""
    if isinstance(value, np.ndarray):
        seq: list[Any] = value.tolist() if value.ndim == 1 else []
    elif isinstance(value, (list, tuple)):
        seq = list(value)
    else:
        return None
    if len(seq) != AXES:
        return None
    try:
        for x in seq:
            if isinstance(x, bool) or not isinstance(x, (float, int)) or not math.isfinite(x):
                return None
    except OverflowError:  # an int too large for a float
        return None
    return [float(x) for x in seq]


@dataclass(slots=True)
class TrajectorySample:
    """One period of the trajectory: neutral-relative pose and its derivatives (m, rad, s).

    ``done``: the target has been reached (a moving target is then followed along its line).
    ``braking``: a plan left the envelope box and the generator is stopping with the full
    Table 1.2 limits instead. ``error``: ruckig failed (the generator then holds the last pose
    at rest) or the state cannot be kept inside the box; it stays set until the next accepted
    ``reset`` or ``set_target``. The arrays are reused by the next step.
    """

    pose: Array = field(default_factory=lambda: np.zeros(AXES))
    velocity: Array = field(default_factory=lambda: np.zeros(AXES))
    acceleration: Array = field(default_factory=lambda: np.zeros(AXES))
    done: bool = True
    braking: bool = False
    error: bool = False


@dataclass(slots=True)
class TargetReport:
    """What ``set_target`` (or ``reset``) did with its input.

    ``accepted`` false: the input was not a finite 6-vector (``reason`` says which) and the
    previous target stands. ``position_clipped``: some axis was outside the envelope box.
    ``velocity_clipped``: some target speed was beyond the velocity limit or beyond what can
    brake to rest inside the box. ``pose`` and ``velocity`` are the target actually used
    (after extrapolation and clipping); the object is reused by the next call.
    """

    accepted: bool = True
    position_clipped: bool = False
    velocity_clipped: bool = False
    reason: str = ""
    pose: Array = field(default_factory=lambda: np.zeros(AXES))
    velocity: Array = field(default_factory=lambda: np.zeros(AXES))


class TrajectoryGenerator:
    """Jerk-limited pose trajectories inside the Table 1.2 envelope, one sample per period.

    ``period``: the loop period (s). ``lead``: how far ahead (s) a moving target is
    extrapolated on top of the command's age, e.g. to cancel a known transport or servo lag
    (default 0). ``streaming_sync`` / ``point_sync``: the :class:`Sync` for targets with a
    velocity (streamed) and without one (point-to-point moves: engage, park, hold), unless
    :meth:`set_target` names one.
    """

    __slots__ = (
        "_acceleration_limit",
        "_axis_deadline",
        "_braking",
        "_drift",
        "_drift_offset",
        "_drifting",
        "_error",
        "_full_acceleration",
        "_full_velocity",
        "_high",
        "_high_array",
        "_input",
        "_jerk",
        "_limits",
        "_low",
        "_low_array",
        "_margin_deadline",
        "_origin",
        "_otg",
        "_output",
        "_plan_acceleration",
        "_plan_max_velocity",
        "_plan_min_velocity",
        "_plan_pose",
        "_plan_sync",
        "_report",
        "_sample",
        "_sync",
        "_target_age",
        "_target_pose",
        "_target_velocity",
        "_tau",
        "_velocity_limit",
        "last_error",
        "lead",
        "period",
        "point_sync",
        "streaming_sync",
    )

    def __init__(
        self,
        envelope: EnvelopeConfig,
        period: float,
        *,
        lead: float = 0.0,
        streaming_sync: Sync = Sync.INDEPENDENT,
        point_sync: Sync = Sync.PHASE,
    ) -> None:
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"period must be positive, got {period}")
        if not (math.isfinite(lead) and lead >= 0.0):
            raise ValueError(f"lead must be >= 0 s, got {lead}")
        self.period = period
        self.lead = lead
        self.streaming_sync = streaming_sync
        self.point_sync = point_sync
        e = envelope
        # per-axis figures are plain lists: six scalars are cheaper in Python than in numpy
        self._high = [e.translation] * 3 + [e.rotation] * 3
        self._low = [-x for x in self._high]
        self._high_array = np.array(self._high)
        self._low_array = -self._high_array
        self._full_velocity = [e.velocity] * 3 + [e.angular_velocity] * 3
        self._full_acceleration = [e.acceleration] * 3 + [e.angular_acceleration] * 3
        self._jerk = [e.jerk] * 3 + [e.angular_jerk] * 3
        self._velocity_limit = list(self._full_velocity)
        self._acceleration_limit = list(self._full_acceleration)
        #: the limits in force as one array for the compiled kernels (rows: motiond._tracking)
        self._limits = np.array(
            [self._jerk, self._acceleration_limit, self._velocity_limit, self._high]
        )
        # the user's target: a point moving on a line, _target_age seconds after it was set
        self._target_pose = [0.0] * AXES
        self._target_velocity = [0.0] * AXES
        self._target_age = 0.0
        self._sync = point_sync
        # each axis is planned in a frame at _origin + _drift * _tau (world = frame + that)
        self._origin = np.zeros(AXES)
        self._drift = np.zeros(AXES)
        self._drift_offset = np.zeros(AXES)
        self._tau = 0.0
        self._drifting = False
        # what ruckig is given (frame coordinates; full limits on axes that are braking)
        self._plan_pose = [0.0] * AXES
        self._plan_max_velocity = list(self._full_velocity)
        self._plan_min_velocity = [-x for x in self._full_velocity]
        self._plan_acceleration = list(self._full_acceleration)
        self._plan_sync = point_sync
        self._axis_deadline = [math.inf] * AXES
        self._margin_deadline = math.inf
        self._braking = False
        self._error = False
        self.last_error = ""
        self._otg = ruckig.Ruckig(AXES, period)
        self._input = ruckig.InputParameter(AXES)
        self._input.max_jerk = self._jerk
        self._input.target_velocity = [0.0] * AXES
        self._input.target_acceleration = [0.0] * AXES
        self._output = ruckig.OutputParameter(AXES)
        self._sample = TrajectorySample()
        self._report = TargetReport()
        self.reset(np.zeros(AXES))

    # --- limits ----------------------------------------------------------------------------

    @property
    def velocity_limit(self) -> Array:
        """Per-axis speed limits in force (m/s, rad/s)."""
        return np.array(self._velocity_limit)

    @property
    def acceleration_limit(self) -> Array:
        """Per-axis acceleration limits in force (m/s^2, rad/s^2)."""
        return np.array(self._acceleration_limit)

    @property
    def jerk_limit(self) -> Array:
        """Per-axis jerk limits (m/s^3, rad/s^3): always the docs/parameters.md ones."""
        return np.array(self._jerk)

    @property
    def box(self) -> Array:
        """The envelope box: per-axis displacement limits (m, rad), symmetric about neutral."""
        return np.array(self._high)

    def set_limits(self, scale: float = 1.0) -> None:
        """Table 1.2 velocity and acceleration times ``scale`` (0, 1]; the docs/parameters.md jerk as is.

        The jerk is never reduced: with a lower jerk a state that is still accelerating takes
        longer to stop accelerating, and its speed can overshoot even the Table 1.2 limit
        (``docs/trajectory.md``). With the full jerk it cannot.
        """
        if not (math.isfinite(scale) and 0.0 < scale <= 1.0):
            raise ValueError(f"scale must be in (0, 1], got {scale}")
        self._velocity_limit = [x * scale for x in self._full_velocity]
        self._acceleration_limit = [x * scale for x in self._full_acceleration]
        self._limits_changed()

    def set_limits_park(self, speed: float, acceleration: float) -> None:
        """Parking limits (docs/parameters.md): translations at ``speed`` (m/s) and ``acceleration`` (m/s^2).

        Rotations get the same fractions of their Table 1.2 limits (0.1 m/s of 1 m/s gives
        3 deg/s of 30 deg/s; 0.5 m/s^2 of 9.8 gives 20.4 deg/s^2 of 400); the jerk stays
        as in :meth:`set_limits`.
        """
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"park speed must be positive, got {speed}")
        if not (math.isfinite(acceleration) and acceleration > 0.0):
            raise ValueError(f"park acceleration must be positive, got {acceleration}")
        speed_fraction = min(speed / self._full_velocity[0], 1.0)
        acceleration_fraction = min(acceleration / self._full_acceleration[0], 1.0)
        self._velocity_limit = [x * speed_fraction for x in self._full_velocity]
        self._acceleration_limit = [x * acceleration_fraction for x in self._full_acceleration]
        self._limits_changed()

    def _limits_changed(self) -> None:
        self._limits[_tracking.ACCELERATION] = self._acceleration_limit
        self._limits[_tracking.VELOCITY] = self._velocity_limit
        self._plan_user_target()

    # --- inputs ------------------------------------------------------------------------------

    def reset(
        self,
        pose: ArrayLike,
        velocity: ArrayLike | None = None,
        acceleration: ArrayLike | None = None,
    ) -> TargetReport:
        """Start from a given state (e.g. the measured pose at engage) and hold it.

        The pose is clipped into the envelope box (reported); the velocity and acceleration
        are taken as given (default zero): ruckig brings a state beyond the limits back within
        them. A state moving fast toward a face may not be able to stop inside the box; the
        next step then reports ``error``.
        """
        r = self._report
        r.position_clipped = r.velocity_clipped = False
        p = _six(pose)
        v = [0.0] * AXES if velocity is None else _six(velocity)
        a = [0.0] * AXES if acceleration is None else _six(acceleration)
        if p is None or v is None or a is None:
            r.accepted = False
            r.reason = "reset state must be three finite 6-vectors"
            return r
        clipped = [min(max(x, lo), hi) for x, lo, hi in zip(p, self._low, self._high, strict=True)]
        r.position_clipped = clipped != p
        r.pose[:] = clipped
        r.velocity[:] = 0.0
        r.accepted, r.reason = True, ""
        s = self._sample
        s.pose[:] = clipped
        s.velocity[:] = v
        s.acceleration[:] = a
        s.done = False
        self._origin[:] = 0.0
        self._drift[:] = 0.0
        self._tau = 0.0
        inp = self._input
        inp.current_position = clipped
        inp.current_velocity = v
        inp.current_acceleration = a
        self._target_pose = clipped
        self._target_velocity = [0.0] * AXES
        self._target_age = 0.0
        self._sync = self.point_sync
        self._error = False
        self.last_error = ""
        self._otg.reset()
        self._plan_user_target()
        return r

    def set_target(
        self,
        pose: ArrayLike,
        velocity: ArrayLike | None = None,
        *,
        age: float = 0.0,
        sync: Sync | None = None,
    ) -> TargetReport:
        """Aim at ``pose`` (m, rad), moving at ``velocity`` (m/s, rad/s; default at rest).

        With a velocity the target is the moving point ``pose + velocity (age + lead + t)``,
        where ``age`` (s) is how long ago the command was received and ``t`` the time from
        now. The target is clipped to the envelope box and its velocity to the limits and the
        braking margin (reported). An input that is not a finite 6-vector is rejected and
        never reaches ruckig.
        """
        r = self._report
        r.position_clipped = r.velocity_clipped = False
        p = _six(pose)
        v = [0.0] * AXES if velocity is None else _six(velocity)
        if p is None or v is None or not math.isfinite(age):
            r.accepted = False
            r.reason = "target must be a finite 6-vector (pose and velocity) and a finite age"
            return r
        if velocity is not None:
            ahead = max(age, 0.0) + self.lead
            if ahead:
                p = [x + vx * ahead for x, vx in zip(p, v, strict=True)]
        target = [min(max(x, lo), hi) for x, lo, hi in zip(p, self._low, self._high, strict=True)]
        r.position_clipped = target != p
        if sync is None:
            sync = self.point_sync if velocity is None else self.streaming_sync
        if (
            velocity is None
            and not self._error
            and sync is self._sync
            and target == self._target_pose
            and not any(self._target_velocity)
        ):  # the resting target in force again (a held pose streamed): the plan stands
            r.pose[:] = target
            r.velocity[:] = 0.0
            r.accepted, r.reason = True, ""
            return r
        r.velocity_clipped = self._clip_velocity(target, v)
        r.pose[:] = target
        r.velocity[:] = v
        r.accepted, r.reason = True, ""
        self._target_pose = target
        self._target_velocity = v
        self._target_age = 0.0
        self._sync = sync
        self._error = False
        self.last_error = ""
        self._plan_user_target()
        return r

    def _clip_velocity(self, pose: list[float], velocity: list[float]) -> bool:
        """Clip ``velocity`` in place to the limits and to braking inside the box; True if cut.

        The braking room toward the face ahead is reduced by one period at the speed limit,
        so the guard of :meth:`_stop_at_margin` (which looks one period ahead) is in time.
        """
        clipped = False
        for i in range(AXES):
            v = velocity[i]
            if v == 0.0:
                continue
            room = (self._high[i] - pose[i]) if v > 0.0 else (pose[i] - self._low[i])
            room -= self._velocity_limit[i] * self.period
            limit = min(
                self._velocity_limit[i],
                safe_speed(room, self._acceleration_limit[i], self._jerk[i]),
            )
            if abs(v) > limit:
                velocity[i] = math.copysign(limit, v)
                clipped = True
        return clipped

    # --- frames and plans --------------------------------------------------------------------

    def _rebase(self) -> None:
        """Move the frames' origins to where they are now (the frame states do not change)."""
        if self._tau:
            self._origin += self._drift * self._tau
            self._tau = 0.0

    def _plan_user_target(self) -> None:
        """Plan from the current state to the user's target, with its limits and sync.

        Every axis gets a frame: at rest for a resting target (the target is a position to
        reach), moving with a moving target (the target is the frame's origin).
        """
        self._braking = False
        self._rebase()
        age = self._target_age
        pose, velocity = self._target_pose, self._target_velocity
        if age:  # a moving target has moved on since it was set
            for i in range(AXES):
                if velocity[i]:
                    pose[i] = min(max(pose[i] + velocity[i] * age, self._low[i]), self._high[i])
            self._target_age = 0.0
        self._clip_velocity(pose, velocity)
        inp = self._input
        position, speed = inp.current_position, inp.current_velocity
        origin, drift = self._origin, self._drift
        for i in range(AXES):
            world_position = position[i] + origin[i]
            world_speed = speed[i] + drift[i]
            limit = self._velocity_limit[i]
            v = velocity[i]
            if v:
                o, u = pose[i], math.copysign(min(abs(v), DRIFT_FRACTION * limit), v)
                self._plan_pose[i] = 0.0
            else:
                o = u = 0.0
                self._plan_pose[i] = pose[i]
            origin[i], drift[i] = o, u
            position[i] = world_position - o
            speed[i] = world_speed - u
            self._plan_max_velocity[i] = limit - u
            self._plan_min_velocity[i] = -limit - u
        inp.current_position = position
        inp.current_velocity = speed
        self._plan_acceleration = list(self._acceleration_limit)
        self._plan_sync = self._sync
        self._write_plan()

    def _to_rest_frame(self, i: int, position: list[float], speed: list[float]) -> None:
        """Give axis ``i`` a frame at rest (in the lists of current frame states, ``tau`` = 0)."""
        position[i] += self._origin[i]
        speed[i] += self._drift[i]
        self._origin[i] = self._drift[i] = 0.0

    def _write_plan(self) -> None:
        inp = self._input
        inp.target_position = self._plan_pose
        inp.max_velocity = self._plan_max_velocity
        inp.min_velocity = self._plan_min_velocity
        inp.max_acceleration = self._plan_acceleration
        inp.synchronization = _RUCKIG_SYNC[self._plan_sync]
        self._arm_guard()

    # --- the cycle ---------------------------------------------------------------------------

    def step(self) -> TrajectorySample:
        """Advance one period and return the new setpoint (never raises)."""
        inp, out, s = self._input, self._output, self._sample
        try:
            result = self._otg.update(inp, out)
            if out.new_calculation:
                result = self._vet_plan(result)
        except ruckig.RuckigError as exc:
            self._hold(str(exc))
            return s
        tau = self._tau = self._tau + self.period
        self._target_age += self.period
        s.pose[:] = out.new_position
        s.velocity[:] = out.new_velocity
        s.acceleration[:] = out.new_acceleration
        if self._drifting:
            offset = self._drift_offset
            np.multiply(self._drift, tau, out=offset)
            offset += self._origin
            s.pose += offset
            s.velocity += self._drift
        elif self._origin.any():
            s.pose += self._origin
        # ruckig's extrema carry ~1e-8 of rounding at these jerks: the box holds exactly
        np.clip(s.pose, self._low_array, self._high_array, out=s.pose)
        out.pass_to_input(inp)
        finished = result == _FINISHED
        if finished and self._braking:
            self._plan_user_target()  # stopped: head for the target again from rest
            finished = False
        else:
            near = self._near_face(tau) if self._drifting else []
            if near or tau + self.period > self._margin_deadline:
                self._stop_at_margin(tau, near)
        s.done = finished
        s.braking = self._braking
        s.error = self._error
        return s

    def _hold(self, reason: str) -> None:
        """Ruckig failed: stay at the last pose, at rest, and report it."""
        s, inp = self._sample, self._input
        self._error = True
        self.last_error = reason
        s.velocity[:] = 0.0
        s.acceleration[:] = 0.0
        s.done = False
        s.braking = False
        s.error = True
        here = s.pose.tolist()
        self._origin[:] = 0.0
        self._drift[:] = 0.0
        self._tau = 0.0
        inp.current_position = here
        inp.current_velocity = [0.0] * AXES
        inp.current_acceleration = [0.0] * AXES
        self._target_pose = here
        self._target_velocity = [0.0] * AXES
        self._target_age = 0.0
        self._otg.reset()
        self._plan_user_target()

    def _outside_box(self) -> list[int]:
        """Axes whose new plan leaves the box.

        Ruckig's position extrema are in the axis's frame; over the plan's duration the frame
        drifts by at most ``drift * duration``, which widens them (exact for frames at rest).
        A state beyond the plan's velocity or acceleration limits (a limit cut mid-move, e.g.
        to park) is braked first, and ruckig's extrema do not reach where that brake ends (a
        stop at 1.005 m reported as 0.996); nor do they always for a state whose acceleration
        still speeds it up (at the limit toward a face: -0.776 rad reported, -0.786 reached).
        Such an axis is also checked by its own stop point, :func:`braking_distance` at the
        plan's acceleration from the current state: exact when the acceleration does not slow
        the motion (no plan stops sooner), an upper bound only for the state beyond limits.
        """
        trajectory = self._output.trajectory
        if self._plan_sync is Sync.INDEPENDENT:
            ends: list[float] = trajectory.independent_min_durations
        else:
            ends = [trajectory.duration] * AXES
        low, high = self._low, self._high
        origin, drift = self._origin.tolist(), self._drift.tolist()
        inp = self._input
        position, speed = inp.current_position, inp.current_velocity
        start_acceleration = inp.current_acceleration
        bad = []
        for i, bound in enumerate(trajectory.position_extrema):
            u = drift[i]
            lowest = origin[i] + bound.min + min(u, 0.0) * ends[i]
            highest = origin[i] + bound.max + max(u, 0.0) * ends[i]
            v, a0, limit = speed[i], start_acceleration[i], self._plan_acceleration[i]
            world = v + u
            if (
                not self._plan_min_velocity[i] <= v <= self._plan_max_velocity[i]
                or not abs(a0) <= limit
                or world * a0 >= 0.0
            ):  # the stop point, where ruckig's extrema may miss it (docstring)
                d = braking_distance(world, limit, self._jerk[i], a0)
                stop = position[i] + origin[i] + math.copysign(d, world if world else a0)
                lowest, highest = min(lowest, stop), max(highest, stop)
            if lowest < low[i] - ENVELOPE_TOLERANCE or highest > high[i] + ENVELOPE_TOLERANCE:
                bad.append(i)
        return bad

    def _vet_plan(self, result: Any) -> Any:
        """Replace a new plan that leaves the box (module docstring, item 2); arm the guard."""
        inp = self._input
        bad = self._outside_box()
        moving = [i for i in bad if self._drift[i] != 0.0]
        if moving:  # first: come to rest where the moving target is now
            position, speed = inp.current_position, inp.current_velocity
            for i in moving:
                self._plan_pose[i] = self._target_pose[i] = float(self._origin[i])
                self._target_velocity[i] = 0.0
                self._to_rest_frame(i, position, speed)
                limit = self._velocity_limit[i]
                self._plan_max_velocity[i], self._plan_min_velocity[i] = limit, -limit
            inp.current_position = position
            inp.current_velocity = speed
            self._write_plan()
            result = self._otg.update(inp, self._output)
            bad = self._outside_box()
        stopping: set[int] = set()
        while bad and not stopping.issuperset(bad):
            # then: stop as fast as Table 1.2 allows and come back to where the stop began
            self._braking = True
            stopping.update(bad)
            position, speed = inp.current_position, inp.current_velocity
            for i in bad:
                self._to_rest_frame(i, position, speed)
                self._plan_pose[i] = position[i]
                self._plan_max_velocity[i] = self._full_velocity[i]
                self._plan_min_velocity[i] = -self._full_velocity[i]
                self._plan_acceleration[i] = self._full_acceleration[i]
            inp.current_position = position
            inp.current_velocity = speed
            self._plan_sync = Sync.INDEPENDENT
            self._write_plan()
            result = self._otg.update(inp, self._output)
            bad = self._outside_box()
        if bad:
            self._error = True
            self.last_error = "the state cannot be kept inside the envelope box"
        return result

    def _arm_guard(self) -> None:
        """When (``tau``) each drifting frame comes within braking distance of the box."""
        deadline = self._axis_deadline
        origin, drift = self._origin.tolist(), self._drift.tolist()
        self._drifting = any(drift)
        for i in range(AXES):
            u = drift[i]
            if u == 0.0:
                deadline[i] = math.inf
                continue
            room = (self._high[i] - origin[i]) if u > 0.0 else (origin[i] - self._low[i])
            d = braking_distance(u, self._plan_acceleration[i], self._jerk[i])
            deadline[i] = (room - d) / abs(u)
        self._margin_deadline = min(deadline)

    def _near_face(self, tau: float) -> list[int]:
        """Drifting axes whose state could not stop inside the box after one more period.

        The frame's guard (:meth:`_arm_guard`) times the moving *target*; a state still
        catching up with it (faster, accelerating) reaches its point of no return sooner.
        One period ahead, the acceleration grown by the jerk limit toward the face, then a
        :func:`braking_distance` from there."""
        inp, dt = self._input, self.period
        position, speed = inp.current_position, inp.current_velocity
        acceleration = inp.current_acceleration
        origin, drift = self._origin.tolist(), self._drift.tolist()
        near = []
        for i in range(AXES):
            u = drift[i]
            if u == 0.0:
                continue
            v, a, limit = speed[i] + u, acceleration[i], self._plan_acceleration[i]
            toward = math.copysign(1.0, v if v else a)
            a_next = toward * min(max(toward * a + self._jerk[i] * dt, 0.0), limit)
            v_next = v + 0.5 * (a + a_next) * dt
            p_next = position[i] + origin[i] + u * tau + 0.5 * (v + v_next) * dt
            stop = p_next + toward * braking_distance(v_next, limit, self._jerk[i], a_next)
            if not (self._low[i] <= stop <= self._high[i]):  # NaN counts as near
                near.append(i)
        return near

    def _stop_at_margin(self, tau: float, near: list[int]) -> None:
        """Stop the axes whose moving target would come within braking distance of the box,
        and ``near``, those whose state would otherwise pass its point of no return
        (:meth:`_near_face`). The stop is where the state comes to rest braking from its speed
        and acceleration."""
        horizon = tau + self.period
        stop_axes = [i for i in range(AXES) if self._axis_deadline[i] < horizon or i in near]
        self._rebase()
        inp = self._input
        position, speed = inp.current_position, inp.current_velocity
        acceleration = inp.current_acceleration
        for i in stop_axes:
            self._to_rest_frame(i, position, speed)
            v = speed[i]
            d = braking_distance(v, self._plan_acceleration[i], self._jerk[i], acceleration[i])
            ahead = math.copysign(d, v if v else acceleration[i])
            stop = min(max(position[i] + ahead, self._low[i]), self._high[i])
            self._plan_pose[i] = self._target_pose[i] = stop
            self._target_velocity[i] = 0.0
            limit = self._velocity_limit[i]
            self._plan_max_velocity[i], self._plan_min_velocity[i] = limit, -limit
        inp.current_position = position
        inp.current_velocity = speed
        self._plan_sync = Sync.INDEPENDENT
        self._write_plan()


class StreamVelocityEstimator:
    """Velocity (m/s, rad/s) of a stream of neutral-relative poses that carries none.

    The least-squares slope of pose against receive time over the last ``window`` seconds
    (at least ``min_samples`` samples): receive-time jitter averages out instead of being
    divided by one short interval, at the cost of a lag of about half the window. A gap
    longer than ``pause`` (s), or a time going backwards, starts afresh (velocity zero until a
    second sample). Non-finite poses are ignored. The returned array is reused.
    """

    __slots__ = (
        "_count",
        "_head",
        "_poses",
        "_times",
        "_velocity",
        "capacity",
        "min_samples",
        "pause",
        "window",
    )

    def __init__(
        self,
        window: float = 0.02,
        pause: float = 0.1,
        min_samples: int = 3,
        capacity: int = 64,
    ) -> None:
        if not (window > 0.0 and pause > 0.0 and 2 <= min_samples <= capacity):
            raise ValueError("need window > 0, pause > 0 and 2 <= min_samples <= capacity")
        self.window = window
        self.pause = pause
        self.min_samples = min_samples
        self.capacity = capacity
        # each sample is written twice, so the latest n are always one contiguous slice
        self._times = np.zeros(2 * capacity)
        self._poses = np.zeros((2 * capacity, AXES))
        self._velocity = np.zeros(AXES)
        self._count = 0
        self._head = 0

    def reset(self) -> None:
        """Forget the stream."""
        self._count = 0
        self._head = 0
        self._velocity[:] = 0.0

    def update(self, pose: ArrayLike, received: float) -> Array:
        """Add a sample (pose, receive time in s) and return the velocity estimate."""
        p = _six(pose)
        if p is None or not math.isfinite(received):
            return self._velocity
        cap = self.capacity
        if self._count:
            last = self._times[self._head + cap - 1]
            if received - last > self.pause or received < last:
                self.reset()
        k = self._head
        self._times[k] = self._times[k + cap] = received
        self._poses[k] = self._poses[k + cap] = p
        self._head = (k + 1) % cap
        self._count = min(self._count + 1, cap)
        end = self._head + cap  # the latest sample is at end - 1
        times = self._times[end - self._count : end]
        n = max(int(np.count_nonzero(times >= received - self.window)), self.min_samples)
        n = min(n, self._count)
        if n < 2:
            self._velocity[:] = 0.0
            return self._velocity
        t = times[-n:] - times[-n:].mean()
        tt = float(t @ t)
        if tt <= 0.0:  # all at the same instant: keep the last estimate
            return self._velocity
        poses = self._poses[end - n : end]
        np.divide(t @ (poses - poses.mean(axis=0)), tt, out=self._velocity)
        return self._velocity


@dataclass(slots=True)
class StreamSample:
    """A streamed command as the generator should aim at it (neutral-relative, SI).

    ``pose``, ``velocity``, ``acceleration``, ``jerk``: the stream's state at the sample's own
    ``time`` (s), each axis scaled by ``scale`` (1 for a stream inside the envelope). ``step``: the sample
    jumped further than the envelope's speed allows over its interval (a step or a spike):
    its velocity and acceleration are zero, the generator moves there as a point-to-point
    target. ``restart``: the hold's derivatives restarted at this sample (a kink or a pause
    in a moving stream): the tracker takes the stream up anew, as at its start. The object
    and its arrays are reused by the next update.
    """

    pose: Array = field(default_factory=lambda: np.zeros(AXES))
    velocity: Array = field(default_factory=lambda: np.zeros(AXES))
    acceleration: Array = field(default_factory=lambda: np.zeros(AXES))
    jerk: Array = field(default_factory=lambda: np.zeros(AXES))
    scale: Array = field(default_factory=lambda: np.ones(AXES))
    time: float = 0.0
    step: bool = False
    restart: bool = False


class StreamShaper:
    """A second-order hold of a pose stream, with adaptive scaling of what is infeasible.

    Each sample (pose, optional velocity, the time it was *sent*, s) gives the stream's state at
    that time: the velocity given, or the slope of the quadratic through the last three poses
    (lag-free for any quadratic), and the acceleration, the slope of the quadratic through the
    last three velocities (or the curvature of the poses' quadratic). Sample times are the
    client's send times when it stamps its commands, so arrival jitter does not enter the
    derivatives; dropped samples only widen the spacing.

    Adaptive scaling (per axis, about neutral): a stream that demands more than the envelope
    (``|pose| / box``, ``|velocity| / V``, ``|acceleration| / A`` above ``FEASIBLE``) is
    scaled toward the factor that brings it back inside with the time constant ``attack``
    (s; default 0: at once, so that the factor stays put over a period of a sine), and
    the factor returns
    toward 1 with the time constant ``release`` (s) when the demand falls. The tracker keeps
    the limits meanwhile. A scaled sine is a
    smaller sine in phase, never a triangle behind it (what a plain rate limiter makes), and
    never beyond the commanded excursion (the factor is at most 1).

    Steps and spikes: a pose that moved further since the last sample than the speed limit
    allows over the interval (times ``STEP_FACTOR``) is not a sampled trajectory: the hold
    restarts there at rest (``step``), and the generator shapes the move, time-optimally and
    without overshoot. A gap longer than ``pause`` (s) or a time going backwards restarts too.

    Kinks: a stream whose acceleration jumps at one sample (a sine started at full speed from
    rest, a stream that stops dead; ``KINK_FACTOR``) restarts the hold's derivatives at that
    sample, moving, without scaling the stream: the central differences across a kink read
    an acceleration of ``Δv / (t₂ - t₀)`` that lasts two samples, and scaling on it would
    shrink the whole stream for seconds (the release). The tracker takes it up anew
    (``restart``: fade-in or plan), as at a stream's start.
    """

    #: demand above a limit is scaled down to this fraction of it
    FEASIBLE = 0.98
    #: a jump beyond this many times the speed limit over the interval is a step
    STEP_FACTOR = 2.0
    #: a jump of the stream's acceleration between two intervals beyond this many times the
    #: limit is a kink (:meth:`_kinked`): exactly the jump whose central difference would read
    #: as a demand above the limit; a sine at k A/w^2 sampled every T jumps by only k A wT
    KINK_FACTOR = 2.0
    #: s: a sample sent closer than this (and than half the last interval) after the last
    #: one taken is skipped (:meth:`spaced`)
    MIN_SPACING = 0.001

    __slots__ = (
        "_acceleration",
        "_box",
        "_count",
        "_curvature",
        "_curvature_before",
        "_curvature_time",
        "_curvatures",
        "_curvatures_before",
        "_demand",
        "_have_acceleration",
        "_kink",
        "_last_acceleration",
        "_later",
        "_poses",
        "_same_sign",
        "_sample",
        "_speed",
        "_times",
        "_velocities",
        "_work",
        "attack",
        "pause",
        "release",
    )

    def __init__(
        self,
        envelope: EnvelopeConfig,
        *,
        attack: float = 0.0,
        release: float = 2.0,
        pause: float = 0.1,
    ) -> None:
        if not (attack >= 0.0 and release > 0.0 and pause > 0.0):
            raise ValueError("need attack >= 0, release > 0 and pause > 0 (s)")
        self.attack = attack
        e = envelope
        self._box = np.array([e.translation] * 3 + [e.rotation] * 3)
        self._speed = np.array([e.velocity] * 3 + [e.angular_velocity] * 3)
        self._acceleration = np.array([e.acceleration] * 3 + [e.angular_acceleration] * 3)
        self.release = release
        self.pause = pause
        self._times = [0.0, 0.0, 0.0]  # oldest first
        self._poses = np.zeros((3, AXES))
        self._velocities = np.zeros((3, AXES))
        self._count = 0
        self._demand = np.zeros(AXES)
        self._work = np.zeros(AXES)
        self._kink = np.zeros(AXES)
        self._curvature = np.zeros(AXES)
        self._curvature_before = np.zeros(AXES)
        self._curvature_time = 0.0
        self._curvatures = False
        self._curvatures_before = False
        self._later = np.zeros(AXES)
        self._same_sign = np.zeros(AXES, dtype=bool)
        self._last_acceleration = np.zeros(AXES)
        self._have_acceleration = False
        self._sample = StreamSample()

    def reset(self) -> None:
        """Forget the stream (scale back to 1)."""
        self._count = 0
        self._curvatures = False
        self._have_acceleration = False
        s = self._sample
        s.velocity[:] = 0.0
        s.acceleration[:] = 0.0
        s.jerk[:] = 0.0
        s.scale[:] = 1.0
        s.step = False

    def _push(self, t: float, pose: Array, velocity: Array | None) -> None:
        self._times[0], self._times[1], self._times[2] = self._times[1], self._times[2], t
        self._poses[0:2] = self._poses[1:3]
        self._poses[2] = pose
        self._velocities[0:2] = self._velocities[1:3]
        if velocity is not None:
            self._velocities[2] = velocity
        self._count = min(self._count + 1, 3)

    def _stream_demand(self, velocity: Array | None, s: StreamSample) -> None:
        """Per axis, the largest of ``|pose| / box``, ``|velocity| / V``, ``|acceleration| / A``
        into ``_demand``: what the stream asks of the envelope, judged on the samples
        themselves, not on the hold's extrapolated derivatives (whose error, up to ~(w T)^2 / 3
        at the newest sample, would scale a sine exactly at a limit).

        With three samples the velocity is the central difference at the middle one,
        ``(p2 - p0) / (t2 - t0)`` (or the given velocity), and the acceleration the smaller of
        the last two interval accelerations ``(v2 - v1) / (t2 - t1)`` and ``(v1 - v0) / (t1 -
        t0)`` (or of the poses' last two curvatures), 0 when they differ in sign. Each is the
        stream's mean over its span, so for exact samples of a feasible stream none exceeds
        the limit (for a sine they read low by about (w T)^2 / 6, at most 1.6 % at 5 Hz
        streamed at 100 Hz: a stream exactly at a limit is never scaled, one beyond it is
        scaled to just under it); and a jump in one interval alone (a sine started at speed
        after a pause, which the kink test misses when the intervals differ: 16 ms then 2 ms
        at 500 Hz read 1.45 A and scaled a 50 % sine to 0.68) is not a demand.
        """
        demand, work = self._demand, self._work
        np.divide(np.abs(self._poses[2]), self._box, out=demand)
        if self._count < 3:  # too few samples for central differences: the hold's estimates
            np.divide(np.abs(s.velocity), self._speed, out=work)
            np.maximum(demand, work, out=demand)
            np.divide(np.abs(s.acceleration), self._acceleration, out=work)
            np.maximum(demand, work, out=demand)
            return
        t0, t1, t2 = self._times
        if velocity is None:
            np.subtract(self._poses[2], self._poses[0], out=work)
            work /= t2 - t0
        else:
            work[:] = velocity
        np.abs(work, out=work)
        work /= self._speed
        np.maximum(demand, work, out=demand)
        later = self._later
        if velocity is None:  # the quadratic's curvature (at its nodes' mean), the one before
            later[:] = self._curvature
            work[:] = self._curvature_before if self._curvatures_before else self._curvature
        else:
            v = self._velocities
            np.subtract(v[2], v[1], out=later)
            later /= t2 - t1
            np.subtract(v[1], v[0], out=work)
            work /= t1 - t0
        np.multiply(work, later, out=self._kink)  # free until _kinked
        np.greater(self._kink, 0.0, out=self._same_sign)
        np.abs(work, out=work)
        np.abs(later, out=later)
        np.minimum(work, later, out=work)
        work *= self._same_sign
        work /= self._acceleration
        np.maximum(demand, work, out=demand)

    def _kinked(self, pose: Array, velocity: Array | None, gap: float) -> bool:
        """True when the stream's acceleration jumps at this sample by more than
        ``KINK_FACTOR`` times the limit: the jump the central differences would read as a
        demand above the limit (a sine at k A/w^2 sampled every T jumps by k A wT).

        Velocity given (two samples before this one): the interval accelerations ``a =
        (v - v₂)/gap`` and ``a₂ = (v₂ - v₁)/(t₂ - t₁)``, kink if ``|a - a₂| > K A`` (the central
        difference across a jump ``Δv`` reads ``Δv / 2T``). Poses alone (three before): the
        second divided differences of the poses, kink if they differ by more than ``K A / 2``
        (the poses' curvature across a jump in slope reads it twice as high)."""
        p, t, kink, work = self._poses, self._times, self._kink, self._work
        before = t[2] - t[1]
        if velocity is not None and self._count >= 2:
            v = self._velocities
            np.subtract(velocity, v[2], out=kink)
            kink /= gap
            np.subtract(v[2], v[1], out=work)
            work /= before
            threshold = self.KINK_FACTOR
        elif velocity is None and self._count >= 3:
            earlier = t[1] - t[0]
            # the newest second divided difference, 2 (s - s₂) / (gap + before) ...
            np.subtract(pose, p[2], out=kink)
            kink /= gap
            np.subtract(p[2], p[1], out=work)
            work /= before
            kink -= work
            kink *= 2.0 / (gap + before)
            # ... and the one before it, 2 (s₂ - s₁) / (before + earlier)
            np.subtract(p[1], p[0], out=self._demand)  # free until _stream_demand
            self._demand /= earlier
            self._demand *= -1.0
            self._demand += work
            np.multiply(self._demand, 2.0 / (before + earlier), out=work)
            threshold = 0.5 * self.KINK_FACTOR
        else:
            return False
        kink -= work
        np.abs(kink, out=kink)
        kink /= self._acceleration
        return bool(np.any(kink > threshold))

    def spaced(self, sent: float) -> bool:
        """False for a sample sent less than ``MIN_SPACING`` s, and less than half the last
        interval, after the last one this shaper took: its caller skips it and the hold goes
        on from the last one (docs/trajectory.md, "Irregular streams"). Three samples a
        fraction of a millisecond apart make the hold's derivatives divide the stream's
        curvature by that fraction. True otherwise, and for a time going backwards or not a
        number (:meth:`update` restarts on those)."""
        if self._count < 2:
            return True
        t = self._times
        return not (0.0 < sent - t[2] < min(self.MIN_SPACING, 0.5 * (t[2] - t[1])))

    def update(self, pose: Array, velocity: Array | None, sent: float) -> StreamSample:
        """Add a sample (finite 6-vectors, already accepted; ``sent`` in s) and return the state
        to aim at. Never raises on finite input."""
        s = self._sample
        s.step = s.restart = False
        if self._count:
            last = self._times[2]
            gap = sent - last
            if not (0.0 < gap <= self.pause):  # a pause, or a time going backwards (or NaN)
                self._count = 0
                s.restart = True
            else:
                jump = np.abs(pose - self._poses[2])
                if np.any(jump > self.STEP_FACTOR * self._speed * gap):
                    self._count = 0
                    s.step = True
                elif self._kinked(pose, velocity, gap):
                    self._count = 0  # the derivatives restart here; the hold keeps moving
                    s.restart = True
        self._push(sent, pose, velocity)
        n = self._count
        if n < 3:
            self._curvatures = False
        t0, t1, t2 = self._times
        if n >= 3:
            # derivatives at t2 of the quadratic through the last three samples (Lagrange)
            d01, d02, d12 = t0 - t1, t0 - t2, t1 - t2
            w0 = -d12 / (d01 * d02)  # (t2 - t1) / ((t0 - t1)(t0 - t2))
            w1 = d02 / (d01 * d12)  # (t2 - t0) / ((t1 - t0)(t1 - t2))
            w2 = -(1.0 / d02 + 1.0 / d12)  # (2 t2 - t0 - t1) / ((t2 - t0)(t2 - t1))
            if velocity is None:
                p = self._poses
                np.multiply(p[0], w0, out=s.velocity)
                s.velocity += w1 * p[1]
                s.velocity += w2 * p[2]
                c0, c1, c2 = 2.0 / (d01 * d02), -2.0 / (d01 * d12), 2.0 / (d02 * d12)
                curvature = self._work
                # the acceleration at the nodes' mean (exact for a cubic, at any spacing) ...
                np.multiply(p[0], c0, out=curvature)
                curvature += c1 * p[1]
                curvature += c2 * p[2]
                mean = (t0 + t1 + t2) / 3.0
                # ... carried to t2 with the jerk of the last two curvatures (a cubic's)
                np.subtract(curvature, self._curvature, out=s.acceleration)
                if self._curvatures:
                    s.acceleration *= (t2 - mean) / (mean - self._curvature_time)
                    s.acceleration += curvature
                else:
                    s.acceleration[:] = curvature
                self._curvature_before[:] = self._curvature
                self._curvatures_before = self._curvatures
                self._curvature[:] = curvature
                self._curvature_time = mean
                self._curvatures = True
                self._velocities[2] = s.velocity
            else:
                v = self._velocities
                s.velocity[:] = velocity
                np.multiply(v[0], w0, out=s.acceleration)
                s.acceleration += w1 * v[1]
                s.acceleration += w2 * v[2]
        elif n == 2:
            dt = t2 - t1
            if velocity is None:
                np.subtract(self._poses[2], self._poses[1], out=s.velocity)
                s.velocity /= dt
                self._velocities[2] = s.velocity
                s.acceleration[:] = 0.0
            else:
                s.velocity[:] = velocity
                np.subtract(self._velocities[2], self._velocities[1], out=s.acceleration)
                s.acceleration /= dt
        else:
            s.velocity[:] = 0.0 if velocity is None or s.step else velocity
            s.acceleration[:] = 0.0
            if velocity is not None and not s.step:
                self._velocities[2] = velocity
        # the jerk: the slope of the last two accelerations (zero until there are two)
        if n >= 2 and self._have_acceleration:
            np.subtract(s.acceleration, self._last_acceleration, out=s.jerk)
            s.jerk /= t2 - t1
        else:
            s.jerk[:] = 0.0
        self._last_acceleration[:] = s.acceleration
        self._have_acceleration = n >= 2
        s.time = sent
        # adaptive scaling: attack at once, release with the time constant
        demand, work = self._demand, self._work
        self._stream_demand(velocity, s)
        # above the limit (with no tolerance), the factor that brings it to FEASIBLE of it
        np.maximum(demand, 1.0, out=work)
        np.divide(self.FEASIBLE, work, out=work)
        work[demand <= 1.0] = 1.0  # the factor this sample needs
        scale = s.scale
        if n >= 2:  # down with the attack time constant, up with the release one
            interval = t2 - t1
            down = 1.0 - math.exp(-interval / self.attack) if self.attack > 0.0 else 1.0
            up = 1.0 - math.exp(-interval / self.release)
            np.subtract(work, scale, out=work)
            work *= np.where(work < 0.0, down, up)
            scale += work
        else:
            np.minimum(scale, work, out=scale)
        np.multiply(pose, scale, out=s.pose)
        s.velocity *= scale
        s.acceleration *= scale
        s.jerk *= scale
        return s


class StreamTracker:
    """Follows a stream's hold exactly where it is feasible; shapes the rest smoothly.

    The reference is the latest :class:`StreamSample` carried forward from its send time by a
    third-order hold, ``p + v τ + a τ²/2 + j τ³/6`` (``τ`` = now - sent: the transport delay
    is compensated); the acceleration and jerk terms stop growing after ``hold`` s (a stream
    that stops goes on along a straight line until the controller's staleness timeout).

    Four regimes, chosen every cycle:

    * *tracking* (the normal case): the setpoint follows the reference with the jerk
      ``u = j_r + λ³ e_p + 3 λ² e_v + 3 λ e_a`` (``e`` = reference - setpoint: a triple pole
      at ``-λ``, so the small jumps of the hold at each new sample are smoothed over a few ms
      and a stream on a smooth curve is reproduced without lag), while ``|u|`` stays within
      the jerk limit and the next state within the speed, acceleration and braking limits
      (a next acceleration or speed a little beyond its limit, the hold's error at a peak, is
      held at the limit, and what that leaves is corrected at a lower bandwidth, ``SLOWER``);
    * *fade-in* (a stream the law cannot take up at once: its start off the setpoint's
      state): the reference is ``q + c (r - q)``, ``q`` the setpoint's pose when the fade
      began, ``r`` the hold, ``c`` a quintic smoothstep from 0 to 1 over ``fade`` s or
      longer; a convex combination, so nothing overshoots while the stream is caught. Only
      for a far stream (the plan does not reach it within one horizon) and a setpoint that
      can stop short of it (:meth:`_stops_short`); the plan takes the others;
    * *shaping* (a step, a spike, a jump of the scale, what the fade cannot reach): ruckig, every
      cycle, plans from the setpoint to the reference's state ``horizon`` s ahead (position,
      velocity, acceleration) in at least that time, all axes together: a receding horizon
      that converges onto a moving, curving reference without looping around it, and that
      moves to a resting one time-optimally and without overshoot;
    * *boxed*: a shaping plan that would leave the envelope box (ruckig's community edition
      ignores position limits) is replaced by the :class:`TrajectoryGenerator`, which stops
      inside the box at the reference's clipped pose; shaping resumes once it is at rest.

    ``step(now)`` returns the generator's :class:`TrajectorySample` (reused) in every case.
    """

    #: the tracking law may ask up to this many times the jerk limit (it is then clamped to
    #: the limit) before the plan takes over: the hold's jumps at each sample saturate it
    #: briefly near the envelope's limits
    SATURATION = 2.0
    #: a next acceleration beyond the limit by up to this fraction of it is clamped to the
    #: limit and the law goes on: the hold of a stream exactly at the limit overshoots it by a
    #: few per cent near the peaks (its derivative estimates), which is not a reason to shape
    ACCELERATION_TOLERANCE = 0.1
    #: the tracking law's bandwidth is tried divided by these in turn before the plan (the
    #: fifth: a law at 3.375 asked 2.01 times the jerk limit after a noisy sample, measured)
    SLOWER = (1.0, 1.5, 2.25, 3.375, 5.0625)
    #: at most this many periods the loop skipped are stepped before the current one
    #: (:meth:`step`); a longer stall leaves the setpoint behind by the rest
    CATCH_UP = 4
    #: the shaping plan's attempts (see :meth:`_shape`): horizon in multiples of ``horizon``,
    #: and whether the target carries the reference's acceleration
    ATTEMPTS = ((1.0, True), (2.5, True))

    __slots__ = (
        "_boxed",
        "_fade_from",
        "_fade_pending",
        "_fade_start",
        "_fade_time",
        "_gains",
        "_gen",
        "_have",
        "_hold_kernel",
        "_inp",
        "_last_now",
        "_otg",
        "_out",
        "_ref",
        "_ref_a",
        "_ref_j",
        "_ref_p",
        "_ref_v",
        "_sample",
        "_samples",
        "_slowers",
        "_stream",
        "_stream_rows",
        "_taken_up",
        "_track_kernel",
        "_track_work",
        "_tracking",
        "_u",
        "_work",
        "boxed_cycles",
        "fade",
        "hold",
        "horizon",
        "shaped_cycles",
        "tracked_cycles",
    )

    def __init__(
        self,
        generator: TrajectoryGenerator,
        *,
        bandwidth: float = 150.0,
        hold: float = 0.06,
        horizon: float = 0.02,
        fade: float = 1.0,
        compiled: bool = True,
    ) -> None:
        """``compiled``: the hold and the law as numba kernels (:mod:`motiond._tracking`)."""
        if not (bandwidth > 0.0 and hold >= 0.0 and horizon > 0.0 and fade > 0.0):
            raise ValueError("need bandwidth > 0 (1/s), hold >= 0, horizon > 0 and fade > 0 (s)")
        self.fade = fade
        self._gen = generator
        lam = bandwidth
        self._gains = np.array([lam**3, 3.0 * lam**2, 3.0 * lam])  # the triple pole at -lam
        self._slowers = np.array(self.SLOWER)
        self.hold = hold
        self.horizon = horizon
        # the stream's sample: pose, velocity, acceleration, jerk (rows of one array)
        self._stream_rows = np.zeros((4, AXES))
        self._stream = StreamSample(*self._stream_rows)
        self._have = False
        self._tracking = False
        self._taken_up = False
        self._boxed = False
        self._sample = generator._sample  # the generator's output object, shared
        self._ref = np.zeros((4, AXES))  # the reference: pose, velocity, acceleration, jerk
        self._ref_p, self._ref_v, self._ref_a, self._ref_j = self._ref
        self._u = np.zeros(AXES)
        self._work = np.zeros(AXES)
        self._track_work = np.zeros((3, AXES))
        if compiled:
            self._hold_kernel = _tracking.load_hold_kernel()
            self._track_kernel = _tracking.load_track_kernel()
        else:
            self._hold_kernel = _tracking.hold_kernel
            self._track_kernel = _tracking.track_kernel
        self._fade_from = np.zeros(AXES)
        self._fade_start = math.nan  # no fade in progress
        self._fade_time = 0.0
        self._fade_pending = False
        self._samples = 0  # of the stream being followed
        self._last_now = math.nan  # the last step's time
        self._otg = ruckig.Ruckig(AXES, generator.period)
        self._inp = ruckig.InputParameter(AXES)
        self._inp.max_jerk = list(generator._jerk)
        self._inp.synchronization = ruckig.Synchronization.Time
        self._out = ruckig.OutputParameter(AXES)
        self.tracked_cycles = 0
        self.shaped_cycles = 0
        self.boxed_cycles = 0

    @property
    def tracking(self) -> bool:
        """True while the setpoint follows the hold itself."""
        return self._tracking

    def reset(self) -> None:
        """Forget the stream and hand the state to the generator (which then holds it, or
        moves to a target the caller gives it)."""
        if self._have and not self._boxed:
            s = self._sample
            self._gen.reset(s.pose.copy(), s.velocity.copy(), s.acceleration.copy())
        self._have = False
        self._tracking = False
        self._taken_up = False
        self._boxed = False
        self._fade_start = math.nan
        self._fade_pending = False
        self._last_now = math.nan

    def follow(self, sample: StreamSample) -> None:
        """A new sample of the stream (from :class:`StreamShaper`; copied)."""
        st = self._stream
        st.pose[:] = sample.pose
        st.velocity[:] = sample.velocity
        st.acceleration[:] = sample.acceleration
        st.jerk[:] = sample.jerk
        st.time = sample.time
        st.step = sample.step
        if not self._have or sample.restart:  # a new stream (or one restarted): taken up anew
            if not self._have:
                self._last_now = math.nan
            self._tracking = False
            self._taken_up = False
            self._boxed = self._boxed and self._have
            self._fade_pending = True
            self._samples = 0
        self._samples += 1
        if sample.step:  # a step is shaped to rest (no fade)
            self._taken_up = False
            self._fade_start = math.nan
            self._fade_pending = False
        self._have = True

    def _stops_short(self) -> bool:
        """True if, on every axis, the setpoint can come to rest (its acceleration ramped to
        zero at the jerk limit first, then braked) without passing the reference's pose, and
        moves toward it (or by less than a micrometre away): a fade that starts at rest at its
        pose then lies between it and the stream. A setpoint faster than that (a stream
        started while it moves) is left to the plan."""
        gen, s = self._gen, self._sample
        alim, jerk = gen._acceleration_limit, gen._jerk
        pose, ref = s.pose.tolist(), self._ref_p.tolist()
        velocity, acceleration = s.velocity.tolist(), s.acceleration.tolist()
        for i in range(AXES):
            v, acc, d = velocity[i], acceleration[i], ref[i] - pose[i]
            speed, extra = abs(v), 0.0
            if acc * v > 0.0:  # still accelerating: the ramp of the acceleration to 0 first
                ramp = abs(acc) / jerk[i]
                speed += 0.5 * acc * acc / jerk[i]
                extra = (abs(v) + acc * acc / (3.0 * jerk[i])) * ramp
            room = abs(d) if v * d >= 0.0 else 0.0
            if braking_distance(speed, alim[i], jerk[i]) + extra > room + 1e-6:
                return False
        return True

    def _start_fade(self, at: float) -> None:
        """Fade into the stream from the setpoint's pose, from ``at`` (class docstring, *fade-in*).

        The fade lasts ``fade`` s, longer when the distance ``d`` to the stream needs it: its
        velocity term ``c1 d`` peaks at ``1.875 d / T`` and its acceleration ``c2 d`` at
        ``5.77 d / T^2``; both are kept under half the speed and acceleration limits.
        """
        gen = self._gen
        self._fade_from[:] = self._sample.pose
        d = np.abs(self._ref_p - self._fade_from)
        vlim = np.asarray(gen._velocity_limit)
        alim = np.asarray(gen._acceleration_limit)
        self._fade_time = max(
            self.fade,
            float(np.max(1.875 * d / (0.5 * vlim))),
            float(np.max(np.sqrt(5.78 * d / (0.5 * alim)))),
        )
        self._fade_start = at
        self._fade_pending = False

    def _fade(self, at: float) -> None:
        """The reference faded in: ``q + c (r - q)``, ``q`` the pose the fade started from,
        ``c`` the quintic smoothstep ``10 s^3 - 15 s^4 + 6 s^5`` of ``s = (at - start) / T``
        (c1, c2, c3 its derivatives in time); the derivatives of the product by the product
        rule, so the reference stays C^2 with a continuous jerk."""
        x = (at - self._fade_start) / self._fade_time
        if x >= 1.0:
            self._fade_start = math.nan  # done: the stream itself from here
            return
        x = max(x, 0.0)
        t = self._fade_time
        c = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
        c1 = 30.0 * x * x * (1.0 - x) ** 2 / t
        c2 = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / (t * t)
        c3 = 60.0 * (1.0 - 6.0 * x + 6.0 * x * x) / (t * t * t)
        p, v, a, j, d = self._ref_p, self._ref_v, self._ref_a, self._ref_j, self._work
        np.subtract(p, self._fade_from, out=d)  # r - q
        j *= c  # j = c j_r + 3 c1 a_r + 3 c2 v_r + c3 d
        j += (3.0 * c1) * a
        j += (3.0 * c2) * v
        j += c3 * d
        a *= c  # a = c a_r + 2 c1 v_r + c2 d
        a += (2.0 * c1) * v
        a += c2 * d
        v *= c  # v = c v_r + c1 d
        v += c1 * d
        p[:] = self._fade_from  # p = q + c d
        p += c * d

    def _reference(self, at: float) -> None:
        """The hold at time ``at``: reference pose, velocity, acceleration, jerk."""
        st = self._stream
        if st.step:
            self._ref_p[:] = st.pose
            self._ref_v[:] = 0.0
            self._ref_a[:] = 0.0
            self._ref_j[:] = 0.0
            return
        # tau may be slightly negative: a sample stamped after ``at``
        self._hold_kernel(self._stream_rows, at - st.time, self.hold, self._ref)
        if self._fade_start == self._fade_start:  # a fade in progress (not NaN)
            self._fade(at)

    def _track(self) -> bool:
        """One period of the tracking law, at its bandwidth or, where that would ask more
        than the limits allow (after a clamped stretch near a limit), at a lower one
        (``SLOWER``, only for a moving reference of a stream it had taken up, also after
        the plan's cycles: a gentler correction of what a clamp or the plan left, instead of
        more plan; a resting reference is reached
        by the plan instead, time-optimally and without overshoot). The arithmetic is
        :func:`motiond._tracking.track_kernel`. True if the sample advanced."""
        s, gen = self._sample, self._gen
        used = self._track_kernel(
            self._ref,
            s.pose,
            s.velocity,
            s.acceleration,
            self._gains,
            self._slowers,
            (self._tracking or self._taken_up) and not self._fade_pending,
            self.SATURATION,
            gen._limits,
            gen.period,
            self.ACCELERATION_TOLERANCE,
            self._u,
            self._track_work,
        )
        if used < 0:
            return False
        s.done = True
        s.braking = False
        s.error = False
        self._tracking = True
        self.tracked_cycles += 1
        return True

    def step(self, now: float) -> TrajectorySample:
        """The setpoint for the cycle at ``now`` (s, the clock of the samples' times).

        The law, the plan and the generator advance one period per step: after cycles the
        loop skipped (``now`` more than a period after the last step), the periods missed
        are stepped first, up to ``CATCH_UP`` of them, so that the setpoint stays at the
        stream's time instead of falling a period behind it per skipped cycle."""
        if not self._have:
            self._last_now = math.nan
            return self._gen.step()
        period = self._gen.period
        # NaN (never stepped): none missed
        missed = missed_periods(now - self._last_now, period, self.CATCH_UP)
        self._last_now = now
        for k in range(missed, 0, -1):
            self._step_at(now - k * period)
        return self._step_at(now)

    def _step_at(self, now: float) -> TrajectorySample:
        """One period of :meth:`step`, ending at ``now`` (a stream is being followed)."""
        gen, s = self._gen, self._sample
        if self._boxed:
            self.boxed_cycles += 1
            out = gen.step()
            if out.done and not out.braking:
                self._boxed = False  # at rest inside the box: shape toward the stream again
            return out
        # the current sample is the state one period before now: the law and the plan start
        # there and end at now (plus the generator's lead, if any)
        at = now - gen.period + gen.lead
        self._reference(at)
        if self._track():
            if self._samples >= 3:  # the hold has all its derivatives: the stream is taken up
                self._fade_pending = False
                self._taken_up = True
            return s
        if (
            self._fade_pending and not self._stream.step and float(np.abs(self._ref_v).max()) > 1e-6
        ):  # a moving stream the law cannot take up (a resting one far off is a step: planned)
            self._tracking = False
            if self._shape(at, near=True):  # the plan reaches it within its horizon: no fade
                self.shaped_cycles += 1
                return s
            self._reference(at)
            if self._stops_short():  # far, and a fade from the setpoint's pose is in between
                self._start_fade(at)
                self._reference(at)
                if self._track():
                    return s
            # else the plan takes the stream itself (a fade would stop and turn it back)
        self._tracking = False
        self.shaped_cycles += 1
        if self._shape(at):
            return s
        # the shaping plan would leave the box (or failed): the generator stops inside it
        self._boxed = True
        gen.reset(s.pose.copy(), s.velocity.copy(), s.acceleration.copy())
        gen.set_target(self._ref_p.copy())
        return gen.step()

    def _shape(self, at: float, near: bool = False) -> bool:
        """One cycle of the receding-horizon plan toward the reference ``horizon`` s after
        ``at``; False when the plan leaves the box or ruckig fails (nothing changed then).
        ``near``: only the first attempt, and False (nothing changed) unless it arrives within
        ``1.5 horizon``: the test of a stream the plan takes up at once (no fade).

        From some states no jerk-limited profile reaches the reference's state (moving and
        accelerating) within the horizon, and ruckig's time-optimal answer is then a long
        detour (0.27 s measured, starting at full acceleration the wrong way): the tracking
        law, clamped to the limits, takes that cycle instead where it keeps them, else the
        plan gets a wider horizon (``ATTEMPTS``, within ``hold``).
        """
        gen, s, inp, out = self._gen, self._sample, self._inp, self._out
        vlim, alim, high, jerk = gen._velocity_limit, gen._acceleration_limit, gen._high, gen._jerk
        inp.current_position = s.pose.tolist()
        inp.current_velocity = s.velocity.tolist()
        inp.current_acceleration = s.acceleration.tolist()
        inp.max_velocity = vlim
        inp.max_acceleration = alim
        for widen, with_acceleration in self.ATTEMPTS:
            horizon = self.horizon * widen
            self._reference(at + horizon)
            p = self._ref_p.tolist()
            v = self._ref_v.tolist()
            a = self._ref_a.tolist() if with_acceleration else [0.0] * AXES
            for i in range(AXES):  # a target inside the limits that can still brake in the box
                p[i] = min(max(p[i], -high[i]), high[i])
                v[i] = min(max(v[i], -0.999 * vlim[i]), 0.999 * vlim[i])
                a[i] = min(max(a[i], -0.999 * alim[i]), 0.999 * alim[i])
                room = (high[i] - p[i]) if v[i] >= 0.0 else (high[i] + p[i])
                if braking_distance(v[i], alim[i], jerk[i]) + abs(v[i]) * gen.period > room:
                    return False
            inp.target_position = p
            inp.target_velocity = v
            inp.target_acceleration = a
            inp.minimum_duration = horizon
            try:
                self._otg.update(inp, out)
            except ruckig.RuckigError:
                return False
            if out.trajectory.duration <= 1.5 * horizon:
                break
            if near:
                return False
        for i, bound in enumerate(out.trajectory.position_extrema):
            if (
                bound.min < -high[i] - ENVELOPE_TOLERANCE
                or bound.max > high[i] + ENVELOPE_TOLERANCE
            ):
                return False
        s.pose[:] = out.new_position
        s.velocity[:] = out.new_velocity
        s.acceleration[:] = out.new_acceleration
        s.done = False
        s.braking = False
        s.error = False
        return True
