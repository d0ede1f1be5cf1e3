"""End to end as a client sees it (docs/benchmarks.md): the client's-view Bode, six axes.

A real Zenoh client (this process) engages ``motiond run`` (simulated plant, 1 kHz, the
embedded default unless ``--config``) and streams sines as pose commands at ``--rates``
(100 and 500 Hz), with and without ``velocity``, on each axis and frequency, at ``--levels``
per cent (50, 100; 200 on request) of the largest amplitude allowed at that frequency:

    A_max(f) = min(90 % of the axis's single-axis reach, V / w, A / w^2, v_leg / (|J_i| w))

(the reach measured with the workspace clamp along the axis from neutral; V, A the Table 1.2
limits; v_leg the actuators' speed limit over the largest leg rate per unit of axis rate at
neutral). Gain and phase of the measured ``pose`` (the ``state`` the daemon publishes) behind
the command, from the client's send time (``time.time()`` at each put) to the state sample's
``stamp``, nothing subtracted: least squares ``a sin + b cos + c`` over whole periods after
``--settle`` s. Targets: with velocity +-0.5 dB and lag <= 10 deg to 5 Hz; without, +-1 dB and
lag <= 10 deg to 3 Hz, <= 15 deg at 5 Hz; at 200 % the excursion stays inside the box, never
past the commanded one, the lag at 1 Hz <= 45 deg, and the gain above ``MOVED_DB`` (it moves).
Each verdict names the modes other than ``engaged`` and the commands the daemon rejected
(a command whose pose or velocity is outside the Table 1.2 envelope is rejected, not shaped).

Beside it, in the same run, the raw-setpoint closed loop (benchmarks/closed_loop.py's
lockstep machinery: the full controller fed the same sine as raw setpoints every cycle, no
network, no generator): what the actuator loops themselves do at that amplitude.

    python benchmarks/end_to_end.py [--axes x,yaw] [--freqs 0.1,0.5,1,2,3,5]
        [--levels 50,100] [--rates 100] [--velocity both|with|without] [--periods 4]
        [--settle 1] [--config FILE] [--lockstep [--delay S] [--jitter S] [--drop F]]

A full table (6 axes x 6 frequencies x 2 levels x 2 rates x 2) streams for well over an hour:
run subsets. Not for CI. A daemon that stops answering is reported and the run goes on.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _configs import describe_config
from _daemon import DaemonProcess
from closed_loop import sweep_point
from latency import come_to_rest, stop_daemon, wait_engaged

from motiond.config import Config, load_config
from motiond.edge.client import Client
from motiond.kinematics.stewart import jacobian
from motiond.kinematics.workspace import clamp_pose

Array = NDArray[np.float64]

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
UNIT = ("mm", "mm", "mm", "deg", "deg", "deg")
TO_UNIT = (1e3, 1e3, 1e3, math.degrees(1.0), math.degrees(1.0), math.degrees(1.0))


def reach(config: Config, axis: int) -> float:
    """The single-axis reach (m or rad) from neutral: the smallest of the two directions'
    largest displacements that the workspace clamp leaves as they are (bisection)."""
    geometry, limits = config.geometry.geometry(), config.workspace_limits()
    neutral = geometry.neutral
    out = math.inf
    for sign in (1.0, -1.0):
        lo, hi = 0.0, 1.5 if axis < 3 else math.pi / 2
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            target = neutral.copy()
            target[axis] += sign * mid
            if clamp_pose(geometry, limits, neutral, target).clamped:
                hi = mid
            else:
                lo = mid
        out = min(out, lo)
    return out


def leg_rate_per_axis(config: Config, axis: int) -> float:
    """Largest leg speed per unit of axis rate at neutral (|J v| for v along the axis)."""
    geometry = config.geometry.geometry()
    j = jacobian(geometry, geometry.neutral)
    rate = np.zeros(6)
    rate[axis] = 1.0  # pose rates ~ twist at neutral (zero angles: B = I)
    return float(np.max(np.abs(j @ rate)))


@dataclass(slots=True)
class Limits:
    """What bounds the amplitude on one axis (SI)."""

    reach: float
    velocity: float
    acceleration: float
    leg_speed: float  # axis rate the actuators' speed allows

    def amplitude(self, frequency: float) -> tuple[float, str]:
        w = 2 * math.pi * frequency
        options = {
            "reach": 0.9 * self.reach,
            "V/w": self.velocity / w,
            "A/w^2": self.acceleration / w**2,
            "legs": self.leg_speed / w,
        }
        name = min(options, key=lambda k: options[k])
        return options[name], name


def axis_limits(config: Config, axis: int) -> Limits:
    e = config.envelope
    v = e.velocity if axis < 3 else e.angular_velocity
    a = e.acceleration if axis < 3 else e.angular_acceleration
    return Limits(
        reach(config, axis), v, a, config.actuators.speed_limit / leg_rate_per_axis(config, axis)
    )


def fit(t: Array, y: Array, frequency: float) -> complex:
    """Complex amplitude of the ``frequency`` component (least squares, any spacing)."""
    w = 2 * math.pi * frequency
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return complex(a, b)


@dataclass(slots=True)
class Point:
    """One sine: axis, frequency, level (% of A_max), amplitude, and what was measured."""

    axis: int
    frequency: float
    level: float
    amplitude: float
    bound: str
    box: float = math.inf  # the envelope box on this axis (m or rad)
    gain_db: float = math.nan
    lag_deg: float = math.nan
    setpoint_gain_db: float = math.nan
    setpoint_lag_deg: float = math.nan
    peak: float = math.nan  # largest |pose| while fitted (SI)
    modes: list[str] = field(default_factory=list)
    rejected: int = 0  # reject events while it streamed (the parser's; rate-limited: at least)
    shaped: float = math.nan  # fraction of the cycles the plan (or the box) took, not the law
    error: str = ""


#: dB: beyond the envelope (over 100 %) the gain may fall, but gracefully: a platform that moves
#: less than a quarter of the command (scaling to the limit alone gives -6 dB at 200 %) fails
MOVED_DB = -12.0

#: the command path's regimes counted in the state's ``loop`` (docs/zenoh.md)
REGIMES = ("command_tracked_cycles", "command_shaped_cycles", "command_boxed_cycles")

#: s of the neutral pose at rest streamed after each sine (benchmarks/latency.py's come_to_rest)
REST = 0.8


def stream_point(
    c: Client,
    states: list[tuple[float, Array, Array, str, tuple[int, ...]]],
    rejects: list[dict[str, Any]],
    p: Point,
    rate: float,
    with_velocity: bool,
    periods: int,
    settle: float,
) -> None:
    """Stream one sine, fit pose and setpoint against it, fill ``p``."""
    w = 2 * math.pi * p.frequency
    fitted = max(periods / p.frequency, 2.0)
    fitted = math.ceil(fitted * p.frequency) / p.frequency  # whole periods
    seconds = settle + fitted
    commands: list[tuple[float, float]] = []
    pose, velocity = [0.0] * 6, [0.0] * 6
    first, rejected_before = len(states), len(rejects)
    t0 = time.time()
    next_t = time.monotonic()
    while True:
        now = time.time()
        t = now - t0
        if t > seconds + 0.05:
            break
        pose[p.axis] = p.amplitude * math.sin(w * t)
        velocity[p.axis] = p.amplitude * w * math.cos(w * t)
        c.send_pose(pose, velocity if with_velocity else None, stamp=now)  # the pose's time
        commands.append((now, pose[p.axis]))
        next_t += 1.0 / rate
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -0.5:
            next_t = time.monotonic()
    # back to neutral smoothly: a quarter period's ramp would be a step; stream rest
    come_to_rest(c, REST)
    p.rejected = len(rejects) - rejected_before
    start, end = t0 + settle, t0 + settle + fitted
    cmd = np.array([(t - t0, y) for t, y in commands if start <= t < end])
    rows = [s for s in states[first:] if start <= s[0] < end]
    if len(cmd) < 10 or len(rows) < 10:
        p.error = f"too few samples: {len(cmd)} commands, {len(rows)} states"
        return
    st = np.array([s[0] - t0 for s in rows])
    out = np.array([s[1][p.axis] for s in rows])
    sp = np.array([s[2][p.axis] for s in rows])
    ref = fit(cmd[:, 0], cmd[:, 1], p.frequency)
    for name, series in (("pose", out), ("setpoint", sp)):
        ratio = fit(st, series, p.frequency) / ref
        gain = 20 * math.log10(abs(ratio))
        lag = -math.degrees(math.atan2(ratio.imag, ratio.real))
        if name == "pose":
            p.gain_db, p.lag_deg = gain, lag
        else:
            p.setpoint_gain_db, p.setpoint_lag_deg = gain, lag
    p.peak = float(np.max(np.abs(out)))
    p.modes = sorted({s[3] for s in rows})
    # the regimes' counters are refreshed once a second: the fitted stretch's states read
    # (roughly) the cycles of the stretch one second earlier, which is inside the sine
    first_count, last_count = rows[0][4], rows[-1][4]
    cycles = [b - a for a, b in zip(first_count, last_count, strict=True)]
    p.shaped = (cycles[1] + cycles[2]) / sum(cycles) if sum(cycles) > 0 else math.nan


def lockstep_point(
    ls: Any,
    p: Point,
    rate: float,
    with_velocity: bool,
    periods: int,
    settle: float,
    delay: float,
    jitter: float,
    drop: float = 0.0,
) -> None:
    """The same sine through the daemon's controller and simulated plant in lockstep (``ls``,
    a :class:`motiond.lockstep.Lockstep`: plant time, no network, no machine stalls): the
    client's samples sent every 1/rate s, each arriving ``delay`` plus up to ``jitter`` s
    later (Zenoh's one-way figures on this host), a fraction ``drop`` never arriving; the
    state's pose against the send times, then ``REST`` s of the neutral pose at rest, like
    the Zenoh run (one controller for a series: each sine starts from a resting stream)."""
    rng = np.random.default_rng(p.axis * 1000 + int(p.frequency * 100))
    if ls.controller.mode.value != "engaged":
        p.error = f"not engaged (lockstep: {ls.controller.mode.value})"
        return
    w = 2 * math.pi * p.frequency
    fitted = math.ceil(max(periods / p.frequency, 2.0) * p.frequency) / p.frequency
    start = ls.t
    next_send = start
    pending: list[tuple[float, float, Array, Array | None]] = []
    ts: list[float] = []
    out: list[float] = []
    sp: list[float] = []
    modes: set[str] = set()
    while ls.t < start + settle + fitted:
        now = ls.t
        while now >= next_send - 1e-12:
            t = next_send - start
            pose, vel = np.zeros(6), np.zeros(6)
            pose[p.axis] = p.amplitude * math.sin(w * t)
            vel[p.axis] = p.amplitude * w * math.cos(w * t)
            if drop <= 0.0 or rng.random() >= drop:
                pending.append(
                    (
                        next_send + delay + jitter * rng.random(),
                        next_send,
                        pose,
                        vel if with_velocity else None,
                    )
                )
            next_send += 1.0 / rate
        pending.sort(key=lambda x: x[0])
        while pending and pending[0][0] <= now + 1e-12:
            _, sent, sample, sample_velocity = pending.pop(0)
            ls.controller.command(sample, sample_velocity, now, sent)
        ls.step(None, record=False)
        if now - start >= settle:
            ts.append(now - start)
            out.append(float(ls.controller.state.pose[p.axis]))
            sp.append(float(ls.controller.state.setpoint[p.axis]))
            modes.add(ls.controller.mode.value)
    rest = ls.t + REST  # come_to_rest's stream: neutral, at rest, 100 Hz
    while ls.t < rest:
        if ls.t >= next_send - 1e-12:
            ls.controller.command(np.zeros(6), np.zeros(6), ls.t, ls.t - delay)
            next_send = ls.t + 0.01
        ls.step(None, record=False)
    times = np.array(ts)
    ref = fit(times, p.amplitude * np.sin(w * times), p.frequency)

    for name, series in (("pose", np.array(out)), ("setpoint", np.array(sp))):
        ratio = fit(times, series, p.frequency) / ref
        gain, lag = 20 * math.log10(abs(ratio)), -math.degrees(math.atan2(ratio.imag, ratio.real))
        if name == "pose":
            p.gain_db, p.lag_deg = gain, lag
        else:
            p.setpoint_gain_db, p.setpoint_lag_deg = gain, lag
    p.peak = float(np.max(np.abs(out)))
    p.modes = sorted(modes)


def run_daemon(
    points: list[Point],
    rate: float,
    with_velocity: bool,
    args: argparse.Namespace,
    tmp: Path,
    name: str,
) -> dict[str, Any]:
    """One daemon for a (rate, velocity) series of points; returns its summary and trips."""
    d = DaemonProcess(args.config, tmp / f"{name}.log")
    states: list[tuple[float, Array, Array, str, tuple[int, ...]]] = []
    rejects: list[dict[str, Any]] = []
    try:
        with Client(d.endpoint) as c:
            c.subscribe_events(lambda e: rejects.append(e) if e.get("kind") == "reject" else None)
            c.subscribe_state(
                lambda s: states.append(
                    (
                        float(s["stamp"]),
                        np.asarray(s["pose"]),
                        np.asarray(s["setpoint"]),
                        str(s["mode"]),
                        tuple(int(s["loop"].get(k, 0)) for k in REGIMES),
                    )
                )
            )
            for p in points:
                try:
                    if c.status().get("mode") != "engaged":
                        if c.status().get("trips"):
                            c.reset()
                        if not wait_engaged(c, name):
                            p.error = "not engaged"
                            continue
                    stream_point(
                        c, states, rejects, p, rate, with_velocity, args.periods, args.settle
                    )
                except Exception as exc:  # the daemon stopped answering: report, go on
                    p.error = f"{type(exc).__name__}: {exc}"
                print(f"  {row(p, rate, with_velocity, {})}", flush=True)
    finally:
        summary = stop_daemon(d, name)
    return {"summary": summary, "trips": d.trips()}


def row(
    p: Point,
    rate: float,
    with_velocity: bool,
    raw: dict[tuple[int, float, float], tuple[float, float]],
) -> str:
    k = TO_UNIT[p.axis]
    base = raw.get((p.axis, p.frequency, p.level))
    base_text = f"{base[0]:+.2f} | {base[1]:.1f}" if base else " | "
    if p.error:
        return f"| {AXES[p.axis]} | {p.frequency:g} | {p.level:g} % | {p.amplitude * k:.3g} {UNIT[p.axis]} ({p.bound}) | {rate:g} | {'yes' if with_velocity else 'no'} | FAILED: {p.error} | | | | {base_text} | |"
    verdict = judge(p, with_velocity)
    return (
        f"| {AXES[p.axis]} | {p.frequency:g} | {p.level:g} % | {p.amplitude * k:.3g} {UNIT[p.axis]} ({p.bound}) | "
        f"{rate:g} | {'yes' if with_velocity else 'no'} | {p.gain_db:+.2f} | {p.lag_deg:.1f} | "
        f"{p.setpoint_gain_db:+.2f} / {p.setpoint_lag_deg:.1f} | {p.peak * k:.3g} ({p.peak / p.amplitude:.3f}) | {base_text} | {verdict} |"
    )


def judge(p: Point, with_velocity: bool) -> str:
    """PASS / FAIL against the targets of the module docstring."""
    notes = (
        ("" if p.modes == ["engaged"] else f" (modes {p.modes})")
        + (f" ({p.rejected} commands rejected)" if p.rejected else "")
        + (f" (shaped {p.shaped:.0%})" if p.shaped > 0.0 else "")
    )
    if p.level > 100:  # inside the box, never past the command, <= 45 deg at 1 Hz, and moving
        ok = (
            p.gain_db >= MOVED_DB
            and p.peak <= min(p.amplitude * 1.001, p.box)
            and (p.frequency != 1.0 or p.lag_deg <= 45.0)
        )
        return ("PASS" if ok else "FAIL") + notes
    if with_velocity:
        ok = abs(p.gain_db) <= 0.5 and p.lag_deg <= 10.0
    else:
        lag_limit = 10.0 if p.frequency <= 3.0 else 15.0
        ok = abs(p.gain_db) <= 1.0 and p.lag_deg <= lag_limit
    return ("PASS" if ok else "FAIL") + notes


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--axes", default="x,y,z,roll,pitch,yaw")
    parser.add_argument("--freqs", default="0.1,0.5,1,2,3,5", help="Hz, comma-separated")
    parser.add_argument("--levels", default="50,100", help="%% of A_max, comma-separated")
    parser.add_argument("--rates", default="100,500", help="stream rates, Hz")
    parser.add_argument("--velocity", choices=("both", "with", "without"), default="both")
    parser.add_argument("--periods", type=int, default=4, help="periods fitted (at least 2 s)")
    parser.add_argument("--settle", type=float, default=1.0, help="s of each sine not fitted")
    parser.add_argument("--config", type=Path, default=None, help="default: the embedded one")
    parser.add_argument("--no-raw", action="store_true", help="skip the raw-setpoint baseline")
    parser.add_argument(
        "--raw-levels", default=None, help="levels of the raw baseline (default: --levels)"
    )
    parser.add_argument(
        "--lockstep",
        action="store_true",
        help="instead of Zenoh: the controller and plant in lockstep with a simulated "
        "transport (--delay, --jitter): the command path without the machine's stalls",
    )
    parser.add_argument("--delay", type=float, default=0.0003, help="lockstep transport, s")
    parser.add_argument("--jitter", type=float, default=0.001, help="lockstep jitter, s")
    parser.add_argument(
        "--drop", type=float, default=0.0, help="lockstep: fraction of samples dropped"
    )
    args = parser.parse_args()
    config = load_config(args.config)
    axes = [AXES.index(a.strip()) for a in args.axes.split(",")]
    freqs = [float(f) for f in args.freqs.split(",")]
    levels = [float(x) for x in args.levels.split(",")]
    raw_levels = [float(x) for x in (args.raw_levels or args.levels).split(",")]
    rates = [float(r) for r in args.rates.split(",")]
    velocity_modes = {"both": [True, False], "with": [True], "without": [False]}[args.velocity]
    print(
        f"client's-view Bode ({'lockstep, simulated transport' if args.lockstep else 'Zenoh'}); "
        f"config: {describe_config(args.config)}"
    )
    print("\nlargest amplitude allowed per axis and frequency (A_max, what bounds it):\n")
    print("| axis | " + " | ".join(f"{f:g} Hz" for f in freqs) + " |")
    print("|---|" + "---|" * len(freqs))
    limits = {a: axis_limits(config, a) for a in axes}
    for a in axes:
        cells = []
        for f in freqs:
            amp, bound = limits[a].amplitude(f)
            cells.append(f"{amp * TO_UNIT[a]:.3g} {UNIT[a]} ({bound})")
        print(f"| {AXES[a]} | " + " | ".join(cells) + " |")
    raw: dict[tuple[int, float, float], tuple[float, float]] = {}
    if not args.no_raw:
        for a in axes:
            for f in freqs:
                for level in raw_levels:
                    amp = limits[a].amplitude(f)[0] * level / 100.0
                    _, gain, phase = sweep_point(("full", a, amp, f))
                    raw[(a, f, level)] = (gain, -phase)
    header = (
        "| axis | Hz | level | amplitude | stream Hz | velocity | gain dB | lag deg | setpoint "
        "dB / lag deg | peak (of the command) | raw setpoints: gain dB | lag deg | verdict |"
    )
    results: list[tuple[Point, float, bool]] = []
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for rate in rates:
            for with_velocity in velocity_modes:
                points = [
                    Point(
                        a,
                        f,
                        lv,
                        limits[a].amplitude(f)[0] * lv / 100.0,
                        limits[a].amplitude(f)[1],
                        config.envelope.translation if a < 3 else config.envelope.rotation,
                    )
                    for a in axes
                    for f in freqs
                    for lv in levels
                ]
                # the points beyond the envelope last: the shaper's scale of one returns to 1
                # with its release (2 s), which would still lower the next point's gain
                points.sort(key=lambda p: p.level > 100)
                name = f"r{rate:g}{'v' if with_velocity else 'p'}"
                if args.lockstep:
                    print(
                        f"\nlockstep, stream {rate:g} Hz, velocity {'given' if with_velocity else 'not given'}, transport {args.delay * 1e3:g} ms + up to {args.jitter * 1e3:g} ms, {args.drop:.0%} dropped:",
                        flush=True,
                    )
                    from motiond.lockstep import Lockstep

                    ls = Lockstep(config, seed=0)
                    ls.engage(30.0)
                    for p in points:
                        lockstep_point(
                            ls,
                            p,
                            rate,
                            with_velocity,
                            args.periods,
                            args.settle,
                            args.delay,
                            args.jitter,
                            args.drop,
                        )
                        print(f"  {row(p, rate, with_velocity, raw)}", flush=True)
                    results += [(p, rate, with_velocity) for p in points]
                    continue
                print(
                    f"\nstreaming at {rate:g} Hz, velocity {'given' if with_velocity else 'not given'}:",
                    flush=True,
                )
                info = run_daemon(points, rate, with_velocity, args, tmp, name)
                s = info["summary"]
                print(
                    f"  daemon: trips {info['trips'] or '-'}, overruns {s.get('overruns')} / "
                    f"{s.get('cycles')} cycles, command latency (sent) p50 "
                    f"{s.get('command_latency_sent_p50_s', math.nan) * 1e3:.3f} ms",
                    flush=True,
                )
                results += [(p, rate, with_velocity) for p in points]
    print("\n" + header)
    print("|---" * 13 + "|")
    for p, rate, with_velocity in results:
        print(row(p, rate, with_velocity, raw))
    passed = sum(1 for p, _, v in results if not p.error and judge(p, v).startswith("PASS"))
    print(f"\n{passed} of {len(results)} points PASS")
    return 0


if __name__ == "__main__":
    sys.exit(main())
