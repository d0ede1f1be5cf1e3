"""The compiled cycle kernels against the numpy references they replace on the hot path."""

from __future__ import annotations

import importlib.util
import math
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motiond import _tracking, estimator
from motiond.config import load_config
from motiond.control import ValveLaw
from motiond.controller import load_leg_kernels, safety_limits
from motiond.kinematics import _feasible, _setpoint
from motiond.kinematics.dynamics import inverse_dynamics, mass_matrix
from motiond.kinematics.rotation import euler_rate_matrix, euler_rate_matrix_dot
from motiond.kinematics.stewart import condition_number, jacobian_from_legs, leg_state
from motiond.kinematics.workspace import is_feasible, is_feasible_numpy
from motiond.trajectory import StreamTracker
from safety import _legs
from safety.rules import InputMonitor

CONFIG = load_config(None)
GEOMETRY = CONFIG.geometry.geometry()
BODY = CONFIG.rigid_body()
LIMITS = CONFIG.workspace_limits()
VALVE = CONFIG.valve_cylinder()
B_VISC = CONFIG.actuators.viscous_damping

vec6 = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6).map(np.array)


@settings(deadline=None, max_examples=80)
@given(offset=vec6, rates=vec6, acc=vec6, dynamic=st.booleans())
def test_setpoint_kernel_matches_the_numpy_dynamics(offset, rates, acc, dynamic) -> None:  # type: ignore[no-untyped-def]
    pose = GEOMETRY.neutral + offset * np.array([0.3, 0.3, 0.3, 0.4, 0.4, 0.4])
    rates = rates * np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5])
    acc = acc * 9.8
    body = np.array([BODY.mass, *BODY.inertia, BODY.moving_mass, BODY.gravity, B_VISC])
    out = [np.zeros(6) for _ in range(4)]
    ok = _setpoint.load_kernel()(
        GEOMETRY.base_joints,
        GEOMETRY.platform_joints,
        pose,
        rates,
        acc,
        body,
        dynamic,
        *out,
        np.zeros(200),
    )
    assert ok
    B = euler_rate_matrix(*pose[3:])
    Bdot = euler_rate_matrix_dot(pose[3], pose[4], pose[5], rates[4], rates[5])
    twist = np.r_[rates[:3], B @ rates[3:]] if dynamic else np.zeros(6)
    accel = np.r_[acc[:3], B @ acc[3:] + Bdot @ rates[3:]] if dynamic else np.zeros(6)
    legs = leg_state(GEOMETRY, pose)
    J = jacobian_from_legs(legs)
    forces = inverse_dynamics(
        BODY, GEOMETRY, pose, twist, accel, viscous_damping=B_VISC if dynamic else 0.0
    )
    Jinv = np.linalg.inv(J)
    mass = BODY.moving_mass + np.einsum("ji,jk,ki->i", Jinv, mass_matrix(BODY, legs.rotation), Jinv)
    assert out[0] == pytest.approx(legs.lengths, abs=1e-12)
    assert out[1] == pytest.approx(J @ twist, abs=1e-9)
    assert out[2] == pytest.approx(forces, rel=1e-9, abs=1e-6)
    assert out[3] == pytest.approx(mass, rel=1e-9)


@settings(deadline=None, max_examples=300)
@given(offset=vec6)
def test_feasibility_kernel_agrees_with_numpy(offset: np.ndarray) -> None:
    pose = GEOMETRY.neutral + offset * np.array([1.0, 1.0, 1.0, 0.9, 0.9, 0.9])
    assert is_feasible(GEOMETRY, LIMITS, pose) == is_feasible_numpy(GEOMETRY, LIMITS, pose)


@settings(deadline=None, max_examples=100)
@given(offset=vec6)
def test_jacobi_condition_number_matches_the_svd(offset: np.ndarray) -> None:
    pose = GEOMETRY.neutral + offset * np.array([0.5, 0.5, 0.5, 1.2, 1.2, 1.2])
    J = jacobian_from_legs(leg_state(GEOMETRY, pose))
    expected = condition_number(J)
    got = _feasible._condition_jtj(J.T @ J)
    if expected < 1e6:
        assert got == pytest.approx(expected, rel=1e-6)


@settings(deadline=None, max_examples=100)
@given(offset=vec6)
def test_condition_kernel_is_the_svd_condition_of_the_jacobian(offset: np.ndarray) -> None:
    """The loop's compiled cond(J) at a pose against numpy's SVD of eq. 2.15's J there."""
    pose = GEOMETRY.neutral + offset * np.array([0.5, 0.5, 0.5, 1.2, 1.2, 1.2])
    expected = condition_number(jacobian_from_legs(leg_state(GEOMETRY, pose)))
    kernel = _feasible.load_condition_kernel()
    got = kernel(GEOMETRY.base_joints, GEOMETRY.platform_joints, pose, np.zeros(81))
    if expected < 1e6:
        assert got == pytest.approx(expected, rel=1e-6)


def _law(**flags: bool) -> ValveLaw:
    c = CONFIG.control
    return ValveLaw(
        VALVE,
        law="full",
        gain_margin=c.gain_margin,
        position_gain_max=c.position_gain_max,
        target_damping=c.target_damping,
        **flags,
    )


def test_valve_law_at_rest_holds_the_load() -> None:
    """At the setpoint with the static load, the flow command is zero: the spool sits at the
    null of eq. 4.90 for that pressure (a little off centre, from the underlap)."""
    law = _law()
    lengths = np.full(6, 2.6)
    Ps = CONFIG.power_unit.supply_pressure
    force = np.full(6, -500.0)
    Pc = (force + Ps * VALVE.annulus_area) / VALVE.piston_area
    law.schedule(np.full(6, 100.0))
    spool = law.command(lengths, lengths, np.zeros(6), force, Pc - Ps, Ps, 0.001)
    flow = VALVE.flow(spool * VALVE.spool_stroke, Pc, Ps)
    assert np.abs(flow).max() < 1e-12
    assert np.abs(spool).max() < 1e-3


def test_valve_law_velocity_feedforward_gives_that_speed() -> None:
    """With only velocity feed-forward and load compensation, Q = A l̇_d through eq. 4.90."""
    law = _law(flow_feedforward=False, pressure_feedback=False)
    lengths = np.full(6, 2.6)
    Ps = CONFIG.power_unit.supply_pressure
    Pc = np.full(6, 7.2e6)
    v = np.array([0.3, -0.3, 0.1, -0.1, 0.5, -0.5])
    spool = law.command(lengths, lengths, v, np.full(6, -500.0), Pc - Ps, Ps, 0.001)
    flow = VALVE.flow(spool * VALVE.spool_stroke, Pc, Ps)
    assert flow == pytest.approx(VALVE.piston_area * v, rel=1e-9)


@pytest.mark.parametrize("compensated", [True, False])
def test_scheduled_gain_is_a_margin_of_the_routh_hurwitz_bound(compensated: bool) -> None:
    """Eq. 4.109 with the valve's K_c (eq. 4.102) uncompensated; with the orifice inverse at
    the measured load pressure the valve's K_c is cancelled and the bound has K_c = 0."""
    law = _law(pressure_feedback=False, load_pressure_compensation=compensated)
    lengths = np.linspace(1.9, 3.0, 6)
    mass = np.linspace(20.0, 500.0, 6)
    law.schedule(mass)
    Ps = CONFIG.power_unit.supply_pressure
    force = np.full(6, -500.0)
    Pc = (force + Ps * VALVE.annulus_area) / VALVE.piston_area  # = P_d: same linearisation
    law.command(lengths, lengths, np.zeros(6), force, Pc - Ps, Ps, 0.001)
    x = np.zeros(6)  # linearised at the previous cycle's spool: centred on the first call
    Kc = VALVE.flow_pressure_coefficient(x, Pc, Ps) if not compensated else np.zeros(6)
    Kq = VALVE.flow_gain(x, Pc, Ps)
    kp_bound = VALVE.routh_hurwitz_gain(lengths, mass, Kc, Kq)  # eq. 4.109, m/m
    kv_bound = kp_bound * Kq / VALVE.piston_area
    expected = np.minimum(CONFIG.control.gain_margin * kv_bound, CONFIG.control.position_gain_max)
    assert law.position_gain == pytest.approx(expected, rel=1e-9)
    # the hydraulic frequency falls with volume and mass, so does the gain where uncapped
    uncapped = expected < CONFIG.control.position_gain_max
    assert np.all(np.diff(law.position_gain[uncapped]) < 0)


def test_pressure_feedback_reaches_the_target_damping() -> None:
    law = _law()
    lengths = np.full(6, 2.6)
    mass = np.full(6, 200.0)
    law.schedule(mass)
    Ps = CONFIG.power_unit.supply_pressure
    Pc = np.full(6, 7.2e6)
    law.command(lengths, lengths, np.zeros(6), np.full(6, -500.0), Pc - Ps, Ps, 0.001)
    # the orifice inverse at the measured P_c cancels the valve's K_c: G supplies it all
    xi = VALVE.hydraulic_damping(lengths, mass, law.damping_gain)
    assert xi == pytest.approx(np.full(6, CONFIG.control.target_damping), rel=1e-9)


def test_thesis_law_is_proportional() -> None:
    law = ValveLaw(VALVE, law="thesis", proportional_gain=0.025)
    lengths = np.full(6, 2.6)
    error = np.array([0.001, -0.002, 0.0, 0.01, -0.5, 0.05])
    spool = law.command(
        lengths, lengths + error, np.ones(6), np.zeros(6), np.zeros(6), 1.3e7, 0.001
    )
    expected = np.clip(0.025 * error / VALVE.spool_stroke, -1, 1)
    assert spool == pytest.approx(expected)
    assert math.isclose(spool[4], -1.0)


@settings(deadline=None, max_examples=80)
@given(
    st.floats(-2e-3, 2e-3),  # m^3/s
    st.floats(1e6, 13e6),  # Pa
    st.floats(12e6, 16e6),  # Pa
)
def test_flow_for_spool_inverts_spool_for_flow(flow: float, Pc: float, Ps: float) -> None:
    """The observer's forward orifice law (eq. 4.90) undoes the law's inverse of it."""
    from motiond.control import _flow_for_spool, _spool_for_flow

    coef, U = VALVE.orifice_coefficient, VALVE.underlap
    x = _spool_for_flow(flow, Pc, Ps, 0.0, coef, U)
    assert _flow_for_spool(x, Pc, Ps, 0.0, coef, U) == pytest.approx(flow, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("observer", [False, True])
def test_flow_observer_delivers_the_commanded_speed_through_a_weak_valve(observer: bool) -> None:
    """A valve passing 90 % of the modelled flow, the leg's length integrating what it passes
    (pressure held): with the flow observer the leg moves at the commanded 0.2 m/s after 1 s,
    without it at 90 % of that."""
    law = ValveLaw(VALVE, flow_feedforward=False, pressure_feedback=False, flow_observer=observer)
    law.schedule(np.full(6, 475.0))
    Ps = CONFIG.power_unit.supply_pressure
    Pc = np.full(6, 7.2e6)
    dt = 0.001
    lengths = np.full(6, 2.4)
    v = np.full(6, 0.2)
    for _ in range(1000):
        spool = law.command(lengths, lengths, v, np.full(6, -500.0), Pc - Ps, Ps, dt)
        speed = 0.9 * VALVE.flow(spool * VALVE.spool_stroke, Pc, Ps) / VALVE.piston_area
        lengths = lengths + speed * dt
    assert speed == pytest.approx(v if observer else 0.9 * v, rel=5e-3)


def _fresh_module(module: ModuleType) -> ModuleType:
    """A never-jitted copy of ``module`` (its kernels' helpers are replaced in place when
    compiled: loading the file again under a private name gives the plain functions)."""
    spec = importlib.util.spec_from_file_location(f"_plain_{module.__name__}", module.__file__)
    assert spec is not None and spec.loader is not None
    copy = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(copy)
    return copy


maybe_nan = st.one_of(st.floats(-3.0, 3.0), st.just(math.nan), st.just(math.inf))
leg_sample = st.tuples(
    st.lists(st.one_of(st.floats(1.7, 3.3), st.just(math.nan)), min_size=6, max_size=6),
    st.lists(st.booleans(), min_size=6, max_size=6),
    st.lists(maybe_nan, min_size=6, max_size=6),  # spool feedback
    st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),  # spool command
    st.lists(st.floats(1.7, 3.3), min_size=6, max_size=6),  # length setpoints
    st.floats(0.0, 0.03),  # time step of the sample clock
    st.booleans(),  # valves on
    st.lists(st.one_of(st.floats(-3e7, 3e7), st.just(math.nan)), min_size=6, max_size=6),  # Pa
)


@settings(deadline=None, max_examples=150)
@given(st.lists(leg_sample, min_size=1, max_size=30))
def test_compiled_leg_rules_give_the_plain_rules_trips(samples: list[tuple[Any, ...]]) -> None:
    """Two InputMonitors, one on the plain kernels and one on the compiled ones, fed the same
    random samples (NaN, out-of-range, jumps, stale legs, late samples, implausible pressures)
    return the same trips with the same reasons and values, and keep the same counters."""
    limits = safety_limits(CONFIG)
    plain = InputMonitor(limits, 0.001, _legs.PLAIN)
    compiled = InputMonitor(limits, 0.001, load_leg_kernels())
    now = 0.0
    for lengths, fresh, feedback, command, setpoints, step, active, pressures in samples:
        now += step
        got = []
        for mon in (plain, compiled):
            trips = mon.check_transducers(np.array(lengths), np.array(fresh), step, [])
            trips += mon.check_spools(np.array(command), np.array(feedback), now, True)
            trips += mon.check_tracking(np.array(setpoints), np.array(lengths), now, active)
            trips += mon.check_analog(np.array(pressures), 40.0)
            got.append(repr(trips))
        assert got[0] == got[1]
        for name in ("_stale", "_last_lengths", "_spool_bad_since", "_tracking_bad_since"):
            np.testing.assert_array_equal(getattr(plain, name), getattr(compiled, name))
        assert plain._have_last == compiled._have_last


@settings(deadline=None, max_examples=200)
@given(
    pose=vec6,
    last=vec6,
    rate=vec6,
    dt=st.one_of(st.floats(1e-4, 0.02), st.just(0.0)),
)
def test_estimator_kernel_is_the_filtered_difference_and_eq_2_8(
    pose: np.ndarray, last: np.ndarray, rate: np.ndarray, dt: float
) -> None:
    """The compiled estimator step against its numpy formula: the low-pass of the pose
    difference, then omega = B(pitch, yaw) · angle rates."""
    alpha = 1.0 - math.exp(-2.0 * math.pi * 50.0 * dt) if dt > 0.0 else 0.0
    expected_rate = rate + alpha * ((pose - last) / dt - rate) if alpha > 0.0 else rate.copy()
    expected_twist = np.r_[expected_rate[:3], euler_rate_matrix(*pose[3:]) @ expected_rate[3:]]
    pose_rate, previous, twist = rate.copy(), last.copy(), np.zeros(6)
    estimator.load_kernel()(pose, previous, alpha, dt, pose_rate, twist)
    np.testing.assert_allclose(pose_rate, expected_rate, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(twist, expected_twist, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(previous, pose)


def _hold_reference(hold: np.ndarray, tau: float, horizon: float) -> np.ndarray:
    """The hold in numpy: p + v h + a h^2/2 + j h^3/6, then a line after ``horizon``."""
    h = max(min(tau, horizon), -horizon)
    p, v, a, j = hold
    ref = np.array(
        [p + v * h + a * h**2 / 2 + j * h**3 / 6, v + a * h + j * h**2 / 2, a + j * h, j]
    )
    if tau > horizon:
        ref[0] += ref[1] * (tau - horizon)
        ref[2:] = 0.0
    return ref


state6 = st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6)


@settings(deadline=None, max_examples=200)
@given(rows=st.lists(state6, min_size=4, max_size=4), tau=st.floats(-0.01, 0.2))
def test_hold_kernel_is_the_third_order_hold(rows: list[list[float]], tau: float) -> None:
    hold = np.array(rows) * np.array([[0.3], [1.0], [9.8], [500.0]])
    ref = np.zeros((4, 6))
    _tracking.load_hold_kernel()(hold, tau, 0.06, ref)
    np.testing.assert_allclose(ref, _hold_reference(hold, tau, 0.06), rtol=1e-9, atol=1e-9)


@settings(deadline=None, max_examples=300)
@given(
    ref=st.lists(state6, min_size=4, max_size=4),
    state=st.lists(state6, min_size=3, max_size=3),
    tracking=st.booleans(),
    near=st.booleans(),
    scale=st.sampled_from([1.0, 0.1]),
)
def test_track_kernel_compiled_is_the_plain_law(
    ref: list[list[float]], state: list[list[float]], tracking: bool, near: bool, scale: float
) -> None:
    """The compiled tracking step and its never-jitted source, on random references and
    states near and beyond the limits (full and park-like limits): same verdict, same
    next state, same jerk."""
    tr = CONFIG.envelope
    limits = np.array(
        [
            [tr.jerk] * 3 + [tr.angular_jerk] * 3,
            [scale * tr.acceleration] * 3 + [scale * tr.angular_acceleration] * 3,
            [scale * tr.velocity] * 3 + [scale * tr.angular_velocity] * 3,
            [tr.translation] * 3 + [tr.rotation] * 3,
        ]
    )
    spread = np.array([[0.3], [1.0], [9.8], [500.0]]) * (0.3 if near else 1.0)
    reference = np.array(ref) * spread
    lam = 150.0
    gains = np.array([lam**3, 3.0 * lam**2, 3.0 * lam])
    slowers = np.array(StreamTracker.SLOWER)
    results = []
    for kernel in (_tracking.load_track_kernel(), _fresh_module(_tracking).track_kernel):
        pose, velocity, acceleration = (
            np.array(x) * k for x, k in zip(state, (0.3, 0.5, 5.0), strict=True)
        )
        if near:  # a state close to the reference, where the law often takes the step
            pose, velocity, acceleration = (
                reference[0] + 1e-5 * pose,
                reference[1] + 1e-4 * velocity,
                reference[2] + 1e-3 * acceleration,
            )
        u, work = np.zeros(6), np.zeros((3, 6))
        used = kernel(
            reference, pose, velocity, acceleration, gains, slowers, tracking, 2.0, limits,
            0.001, 0.1, u, work,
        )  # fmt: skip
        results.append((used, pose, velocity, acceleration, u))
    (used_c, *arrays_c), (used_p, *arrays_p) = results
    assert used_c == used_p
    for got, expected in zip(arrays_c, arrays_p, strict=True):
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


@settings(deadline=None, max_examples=300)
@given(
    speed=st.floats(0.0, 1.0),
    acceleration=st.floats(-1.0, 1.0),
    sign=st.sampled_from([1.0, -1.0]),
    rotation=st.booleans(),
)
def test_speed_held_keeps_the_speed_within_the_limit_and_the_jerk(
    speed: float, acceleration: float, sign: float, rotation: bool
) -> None:
    """From a state whose speed once its acceleration has ramped to 0 (``|v| + a²/2J`` along
    the motion) is within the limit: the held next acceleration is within the jerk limit
    of the current one, and the next state's speed in the same measure within the limit;
    NaN never."""
    tr = CONFIG.envelope
    limit, alim, jerk = (
        (tr.angular_velocity, tr.angular_acceleration, tr.angular_jerk)
        if rotation
        else (tr.velocity, tr.acceleration, tr.jerk)
    )
    dt = 0.001
    a = acceleration * alim
    v = speed * limit
    if a > 0.0:  # keep the state inside: |v| + a^2/2J <= limit
        v = min(v, limit - 0.5 * a * a / jerk)
    v, a = sign * v, sign * a
    held = _tracking._speed_held(v, a, sign, limit, jerk, dt)
    assert math.isfinite(held)
    assert abs(held - a) <= jerk * dt * (1.0 + 1e-9)
    nxt = v + 0.5 * (a + held) * dt
    along = sign * held
    assert sign * nxt + (0.5 * along * along / jerk if along > 0.0 else 0.0) <= limit * (1.0 + 1e-9)


def _signatures_added_by_a_lockstep_run() -> list[str]:
    """In this process: a controller on the embedded default (its warm-up), then engage, a
    streamed sine, a NaN length and its trip in lockstep; the kernel signatures the run added,
    by kernel name."""
    from motiond.lockstep import Lockstep

    ls = Lockstep(load_config(None), seed=0)
    ctl = ls.controller
    assert ctl.identifier is not None
    kernels = [
        *ctl.monitor.kernels,
        ctl.estimator._kernel,
        ctl.tracker._hold_kernel,
        ctl.tracker._track_kernel,
        ctl._condition_kernel,
        ctl._setpoint_kernel,
        ctl.fk._kernel,
        ctl.law._kernel,
        ctl.identifier._step_kernel,
        ctl.identifier._solve_kernel,
    ]
    assert all(hasattr(k, "signatures") for k in kernels), "a kernel is not compiled"
    before = [list(k.signatures) for k in kernels]
    assert ls.engage()
    w = 2.0 * math.pi
    for k in range(600):
        t = ls.t
        if k % 10 == 0:
            ctl.command(0.02 * math.sin(w * t) * np.ones(6), None, t)
        inputs = ls.driver.read()
        if k == 500:
            inputs.actuator_lengths[2] = math.nan
        ls.driver.write(ctl.cycle(inputs, t))
        ctl.written(t)
        ls.t += ls.period
    assert ctl.mode.value == "fault"
    return [
        f"{k.py_func.__name__}: {sig}"
        for k, old in zip(kernels, before, strict=True)
        for sig in k.signatures
        if sig not in old
    ]


def test_the_loop_compiles_nothing_after_the_warm_up() -> None:
    """In a fresh interpreter (what earlier tests compiled in this one would hide a new
    signature): a lockstep run on the embedded default (engage, a streamed sine, a NaN length
    and its trip) adds no signature to any of the controller's compiled kernels after its
    warm-up (a new signature is a compile inside the loop)."""
    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        added = pool.submit(_signatures_added_by_a_lockstep_run).result(timeout=300)
    assert added == []
