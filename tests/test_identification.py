"""Online load identification (motiond/identification.py) in lockstep with the plant."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from motiond import _identification as _kernels
from motiond import identification
from motiond.config import Config, load_config
from motiond.demos import DEMOS, sine
from motiond.identification import (
    FRICTION_SPEED_MIN,
    FRICTION_STROKE_MIN,
    INERTIA_STD_LIMIT,
    MANEUVER_DURATION,
    RESIDUAL_LIMIT,
    LoadIdentifier,
    maneuver,
)
from motiond.kinematics import jacobian
from motiond.kinematics.dynamics import inverse_dynamics
from motiond.kinematics.rotation import euler_rate_matrix, euler_rate_matrix_dot
from motiond.lockstep import Lockstep
from safety.modes import Mode

Array = NDArray[np.float64]
TOUR = DEMOS["tour"][0]


def plant_config(mass: float, com_x: float = 0.0, friction: float = 0.0) -> Config:
    """The default config with the plant's moving mass, centre of mass and friction changed."""
    base = load_config(None)
    platform = dataclasses.replace(base.platform, mass=mass, com_offset=np.array([com_x, 0, 0]))
    plant = dataclasses.replace(
        base.plant, coulomb_friction=np.full(6, friction) if friction else None
    )
    return dataclasses.replace(base, platform=platform, plant=plant)


def control(**fields: Any) -> Config:
    """The default config with identification on and the given control fields."""
    base = load_config(None)
    fields.setdefault("identification", True)
    return dataclasses.replace(base, control=dataclasses.replace(base.control, **fields))


def tour(ls: Lockstep, duration: float) -> None:
    """Stream the tour demo's commands every 10 ms for ``duration`` s of plant time."""
    start, k = ls.t, 0
    while ls.t < start + duration - 1e-12:
        ls.step(TOUR(ls.t - start) if k % 10 == 0 else None, record=False)
        k += 1


@pytest.mark.parametrize(("mass", "com_x", "friction"), [(175.0, 0.0, 0.0), (350.0, 0.1, 300.0)])
def test_converges_within_5_percent_from_tour_motion(
    mass: float, com_x: float, friction: float
) -> None:
    """5 s of the tour demo on a plant of 175 kg, or 350 kg with its centre of mass 0.1 m
    forward and 300 N of friction, against a controller configured for 250 kg: accepted,
    mass within 5 %, centre of mass within 2 cm, friction within 30 N."""
    ls = Lockstep(control(), plant_config=plant_config(mass, com_x, friction))
    assert ls.engage(10.0)
    tour(ls, 5.0)
    st = ls.controller.state
    assert st.identification == "accepted", st.identification_reason
    assert st.identified_mass == pytest.approx(mass, rel=0.05)
    assert abs(st.identified_com[0] - com_x) < 0.02
    assert abs(st.identified_com[1]) < 0.02
    assert st.identified_friction == pytest.approx(friction, abs=30.0)
    assert 0.0 < st.identified_mass_std < 0.02 * mass


def small_yaw(ls: Lockstep, duration: float) -> None:
    """Stream a 0.25° yaw sine at 3 Hz (the robustness benchmark's smallest sweep; through
    the trajectory generator ~0.2 mm of leg motion) every 10 ms for ``duration`` s."""
    source = sine(5, math.radians(0.25), 3.0)
    start, k = ls.t, 0
    while ls.t < start + duration - 1e-12:
        ls.step(source(ls.t - start) if k % 10 == 0 else None, record=False)
        k += 1


def test_friction_from_sub_millimetre_motion_is_not_accepted() -> None:
    """4 s of a 0.25° yaw sine at 3 Hz on a 350 kg plant with 300 N of friction per leg,
    nothing identified before: no friction is accepted (status none, nothing applied), the
    estimate is rejected for the friction's excitation, and the reason names the legs'
    speed and stroke, which are below the limits."""
    ls = Lockstep(control(friction_feedforward=True), plant_config=plant_config(350.0, 0.0, 300.0))
    assert ls.engage(10.0)
    small_yaw(ls, 4.0)
    st = ls.controller.state
    est = ls.controller.identifier.estimate  # type: ignore[union-attr]
    assert st.identification_friction_status == est.friction_status == "none"
    assert est.accepted_friction == 0.0 and st.applied_friction == 0.0
    assert st.identification == "rejected"
    assert st.identification_reason.startswith("excitation too low: friction")
    assert np.all(st.identification_leg_speed < FRICTION_SPEED_MIN)
    assert np.all(st.identification_leg_stroke < FRICTION_STROKE_MIN)
    assert np.all(st.identification_leg_stroke > 0.0001)  # it did move
    assert "legs 1, 2, 3, 4, 5, 6 below 20 mm/s or 2 mm RMS" in est.friction_text


def test_friction_from_the_tour_is_accepted_and_kept_through_small_motion() -> None:
    """5 s of the tour demo on a 350 kg plant with 300 N of friction per leg: the friction is
    estimated within 15 N of 300; then 4 s of the 0.25° 3 Hz yaw sine: the friction stays
    within 3 N of the tour's (the small motion adds nothing to it) and the mass stays
    accepted within 5 %. A second controller that starts with the tour's estimate but none
    of its data (as after a restart of the estimator) holds the tour's friction exactly
    through the same small motion, saying why, and accepts the mass."""
    plant = plant_config(350.0, 0.0, 300.0)
    ls = Lockstep(control(friction_feedforward=True), plant_config=plant)
    assert ls.engage(10.0)
    tour(ls, 5.0)
    ident = ls.controller.identifier
    assert ident is not None
    assert ident.estimate.status == "accepted" and ident.estimate.friction_status == "estimated"
    assert ident.estimate.accepted_friction == pytest.approx(300.0, abs=15.0)
    toured = dataclasses.replace(ident.estimate)
    small_yaw(ls, 4.0)
    est = ident.estimate
    assert est.status == "accepted", est.reason
    assert est.accepted_friction == pytest.approx(toured.accepted_friction, abs=3.0)
    assert est.accepted_mass == pytest.approx(350.0, rel=0.05)

    fresh = Lockstep(control(friction_feedforward=True), plant_config=plant)
    assert fresh.engage(10.0)
    assert fresh.controller.identifier is not None
    fresh.controller.identifier.estimate = toured
    small_yaw(fresh, 4.0)
    est = fresh.controller.identifier.estimate
    assert est.friction_status == fresh.controller.state.identification_friction_status == "held"
    assert est.accepted_friction == toured.accepted_friction
    assert est.friction_text.startswith("held: friction ±")
    assert "below 20 mm/s or 2 mm RMS" in est.friction_text
    assert est.status == "accepted", est.reason
    assert est.accepted_mass == pytest.approx(350.0, rel=0.05)


def test_rejected_at_rest() -> None:
    """Held at neutral (a constant command) for 3 s: rejected for lack of excitation, and the
    controller keeps the configured load."""
    ls = Lockstep(control(identified_load=True), plant_config=plant_config(350.0, 0.1, 300.0))
    assert ls.engage(10.0)
    zero = (np.zeros(6), np.zeros(6))
    for k in range(3000):
        ls.step(zero if k % 10 == 0 else None, record=False)
    st = ls.controller.state
    assert st.identification == "rejected"
    assert st.identification_reason.startswith("excitation too low")
    assert st.applied_mass == 250.0
    assert np.all(st.applied_com == 0.0)


def test_accepted_estimate_is_applied_when_switched_on() -> None:
    """With identified_load the feed-forward's mass moves to the estimate; without it, not."""
    plant = plant_config(350.0)
    on = Lockstep(control(identified_load=True), plant_config=plant)
    off = Lockstep(control(identified_load=False), plant_config=plant)
    for ls in (on, off):
        assert ls.engage(10.0)
        tour(ls, 3.0)
    assert on.controller.state.applied_mass == pytest.approx(350.0, rel=0.03)
    assert on.controller.state.identification == "accepted"
    assert off.controller.state.applied_mass == 250.0


def _synthetic(
    noise: float,
    seed: int = 0,
    *,
    compiled: bool = True,
    plain: bool = False,
    bad_force: int | None = None,
) -> LoadIdentifier:
    """The identifier fed 4 s of exact inverse-dynamics forces (350 kg, c_x 0.1 m) of a
    multi-axis sine, plus gaussian noise of ``noise`` N on every leg force. ``compiled``:
    the kernels (``plain``: run as plain Python) or the numpy reference; ``bad_force``: that
    actuator's force is NaN throughout."""
    config = plant_config(350.0, 0.1)
    body = config.rigid_body()
    geometry = config.geometry.geometry()
    ident = LoadIdentifier(
        geometry, load_config(None).rigid_body(), 5000.0, 1e-3, compiled=compiled
    )
    if plain:
        ident._step_kernel = _kernels.identify_step_kernel
        ident._solve_kernel = _kernels.identify_solve_kernel
    rng = np.random.default_rng(seed)
    amp = np.array([0.1, 0.1, 0.05, 0.05, 0.05, 0.14])
    w = 2 * math.pi * np.array([0.7, 0.5, 0.6, 0.4, 0.45, 0.3])
    for k in range(4000):
        t = k * 1e-3
        pose = geometry.neutral + amp * np.sin(w * t)
        rates = amp * w * np.cos(w * t)
        acc = -amp * w * w * np.sin(w * t)

        B = euler_rate_matrix(*pose[3:])
        Bd = euler_rate_matrix_dot(pose[3], pose[4], pose[5], rates[4], rates[5])
        twist = np.r_[rates[:3], B @ rates[3:]]
        accel = np.r_[acc[:3], B @ acc[3:] + Bd @ rates[3:]]
        forces = inverse_dynamics(body, geometry, pose, twist, accel, viscous_damping=5000.0)
        if noise:
            forces = forces + rng.normal(0.0, noise, 6)
        if bad_force is not None:
            forces[bad_force] = math.nan
        ident.update(pose, forces, 1e-3, True)
    return ident


def test_friction_of_a_1_hz_sine_is_not_biased_by_the_filter() -> None:
    """Exact inverse-dynamics forces (350 kg) plus 300 N of friction per leg, f_c tanh(l̇/v_c)
    of the true leg rates, for 3 s of the thesis's 0.15 m 1 Hz sine in x: friction estimated
    within 10 N of 300 (tanh of the filtered rate gave 263 N: the friction's sign has to pass
    the forces' filter)."""
    config = plant_config(350.0)
    body, geometry = config.rigid_body(), config.geometry.geometry()
    B = config.actuators.viscous_damping
    ident = LoadIdentifier(geometry, load_config(None).rigid_body(), B, 1e-3)
    w = 2 * math.pi
    for k in range(3000):
        t = k * 1e-3
        pose = geometry.neutral.copy()
        pose[0] += 0.15 * math.sin(w * t)
        twist, acc = np.zeros(6), np.zeros(6)
        twist[0] = 0.15 * w * math.cos(w * t)
        acc[0] = -0.15 * w * w * math.sin(w * t)
        forces = inverse_dynamics(body, geometry, pose, twist, acc, viscous_damping=B)
        forces += 300.0 * np.tanh(jacobian(geometry, pose) @ twist / 0.005)
        ident.update(pose, forces, 1e-3, True)
    est = ident.estimate
    assert est.status == "accepted", est.reason
    assert est.friction_status == "estimated"
    assert est.accepted_friction == pytest.approx(300.0, abs=10.0)
    assert est.mass == pytest.approx(350.0, rel=0.01)


def test_synthetic_exact_data_identify_the_load() -> None:
    """Exact inverse-dynamics forces: the estimate is accepted and within 1 % / 5 mm."""
    est = _synthetic(0.0).estimate
    assert est.status == "accepted", est.reason
    assert est.mass == pytest.approx(350.0, rel=0.01)
    assert est.com[0] == pytest.approx(0.1, abs=0.005)


def test_the_inertia_is_applied_only_when_the_data_pin_it_down(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Exact inverse-dynamics forces (350 kg, principal inertia 24.5 / 24.5 / 43.75 kg m²):
    with the assumed equation noise of 30 N the inertia's standard deviations are above
    INERTIA_STD_LIMIT of it and no inertia is accepted (NaN: the scaled configured one
    applies), while the estimate is within two of them of the truth; with an assumed noise
    of 1 N it is accepted as estimated, within 15 % of the truth (these rotations of 3-8°
    reach 0.3 rad/s²: the filter's and the kinematics' mismatch is what is left)."""
    true = plant_config(350.0, 0.1).rigid_body().inertia
    est = _synthetic(0.0).estimate
    assert est.status == "accepted", est.reason
    assert np.all(est.inertia_std > INERTIA_STD_LIMIT * np.abs(est.inertia))
    assert np.all(np.isnan(est.accepted_inertia))
    assert np.all(np.abs(est.inertia - true) <= 2.0 * est.inertia_std)
    monkeypatch.setattr(identification, "NOISE", 1.0)
    est = _synthetic(0.0).estimate
    assert est.status == "accepted", est.reason
    np.testing.assert_allclose(est.inertia, true, rtol=0.15)
    np.testing.assert_array_equal(est.accepted_inertia, est.inertia)


def test_residual_too_large_is_rejected() -> None:
    """Forces with 2 kN of noise per leg: the model does not fit; rejected, saying so."""
    est = _synthetic(2000.0).estimate
    assert est.residual > RESIDUAL_LIMIT
    assert est.status == "rejected"
    assert est.reason.startswith("residual too large")


@pytest.mark.parametrize("plain", [False, True])
def test_kernels_agree_with_the_numpy_reference(plain: bool) -> None:
    """The same 4 s of noisy data through the numpy reference and the kernels (compiled, or
    run as plain Python): the same normal equations, sums and estimate (to rounding)."""
    ref = _synthetic(20.0, compiled=False)
    ker = _synthetic(20.0, plain=plain)
    assert ker.estimate.samples == ref.estimate.samples > 300
    scale = float(np.abs(ref._info).max())
    np.testing.assert_allclose(ker._info, ref._info, rtol=0.0, atol=1e-12 * scale)
    np.testing.assert_allclose(ker._b, ref._b, rtol=1e-10, atol=1e-9 * float(np.abs(ref._b).max()))
    np.testing.assert_allclose(ker._sums, ref._sums, rtol=1e-12)
    np.testing.assert_allclose(ker._filt, ref._filt, rtol=1e-12, atol=1e-12)
    a, b = ref.estimate, ker.estimate
    assert (a.status, a.reason) == (b.status, b.reason) == ("accepted", "")
    assert b.mass == pytest.approx(a.mass, rel=1e-9)
    assert b.mass_std == pytest.approx(a.mass_std, rel=1e-9)
    np.testing.assert_allclose(b.com, a.com, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(b.com_std, a.com_std, rtol=1e-8)
    assert b.friction == pytest.approx(a.friction, rel=1e-6, abs=1e-6)
    np.testing.assert_allclose(b.inertia, a.inertia, rtol=1e-8)
    np.testing.assert_allclose(b.inertia_std, a.inertia_std, rtol=1e-8)
    assert b.residual == pytest.approx(a.residual, rel=1e-6)


def test_solve_kernel_inverts_like_numpy() -> None:
    """A random symmetric positive definite N_THETA x N_THETA system: the solve kernel's covariance,
    estimate and residual sum of squares against numpy's; a singular one returns -1."""
    n = _kernels.N_THETA
    rng = np.random.default_rng(3)
    m = rng.normal(size=(40, n))
    info, b = m.T @ m, rng.normal(size=n)
    sums = np.array([50.0, 40.0])
    prior, mean = rng.uniform(0.1, 1.0, n), rng.normal(size=n)
    theta, cov0, work = np.zeros(n), np.zeros((n, n)), np.zeros(_kernels.WORK_SIZE)
    solve = _kernels.load_solve_kernel()
    rss = solve(info, b, sums, prior, mean, 2.0, theta, cov0, work)
    expected_cov = np.linalg.inv(info / 4.0 + np.diag(prior))
    expected_theta = expected_cov @ (b / 4.0 + prior * mean)
    np.testing.assert_allclose(cov0, expected_cov, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(theta, expected_theta, rtol=1e-10)
    assert rss == pytest.approx(
        50.0 - 2 * expected_theta @ b + expected_theta @ info @ expected_theta, rel=1e-10
    )
    assert solve(np.zeros((n, n)), b, sums, np.zeros(n), mean, 2.0, theta, cov0, work) == -1.0


def test_nan_force_never_gives_an_estimate() -> None:
    """One actuator's force NaN throughout the 4 s of otherwise exact data: no sample is
    taken, no solution exists, the mass stays NaN."""
    est = _synthetic(0.0, bad_force=2).estimate
    assert est.samples == 0
    assert est.status == "collecting"
    assert math.isnan(est.mass)


def test_maneuver_starts_and_ends_at_neutral_at_rest() -> None:
    """The identify maneuver is neutral at rest at 0 and at its end, and moves every axis."""
    for t in (0.0, MANEUVER_DURATION, MANEUVER_DURATION + 1.0):
        pose, rate = maneuver(t)
        assert np.all(pose == 0.0) and np.all(rate == 0.0)
    poses = np.array([maneuver(t)[0] for t in np.arange(0.0, MANEUVER_DURATION, 0.01)])
    assert np.all(np.ptp(poses, axis=0) > 0.0)
    near_end = maneuver(MANEUVER_DURATION - 1e-3)
    assert np.max(np.abs(near_end[0])) < 1e-6 and np.max(np.abs(near_end[1])) < 1e-2


def identify(ls: Lockstep, seconds: float) -> float:
    """Ask for the identify maneuver and step ``seconds``; returns when the status first
    said ``applied`` (s after the request; NaN: never)."""
    reply = ls.request("identify")
    assert reply["ok"], reply
    st, start, first = ls.controller.state, ls.t, math.nan
    while ls.t < start + seconds - 1e-12:
        ls.step(None, record=False)
        if math.isnan(first) and st.identification_status == "applied":
            first = ls.t - start
    return first


@pytest.mark.parametrize(("mass", "com_x"), [(175.0, 0.0), (250.0, 0.1), (350.0, 0.1)])
def test_identify_maneuver_identifies_the_load_within_5_s(mass: float, com_x: float) -> None:
    """``identify`` on the default config (identification on, identified load applied) with
    a plant of 175, 250 or 350 kg: applied within 5 s, mass within 5 %, centre of mass within
    2 cm, the feed-forward's mass on it; the maneuver's end is an event; the platform is back
    at neutral."""
    ls = Lockstep(load_config(None), plant_config=plant_config(mass, com_x))
    assert ls.engage(10.0)
    first = identify(ls, MANEUVER_DURATION + 0.5)
    st = ls.controller.state
    assert first <= 5.0
    assert st.identification_status == "applied"
    assert st.identified_mass == pytest.approx(mass, rel=0.05)
    assert math.hypot(st.identified_com[0] - com_x, st.identified_com[1]) < 0.02
    assert st.applied_mass == pytest.approx(mass, rel=0.05)
    # the inertia: reported with its uncertainty, which the maneuver brings below the prior's
    # ±50 %; applied only once identified (until then the configured shape, scaled)
    true = plant_config(mass, com_x).rigid_body().inertia
    configured_body = load_config(None).rigid_body()
    configured = configured_body.inertia
    assert np.all(st.identified_inertia_std < 0.5 * configured)
    assert np.all(np.abs(st.identified_inertia - true) <= 2.0 * st.identified_inertia_std)
    accepted = ls.controller.identifier.estimate.accepted_inertia
    expected = (
        accepted
        if np.all(np.isfinite(accepted))
        else configured * st.applied_mass / configured_body.mass
    )
    np.testing.assert_allclose(st.applied_inertia, expected, rtol=0.02)
    assert not st.identification_maneuver
    ends = [v for _, k, _, v in ls.recording.events if k == "identification" and "maneuver" in v]
    assert [v["maneuver"] for v in ends] == ["started", "done"]
    assert ends[-1]["status"] == "applied"
    assert ends[-1]["mass"] == pytest.approx(mass, rel=0.05)
    assert len(ends[-1]["inertia"]) == len(ends[-1]["applied_inertia"]) == 3
    assert np.max(np.abs(st.pose[:3])) < 0.005


def test_no_excitation_is_rejected_and_reported() -> None:
    """Engaged and held at neutral for 3 s on the default config: the status says
    ``rejected: excitation too low``, an identification event says so, and the configured
    load stays applied."""
    ls = Lockstep(load_config(None), plant_config=plant_config(350.0, 0.1))
    assert ls.engage(10.0)
    zero = (np.zeros(6), np.zeros(6))
    for k in range(3000):
        ls.step(zero if k % 10 == 0 else None, record=False)
    st = ls.controller.state
    assert st.identification_status.startswith("rejected: excitation too low")
    events = [(r, v) for _, k, r, v in ls.recording.events if k == "identification"]
    assert events and str(events[0][1]["status"]).startswith("rejected: excitation too low")
    assert st.applied_mass == 250.0


def test_nan_pressure_during_the_maneuver_gives_no_estimate() -> None:
    """A NaN differential pressure on actuator 3 from 0.1 s into the maneuver: the loop
    trips, the maneuver is reported interrupted, and no estimate ever appears."""
    ls = Lockstep(load_config(None), plant_config=plant_config(350.0, 0.1))
    assert ls.engage(10.0)
    assert ls.request("identify")["ok"]
    ctl, driver = ls.controller, ls.driver
    start = ls.t
    while ls.t < start + MANEUVER_DURATION + 0.5:
        inputs = driver.read()
        if ls.t - start >= 0.1:
            inputs.pressure_diff[2] = math.nan
        driver.write(ctl.cycle(inputs, ls.t))
        ctl.written(ls.t)
        ls.recording.events.extend((ls.t, *e) for e in ctl.events)
        ctl.events.clear()
        ls.t += ls.period
        assert math.isnan(ctl.state.identified_mass)
        assert ctl.state.identification_status in ("nominal", "estimating")
    assert ctl.mode == Mode.FAULT
    ends = [v for _, k, _, v in ls.recording.events if k == "identification" and "maneuver" in v]
    assert [v["maneuver"] for v in ends] == ["started", "interrupted"]


def test_identify_follows_the_authority_rules() -> None:
    """Over Zenoh (remote) only the holder with its token may identify; not while safe; a
    pose command during the maneuver is not executed; a stop interrupts it."""
    ls = Lockstep(load_config(None))
    ctl = ls.controller
    safe = ctl.request("identify", {}, ls.t, remote=True)
    assert not safe["ok"] and safe["denied"] and "engage first" in safe["error"]
    reply = ctl.request("engage", {"client": "alice"}, ls.t, remote=True)
    assert reply["ok"]
    assert ls.run_until(lambda s: s.controller.mode == Mode.ENGAGED, 10.0, record=False)
    other = ctl.request("identify", {"token": "not-the-token"}, ls.t, remote=True)
    assert not other["ok"] and other["denied"] and "alice" in other["error"]
    ok = ctl.request("identify", {"token": reply["token"]}, ls.t, remote=True)
    assert ok["ok"] and ok["duration"] == MANEUVER_DURATION
    ls.step(None, record=False)
    assert not ctl.command(np.full(6, 0.01), None, ls.t)
    for _ in range(500):
        ls.step(None, record=False)
    assert ctl.request("stop", {}, ls.t, remote=True)["ok"]
    ls.step(None, record=False)
    ends = [v for _, k, _, v in ls.recording.events if k == "identification" and "maneuver" in v]
    assert [v["maneuver"] for v in ends] == ["started", "interrupted"]
    assert not ctl.state.identification_maneuver


def test_engage_with_identify_runs_the_maneuver_at_neutral() -> None:
    """``engage`` with ``identify: true`` starts the maneuver on reaching neutral; with
    identification off both it and ``identify`` are refused, saying so."""
    ls = Lockstep(load_config(None), plant_config=plant_config(175.0))
    reply = ls.request("engage", {"identify": True})
    assert reply["ok"] and reply["identify_duration"] == MANEUVER_DURATION
    ls.run_until(lambda s: s.controller.state.identification_maneuver, 10.0, record=False)
    assert ls.controller.mode == Mode.ENGAGED
    off = Lockstep(control(identification=False))
    requests: list[tuple[str, dict[str, object]]] = [
        ("engage", {"identify": True}),
        ("identify", {}),
    ]
    for kind, payload in requests:
        refused = off.request(kind, payload)
        assert not refused["ok"] and "identification is off" in str(refused["error"])
    assert off.controller.mode == Mode.SAFE
