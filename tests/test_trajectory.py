"""The pose trajectory generator (motiond.trajectory) against hand calculations.

Limits are checked on the produced samples by finite differences: a first difference over one
period is the mean velocity over it, a second and third difference are weighted means of the
acceleration and the jerk, so none may exceed the limit (tolerance: rounding only). Minimum
times and rise times come from the jerk-limited profile formulas, computed here on their own.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import ruckig
from hypothesis import example, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from motiond.config.schema import EnvelopeConfig
from motiond.trajectory import (
    StreamShaper,
    StreamTracker,
    StreamVelocityEstimator,
    Sync,
    TrajectoryGenerator,
    braking_distance,
    safe_speed,
)

Array = NDArray[np.float64]
ENV = EnvelopeConfig()
DT = 0.001
DEG = math.pi / 180.0
BOX = np.array([1.0, 1.0, 1.0, 45 * DEG, 45 * DEG, 45 * DEG])  # Table 1.2
VMAX = np.array([1.0, 1.0, 1.0, 30 * DEG, 30 * DEG, 30 * DEG])
AMAX = np.array([9.8, 9.8, 9.8, 400 * DEG, 400 * DEG, 400 * DEG])
JMAX = np.array([500.0, 500.0, 500.0, 20000 * DEG, 20000 * DEG, 20000 * DEG])  # docs/parameters.md


def run(gen: TrajectoryGenerator, steps: int, until_done: bool = False) -> dict[str, Array]:
    """Step ``gen`` and stack its samples (pose, velocity, acceleration, flags)."""
    pose, vel, acc, done, braking, error = [], [], [], [], [], []
    for _ in range(steps):
        s = gen.step()
        pose.append(s.pose.copy())
        vel.append(s.velocity.copy())
        acc.append(s.acceleration.copy())
        done.append(s.done)
        braking.append(s.braking)
        error.append(s.error)
        if until_done and s.done:
            break
    return {
        "pose": np.array(pose),
        "velocity": np.array(vel),
        "acceleration": np.array(acc),
        "done": np.array(done),
        "braking": np.array(braking),
        "error": np.array(error),
    }


def assert_within_limits(
    poses: Array, dt: float, vmax: Array = VMAX, amax: Array = AMAX, jmax: Array = JMAX
) -> None:
    """Velocity, acceleration and jerk by finite differences of the poses (rows = samples)."""
    rel = 1e-9
    v = np.abs(np.diff(poses, axis=0)) / dt
    a = np.abs(np.diff(poses, 2, axis=0)) / dt**2
    j = np.abs(np.diff(poses, 3, axis=0)) / dt**3
    assert np.all(v <= vmax * (1 + rel) + 1e-12), np.max(v / vmax)
    assert np.all(a <= amax * (1 + rel) + 1e-9), np.max(a / amax)
    # third differences of positions ~1 m carry ~8 eps / dt^3 ~ 2e-6 of rounding
    assert np.all(j <= jmax * (1 + rel) + 1e-5 * (1e-3 / dt) ** 3), np.max(j / jmax)


def at_rest_before(p0: Array, samples: Array) -> Array:
    """The samples with three copies of the resting start in front (for the differences)."""
    return np.vstack([np.tile(p0, (3, 1)), samples])


# --- independent jerk-limited profile formulas ----------------------------------------------


def accelerate(peak: float, a: float, j: float) -> tuple[float, float]:
    """Time and distance from rest to ``peak`` speed (and zero acceleration) as fast as allowed."""
    t = 2.0 * math.sqrt(peak / j) if peak * j <= a * a else peak / a + a / j
    return t, peak * t / 2.0  # the speed curve is point-symmetric: mean speed peak / 2


def rest_to_rest_time(d: float, v: float, a: float, j: float) -> float:
    """Minimum time of a rest-to-rest move over ``d`` with speed, acceleration, jerk limits."""
    t_v, d_v = accelerate(v, a, j)
    if 2.0 * d_v <= d:
        return 2.0 * t_v + (d - 2.0 * d_v) / v
    lo, hi = 0.0, v
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if 2.0 * accelerate(mid, a, j)[1] < d else (lo, mid)
    return 2.0 * accelerate(lo, a, j)[0]


def rest_to_rest_profile(d: float, v: float, a: float, j: float, t: Array) -> Array:
    """Position of the time-optimal rest-to-rest move over ``d`` (speed, acceleration and jerk
    limits), integrated segment by segment: jerk +j, 0, -j up to the peak speed, a cruise,
    and the mirror image down."""
    _t_v, d_v = accelerate(v, a, j)
    if 2.0 * d_v <= d:
        peak, cruise = v, (d - 2.0 * d_v) / v
    else:
        lo, hi = 0.0, v
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if 2.0 * accelerate(mid, a, j)[1] < d else (lo, mid)
        peak, cruise = lo, 0.0
    ramp = math.sqrt(peak / j) if peak * j <= a * a else a / j  # jerk phase
    flat = 0.0 if peak * j <= a * a else peak / a - a / j  # constant-acceleration phase
    segments = [
        (j, ramp),
        (0.0, flat),
        (-j, ramp),
        (0.0, cruise),
        (-j, ramp),
        (0.0, flat),
        (j, ramp),
    ]
    out = np.full_like(t, d)
    p = vel = acc = start = 0.0
    for jerk, length in segments:
        m = (t >= start) & (t <= start + length)
        tau = t[m] - start
        out[m] = p + vel * tau + acc * tau**2 / 2 + jerk * tau**3 / 6
        p, vel, acc = (
            p + vel * length + acc * length**2 / 2 + jerk * length**3 / 6,
            vel + acc * length + jerk * length**2 / 2,
            acc + jerk * length,
        )
        start += length
    return out


def rise_time(t: Array, x: Array, final: float) -> float:
    """10-90 % rise time of a monotonic response ``x(t)`` toward ``final``."""
    return float(t[np.argmax(x >= 0.9 * final)] - t[np.argmax(x >= 0.1 * final)])


# --- the helpers of the module against ruckig itself --------------------------------------


@pytest.mark.parametrize(
    ("speed", "acceleration", "jerk", "start"),
    [
        (0.05, 9.8, 50.0, 0.0),
        (0.3, 9.8, 50.0, 0.0),
        (1.0, 9.8, 50.0, 0.0),
        (2.5, 9.8, 50.0, 0.0),
        (0.5, 6.98, 17.45, 0.0),
        (0.63, 0.5, 500.0, 3.0),  # still speeding up, beyond the acceleration limit
        (0.3, 9.8, 500.0, 4.0),
        (-0.4, 9.8, 500.0, -9.8),
        (0.3, 9.8, 500.0, -5.0),  # already slowing down: an upper bound
    ],
)
def test_braking_distance_is_ruckigs_brake(
    speed: float, acceleration: float, jerk: float, start: float
) -> None:
    otg = ruckig.Ruckig(1)
    inp = ruckig.InputParameter(1)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.target_velocity = [0.0], [speed], [0.0]
    inp.current_acceleration = [start]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [10.0], [acceleration], [jerk]
    trajectory = ruckig.Trajectory(1)
    otg.calculate(inp, trajectory)
    stop = abs(trajectory.at_time(trajectory.duration)[0][0])
    distance = braking_distance(speed, acceleration, jerk, start)
    if start * speed >= 0.0:
        assert distance == pytest.approx(stop, rel=1e-9)
    else:
        assert stop <= distance
    if start == 0.0:
        assert safe_speed(stop, acceleration, jerk) == pytest.approx(abs(speed), rel=1e-9)


# --- point-to-point moves ------------------------------------------------------------------


@pytest.mark.parametrize("period", [0.0005, 0.001, 0.004])
@pytest.mark.parametrize(
    ("start", "target", "sync"),
    [
        ([0, 0, 0, 0, 0, 0], [0.3, 0, 0, 0, 0, 0], None),
        ([0, 0, 0, 0, 0, 0], [0.3, -0.6, 0.9, 0.2, -0.5, 0.7], None),
        ([0.5, 0.2, -0.3, 0.1, 0.1, -0.2], [-0.8, 0.0, 0.4, -0.7, 0.3, 0.0], Sync.INDEPENDENT),
        ([0.5, 0.2, -0.3, 0.1, 0.1, -0.2], [-0.8, 0.0, 0.4, -0.7, 0.3, 0.0], Sync.TIME),
    ],
)
def test_point_to_point_respects_limits_and_ends_at_target(
    period: float, start: list[float], target: list[float], sync: Sync | None
) -> None:
    gen = TrajectoryGenerator(ENV, period)
    gen.reset(start)
    report = gen.set_target(target, sync=sync)
    assert report.accepted and not report.position_clipped and not report.velocity_clipped
    out = run(gen, int(5.0 / period), until_done=True)
    assert out["done"][-1], "did not arrive within 5 s"
    assert np.allclose(out["pose"][-1], target, atol=1e-9, rtol=0)
    assert np.allclose(out["velocity"][-1], 0.0, atol=1e-9)
    assert np.allclose(out["acceleration"][-1], 0.0, atol=1e-9)
    assert_within_limits(at_rest_before(np.array(start, float), out["pose"]), period)
    assert np.all(np.abs(out["velocity"]) <= VMAX * (1 + 1e-9))
    assert np.all(np.abs(out["acceleration"]) <= AMAX * (1 + 1e-9))
    assert not out["braking"].any() and not out["error"].any()


def test_step_of_0p1_m_takes_the_minimum_time_and_rise() -> None:
    """A 0.1 m step in x: arrival time and 10-90 % rise against the time-optimal profile."""
    # 0.1 m rest to rest at 9.8 m/s^2 and 500 m/s^3: the acceleration ramps for 19.6 ms,
    # holds, ramps down; the peak speed stays under 1 m/s (no cruise)
    expected = rest_to_rest_time(0.1, 1.0, 9.8, 500.0)
    gen = TrajectoryGenerator(ENV, DT)
    gen.set_target([0.1, 0, 0, 0, 0, 0])
    out = run(gen, 1000, until_done=True)
    t = DT * np.arange(1, len(out["pose"]) + 1, dtype=np.float64)
    assert t[-1] == pytest.approx(expected, rel=0.02)
    fine: Array = np.linspace(0.0, 0.5, 500_001)
    profile = rest_to_rest_profile(0.1, 1.0, 9.8, 500.0, fine)
    assert profile[-1] == pytest.approx(0.1, abs=1e-9)
    assert np.all(np.diff(profile) >= -1e-15)  # monotonic: no overshoot
    rise_formula = rise_time(fine, profile, 0.1)
    assert rise_time(t, out["pose"][:, 0], 0.1) == pytest.approx(rise_formula, rel=0.03)
    # without a jerk limit (+-9.8 m/s^2 bang-bang) the rise is 0.112 s; the jerk adds a little
    half = math.sqrt(0.1 / 9.8)  # accelerate for half the way, decelerate the rest
    t10 = math.sqrt(2 * 0.01 / 9.8)
    assert 2 * half - 2 * t10 == pytest.approx(0.112, abs=0.001)
    assert 0.112 < rise_formula < 1.2 * 0.112


@pytest.mark.parametrize(
    ("axis", "distance"), [(0, 0.8), (2, -1.6), (3, 10 * DEG), (5, -60 * DEG), (4, 80 * DEG)]
)
def test_single_axis_moves_take_the_minimum_time(axis: int, distance: float) -> None:
    gen = TrajectoryGenerator(ENV, DT)
    start = np.zeros(6)
    start[axis] = -distance / 2
    gen.reset(start)
    target = -start
    gen.set_target(target)
    out = run(gen, 5000, until_done=True)
    expected = rest_to_rest_time(abs(distance), VMAX[axis], AMAX[axis], JMAX[axis])
    assert len(out["pose"]) * DT == pytest.approx(expected, abs=DT + 1e-9)


def test_phase_sync_moves_on_a_straight_line() -> None:
    target = np.array([0.3, -0.1, 0.05, 0.2, 0.0, -0.1])
    deviations = {}
    # translations only: with 500 m/s^3 and 20000 deg/s^3, ruckig cannot always scale a
    # rotation's profile to a translation's and falls back to time synchronisation
    target = np.array([0.3, -0.1, 0.05, 0.0, 0.0, 0.0])
    for sync in (Sync.PHASE, Sync.INDEPENDENT):
        gen = TrajectoryGenerator(ENV, DT)
        gen.set_target(target, sync=sync)
        poses = run(gen, 3000, until_done=True)["pose"]
        along = poses @ target / (target @ target)
        deviations[sync] = np.max(np.abs(poses - np.outer(along, target)))
    assert deviations[Sync.PHASE] < 1e-9
    assert deviations[Sync.INDEPENDENT] > 0.01  # the default for streams is not straight


# --- streaming -----------------------------------------------------------------------------


def stream_sine(
    mode: str,
    *,
    rate: float = 100.0,
    seconds: float = 3.0,
    start_on: bool = True,
    jitter: float = 0.0,
    delay: float = 0.0,
    drop: float = 0.0,
    amplitude: float = 0.05,
    frequency: float = 1.0,
    axis: int = 0,
    seed: int = 0,
) -> tuple[Array, Array, Array, Array]:
    """Stream ``amplitude sin(2 pi f t)`` on ``axis`` at ``rate`` through the controller's
    path (StreamShaper, StreamTracker, 1 kHz) or, for ``mode`` "rest", as resting targets
    straight into the generator; each sample arrives ``delay`` plus up to ``jitter`` s after
    it was sent, a fraction ``drop`` never arrives. Returns t, pose (rows), command, velocity."""
    w = 2 * math.pi * frequency
    gen = TrajectoryGenerator(ENV, DT)
    shaper = StreamShaper(ENV)
    tracker = StreamTracker(gen)
    if start_on:
        v0 = np.zeros(6)
        v0[axis] = amplitude * w
        gen.reset(np.zeros(6), v0)
    rng = np.random.default_rng(seed)
    sent = np.arange(0.0, seconds, 1.0 / rate)
    sent = sent[rng.random(len(sent)) >= drop]
    received = sent + delay + rng.uniform(0.0, jitter, len(sent))
    order = np.argsort(received, kind="stable")
    n = round(seconds / DT)
    poses, vel = np.empty((n, 6)), np.empty(n)
    pose, velocity = np.zeros(6), np.zeros(6)
    k_cmd = 0
    for k in range(n):
        now = k * DT
        while k_cmd < len(order) and received[order[k_cmd]] <= now + 1e-12:
            ts = sent[order[k_cmd]]
            pose[axis] = amplitude * math.sin(w * ts)
            velocity[axis] = amplitude * w * math.cos(w * ts)
            if mode == "rest":
                gen.set_target(pose)
            else:
                tracker.follow(shaper.update(pose, velocity if mode == "velocity" else None, ts))
            k_cmd += 1
        # the setpoint of the cycle at ``now`` is the state at ``now`` (compared with the
        # command sent at that time)
        sample = gen.step() if mode == "rest" else tracker.step(now)
        poses[k], vel[k] = sample.pose, sample.velocity[axis]
    t = DT * np.arange(n, dtype=np.float64)
    return t, poses, amplitude * np.sin(w * t), vel


def harmonic(t: Array, y: Array, frequency: float) -> tuple[float, float]:
    """Amplitude and phase (rad) of the ``frequency`` component of ``y(t)`` (least squares)."""
    w = 2 * math.pi * frequency
    design = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    c = np.linalg.lstsq(design, y, rcond=None)[0]
    return math.hypot(c[0], c[1]), math.atan2(c[1], c[0])


def response(
    t: Array, y: Array, command: Array, frequency: float, after: float
) -> tuple[float, float]:
    """Gain and lag (s; positive = behind) of ``y`` behind ``command`` over whole periods
    after ``after`` s."""
    periods = math.floor((t[-1] - after) * frequency)
    m = (t > after) & (t <= after + periods / frequency)
    a_c, p_c = harmonic(t[m], command[m], frequency)
    a_y, p_y = harmonic(t[m], y[m], frequency)
    lag = (p_c - p_y + math.pi) % (2 * math.pi) - math.pi
    return a_y / a_c, lag / (2 * math.pi * frequency)


def hold_tolerance(mode: str, frequency: float, rate: float, drop: float = 0.0) -> float:
    """Relative error allowed for a sine at ``frequency`` streamed at ``rate``: 1 % plus the
    hold's own: given velocities leave the error of the estimated jerk, ~(w T)^3; poses
    alone, that of the quadratic's slope and its extrapolation, ~(w T)^2 (T the longest
    sample interval: two with dropped samples)."""
    wt = 2 * math.pi * frequency / rate * (2.0 if drop else 1.0)
    return 0.01 + (wt**3 if mode == "velocity" else wt**2)


@pytest.mark.parametrize(
    ("mode", "jitter", "drop"),
    [
        ("velocity", 0.0, 0.0),
        ("estimated", 0.0, 0.0),
        ("velocity", 0.004, 0.1),
        ("estimated", 0.004, 0.1),
    ],
)
def test_feasible_sines_at_100_hz_are_followed_unchanged(
    mode: str, jitter: float, drop: float
) -> None:
    """Sines inside the envelope, streamed at 100 Hz with or without velocities, jittered
    arrival and dropped samples: gain, lag and error of the setpoint against the command."""
    # 0.05 m at 2 Hz: 0.63 m/s, 7.9 m/s^2, 99 m/s^3; 4 deg yaw at 1 Hz: 25 deg/s, 158 deg/s^2
    cases = [(0, 0.05, 2.0), (5, 4 * DEG, 1.0)]
    if mode == "velocity":  # poses alone: not at 4 Hz (docs/trajectory.md, known limits)
        cases.append((1, 0.012, 4.0))
    for axis, amplitude, frequency in cases:
        t, poses, command, _ = stream_sine(
            mode,
            axis=axis,
            amplitude=amplitude,
            frequency=frequency,
            jitter=jitter,
            drop=drop,
            delay=0.0005,
            seed=axis,
        )
        x = poses[:, axis]
        gain, lag = response(t, x, command, frequency, after=1.0)
        tolerance = hold_tolerance(mode, frequency, 100.0, drop)
        assert abs(gain - 1.0) < tolerance, (axis, gain)
        assert abs(lag) * 2 * math.pi * frequency < tolerance, (axis, lag)
        m = t > 1.0
        assert np.max(np.abs(x[m] - command[m])) < 3 * tolerance * amplitude, axis
        assert np.abs(x[m]).max() <= amplitude * (1.0 + 3 * tolerance)
        assert np.abs(x).max() <= 1.5 * amplitude  # the start, from a state off the stream
        assert_within_limits(poses, DT)


def test_streamed_sine_from_rest_settles() -> None:
    """A stream that starts at speed while the generator is at rest: converges, within limits."""
    t, poses, command, _ = stream_sine("velocity", start_on=False, frequency=2.0)
    m = t > 1.5
    assert np.max(np.abs(poses[m, 0] - command[m])) < 0.001
    assert_within_limits(at_rest_before(np.zeros(6), poses), DT)


@pytest.mark.parametrize("with_velocity", [True, False])
def test_a_stream_from_rest_with_an_acceleration_step_is_taken_up_at_once(
    with_velocity: bool,
) -> None:
    """``A (1 - cos w t)`` from rest at the resting setpoint (0.1 m, 0.8 Hz: 0.5 m/s at a
    quarter period, an acceleration step of 2.5 m/s^2 at the start), 100 Hz: from 50 ms on
    the setpoint is within 1 mm of the command and at a quarter period within 1 % of its
    speed; never past the command's range, within the limits."""
    amplitude, frequency = 0.1, 0.8
    w = 2 * math.pi * frequency
    gen = TrajectoryGenerator(ENV, DT)
    shaper, tracker = StreamShaper(ENV), StreamTracker(gen)
    quarter = round(0.25 / frequency / DT)
    poses, command, speed = [], [], 0.0
    for k in range(2 * quarter):
        now = k * DT
        if k % 10 == 0:
            p, v = np.zeros(6), np.zeros(6)
            p[2] = amplitude * (1.0 - math.cos(w * now))
            v[2] = amplitude * w * math.sin(w * now)
            tracker.follow(shaper.update(p, v if with_velocity else None, now))
        sample = tracker.step(now)
        poses.append(sample.pose.copy())
        command.append(amplitude * (1.0 - math.cos(w * now)))
        if k == quarter:
            speed = float(sample.velocity[2])
    x, c = np.array(poses)[:, 2], np.array(command)
    assert np.abs(x[50:] - c[50:]).max() < 1e-3, np.abs(x[50:] - c[50:]).max()
    assert abs(speed - amplitude * w) < 0.01 * amplitude * w, speed
    assert x.min() >= -1e-6 and x.max() <= c.max() + 1e-6
    assert_within_limits(at_rest_before(np.zeros(6), np.array(poses)), DT)


def test_beyond_the_envelope_a_sine_is_scaled_in_phase() -> None:
    """Twice the amplitude the acceleration limit allows at 3 Hz: a smaller sine in phase,
    inside the box, never beyond the commanded excursion, within the limits."""
    w = 2 * math.pi * 3.0
    amplitude = 2.0 * 9.8 / w**2  # 200 % of A / w^2
    t, poses, command, _ = stream_sine(
        "velocity", amplitude=amplitude, frequency=3.0, seconds=4.0, start_on=False
    )
    x = poses[:, 0]
    gain, lag = response(t, x, command, 3.0, after=1.0)
    # the factor is set by the peaks' acceleration and recovers a little between them
    assert StreamShaper.FEASIBLE / 2.0 * 0.97 < gain < 0.6
    assert abs(lag) * 360 * 3.0 < 10.0  # degrees: no phase collapse
    assert np.abs(x).max() <= amplitude
    assert_within_limits(poses, DT)


@pytest.mark.parametrize("height", [0.1, -0.3, 0.6])
def test_a_step_in_the_stream_is_shaped_without_overshoot(height: float) -> None:
    """A stream holding 0 then jumping to ``height`` (and a one-sample spike): the setpoint
    moves there within the limits, never past the step nor past the spike's excursion."""
    gen = TrajectoryGenerator(ENV, DT)
    shaper, tracker = StreamShaper(ENV), StreamTracker(gen)
    poses = []
    for k in range(2000):
        now = k * DT
        if k % 10 == 0:
            p = np.zeros(6)
            p[0] = height if k >= 300 else 0.0
            if k == 1500:
                p[0] = height + 0.1 * math.copysign(1.0, height)  # a spike of one sample
            tracker.follow(shaper.update(p, None, now))
        poses.append(tracker.step(now).pose.copy())
    x = np.array(poses)
    peak = np.abs(x[:, 0]).max()
    assert peak <= abs(height) + 0.1 + 1e-9
    assert np.all(np.abs(x[:1500, 0]) <= abs(height) + 1e-9)  # no overshoot past the step
    assert abs(x[1400, 0] - height) < 1e-6 and abs(x[-1, 0] - height) < 1e-6
    assert_within_limits(x, DT)


@settings(max_examples=25, deadline=None)
@given(
    rate=st.sampled_from([50.0, 100.0, 250.0, 500.0, 1000.0]),
    jitter_fraction=st.floats(0.0, 0.8),
    frequency=st.floats(0.2, 3.0),
    fraction=st.floats(0.1, 0.9),
    with_velocity=st.booleans(),
)
# a slow sine started on the moving setpoint, poses alone at 50 Hz: the first sample reads
# at rest, the plan brakes, and a fade from that moving setpoint reversed it, then overspeeded
@example(rate=50.0, jitter_fraction=0.0, frequency=0.21875, fraction=0.75, with_velocity=False)
def test_streams_at_any_rate_and_jitter_are_followed(
    rate: float, jitter_fraction: float, frequency: float, fraction: float, with_velocity: bool
) -> None:
    """Sines inside the envelope at 50-1000 Hz with arrival jitter up to 0.8 of the interval:
    gain and lag against a tolerance from the hold's error at that rate, limits respected."""
    w = 2 * math.pi * frequency
    amplitude = fraction * min(0.9, 1.0 / w, 9.8 / w**2)
    t, poses, command, _ = stream_sine(
        "velocity" if with_velocity else "estimated",
        rate=rate,
        frequency=frequency,
        amplitude=amplitude,
        jitter=jitter_fraction / rate,
        seconds=2.0 + 1.0 / frequency,
    )
    gain, lag = response(t, poses[:, 0], command, frequency, after=1.0)
    tolerance = hold_tolerance("velocity" if with_velocity else "estimated", frequency, rate)
    assert abs(gain - 1.0) < tolerance
    assert abs(lag) * w < tolerance
    m = t > 1.0
    assert np.abs(poses[m, 0]).max() <= amplitude * (1.0 + tolerance)
    assert_within_limits(poses, DT)


def test_velocity_estimate_is_robust_to_receive_jitter() -> None:
    rng = np.random.default_rng(7)
    speed = np.array([0.3, -0.2, 0.1, 0.05, -0.1, 0.2])
    sent = np.arange(0.0, 0.5, 0.001)  # 1 kHz
    received = sent + rng.uniform(0.0, 0.0005, len(sent))
    estimator = StreamVelocityEstimator()
    estimates, naive = [], []
    for k, (ts, tr) in enumerate(zip(sent, received, strict=True)):
        estimates.append(estimator.update(speed * ts, tr).copy())
        if k:
            naive.append(speed * (ts - sent[k - 1]) / (tr - received[k - 1]))
    late = np.array(estimates[50:])
    assert np.max(np.abs(late - speed) / np.abs(speed)) < 0.03
    assert np.max(np.abs(np.array(naive) - speed) / np.abs(speed)) > 0.3  # what it avoids


def test_velocity_estimator_restarts_after_a_pause() -> None:
    estimator = StreamVelocityEstimator(pause=0.1)
    pose = np.zeros(6)
    for k in range(10):
        pose[0] = 0.01 * k
        v = estimator.update(pose, 0.01 * k)
    assert v[0] == pytest.approx(1.0)
    pose[0] = 5.0
    assert np.all(estimator.update(pose, 0.5) == 0.0)  # after a 0.41 s gap: no history
    pose[0] = 5.02
    assert estimator.update(pose, 0.51)[0] == pytest.approx(2.0)
    assert np.all(estimator.update(pose, 0.2) == 0.0)  # time went backwards: start afresh
    before = estimator.update([math.nan] * 6, 0.21).copy()  # ignored
    assert np.all(before == 0.0)


# --- the envelope ----------------------------------------------------------------------------


def test_targets_outside_the_envelope_are_clipped_and_reported() -> None:
    gen = TrajectoryGenerator(ENV, DT)
    report = gen.set_target([1.5, -2.0, 0.3, 60 * DEG, 0.0, -50 * DEG])
    assert report.accepted and report.position_clipped and not report.velocity_clipped
    expected = [1.0, -1.0, 0.3, 45 * DEG, 0.0, -45 * DEG]
    assert np.allclose(report.pose, expected)
    out = run(gen, 5000, until_done=True)
    assert np.allclose(out["pose"][-1], expected, atol=1e-9)
    report = gen.set_target([0.0] * 6, [2.0, 0, 0, 0, 0, -1.0])
    assert report.velocity_clipped and not report.position_clipped
    assert report.velocity[0] == pytest.approx(1.0) and report.velocity[5] == pytest.approx(
        -VMAX[5]
    )
    # at the face, moving toward it: nothing is left to brake in
    report = gen.set_target([1.0, 0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0, 0])
    assert report.velocity_clipped and report.velocity[0] == 0.0


def test_no_overshoot_where_raw_ruckig_overshoots() -> None:
    # a stream heading for the face at 1 m/s: ruckig, given the same target and max_position,
    # carries on past the face (this edition ignores position limits)
    otg, inp, out = ruckig.Ruckig(1, DT), ruckig.InputParameter(1), ruckig.OutputParameter(1)
    inp.current_position, inp.current_velocity = [0.5], [1.0]
    inp.target_position, inp.target_velocity = [0.95], [1.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1.0], [9.8], [500.0]
    inp.max_position, inp.min_position = [1.0], [-1.0]
    peak = -math.inf
    for _ in range(1000):
        otg.update(inp, out)
        out.pass_to_input(inp)
        peak = max(peak, out.new_position[0])
    assert peak > 1.3
    assert braking_distance(1.0, 9.8, 500.0) > 0.05  # 1 m/s cannot stop in the 0.05 m left
    gen = TrajectoryGenerator(ENV, DT)
    gen.reset([0.5, 0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0])
    report = gen.set_target([0.95, 0, 0, 0, 0, 0], [1.0, 0, 0, 0, 0, 0])
    assert report.velocity_clipped
    samples = run(gen, 1000)
    assert samples["pose"][:, 0].max() <= 1.0 + 1e-9
    assert samples["done"][-1] and abs(samples["velocity"][-1, 0]) < 1e-9
    assert_within_limits(samples["pose"], DT)


def test_a_stream_that_stops_coasts_then_stops_inside_the_box() -> None:
    gen = TrajectoryGenerator(ENV, DT)
    gen.reset([0.2, 0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0, 0])
    gen.set_target([0.2, 0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0, 0])
    out = run(gen, 3000)
    x = out["pose"][:, 0]
    assert x.max() <= 1.0 + 1e-9 and x.max() > 0.95  # it followed the line nearly to the face
    assert out["done"][-1] and abs(out["velocity"][-1, 0]) < 1e-12
    assert_within_limits(out["pose"], DT)


def test_park_limits() -> None:
    gen = TrajectoryGenerator(ENV, DT)
    gen.set_limits_park(0.1, 0.5)
    fraction_v, fraction_a = 0.1 / 1.0, 0.5 / 9.8
    assert np.allclose(gen.velocity_limit, VMAX * fraction_v)
    assert np.allclose(gen.acceleration_limit, AMAX * fraction_a)
    assert gen.velocity_limit[3] == pytest.approx(3 * DEG)
    park = np.array([0.0, 0.0, -0.5, 5 * DEG, 0.0, 0.0])
    gen.set_target(park)
    out = run(gen, 20000, until_done=True)
    assert np.allclose(out["pose"][-1], park, atol=1e-9)
    assert len(out["pose"]) * DT > 0.5 / 0.1
    assert_within_limits(at_rest_before(np.zeros(6), out["pose"]), DT, VMAX * 0.1, AMAX * 0.5 / 9.8)
    gen.set_limits()
    assert np.allclose(gen.velocity_limit, VMAX)
    with pytest.raises(ValueError, match="scale"):
        gen.set_limits(1.5)


def test_limits_cut_while_moving_fast_near_a_face() -> None:
    gen = TrajectoryGenerator(ENV, DT)
    gen.reset([0.6, 0, 0, 0, 0, 0], [0.9, 0, 0, 0, 0, 0])
    gen.set_target([0.6, 0, 0, 0, 0, 0], [0.9, 0, 0, 0, 0, 0])
    before = run(gen, 20)
    gen.set_limits_park(0.1, 0.5)  # 0.5 m/s^2 cannot stop 0.9 m/s in the room left
    after = run(gen, 20000, until_done=True)
    poses = np.vstack([before["pose"], after["pose"]])
    assert after["braking"].any()  # the full Table 1.2 limits stopped it
    assert poses[:, 0].max() <= 1.0 + 1e-9
    assert after["done"][-1] and not after["error"].any()
    assert_within_limits(poses, DT)


# --- invalid input ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("pose", "velocity", "age"),
    [
        ([math.nan, 0, 0, 0, 0, 0], None, 0.0),
        ([0, 0, 0, 0, 0, 0], [0, math.inf, 0, 0, 0, 0], 0.0),
        ([0, 0, 0, 0, 0], None, 0.0),
        ("0 0 0 0 0 0", None, 0.0),
        ([0, 0, 0, 0, 0, "1"], None, 0.0),
        ([0, 0, 0, 0, 0, 10**400], None, 0.0),
        (np.zeros((2, 3)), None, 0.0),
        ([0, 0, 0, 0, 0, 0], [0.1] * 6, math.nan),
    ],
)
def test_invalid_targets_are_rejected_and_the_move_goes_on(
    pose: object, velocity: object, age: float
) -> None:
    gen = TrajectoryGenerator(ENV, DT)
    target = [0.2, 0.1, -0.1, 0.1, 0.0, 0.0]
    gen.set_target(target)
    run(gen, 50)
    report = gen.set_target(pose, velocity, age=age)  # type: ignore[arg-type]
    assert not report.accepted and report.reason
    out = run(gen, 3000, until_done=True)
    assert np.all(np.isfinite(out["pose"])) and not out["error"].any()
    assert np.allclose(out["pose"][-1], target, atol=1e-9)
    assert not gen.reset([math.nan] * 6).accepted


def test_a_ruckig_failure_holds_and_is_reported() -> None:
    gen = TrajectoryGenerator(ENV, DT)
    start = [0.1, 0, 0, 0, 0, 0]
    assert gen.reset(start, [1e6, 0, 0, 0, 0, 0]).accepted  # finite, but no profile exists
    out = run(gen, 5)
    assert out["error"].all() and gen.last_error
    assert np.allclose(out["pose"], start) and np.all(out["velocity"] == 0.0)
    gen.set_target([0.2, 0, 0, 0, 0, 0])
    out = run(gen, 2000, until_done=True)
    assert not out["error"].any() and out["pose"][-1, 0] == pytest.approx(0.2, abs=1e-9)


# --- properties ------------------------------------------------------------------------------

positions = st.lists(
    st.one_of(
        st.floats(-1.3, 1.3),
        st.sampled_from([-1.1, -1.0, -0.99, -0.95, 0.95, 0.99, 1.0, 1.1]),
    ),
    min_size=6,
    max_size=6,
).map(lambda xs: np.array(xs) * BOX)
velocities = st.one_of(
    st.none(),
    st.lists(st.floats(-1.5, 1.5), min_size=6, max_size=6).map(lambda xs: np.array(xs) * VMAX),
)
syncs = st.sampled_from([None, Sync.INDEPENDENT, Sync.TIME, Sync.PHASE])
commands = st.lists(
    st.tuples(positions, velocities, syncs, st.one_of(st.integers(1, 400), st.just(2500))),
    min_size=1,
    max_size=8,
)


def replay(
    start: Array, sequence: list[tuple[Array, Array | None, Sync | None, int]], limit_changes: bool
) -> dict[str, Array]:
    gen = TrajectoryGenerator(ENV, DT)
    gen.reset(start)
    parts = [{"pose": np.tile(start, (3, 1))}]
    for k, (pose, velocity, sync, steps) in enumerate(sequence):
        gen.set_target(pose, velocity, sync=sync)
        if limit_changes and k % 2:
            if k % 4 == 1:
                gen.set_limits_park(0.1, 0.5)
            else:
                gen.set_limits(0.3 + 0.1 * k)
        parts.append(run(gen, steps))
    return {key: np.vstack([p[key] for p in parts if key in p]) for key in ("pose", "velocity")}


@settings(deadline=None, max_examples=60)
@given(positions.map(lambda p: np.clip(p, -BOX, BOX)), commands)
def test_random_targets_never_leave_the_envelope_or_the_limits(
    start: Array, sequence: list[tuple[Array, Array | None, Sync | None, int]]
) -> None:
    out = replay(start, sequence, limit_changes=False)
    assert np.all(np.abs(out["pose"]) <= BOX + 1e-9)
    assert np.all(np.abs(out["velocity"]) <= VMAX * (1 + 1e-9))
    assert_within_limits(out["pose"], DT)


@settings(deadline=None, max_examples=40)
@given(positions.map(lambda p: np.clip(p, -BOX, BOX)), commands)
def test_limit_changes_mid_move_never_leave_the_envelope(
    start: Array, sequence: list[tuple[Array, Array | None, Sync | None, int]]
) -> None:
    out = replay(start, sequence, limit_changes=True)
    assert np.all(np.abs(out["pose"]) <= BOX + 1e-9)
    assert_within_limits(out["pose"], DT)  # the full Table 1.2 limits: what braking uses


def test_park_limits_cut_while_racing_toward_a_face_brake_inside_the_box() -> None:
    """y at 0.63 m/s and 0.61 m from its +1 m face when the limits drop to park's (0.1 m/s,
    0.5 m/s^2) and the target to 0: the pose stays inside the box and within the full
    Table 1.2 limits (hypothesis found this: the park limits alone stop y at 1.005 m)."""
    gen = TrajectoryGenerator(ENV, DT)
    gen.reset(np.array([0.0, -0.9375, 0.0, 0.0, 0.0, BOX[5]]))
    gen.set_target(np.array([0.0, 0.953125, 0.0, 0.0, 0.0, -1.0]) * BOX)
    first = run(gen, 2500)
    assert first["velocity"][-1][1] > 0.6  # still racing toward +y
    gen.set_target(np.array([0.0, 0.0, 0.0, 0.0, 0.0, -1.0]) * BOX)
    gen.set_limits_park(0.1, 0.5)
    then = run(gen, 2500)
    poses = np.vstack([first["pose"], then["pose"]])
    assert np.all(np.abs(poses) <= BOX + 1e-9)
    assert_within_limits(poses, DT)


def test_a_rest_target_after_a_moving_one_racing_toward_a_face_stops_inside_the_box() -> None:
    """Yaw 3.5 % of the box from its -face, a moving target heading into that face at 0.875 of
    the speed limit for 22 ms, then a target at rest at 0: the pose stays inside the box and
    within the Table 1.2 limits (hypothesis found this: the state, still catching up with
    the moving target at full acceleration, passed its point of no return before the
    target's guard, and ruckig's extrema for the next plan missed its stop by 10 mrad)."""
    start = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -0.74858262])
    out = replay(
        start,
        [
            (np.array([0.0, 0.0, 0.0, 0.0, 0.0, -1.0]) * BOX, None, None, 42),
            (
                np.array([0.0, 0.0, 0.0, 0.0, 0.0, -0.953125]) * BOX,
                np.array([0.0, 0.0, 0.0, 0.0, 0.0, -0.875]) * VMAX,
                None,
                22,
            ),
            (np.zeros(6), None, None, 2500),
        ],
        limit_changes=False,
    )
    assert np.all(np.abs(out["pose"]) <= BOX + 1e-9)
    assert_within_limits(out["pose"], DT)
    assert abs(out["pose"][-1][5]) < 1e-6  # and it arrives


streams = st.lists(st.floats(-1.5, 1.5), min_size=6, max_size=6).map(
    lambda xs: np.array([x if abs(x) >= 0.2 else 0.0 for x in xs]) * VMAX  # coasts <= 16 s
)


@settings(deadline=None, max_examples=40)
@given(positions.map(lambda p: np.clip(p, -BOX, BOX)), streams)
def test_a_stream_that_stops_anywhere_stays_in_the_envelope(start: Array, velocity: Array) -> None:
    # on the line of the last sample, moving with it (as a followed stream is), then silence
    probe = TrajectoryGenerator(ENV, DT).set_target(start, velocity)
    gen = TrajectoryGenerator(ENV, DT)
    gen.reset(probe.pose, probe.velocity)
    gen.set_target(start, velocity)
    poses = []
    for _ in range(16_000):
        s = gen.step()
        poses.append(s.pose.copy())
        if s.done and np.all(np.abs(s.velocity) < 1e-9):
            break
    assert s.done and np.all(np.abs(s.velocity) < 1e-9)  # stopped
    assert np.all(np.abs(poses) <= BOX + 1e-9)  # inside
    assert_within_limits(np.array(poses), DT)


@pytest.mark.parametrize("frequency", [1.0, 5.0])
@pytest.mark.parametrize("with_velocity", [True, False])
def test_a_sine_started_at_full_speed_from_a_resting_stream_is_not_scaled(
    with_velocity: bool, frequency: float
) -> None:
    """A 100 Hz stream at rest for 1 s, then a sine on x at the largest amplitude the envelope
    allows (1 Hz: V/w; 5 Hz: A/w^2), started at full speed (a kink: 0 to its speed in one
    sample), then rest again at 0.01 m (a kink, not a step): the scale stays 1 throughout,
    and over the sine's whole periods after its first 1.2 s (the tracker's 1 s fade-in) the
    setpoint's gain and lag are within the hold's tolerance."""
    w = 2 * math.pi * frequency
    amplitude = min(ENV.velocity / w, ENV.acceleration / w**2)
    gen = TrajectoryGenerator(ENV, DT)
    shaper, tracker = StreamShaper(ENV), StreamTracker(gen)
    start, stop = 1.0, 4.0  # the sine's start and end, s
    n = round(5.0 / DT)
    t = DT * np.arange(n, dtype=np.float64)
    x, command, scales = np.empty(n), np.zeros(n), []
    for k in range(n):
        now = t[k]
        if k % 10 == 0:
            p, v = np.zeros(6), np.zeros(6)
            if start <= now < stop:
                p[0] = amplitude * math.sin(w * (now - start))
                v[0] = amplitude * w * math.cos(w * (now - start))
            elif now >= stop:
                p[0] = 0.01
            sample = shaper.update(p, v if with_velocity else None, now)
            scales.append(float(sample.scale[0]))
            tracker.follow(sample)
        if start <= now < stop:
            command[k] = amplitude * math.sin(w * (now - start))
        x[k] = tracker.step(now).pose[0]
    assert min(scales) == 1.0, min(scales)
    m = t < stop
    gain, lag = response(t[m] - start, x[m], command[m], frequency, after=1.2)
    tolerance = hold_tolerance("velocity" if with_velocity else "estimated", frequency, 100.0)
    assert abs(gain - 1.0) < tolerance, gain
    assert abs(lag) * w < tolerance, lag
    assert abs(x[-1] - 0.01) < 1e-4


@pytest.mark.parametrize("with_velocity", [True, False])
def test_a_sine_started_after_a_pause_at_another_rate_is_not_scaled(with_velocity: bool) -> None:
    """A resting stream at 100 Hz, a 16 ms pause, then a 500 Hz stream of a sine on roll at
    half of A/w^2 at 3 Hz started at its full speed (intervals 10, 16, then 2 ms: the jump in
    one long interval alone), and the same sine at 120 %: the first is never scaled (scale
    1 at every sample), the second is (below 0.9 within its first period)."""
    w = 2 * math.pi * 3.0
    scales = {}
    for level in (0.5, 1.2):
        amplitude = level * ENV.angular_acceleration / w**2
        shaper = StreamShaper(ENV)
        times = [0.01 * k for k in range(50)] + [0.506 + 0.002 * k for k in range(500)]
        start = times[50]
        seen = []
        for now in times:
            p, v = np.zeros(6), np.zeros(6)
            if now >= start:
                p[3] = amplitude * math.sin(w * (now - start))
                v[3] = amplitude * w * math.cos(w * (now - start))
            sample = shaper.update(p, v if with_velocity else None, now)
            seen.append(float(sample.scale[3]))
        scales[level] = seen
    assert min(scales[0.5]) == 1.0, min(scales[0.5])
    assert min(scales[1.2][50:217]) < 0.9, min(scales[1.2][50:217])


@pytest.mark.parametrize("with_velocity", [True, False])
def test_skipped_cycles_do_not_put_the_setpoint_behind_the_stream(with_velocity: bool) -> None:
    """A 5 Hz sine on x at A/w^2 (the acceleration limit) streamed at 100 Hz from the
    generator's rest, the tracker stepped on a 1 kHz clock that skips the next deadline
    after 3 % of the cycles at random (now jumps 2 ms): over whole periods after 1.5 s the
    setpoint's gain and lag are within the hold's tolerance plus 1 %, never past 1.05 times
    the commanded excursion."""
    frequency, w = 5.0, 2 * math.pi * 5.0
    amplitude = ENV.acceleration / w**2
    gen = TrajectoryGenerator(ENV, DT)
    shaper, tracker = StreamShaper(ENV), StreamTracker(gen)
    rng = np.random.default_rng(3)
    times, x, next_send, now = [], [], 0.0, 0.0
    while now < 4.0:
        while next_send <= now + 1e-12:
            p, v = np.zeros(6), np.zeros(6)
            p[0] = amplitude * math.sin(w * next_send)
            v[0] = amplitude * w * math.cos(w * next_send)
            tracker.follow(shaper.update(p, v if with_velocity else None, next_send))
            next_send += 0.01
        sample = tracker.step(now)
        times.append(now)
        x.append(float(sample.pose[0]))
        now += DT * (2 if rng.random() < 0.03 else 1)
    t, y = np.array(times), np.array(x)
    command = amplitude * np.sin(w * t)
    gain, lag = response(t, y, command, frequency, after=1.5)
    tolerance = hold_tolerance("velocity" if with_velocity else "estimated", frequency, 100.0)
    assert abs(gain - 1.0) < tolerance + 0.01, gain
    assert abs(lag) * w < tolerance + 0.01, lag
    assert np.abs(y[t > 1.5]).max() <= 1.05 * amplitude
    assert int(np.sum(np.diff(t) > 1.5 * DT)) > 50  # the clock did skip


@pytest.mark.parametrize("seed", range(4))
def test_poses_alone_at_the_acceleration_limit_with_jittered_stamps_stay_near_the_stream(
    seed: int,
) -> None:
    """A 5 Hz yaw sine at A/w^2 sent as poses alone at 100 Hz, each stamped 0-2 ms after its
    nominal time (the pose computed at the stamp), the tracker on a 1 kHz clock that skips a
    deadline after 4 % of the cycles: over 6 s, after the first second, the setpoint's gain
    is within 1 dB and its lag at most 15 degrees."""
    frequency, w = 5.0, 2 * math.pi * 5.0
    amplitude = ENV.angular_acceleration / w**2
    gen = TrajectoryGenerator(ENV, DT)
    shaper, tracker = StreamShaper(ENV), StreamTracker(gen)
    rng = np.random.default_rng(seed)
    times, y = [], []
    nominal, now = 0.0, 0.0
    sent = nominal + rng.uniform(0.0, 0.002)
    while now < 6.0:
        while sent <= now + 1e-12:
            p = np.zeros(6)
            p[5] = amplitude * math.sin(w * sent)
            tracker.follow(shaper.update(p, None, sent))
            nominal += 0.01
            sent = nominal + rng.uniform(0.0, 0.002)
        times.append(now)
        y.append(float(tracker.step(now).pose[5]))
        now += DT * (2 if rng.random() < 0.04 else 1)
    t, yaw = np.array(times), np.array(y)
    gain, lag = response(t, yaw, amplitude * np.sin(w * t), frequency, after=1.0)
    assert abs(20 * math.log10(gain)) < 1.0, gain
    assert math.degrees(lag * w) <= 15.0, lag
