"""The controller against plants it does not model (issue #13; docs/control.md, "Identification
and robustness").

The controller always runs on the default config (250 kg moving mass, centre of mass at the
platform origin, β 900 MPa, datasheet valves, 2000 psi); the simulated plant changes. The
named plant set: nominal; one change at a time (moving mass 175 / 350 kg, centre of mass 0.1 m
forward, β 600 / 1000 MPa, valve gain +10 % on actuators 1, 3, 5 and -10 % on 2, 4, 6, spool
offset +2 % on actuator 1, supply 1700 / 2300 psi, Coulomb friction 300 N per actuator); then
the eight worst combinations of all seven, chosen by a screening run (the 0.15 m 1 Hz sine's
RMS error with the baseline controller, 2 s) over all 2^7 = 128 combinations; with
``--robust-screen``, chosen instead by the robust controller's own worst gain (x and yaw at 2
and 3 Hz, after learning each plant), which also counts the combinations within ±1 dB.

Per plant and controller: x and yaw sweeps 0.1-3 Hz (5 mm, 0.25°; raw setpoints, as
benchmarks/closed_loop.py) with the gain range and the lag at 1 and 3 Hz; the RMS error on the
thesis's 0.15 m 1 Hz sine after 1 s; its peak hydraulic leg force (the plant's Pc A - Ps a,
eq. 3.63) beside that plant's own inverse-dynamics peak for the same motion (eq. 4.78 with the
moving masses, its B l̇ and its friction).
Controllers, same run: ``baseline`` (default config with BASELINE: nothing identified or
adapted, no observer) and
``robust`` (identified load and friction fed forward, and the robustness terms; see
ROBUST below), which first learns the load from 5 s of the tour demo's motion. Then the
identification's accuracy and time on 175 / 250 / 350 kg (centred, and 0.1 m forward) in
5 s of the tour demo (through the trajectory generator, as ``motiond run --demo tour``) and
of the ``identify`` maneuver, the controller on the default config
(``--identification-only``: these alone).

    python benchmarks/robustness.py [--plants "a, b + c"|singles|combos|all] [--no-combos] [--quick]
                                    [--screened | --robust-screen] [--hold-load]
                                    [--no-identification | --identification-only]
                                    [--sensor-delay CYCLES] [--robust FIELD=VALUE ...]
                                    [--workers N] [--out DIR]

CPU-heavy (~100 s of simulated time per plant and controller); lockstep, so the figures do not
depend on the machine's speed.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import itertools
import math
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from drivers.base import DriverInputs
from motiond.config import Config, load_config
from motiond.config.loader import parse_yaml
from motiond.config.schema import PSI, ControlConfig
from motiond.config.units import split_suffix
from motiond.demos import DEMOS, sine
from motiond.identification import LoadEstimate
from motiond.kinematics import jacobian
from motiond.kinematics.dynamics import inverse_dynamics
from motiond.lockstep import Lockstep, raw_setpoints

Array = NDArray[np.float64]
TOUR = DEMOS["tour"][0]

#: one change at a time: name -> {section: {field: value}}
CHANGES: dict[str, dict[str, dict[str, Any]]] = {
    "mass 175 kg": {"platform": {"mass": 175.0}},
    "mass 350 kg": {"platform": {"mass": 350.0}},
    "CoM 0.1 m fwd": {"platform": {"com_offset": np.array([0.1, 0.0, 0.0])}},
    "beta 600 MPa": {"fluid": {"bulk_modulus": 600e6}},
    "beta 1000 MPa": {"fluid": {"bulk_modulus": 1000e6}},
    "valve gain +-10 %": {"plant": {"valve_gain": np.array([1.1, 0.9, 1.1, 0.9, 1.1, 0.9])}},
    "spool offset +2 % (1)": {"plant": {"spool_offset": np.array([0.02, 0, 0, 0, 0, 0])}},
    "supply 1700 psi": {"power_unit": {"supply_pressure": 1700 * PSI}},
    "supply 2300 psi": {"power_unit": {"supply_pressure": 2300 * PSI}},
    "friction 300 N": {"plant": {"coulomb_friction": np.full(6, 300.0)}},
}
#: the factors the combinations draw from (each: its alternatives)
FACTORS: list[list[str]] = [
    ["mass 175 kg", "mass 350 kg"],
    ["", "CoM 0.1 m fwd"],
    ["beta 600 MPa", "beta 1000 MPa"],
    ["", "valve gain +-10 %"],
    ["", "spool offset +2 % (1)"],
    ["supply 1700 psi", "supply 2300 psi"],
    ["", "friction 300 N"],
]
#: the baseline controller's switches: the default config without the new parts (the
#: identification is on by default since the compiled kernels)
BASELINE: dict[str, Any] = {
    "identification": False,
    "identified_load": False,
    "friction_feedforward": False,
    "flow_observer": False,
}
#: the robust controller: config/robust.yaml's control section
ROBUST_CONFIG = Path(__file__).resolve().parent.parent / "config" / "robust.yaml"


def _robust_fields() -> dict[str, Any]:
    """The control fields config/robust.yaml sets (SI), every one it names."""
    robust = load_config(ROBUST_CONFIG).control
    keys = parse_yaml(ROBUST_CONFIG.read_text())["control"]
    fields = {f.name for f in dataclasses.fields(robust)}
    return {name: getattr(robust, name) for name, _ in (split_suffix(k, fields) for k in keys)}


ROBUST: dict[str, Any] = _robust_fields()
#: the eight worst combinations as the screening ranked them (2026-12-15, baseline sine RMS
#: 7.5-7.6 mm; the baseline controller and the plant have not changed since): --screened
SCREENED: list[list[str]] = [
    ["mass 350 kg", "CoM 0.1 m fwd", "beta 600 MPa", "spool offset +2 % (1)", "supply 2300 psi",
     "friction 300 N"],
    ["mass 350 kg", "CoM 0.1 m fwd", "beta 600 MPa", "spool offset +2 % (1)", "supply 1700 psi",
     "friction 300 N"],
    ["mass 350 kg", "beta 600 MPa", "spool offset +2 % (1)", "supply 1700 psi", "friction 300 N"],
    ["mass 350 kg", "beta 600 MPa", "spool offset +2 % (1)", "supply 2300 psi", "friction 300 N"],
    ["mass 350 kg", "beta 600 MPa", "supply 1700 psi", "friction 300 N"],
    ["mass 350 kg", "beta 600 MPa", "supply 2300 psi", "friction 300 N"],
    ["mass 350 kg", "CoM 0.1 m fwd", "beta 600 MPa", "valve gain +-10 %",
     "spool offset +2 % (1)", "supply 2300 psi", "friction 300 N"],
    ["mass 350 kg", "CoM 0.1 m fwd", "beta 600 MPa", "supply 1700 psi", "friction 300 N"],
]  # fmt: skip
SWEEP_HZ = (0.1, 0.3, 1.0, 2.0, 3.0)
QUICK_SWEEP_HZ = (0.3, 1.0, 3.0)
GOALS = "gain within ±1 dB and lag <= 15° (0.1-3 Hz), sine RMS <= 3 mm, peak within 10 % of ID"


def combinations() -> list[list[str]]:
    """All 2^7 combinations of FACTORS, each as its list of changes."""
    return [[c for c in combo if c] for combo in itertools.product(*FACTORS)]


def plant_config(changes: list[str]) -> Config:
    """The default config with the named changes applied (the plant's config)."""
    config = load_config(None)
    for name in changes:
        for section, fields in CHANGES[name].items():
            config = dataclasses.replace(
                config, **{section: dataclasses.replace(getattr(config, section), **fields)}
            )
    return config


def controller_config(variant: str, trajectory: bool = False) -> Config:
    """``baseline`` or ``robust``, raw setpoints unless ``trajectory``."""
    base = load_config(None)
    fields: dict[str, Any] = dict(ROBUST) if variant == "robust" else dict(BASELINE)
    if not trajectory:
        return raw_setpoints(base, **fields)
    return dataclasses.replace(base, control=dataclasses.replace(base.control, **fields))


def _windowed_tour(duration: float) -> Callable[[float], tuple[Array, Array]]:
    """The tour demo's motion under a sin² window: starts and ends at rest at neutral."""

    def at(t: float) -> tuple[Array, Array]:
        pose, vel = TOUR(t)
        s = math.sin(math.pi * t / duration) if t < duration else 0.0
        ds = math.pi / duration * math.cos(math.pi * t / duration) if t < duration else 0.0
        return pose * s * s, vel * s * s + pose * 2 * s * ds

    return at


def _stream(ls: Lockstep, source: Callable[[float], tuple[Array, Array]], duration: float,
            every: int = 1) -> None:  # fmt: skip
    start, k = ls.t, 0
    while ls.t < start + duration - 1e-12:
        ls.step(source(ls.t - start) if k % every == 0 else None, record=False)
        k += 1


#: set by --sensor-delay: the measured lengths and pressures reach the controller this many
#: cycles late (a slower DAQ path than the simulated one); stamps and counters stay current
SENSOR_DELAY = 0


def _lockstep(controller: Config, plant: Config) -> Lockstep:
    """A lockstep session, its lengths and pressures delayed by SENSOR_DELAY cycles."""
    ls = Lockstep(controller, plant_config=plant)
    if SENSOR_DELAY > 0:
        read, past = ls.driver.read, collections.deque[tuple[Array, Array]]()

        def delayed() -> DriverInputs:
            inputs = read()
            past.append((inputs.actuator_lengths.copy(), inputs.pressure_diff.copy()))
            lengths, pressures = past.popleft() if len(past) > SENSOR_DELAY else past[0]
            inputs.actuator_lengths[:] = lengths
            inputs.pressure_diff[:] = pressures
            return inputs

        ls.driver.read = delayed  # type: ignore[method-assign]
    return ls


def learn(changes: list[str]) -> tuple[LoadEstimate, Array, float, Array]:
    """The robust controller's load after 5 s of the windowed tour (raw commands at 100 Hz)."""
    ls = _lockstep(controller_config("robust"), plant_config(changes))
    if not ls.engage(10.0):
        raise RuntimeError("did not engage")
    _stream(ls, _windowed_tour(5.0), 5.0, every=10)
    _stream(ls, lambda t: (np.zeros(6), np.zeros(6)), 0.5, every=10)
    ctl = ls.controller
    assert ctl.identifier is not None
    return (
        ctl.identifier.estimate,
        ctl._body_params.copy(),
        ctl._applied_friction,
        ctl.law._memory.copy(),
    )


#: set by --hold-load: the robust controller keeps the tour's load (its identification stops)
HOLD_LOAD = False


def _session(variant: str, changes: list[str], learned: Any) -> Lockstep:
    ls = _lockstep(controller_config(variant), plant_config(changes))
    if not ls.engage(10.0):
        raise RuntimeError("did not engage")
    if variant == "robust" and learned is not None:  # the controller as the tour left it
        estimate, body_params, friction, memory = learned
        ctl = ls.controller
        ctl.law._memory[:] = memory  # the adapted valves, then the loop's own state cleared
        ctl.law.reset()
        assert ctl.identifier is not None
        ctl.identifier.estimate = dataclasses.replace(estimate)
        ctl._body_params[:] = body_params
        ctl._applied_friction = friction
        ctl.state.applied_mass = float(body_params[0])
        ctl.state.applied_com[:] = body_params[7:10]
        ctl.state.applied_friction = friction
        if HOLD_LOAD:
            ctl.identifier = None
    ls.recording = type(ls.recording)()
    return ls


def _run(ls: Lockstep, source: Callable[[float], tuple[Array, Array]], duration: float
         ) -> tuple[Array, Array, Array, Array]:  # fmt: skip
    plant = ls.driver.plant
    act = plant.config.actuators
    t0, ts, cmd, true, forces = ls.t, [], [], [], []
    while ls.t < t0 + duration - 1e-12:
        command = source(ls.t - t0)
        ls.step(command, record=False)
        s = plant.state
        ts.append(ls.t - t0)
        cmd.append(command[0])
        true.append(s.relative_pose)
        forces.append(s.blind_pressure * act.piston_area - s.supply_pressure * act.annulus_area)
    return np.array(ts), np.array(cmd), np.array(true), np.array(forces)


def fit(t: Array, y: Array, frequency: float) -> complex:
    """Complex amplitude of the ``frequency`` component of y (least squares)."""
    w = 2 * math.pi * frequency
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    (a, b, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return complex(a, b)


def id_peak(config: Config, amplitude: float, frequency: float) -> float:
    """The plant's own inverse-dynamics peak leg force (N) for the 0.15 m sine in x, one
    period of the steady motion: eq. 4.78 with the moving masses, B l̇ and its friction."""
    geometry = config.geometry.geometry()
    body = config.rigid_body()
    B = config.actuators.viscous_damping
    fc = config.plant.coulomb_friction
    w = 2 * math.pi * frequency
    peak = 0.0
    for t in np.arange(0.0, 1.0 / frequency, 1e-3):
        pose = geometry.neutral.copy()
        pose[0] += amplitude * math.sin(w * t)
        twist = np.zeros(6)
        twist[0] = amplitude * w * math.cos(w * t)
        acc = np.zeros(6)
        acc[0] = -amplitude * w * w * math.sin(w * t)
        f = inverse_dynamics(body, geometry, pose, twist, acc, viscous_damping=B)
        if fc is not None:
            f = f + fc * np.tanh(jacobian(geometry, pose) @ twist / config.plant.friction_velocity)
        peak = max(peak, float(np.abs(f).max()))
    return peak


#: the sweeps: axis name, pose index and amplitude (5 mm in x, 0.25° in yaw)
SWEEP_AXES = (("x", 0, 0.005), ("yaw", 5, math.radians(0.25)))


def sweep_point(
    variant: str, changes: list[str], learned: Any, axis: int, amplitude: float, frequency: float
) -> complex:
    """Platform over command at ``frequency`` on one axis (a fresh session: 1 s to settle,
    then max(1 period, 1 s) fitted)."""
    settle = 1.0
    ls = _session(variant, changes, learned)
    t, cmd, true, _ = _run(ls, sine(axis, amplitude, frequency), settle + max(1.0 / frequency, 1.0))
    m = t >= settle
    return fit(t[m], true[m, axis], frequency) / fit(t[m], cmd[m, axis], frequency)


def measure(args: tuple[str, str, list[str], Any, tuple[float, ...], bool]) -> dict[str, Any]:
    """Every figure of one plant and controller."""
    label, variant, changes, learned, freqs, hold = args
    global HOLD_LOAD
    HOLD_LOAD = hold
    res: dict[str, Any] = {"plant": label, "variant": variant}
    ls = _session(variant, changes, learned)
    t, cmd, true, forces = _run(ls, sine(0, 0.15, 1.0), 4.0)
    m = t >= 1.0
    res["sine_rms_mm"] = float(np.sqrt(np.mean((true[m, 0] - cmd[m, 0]) ** 2)) * 1e3)
    res["peak_force_n"] = float(np.abs(forces[m]).max())
    res["id_peak_n"] = id_peak(plant_config(changes), 0.15, 1.0)
    for axis_name, axis, amp in SWEEP_AXES:
        gains, lags = [], []
        for f in freqs:
            ratio = sweep_point(variant, changes, learned, axis, amp, f)
            gains.append(20 * math.log10(abs(ratio)))
            lags.append(-math.degrees(math.atan2(ratio.imag, ratio.real)))
        res[f"{axis_name}_gain_min_db"] = min(gains)
        res[f"{axis_name}_gain_max_db"] = max(gains)
        res[f"{axis_name}_lag_1hz_deg"] = lags[freqs.index(1.0)]
        res[f"{axis_name}_lag_3hz_deg"] = lags[freqs.index(3.0)]
        res[f"{axis_name}_lag_max_deg"] = max(lags)
        res[f"{axis_name}_gain_worst_hz"] = freqs[int(np.argmax(np.abs(gains)))]
    if variant == "robust" and learned is not None:
        est = learned[0]
        res["identified"] = (
            f"{est.status} {est.accepted_mass:.0f} kg, c_x {100 * est.accepted_com[0]:.1f} cm, "
            f"f_c {est.accepted_friction:.0f} N"
        )
    return res


def screen(changes: list[str]) -> float:
    """Sine RMS error (mm, 1-2 s) of the baseline controller on a plant (for the combinations)."""
    ls = _session("baseline", changes, None)
    t, cmd, true, _ = _run(ls, sine(0, 0.15, 1.0), 2.0)
    m = t >= 1.0
    return float(np.sqrt(np.mean((true[m, 0] - cmd[m, 0]) ** 2)) * 1e3)


#: the robust screen's sweep frequencies (the robust controller's worst gain was at 2-3 Hz on
#: every plant measured)
ROBUST_SCREEN_HZ = (2.0, 3.0)


def robust_screen(changes: list[str]) -> tuple[float, str]:
    """The robust controller on a plant after learning it: the gain farthest from 0 dB (x and
    yaw sweeps at ROBUST_SCREEN_HZ, 1 s settle and 1 s fit) and a summary line."""
    learned = learn(changes)
    worst, parts = 0.0, []
    for axis_name, axis, amp in SWEEP_AXES:
        for f in ROBUST_SCREEN_HZ:
            gain = 20 * math.log10(abs(sweep_point("robust", changes, learned, axis, amp, f)))
            worst = gain if abs(gain) > abs(worst) else worst
            parts.append(f"{axis_name} {f:g} Hz {gain:+.2f}")
    return worst, ", ".join(parts)


def identification_run(args: tuple[float, float, str]) -> dict[str, Any]:
    """5 s on a plant of ``mass`` kg with its centre of mass ``com_x`` forward, the controller
    on the default config (identification on, the estimate applied): ``tour``, the tour
    demo through the trajectory generator (100 Hz commands, as ``motiond run --demo tour``),
    or ``identify``, the identify maneuver from neutral. The first ``applied`` and the
    estimate at 5 s."""
    mass, com_x, source = args
    changes: dict[str, Any] = {"mass": mass, "com_offset": np.array([com_x, 0.0, 0.0])}
    base = load_config(None)
    plant = dataclasses.replace(base, platform=dataclasses.replace(base.platform, **changes))
    ls = _lockstep(base, plant)
    if not ls.engage(10.0):
        raise RuntimeError("did not engage")
    if source == "identify" and not ls.request("identify").get("ok"):
        raise RuntimeError("identify refused")
    st = ls.controller.state
    start, k, first = ls.t, 0, math.nan
    while ls.t < start + 5.0 - 1e-12:
        command = TOUR(ls.t - start) if source == "tour" and k % 10 == 0 else None
        ls.step(command, record=False)
        k += 1
        if math.isnan(first) and st.identification_status == "applied":
            first = ls.t - start
    return {
        "source": source,
        "mass": mass,
        "com_x": com_x,
        "status": st.identification_status,
        "first_accepted_s": first,
        "estimate": st.identified_mass,
        "std": st.identified_mass_std,
        "error_pct": 100 * (st.identified_mass - mass) / mass,
        "com_x_est": float(st.identified_com[0]),
        "com_err_cm": 100 * float(np.hypot(st.identified_com[0] - com_x, st.identified_com[1])),
        "com_std_cm": 100 * float(max(st.identified_com_std[0], st.identified_com_std[1])),
        "friction": st.identified_friction,
        "applied_mass": st.applied_mass,
        "inertia": st.identified_inertia.copy(),
        "inertia_std": st.identified_inertia_std.copy(),
        "inertia_true": plant.rigid_body().inertia,
        "applied_inertia": st.applied_inertia.copy(),
    }


def identification_table(ident: list[dict[str, Any]]) -> list[str]:
    """The identification runs as a markdown table."""
    lines = [
        "",
        "identification in 5 s (default config: identification on, the estimate applied):",
        "",
        "| motion | mass (kg) | CoM x (m) | status at 5 s | first applied (s) | estimate (kg) | "
        "error (%) | std (kg) | CoM error (cm) | CoM std (cm) | applied (kg) | "
        "inertia x / y / z (kg m²): true | estimate | std | applied |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def three(v: Array) -> str:
        return " / ".join(f"{x:.1f}" for x in v)

    for r in ident:
        lines.append(
            f"| {r['source']} | {r['mass']:.0f} | {r['com_x']:.1f} | {r['status']} | "
            f"{r['first_accepted_s']:.2f} | {r['estimate']:.1f} | {r['error_pct']:+.2f} | "
            f"{r['std']:.2f} | {r['com_err_cm']:.2f} | {r['com_std_cm']:.2f} | "
            f"{r['applied_mass']:.1f} | {three(r['inertia_true'])} | {three(r['inertia'])} | "
            f"{three(r['inertia_std'])} | {three(r['applied_inertia'])} |"
        )
    return lines


IDENTIFICATION_RUNS = [
    (m, c, source)
    for source in ("tour", "identify")
    for m in (175.0, 250.0, 350.0)
    for c in (0.0, 0.1)
]


def _fmt_row(r: dict[str, Any]) -> str:
    ok = (
        max(abs(r["x_gain_min_db"]), abs(r["x_gain_max_db"]), abs(r["yaw_gain_min_db"]),
            abs(r["yaw_gain_max_db"])) <= 1.0
        and max(r["x_lag_max_deg"], r["yaw_lag_max_deg"]) <= 15.0
        and r["sine_rms_mm"] <= 3.0
        and abs(r["peak_force_n"] - r["id_peak_n"]) <= 0.1 * r["id_peak_n"]
    )  # fmt: skip
    return (
        f"| {r['plant']} | {r['variant']} | {r['x_gain_min_db']:+.2f} .. "
        f"{r['x_gain_max_db']:+.2f} ({r['x_gain_worst_hz']:g}) | "
        f"{r['x_lag_1hz_deg']:.1f} / {r['x_lag_3hz_deg']:.1f} | "
        f"{r['yaw_gain_min_db']:+.2f} .. {r['yaw_gain_max_db']:+.2f} ({r['yaw_gain_worst_hz']:g}) | "
        f"{r['yaw_lag_1hz_deg']:.1f} / {r['yaw_lag_3hz_deg']:.1f} | {r['sine_rms_mm']:.2f} | "
        f"{r['peak_force_n']:.0f} / {r['id_peak_n']:.0f} | {'met' if ok else 'missed'} |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--plants",
        default="all",
        help="all | singles | combos | comma-separated names, each a change or changes joined "
        "by ' + '",
    )
    parser.add_argument("--no-combos", action="store_true", help="skip the 8 worst combinations")
    parser.add_argument(
        "--no-identification", action="store_true", help="skip the identification runs"
    )
    parser.add_argument(
        "--identification-only",
        action="store_true",
        help="only the identification runs (tour and identify maneuver, 175 / 250 / 350 kg)",
    )
    parser.add_argument("--quick", action="store_true", help="sweep at 0.3, 1 and 3 Hz only")
    parser.add_argument(
        "--screened",
        action="store_true",
        help="the eight worst combinations as last screened (SCREENED), no screening run",
    )
    parser.add_argument(
        "--robust-screen",
        action="store_true",
        help="screen all 128 combinations with the robust controller (x and yaw gain at 2 and "
        "3 Hz) and measure the eight worst by that instead of the baseline's screening",
    )
    parser.add_argument(
        "--hold-load",
        action="store_true",
        help="the robust controller keeps the tour's load (no identification while measured)",
    )
    parser.add_argument(
        "--sensor-delay",
        type=int,
        default=0,
        metavar="CYCLES",
        help="the measured lengths and pressures reach the controller this many cycles late",
    )
    parser.add_argument(
        "--robust",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a control field of the robust set (SI; repeatable), e.g. "
        "observer_filter_hz=5",
    )
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--out", default="out/robustness")
    args = parser.parse_args()
    global SENSOR_DELAY
    SENSOR_DELAY = args.sensor_delay  # the pool's workers fork after this
    for item in args.robust:
        name, _, text = item.partition("=")
        if name not in {f.name for f in dataclasses.fields(ControlConfig)}:
            parser.error(f"--robust {item}: no control field {name!r}")
        if text.lower() in ("true", "false"):
            ROBUST[name] = text.lower() == "true"
            continue
        try:
            ROBUST[name] = float(text)
        except ValueError:
            parser.error(f"--robust {item}: {text!r} is neither a number nor true/false")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    if args.identification_only:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            rows = list(pool.map(identification_run, IDENTIFICATION_RUNS))
        report = "\n".join(
            ["# Robustness: identification", *identification_table(rows), "",
             f"(wall time {time.perf_counter() - started:.0f} s, {args.workers} workers)"]
        )  # fmt: skip
        (out / "identification.md").write_text(report + "\n")
        print(report)
        return 0
    freqs = QUICK_SWEEP_HZ if args.quick else SWEEP_HZ
    plants: list[tuple[str, list[str]]] = [] if args.plants == "combos" else [("nominal", [])]
    if args.plants in ("all", "singles"):
        plants += [(name, [name]) for name in CHANGES]
    else:
        for item in (n.strip() for n in args.plants.split(",") if n.strip()):
            if item in ("nominal", "combos"):
                continue
            parts = [part.strip() for part in item.split(" + ")]  # a combination
            unknown = [part for part in parts if part not in CHANGES]
            if unknown:
                parser.error(
                    f"--plants: unknown change {unknown[0]!r}; known: {', '.join(CHANGES)}"
                )
            plants.append((" + ".join(parts), parts))
    if args.plants == "combos":
        plants = []
    lines: list[str] = [
        f"baseline: the embedded default with control {BASELINE}",
        f"robust: the embedded default with config/robust.yaml, control {ROBUST}",
        f"sensor delay: {SENSOR_DELAY} cycles (lengths and pressures)",
        "",
    ]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        if args.plants in ("all", "combos") and not args.no_combos and args.robust_screen:
            combos = combinations()
            screened = list(pool.map(robust_screen, combos))
            within = sum(1 for gain, _ in screened if abs(gain) <= 1.0)
            ranked = sorted(range(len(combos)), key=lambda i: -abs(screened[i][0]))
            lines.append(
                f"robust screening (x and yaw gain at {', '.join(f'{f:g}' for f in ROBUST_SCREEN_HZ)}"
                f" Hz after learning the plant): {within} of {len(combos)} within ±1 dB; worst:"
            )
            for i in ranked[:8]:
                lines.append(
                    f"  {screened[i][0]:+.2f} dB  {' + '.join(combos[i])}  ({screened[i][1]})"
                )
                plants.append((" + ".join(combos[i]), combos[i]))
            print("\n".join(lines), flush=True)
        elif args.plants in ("all", "combos") and not args.no_combos and args.screened:
            lines.append("the eight worst combinations as last screened (no screening run)")
            plants += [(" + ".join(c), c) for c in SCREENED]
        elif args.plants in ("all", "combos") and not args.no_combos:
            combos = combinations()
            scores = list(pool.map(screen, combos, chunksize=4))
            worst = sorted(zip(scores, range(len(combos)), strict=True), reverse=True)[:8]
            lines.append("screening (baseline sine RMS, mm, 1-2 s), the eight worst of 128:")
            for score, i in worst:
                lines.append(f"  {score:.2f}  {' + '.join(combos[i])}")
                plants.append((" + ".join(combos[i]), combos[i]))
        learned = list(pool.map(learn, [c for _, c in plants]))
        jobs = []
        for (label, changes), lrn in zip(plants, learned, strict=True):
            for variant in ("baseline", "robust"):
                learned_load = lrn if variant == "robust" else None
                jobs.append((label, variant, changes, learned_load, freqs, args.hold_load))
        results = []
        partial = out / "partial.md"
        partial.write_text("")
        for r in pool.map(measure, jobs):  # in order: each plant's two rows together
            results.append(r)
            row = f"{_fmt_row(r)}  <!-- {time.perf_counter() - started:.0f} s -->"
            print(row, flush=True)
            with partial.open("a") as f:
                f.write(row + "\n")
        ident = (
            []
            if args.no_identification
            else list(pool.map(identification_run, IDENTIFICATION_RUNS))
        )
    elapsed = time.perf_counter() - started
    table = [
        f"sweeps at {', '.join(f'{f:g}' for f in freqs)} Hz; goal: {GOALS}"
        + ("; the robust controller holds the tour's load" if args.hold_load else ""),
        "",
        "| plant | controller | x gain (dB) (worst at Hz) | x lag 1 / 3 Hz (°) | "
        "yaw gain (dB) (worst at Hz) | "
        "yaw lag 1 / 3 Hz (°) | sine RMS (mm) | peak / ID peak (N) | goals |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    table += [_fmt_row(r) for r in results]
    learned_lines = ["", "what the robust controller learned from 5 s of the windowed tour:"]
    learned_lines += [f"  {r['plant']}: {r['identified']}" for r in results if "identified" in r]
    ident_lines = identification_table(ident) if ident else []
    report = "\n".join(
        ["# Robustness", "", *lines, "", *table, *learned_lines, *ident_lines, "",
         f"(wall time {elapsed:.0f} s, {args.workers} workers)"]
    )  # fmt: skip
    (out / "results.md").write_text(report + "\n")
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
