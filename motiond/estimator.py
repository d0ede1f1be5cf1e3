"""Platform velocity from successive FK poses (docs/control.md step 4).

A first-order low-pass of the finite difference of the pose vector (pose rates: m/s and
rad/s of roll, pitch, yaw), then omega = B · angle rates (eq. 2.7) for the twist in the base
frame. Pure state machine: ``update(pose, dt)``; the arithmetic is one scalar kernel
(:func:`estimator_kernel`), compiled where numba is available.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from motiond._jit import KernelLoader

Array = NDArray[np.float64]


def estimator_kernel(
    pose: Array, last: Array, alpha: float, dt: float, pose_rate: Array, twist: Array
) -> None:
    """``pose_rate += alpha ((pose - last) / dt - pose_rate)`` (skipped for ``alpha`` 0), then
    ``last = pose`` and ``twist = [rates_xyz, B(pitch, yaw) · angle rates]`` (eqs. 2.7-2.8)."""
    for k in range(6):
        if alpha > 0.0:
            pose_rate[k] += alpha * ((pose[k] - last[k]) / dt - pose_rate[k])
        last[k] = pose[k]
    cp, sp = math.cos(pose[4]), math.sin(pose[4])
    cy, sy = math.cos(pose[5]), math.sin(pose[5])
    rd, pd, yd = pose_rate[3], pose_rate[4], pose_rate[5]
    twist[0] = pose_rate[0]
    twist[1] = pose_rate[1]
    twist[2] = pose_rate[2]
    twist[3] = cp * cy * rd - sy * pd
    twist[4] = cp * sy * rd + cy * pd
    twist[5] = -sp * rd + yd


#: the compiled :func:`estimator_kernel` (the plain one without numba)
load_kernel = KernelLoader(globals(), (), "estimator_kernel")


class VelocityEstimator:
    """Filtered pose derivative; ``cutoff_hz`` sets the low-pass (default 50 Hz)."""

    __slots__ = ("_have", "_kernel", "_last", "cutoff_hz", "pose_rate", "twist")

    def __init__(self, cutoff_hz: float = 50.0, compiled: bool = True) -> None:
        self.cutoff_hz = cutoff_hz
        self._last = np.zeros(6)
        self._have = False
        self.pose_rate = np.zeros(6)
        self.twist = np.zeros(6)
        self._kernel = load_kernel() if compiled else estimator_kernel

    def reset(self, pose: Array | None = None) -> None:
        """Zero velocity; the next update only records ``pose``."""
        self.pose_rate[:] = 0.0
        self.twist[:] = 0.0
        self._have = pose is not None
        if pose is not None:
            self._last[:] = pose

    def update(self, pose: Array, dt: float) -> Array:
        """New pose (base frame) after ``dt`` s; returns the twist [v, omega] (base frame)."""
        alpha = 0.0
        if self._have and dt > 0.0:
            alpha = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
        self._kernel(pose, self._last, alpha, dt, self.pose_rate, self.twist)
        self._have = True
        return self.twist
