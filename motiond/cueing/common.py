"""What both cueing options share: input checks, the cue point, the output and its limits.

Frames (docs/cueing.md): the vehicle frame is x forward, y left, z up, like the base frame of
docs/interface.md; specific force ``f = a - g`` (m/s^2, vehicle frame) reads ``[0, 0, +g]``
at rest; angular velocity (rad/s) is in the vehicle frame too. The output is a
neutral-relative pose ``[x, y, z, roll, pitch, yaw]`` (m, rad) and its time derivative, as a
client streams them to the command path (docs/zenoh.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from motiond.config.schema import Config, CueingConfig
from motiond.edge.protocol import ANGULAR_VELOCITY_MAX, SPECIFIC_FORCE_MAX
from motiond.kinematics.rotation import cross, rotation_matrix
from motiond.kinematics.workspace import clamp_pose, is_feasible

Array = NDArray[np.float64]

GRAVITY = 9.80665


class CueingInputError(ValueError):
    """A vehicle sample that cannot be a motion (wrong shape, NaN, infinite, absurd)."""


def check_sample(specific_force: Array, angular_velocity: Array) -> tuple[Array, Array]:
    """The sample as float arrays of 3, or :class:`CueingInputError` naming what is wrong."""
    try:
        f = np.asarray(specific_force, dtype=np.float64)
        w = np.asarray(angular_velocity, dtype=np.float64)
    except (TypeError, ValueError):
        raise CueingInputError("vehicle sample: expected numbers") from None
    if f.shape != (3,) or w.shape != (3,):
        raise CueingInputError(
            f"vehicle sample: expected 3 specific forces and 3 angular velocities, "
            f"got shapes {f.shape} and {w.shape}"
        )
    for name, values, hi, unit in (
        ("specific_force", f, SPECIFIC_FORCE_MAX, "m/s^2"),
        ("angular_velocity", w, ANGULAR_VELOCITY_MAX, "rad/s"),
    ):
        for i in range(3):
            if not (abs(values[i]) <= hi):  # NaN fails this
                raise CueingInputError(
                    f"vehicle sample: {name}[{i}] = {values[i]!r} is not a finite value "
                    f"within +/-{hi:g} {unit}"
                )
    return f, w


@dataclass(slots=True)
class CueOutput:
    """One cueing step's result (neutral-relative; m, rad, and their rates).

    ``pose``/``velocity``: what to stream as the pose command; ``tilt``/``tilt_rate``: the
    tilt-coordination part of roll and pitch (rad, rad/s); ``clamped``: the workspace clamp
    changed the pose this step.
    """

    pose: Array = field(default_factory=lambda: np.zeros(6))
    velocity: Array = field(default_factory=lambda: np.zeros(6))
    tilt: Array = field(default_factory=lambda: np.zeros(2))
    tilt_rate: Array = field(default_factory=lambda: np.zeros(2))
    clamped: bool = False


class CuePoint:
    """Specific force at the cue point ``r`` (vehicle frame): ``f + w' x r + w x (w x r)``.

    ``w'`` is the backward difference of successive angular-velocity samples.
    """

    __slots__ = ("_dt", "_last_w", "_out", "_r", "_started")

    def __init__(self, point: Array, dt: float) -> None:
        self._r = np.array(point, dtype=np.float64)
        self._dt = dt
        self._last_w = np.zeros(3)
        self._started = False
        self._out = np.zeros(3)

    def specific_force(self, f: Array, w: Array) -> Array:
        """The specific force at the cue point (array reused)."""
        if not self._started:
            self._last_w[:] = w
            self._started = True
        w_dot = (w - self._last_w) / self._dt
        self._last_w[:] = w
        self._out[:] = f + cross(w_dot, self._r) + cross(w, cross(w, self._r))
        return self._out


class OutputStage:
    """Head pose -> platform pose, box limits, workspace clamp, velocity (both options).

    The cue is computed for the head at ``platform_reference_point`` (platform frame); the
    platform origin goes to ``head - (R p - p)``. The result is clipped into the cueing box
    (``translation_limit``, ``rotation_limit``) and then, if a pose of the box is still
    infeasible, clamped into the workspace along the segment from the last output (the
    controller's own clamp, docs/control.md). Velocity: backward difference of outputs.
    """

    __slots__ = ("_box", "_dt", "_geometry", "_last", "_limits", "_p", "out")

    def __init__(self, config: Config, dt: float) -> None:
        cue = config.cueing
        self._geometry = config.geometry.geometry()
        self._limits = config.workspace_limits()
        self._p = np.array(cue.platform_reference_point, dtype=np.float64)
        self._box = np.concatenate([cue.translation_limit, cue.rotation_limit])
        self._dt = dt
        self._last = np.zeros(6)
        self.out = CueOutput()

    def finish(self, head_pose: Array) -> CueOutput:
        """The output for a head pose (neutral-relative); ``out`` is reused."""
        pose = head_pose.copy()
        if self._p.any():
            R = rotation_matrix(float(pose[3]), float(pose[4]), float(pose[5]))
            pose[:3] -= R @ self._p - self._p
        np.clip(pose, -self._box, self._box, out=pose)
        g = self._geometry
        target = g.to_base(pose)
        clamped = False
        if not is_feasible(g, self._limits, target):
            result = clamp_pose(g, self._limits, g.to_base(self._last), target)
            pose = g.to_relative(result.pose)
            clamped = True
        out = self.out
        out.velocity[:] = (pose - self._last) / self._dt
        out.pose[:] = pose
        out.clamped = clamped
        self._last[:] = pose
        return out


def cueing_box_feasible(config: Config) -> bool:
    """Every corner of the cueing box (64 poses) inside the workspace (docs/cueing.md)."""
    cue: CueingConfig = config.cueing
    box = np.concatenate([cue.translation_limit, cue.rotation_limit])
    g = config.geometry.geometry()
    limits = config.workspace_limits()
    for k in range(64):
        signs = np.array([1.0 if (k >> i) & 1 else -1.0 for i in range(6)])
        if not is_feasible(g, limits, g.to_base(signs * box)):
            return False
    return True


def tilt_angles(f_low: Array, limit: float) -> tuple[float, float]:
    """Roll and pitch whose gravity gives specific force ``f_low`` (x, y; m/s^2).

    Platform frame reading of gravity at roll phi, pitch theta (eq. 2.4):
    ``f_x = -g sin theta``, ``f_y = g cos theta sin phi``; each angle within +/- ``limit``.
    """
    s = math.sin(limit)
    pitch = -math.asin(min(max(float(f_low[0]) / GRAVITY, -s), s))
    roll = math.asin(min(max(float(f_low[1]) / GRAVITY, -s), s))
    return roll, pitch
