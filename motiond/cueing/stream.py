"""Live vehicle inputs through the cueing, sans I/O (docs/hosts.md): samples in, pose commands out.

One :class:`CueingStream` per live input (``cmd/vehicle`` in the bridge's process, the Moog
host's MDA mode and the UDP telemetry in their adapter processes): the configured cueing
(``cueing.algorithm``), one step per sample at the input's nominal period, the velocity clipped
into the Table 1.2 envelope so that the daemon never rejects a cue for its velocity. Vehicle
frame: x forward, y left, z up; specific force ``R^T (a + [0, 0, g])`` (m/s^2), angular velocity
rad/s. The output is a neutral-relative pose ``[x, y, z, roll, pitch, yaw]`` (m, rad) and its
velocity (m/s, rad/s), as a client streams them (docs/zenoh.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from motiond.config.schema import Config
from motiond.cueing import make_cueing
from motiond.cueing.common import GRAVITY, CueingInputError
from motiond.edge.protocol import PoseCommand, Rejection, VehicleCommand
from motiond.kinematics.rotation import rotation_matrix

Array = NDArray[np.float64]

GRAVITY_VECTOR = np.array([0.0, 0.0, GRAVITY])


def specific_force(acceleration: Array, attitude: Array | None = None) -> Array:
    """Specific force (m/s^2, vehicle frame) from the vehicle's acceleration without gravity
    (m/s^2, vehicle frame): ``a + R^T [0, 0, g]`` with R of the attitude (roll, pitch, yaw in
    rad, eq. 2.4), or ``a + [0, 0, g]`` when the attitude is not known."""
    a = np.asarray(acceleration, dtype=np.float64)
    if attitude is None:
        return np.asarray(a + GRAVITY_VECTOR, dtype=np.float64)
    R = rotation_matrix(float(attitude[0]), float(attitude[1]), float(attitude[2]))
    return np.asarray(a + R.T @ GRAVITY_VECTOR, dtype=np.float64)


class CueingStream:
    """The cueing of one live input: :meth:`step` per sample, :meth:`restart` at a new session.

    ``rate_hz``: the input's nominal sample rate (the filters' period is ``1 / rate_hz``);
    ``algorithm``: ``classical`` or ``optimal`` (default ``cueing.algorithm``). Construction
    runs one sample at rest (the compiled kernels' first call) and starts again from neutral.
    """

    __slots__ = ("_config", "_cueing", "_dt", "_limit", "algorithm", "steps")

    def __init__(self, config: Config, rate_hz: float, algorithm: str | None = None) -> None:
        self._config = config
        self._dt = 1.0 / rate_hz
        self.algorithm = algorithm or config.cueing.algorithm
        env = config.envelope
        self._limit = np.array([env.velocity] * 3 + [env.angular_velocity] * 3)
        self._cueing = make_cueing(config, self._dt, self.algorithm)
        # one sample at rest loads the compiled workspace kernels (~2 s on the loaded VM) now,
        # not at a live input's first sample
        self._cueing.step(GRAVITY_VECTOR, np.zeros(3))
        self.restart()

    def restart(self) -> None:
        """Start again from neutral with fresh filter states (a new engagement)."""
        self._cueing = make_cueing(self._config, self._dt, self.algorithm)
        self.steps = 0

    def step(self, specific_force: Array, angular_velocity: Array) -> tuple[Array, Array]:
        """Pose and velocity (new arrays) for one sample; :class:`CueingInputError` (naming the
        component) leaves the state as it was."""
        out = self._cueing.step(specific_force, angular_velocity)
        self.steps += 1
        velocity = np.clip(out.velocity, -self._limit, self._limit)
        return out.pose.copy(), velocity


class VehicleCueing:
    """``cmd/vehicle`` accepted by the bridge's authority -> the pose command the loop reads.

    A new session (engagement) restarts the cueing from neutral. Not thread-safe: the bridge
    calls it under its own lock, in sample order.
    """

    __slots__ = ("_session", "stream")

    def __init__(self, config: Config) -> None:
        self.stream = CueingStream(config, config.hosts.vehicle_rate_hz)
        self._session = 0

    def pose_command(self, command: VehicleCommand) -> PoseCommand | Rejection:
        """The pose command (the vehicle sample's seq, stamp, receive time and session)."""
        if command.session != self._session:
            self.stream.restart()
            self._session = command.session
        try:
            pose, velocity = self.stream.step(command.specific_force, command.angular_velocity)
        except CueingInputError as exc:
            return Rejection(str(exc), {})
        pose.setflags(write=False)
        velocity.setflags(write=False)
        return PoseCommand(
            pose, velocity, command.seq, command.stamp, command.received, command.session
        )
