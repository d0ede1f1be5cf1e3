"""Stops and parks from fast motion stay inside the workspace (docs/safety.md "Stop and park").

Lockstep, the default config (park 0.5 m below neutral at 0.1 m/s, 0.5 m/s^2; stops at 3 m/s^2).
A stream drives the platform fast toward the edge of the workspace, a stop or park is asked
mid-motion, and every cycle's setpoint must be inside the Table 1.2 box and the workspace
(actuator lengths, joint angles, conditioning), the measured pose inside the box and, within
the servo's few millimetres, the workspace, until the platform is parked without a trip. The
stalled runs freeze the loop for 45 ms every 100 ms (under ``timing.output_timeout``) while
the plant runs on with the last valve commands, as the DAQ does when the loop stops writing.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest

from motiond.config import load_config
from motiond.cueing.stream import CueingStream
from motiond.kinematics.workspace import WorkspaceLimits, is_feasible
from motiond.lockstep import Lockstep
from safety.modes import Mode

CONFIG = load_config(None)
PERIOD = 1.0 / CONFIG.loop.rate_hz
#: the stalls: the loop stops this long (s) every STALL_EVERY s
STALL, STALL_EVERY = 0.045, 0.1
#: how far the measured pose may be outside the workspace: the servo's error at a face
SERVO_LENGTH, SERVO_ANGLE = 0.003, math.radians(0.5)

Source = Callable[[float], tuple[np.ndarray, np.ndarray]]


def ramp(axis: int, speed: float, rise: float = 0.5) -> Source:
    """A pose leaving neutral on ``axis`` from rest, its speed rising to ``speed`` (m/s or
    rad/s) over ``rise`` s as ``(1 - cos)/2`` (no acceleration step), then constant; with
    velocity."""
    k = math.pi / rise

    def source(t: float) -> tuple[np.ndarray, np.ndarray]:
        pose, velocity = np.zeros(6), np.zeros(6)
        if t < rise:
            pose[axis] = speed * (0.5 * t - math.sin(k * t) / (2.0 * k))
            velocity[axis] = speed * 0.5 * (1.0 - math.cos(k * t))
        else:
            pose[axis], velocity[axis] = speed * (0.5 * rise + t - rise), speed
        return pose, velocity

    return source


def sine(axis: int, amplitude: float, hz: float) -> Source:
    """``amplitude (1 - cos wt)`` on ``axis``: from rest at neutral (an acceleration step the
    tracking law takes up at once), with velocity."""
    w = 2.0 * math.pi * hz

    def source(t: float) -> tuple[np.ndarray, np.ndarray]:
        pose, velocity = np.zeros(6), np.zeros(6)
        pose[axis] = amplitude * (1.0 - math.cos(w * t))
        velocity[axis] = amplitude * w * math.sin(w * t)
        return pose, velocity

    return source


def vehicle_surge() -> Source:
    """The cueing (docs/hosts.md) of a vehicle pulling 6 m/s^2 forward for 1.5 s, then
    coasting: one cueing sample per 10 ms of plant time, the latest pose and velocity."""
    cueing = CueingStream(CONFIG, 100.0)
    samples = 0
    latest = (np.zeros(6), np.zeros(6))

    def source(t: float) -> tuple[np.ndarray, np.ndarray]:
        nonlocal samples, latest
        while samples * 0.01 <= t + 1e-9:
            force = np.array([6.0 if samples * 0.01 < 1.5 else 0.0, 0.0, 9.81])
            latest = cueing.step(force, np.zeros(3))
            samples += 1
        return latest

    return source


# (name, a new source, axis, where (m or rad) the stop or park is asked, what is asked, the least
# speed (m/s or rad/s) of the setpoint on that axis then)
CASES = [
    ("1-cos x 0.35 m 0.45 Hz, park at 0.2 m", lambda: sine(0, 0.35, 0.45), 0, 0.2, "park", 0.85),
    ("ramp x 0.95 m/s, park at 0.5 m", lambda: ramp(0, 0.95), 0, 0.5, "park", 0.9),
    ("ramp x 0.95 m/s, stop at 0.65 m", lambda: ramp(0, 0.95), 0, 0.65, "stop", 0.9),
    (
        "ramp pitch 28.5 deg/s, park at 20 deg",
        lambda: ramp(4, math.radians(28.5)),
        4,
        math.radians(20.0),
        "park",
        math.radians(27.0),
    ),
    ("vehicle surge 6 m/s^2 cued, park at 0.1 m", vehicle_surge, 0, 0.1, "park", 0.5),
]


def _servo_limits(limits: WorkspaceLimits) -> WorkspaceLimits:
    """The workspace widened by the servo's error at a face, and up to the conditioning trip."""
    return dataclasses.replace(
        limits,
        length_min=limits.length_min - SERVO_LENGTH,
        length_max=limits.length_max + SERVO_LENGTH,
        joint_angle_max=limits.joint_angle_max + SERVO_ANGLE,
        condition_clamp=limits.condition_trip,
    )


@pytest.mark.parametrize("stalls", [False, True], ids=["steady", "stalled"])
@pytest.mark.parametrize(
    ("make_source", "axis", "at", "ask", "least"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_stop_or_park_from_fast_motion_stays_inside_the_workspace(
    make_source: Callable[[], Source],
    axis: int,
    at: float,
    ask: str,
    least: float,
    stalls: bool,
) -> None:
    """Stream until the setpoint passes ``at`` on ``axis`` at ``least`` or faster, ask
    ``ask`` (a stop is followed by a park), run to ``safe``: every setpoint inside the box and
    the workspace, every measured pose inside the box and the servo-widened workspace, no
    trip, parked."""
    source = make_source()
    ls = Lockstep(CONFIG, seed=4)
    assert ls.engage(timeout=5.0)
    ctl = ls.controller
    geometry, workspace = ctl.geometry, ctl.workspace
    servo = _servo_limits(workspace)
    box = workspace.envelope * (1.0 + 1e-9)
    next_stall = ls.t + STALL_EVERY
    checked, speed = 0, 0.0  # cycles checked; the setpoint's speed on axis over the last one

    def cycle(command: tuple[np.ndarray, np.ndarray] | None) -> None:
        nonlocal next_stall, checked, speed
        before, t_before = ctl.state.setpoint[axis], ls.t
        overran = False
        if stalls and ls.t >= next_stall:  # the loop stops; the DAQ keeps the last outputs
            next_stall += STALL_EVERY
            overran = True
            for _ in range(round(STALL / PERIOD)):
                ls.driver.write(ctl.outputs)
                ls.t += PERIOD
                true = ls.driver.plant.state.relative_pose
                assert np.all(np.abs(true) <= box)
                assert is_feasible(geometry, servo, true + geometry.neutral), true
        ls.step(command, record=False, overran=overran)
        setpoint, measured = ctl.state.setpoint, ctl.state.pose
        assert np.all(np.abs(setpoint) <= box), (ctl.mode, setpoint)
        assert is_feasible(geometry, workspace, setpoint + geometry.neutral), (ctl.mode, setpoint)
        assert np.all(np.abs(measured) <= box), (ctl.mode, measured)
        assert is_feasible(geometry, servo, measured + geometry.neutral), (ctl.mode, measured)
        assert ctl.mode != Mode.FAULT, ls.recording.events[-2:]
        speed = abs(float(ctl.state.setpoint[axis] - before)) / (ls.t - t_before)
        checked += 1

    start, next_command = ls.t, ls.t
    while ctl.state.setpoint[axis] < at:
        assert ls.t < start + 10.0, "the stream never got there"
        command = None
        if ls.t >= next_command - 1e-12:
            command = source(ls.t - start)
            next_command += 0.01
        cycle(command)
    assert speed >= least, speed
    assert ls.request(ask)["ok"]
    if ask == "stop":
        for _ in range(round(1.0 / PERIOD)):
            cycle(None)
        assert ctl.mode == Mode.HOLDING
        assert ls.request("park")["ok"]
    while ctl.mode != Mode.SAFE:
        assert ls.t < start + 60.0, f"not parked: {ctl.mode}"
        cycle(None)
    pose = ls.driver.plant.state.relative_pose
    assert pose[2] == pytest.approx(CONFIG.park.heave, abs=0.003)
    assert np.abs(pose[[0, 1, 3, 4, 5]]).max() < 0.003
    assert checked > 1000
