"""The command path in lockstep: a client's stream through the controller's shaper and tracker
to the setpoint and the simulated plant (docs/trajectory.md, "Streamed commands").

Samples are sent every 1/rate s of plant time and reach ``Controller.command`` a transport
delay plus a seeded random jitter later, with their send time; the setpoint's fundamental is
fitted against the command's over whole periods after the stream has settled.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from numpy.typing import NDArray

from motiond.config import load_config
from motiond.lockstep import Lockstep

Array = NDArray[np.float64]
#: a command on one axis: time from the stream's start (s) -> (pose, its rate)
Path = Callable[[float], tuple[float, float]]
CONFIG = load_config(None)
DEG = math.pi / 180.0
#: Table 1.2 accelerations per axis (m/s^2, rad/s^2), as the embedded default has them
ACCELERATION = np.array(
    [CONFIG.envelope.acceleration] * 3 + [CONFIG.envelope.angular_acceleration] * 3
)


def stream(
    axis: int,
    path: Path,
    seconds: float,
    *,
    with_velocity: bool = True,
    rate: float = 100.0,
    delay: float = 0.0003,
    jitter: float = 0.001,
    seed: int = 0,
    skip: float = 0.0,
    shaped: list[int] | None = None,
    irregular: float = 0.0,
) -> tuple[Array, Array, Array, Array]:
    """Engage, then stream ``path(t) -> (pose, velocity)`` on ``axis`` for ``seconds``; returns
    the times from the stream's start, the command at those times, the setpoint and the
    measured pose on that axis (one row per cycle). ``skip``: the fraction of cycles after
    which the loop's clock skips a deadline (the next cycle comes two periods later, told
    that the last one overran), at random. ``shaped``: filled with the count of cycles the
    tracker's law did not take (plan or box) at each cycle. ``irregular``: each interval
    between sends is 1/rate times 1 + ``irregular`` * U(-1, 1) (the poses exact for their
    send times). Samples arrive in the order they were sent, as over Zenoh."""
    ls = Lockstep(CONFIG, seed=seed)
    assert ls.engage(30.0)
    rng = np.random.default_rng(seed)
    start = ls.t
    next_send = start
    pending: list[tuple[float, float, Array, Array | None]] = []
    t, command, setpoint, measured = [], [], [], []
    while ls.t < start + seconds:
        now = ls.t
        while now >= next_send - 1e-12:
            x, v = path(next_send - start)
            pose, velocity = np.zeros(6), np.zeros(6)
            pose[axis], velocity[axis] = x, v
            arrival = next_send + delay + jitter * rng.random()
            if pending:
                arrival = max(arrival, pending[-1][0])
            pending.append((arrival, next_send, pose, velocity if with_velocity else None))
            next_send += (1.0 + irregular * (2.0 * rng.random() - 1.0)) / rate
        pending.sort(key=lambda item: item[0])
        while pending and pending[0][0] <= now + 1e-12:
            _, sent, sample, sample_velocity = pending.pop(0)
            ls.controller.command(sample, sample_velocity, now, sent)
        skipped = skip > 0.0 and rng.random() < skip
        ls.step(None, record=False, overran=skipped)
        if skipped:
            ls.t += ls.period
        t.append(now - start)
        command.append(path(now - start)[0])
        setpoint.append(float(ls.controller.state.setpoint[axis]))
        measured.append(float(ls.controller.state.pose[axis]))
        if shaped is not None:
            regimes = ls.controller.command_path_cycles()
            shaped.append(regimes["command_shaped_cycles"] + regimes["command_boxed_cycles"])
        assert ls.controller.mode.value == "engaged"
    return np.array(t), np.array(command), np.array(setpoint), np.array(measured)


def fundamental(t: Array, y: Array, frequency: float) -> complex:
    """Complex amplitude of the ``frequency`` component of ``y(t)`` (least squares)."""
    w = 2 * math.pi * frequency
    design = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    a, b, _ = np.linalg.lstsq(design, y, rcond=None)[0]
    return complex(a, b)


def gain_and_lag(
    t: Array, y: Array, command: Array, frequency: float, after: float, periods: int
) -> tuple[float, float]:
    """Gain (dB) and lag (deg, positive behind) of ``y`` against ``command`` over ``periods``
    whole periods after ``after`` s."""
    m = (t >= after) & (t < after + periods / frequency)
    ratio = fundamental(t[m], y[m], frequency) / fundamental(t[m], command[m], frequency)
    return 20 * math.log10(abs(ratio)), -math.degrees(math.atan2(ratio.imag, ratio.real))


def sine(amplitude: float, frequency: float) -> Path:
    """``amplitude sin(w t)`` and its rate."""
    w = 2 * math.pi * frequency
    return lambda t: (amplitude * math.sin(w * t), amplitude * w * math.cos(w * t))


@pytest.mark.parametrize(("axis", "with_velocity"), [(0, True), (5, False)])
def test_a_sine_exactly_at_the_acceleration_limit_is_followed_unscaled(
    axis: int, with_velocity: bool
) -> None:
    """5 Hz at 100 % of A / w^2 from rest, 100 Hz stream with jitter: the setpoint's gain and
    lag against the command (+-0.5 dB, <= 10 deg with velocity; +-1 dB, <= 15 deg without)
    and the measured pose's peak against the command's."""
    frequency = 5.0
    amplitude = ACCELERATION[axis] / (2 * math.pi * frequency) ** 2
    t, command, setpoint, measured = stream(
        axis, sine(amplitude, frequency), 2.0, with_velocity=with_velocity
    )
    gain, lag = gain_and_lag(t, setpoint, command, frequency, after=1.0, periods=5)
    assert abs(gain) <= (0.5 if with_velocity else 1.0), gain
    assert abs(lag) <= (10.0 if with_velocity else 15.0), lag
    assert np.abs(measured[t >= 1.0]).max() <= 1.15 * amplitude


def test_a_sine_just_beyond_the_acceleration_limit_is_scaled_smoothly() -> None:
    """5 Hz at 120 % of A / w^2 in x with velocity: a smaller sine in phase (gain about the
    factor 0.98 / 1.2), no larger than the command, and no cycle: the setpoint stays within
    3 % of the amplitude of its fitted sine."""
    frequency = 5.0
    amplitude = 1.2 * ACCELERATION[0] / (2 * math.pi * frequency) ** 2
    t, command, setpoint, _ = stream(0, sine(amplitude, frequency), 2.0)
    gain, lag = gain_and_lag(t, setpoint, command, frequency, after=1.0, periods=5)
    expected = 20 * math.log10(0.98 / 1.2)
    assert expected - 0.5 <= gain <= expected + 0.5, gain
    assert abs(lag) <= 10.0, lag
    m = t >= 1.0
    assert np.abs(setpoint[m]).max() <= amplitude
    c = fundamental(t[m], setpoint[m], frequency)
    w = 2 * math.pi * frequency
    fitted = c.real * np.sin(w * t[m]) + c.imag * np.cos(w * t[m])
    residual = setpoint[m] - fitted
    assert np.abs(residual - residual.mean()).max() <= 0.03 * amplitude


@pytest.mark.parametrize(
    ("frequency", "fraction", "phase"), [(4.0, 0.3, math.pi / 2), (5.0, 0.6, 0.0)]
)
def test_a_stream_off_the_setpoint_is_taken_up_without_overshoot(
    frequency: float, fraction: float, phase: float
) -> None:
    """From rest at neutral, poses alone (no velocity) of a sine at ``fraction`` of A / w^2 in
    x starting at ``phase``: the setpoint never leaves the range from neutral to the command's
    extremes by more than 1 % of the amplitude, and follows the stream after 1 s (gain within
    +-1 dB, lag <= 15 deg)."""
    w = 2 * math.pi * frequency
    amplitude = fraction * ACCELERATION[0] / w**2

    def path(t: float) -> tuple[float, float]:
        return amplitude * math.sin(w * t + phase), amplitude * w * math.cos(w * t + phase)

    t, command, setpoint, _ = stream(0, path, 2.0, with_velocity=False)
    margin = 0.01 * amplitude
    assert setpoint.max() <= max(command.max(), 0.0) + margin
    assert setpoint.min() >= min(command.min(), 0.0) - margin
    gain, lag = gain_and_lag(t, setpoint, command, frequency, after=1.0, periods=4)
    assert abs(gain) <= 1.0 and abs(lag) <= 15.0, (gain, lag)


def test_a_sine_at_the_speed_limit_is_followed_with_a_fifth_of_the_deadlines_skipped() -> None:
    """Heave at 0.5 Hz and V/w (1 m/s at its peak), streamed at 100 Hz with velocity, the
    loop's clock skipping a deadline after 22 % of the cycles: engaged throughout (no trip),
    and over two whole periods after 1 s the measured pose is within 0.5 dB and 10 degrees of
    the command."""
    amplitude = CONFIG.envelope.velocity / (2 * math.pi * 0.5)
    t, command, _, measured = stream(2, sine(amplitude, 0.5), 5.2, skip=0.22, seed=1)
    gain, lag = gain_and_lag(t, measured, command, 0.5, after=1.0, periods=2)
    assert abs(gain) < 0.5, gain
    assert abs(lag) < 10.0, lag


@pytest.mark.parametrize(("axis", "frequency"), [(4, 2.0), (1, 5.0)])
def test_poses_alone_at_the_speed_or_acceleration_limit_stay_with_the_law(
    axis: int, frequency: float
) -> None:
    """Poses alone, 100 Hz with arrival jitter, a sine at the largest amplitude Table 1.2
    allows at that frequency (pitch 2 Hz: V/w, 30 deg/s at its peaks; sway 5 Hz: A/w^2): after
    0.5 s no cycle is left to the plan or the box, and over four periods after 1 s the
    setpoint is within 1 dB and 10 degrees of the command."""
    w = 2 * math.pi * frequency
    speed = CONFIG.envelope.velocity if axis < 3 else CONFIG.envelope.angular_velocity
    amplitude = min(speed / w, ACCELERATION[axis] / w**2)
    shaped: list[int] = []
    t, command, setpoint, _ = stream(
        axis, sine(amplitude, frequency), 3.0, with_velocity=False, shaped=shaped
    )
    counts = np.array(shaped)
    assert counts[-1] - counts[t >= 0.5][0] == 0, counts[-1] - counts[t >= 0.5][0]
    gain, lag = gain_and_lag(t, setpoint, command, frequency, after=1.0, periods=4)
    assert abs(gain) <= 1.0 and abs(lag) <= 10.0, (gain, lag)


@pytest.mark.parametrize("with_velocity", [True, False])
def test_an_irregular_500_hz_stream_at_the_acceleration_limit_is_followed(
    with_velocity: bool,
) -> None:
    """x at 5 Hz and A/w^2, sent at 500 Hz with each interval 0.2-3.8 ms at random (poses
    exact for their send times, 1 ms of arrival jitter, in order): over four periods after
    1 s the setpoint is within 0.5 dB and 5 degrees of the command."""
    w = 2 * math.pi * 5.0
    amplitude = ACCELERATION[0] / w**2
    t, command, setpoint, _ = stream(
        0, sine(amplitude, 5.0), 2.0, with_velocity=with_velocity, rate=500.0, irregular=0.9
    )
    gain, lag = gain_and_lag(t, setpoint, command, 5.0, after=1.0, periods=4)
    assert abs(gain) <= 0.5 and abs(lag) <= 5.0, (gain, lag)
