"""Motion cueing: washout, tilt coordination, the optimal option, scenarios, `motiond cue`."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motiond.config import ConfigError, load_config
from motiond.config.loader import config_from_mapping
from motiond.cueing import ClassicalWashout, CueingInputError, OptimalCueing, make_cueing
from motiond.cueing.common import GRAVITY, cueing_box_feasible
from motiond.cueing.run import omct_point, run_trace, scores
from motiond.cueing.scenarios import (
    SCENARIOS,
    TraceError,
    VehicleTrace,
    coordinated_turn,
    read_csv,
    read_mcap,
    scenario,
    write_csv,
    write_mcap,
)
from motiond.kinematics.workspace import is_feasible

CONFIG = load_config(None)
DT = 0.01
BOX = np.concatenate([CONFIG.cueing.translation_limit, CONFIG.cueing.rotation_limit])
REST = np.array([0.0, 0.0, GRAVITY])


def surge_step(
    cueing: ClassicalWashout | OptimalCueing, seconds: float, force: float
) -> np.ndarray:
    poses = []
    for k in range(round(seconds / DT)):
        f = REST + np.array([force if k >= 100 else 0.0, 0.0, 0.0])
        poses.append(cueing.step(f, np.zeros(3)).pose.copy())
    return np.array(poses)


@pytest.mark.parametrize("algorithm", ["classical", "optimal"])
def test_sustained_specific_force_returns_to_neutral_without_crossing(algorithm: str) -> None:
    """A 1 m/s² surge step held 40 s: surge peaks, returns near neutral, never crosses it after the peak; the tilt holds the cue."""
    poses = surge_step(make_cueing(CONFIG, DT, algorithm), 41.0, 1.0)
    x = poses[:, 0]
    peak = int(np.argmax(x))
    assert x[peak] > 0.05
    assert x[peak:].min() > -1e-3  # no overshoot past centre after the peak
    assert abs(x[-1]) < 0.01
    if algorithm == "classical":
        assert x.min() > -1e-9  # the real-pole filter never goes backward at all
    # the sustained cue is carried by tilt: nose up (negative pitch, docs/cueing.md)
    assert poses[-1, 4] < -math.radians(2.0)


@pytest.mark.parametrize("algorithm", ["classical", "optimal"])
@pytest.mark.parametrize("name", ["car-braking", "lane-change", "takeoff-roll"])
def test_tilt_rate_never_above_its_limit(algorithm: str, name: str) -> None:
    """Every shipped trace named: the tilt rate reported and the tilt angle's change per sample stay within 3°/s."""
    trace = scenario(name)
    cueing = make_cueing(CONFIG, trace.period, algorithm)
    limit = CONFIG.cueing.tilt_rate_limit
    tilts = []
    peak = 0.0
    for f, w in zip(trace.specific_force, trace.angular_velocity, strict=True):
        out = cueing.step(f, w)
        peak = max(peak, float(np.abs(out.tilt_rate).max()))
        tilts.append(out.tilt.copy())
    rates = np.abs(np.diff(np.array(tilts), axis=0)) / trace.period
    assert peak <= limit * (1.0 + 1e-9)
    assert rates.max() <= limit * (1.0 + 1e-6)
    assert peak > 0.5 * limit  # the scenario does use tilt


Segment = tuple[list[float], list[float], int]

vehicle_samples = st.lists(
    st.tuples(
        st.lists(st.floats(-15.0, 15.0), min_size=3, max_size=3),
        st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3),
        st.integers(1, 40),
    ),
    min_size=1,
    max_size=8,
)


def _check_random_trace(cueing: ClassicalWashout | OptimalCueing, segments: list[Segment]) -> None:
    geometry, limits = CONFIG.geometry.geometry(), CONFIG.workspace_limits()
    for f, w, hold in segments:
        for _ in range(hold):
            out = cueing.step(REST + np.array(f), np.array(w))
            assert np.all(np.isfinite(out.pose)) and np.all(np.isfinite(out.velocity))
            assert np.all(np.abs(out.pose) <= BOX * (1.0 + 1e-9))
            assert is_feasible(geometry, limits, geometry.to_base(out.pose))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(vehicle_samples)
def test_classical_output_stays_inside_the_envelope_and_finite(segments: list[Segment]) -> None:
    """Random piecewise-constant vehicle traces through the classical washout: every pose finite, inside the box and the workspace."""
    _check_random_trace(ClassicalWashout(CONFIG, DT), segments)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(vehicle_samples)
def test_optimal_output_stays_inside_the_envelope_and_finite(segments: list[Segment]) -> None:
    """Random piecewise-constant vehicle traces through the optimal option: every pose finite, inside the box and the workspace."""
    _check_random_trace(OptimalCueing(CONFIG, DT), segments)


@pytest.mark.parametrize("algorithm", ["classical", "optimal"])
@pytest.mark.parametrize(
    "bad",
    [
        (np.array([math.nan, 0.0, GRAVITY]), np.zeros(3)),
        (REST, np.array([0.0, math.inf, 0.0])),
        (REST, np.zeros(2)),
        (np.array([1e6, 0.0, GRAVITY]), np.zeros(3)),
    ],
)
def test_bad_input_is_rejected_and_changes_nothing(
    algorithm: str, bad: tuple[np.ndarray, np.ndarray]
) -> None:
    """A NaN, infinite, misshapen or absurd sample raises CueingInputError; the output after it equals a run that never saw it."""
    clean = make_cueing(CONFIG, DT, algorithm)
    dirty = make_cueing(CONFIG, DT, algorithm)
    sample = (REST + np.array([0.8, -0.3, 0.2]), np.array([0.05, -0.02, 0.1]))
    for _ in range(30):
        clean.step(*sample)
        dirty.step(*sample)
    with pytest.raises(CueingInputError, match="vehicle sample"):
        dirty.step(*bad)
    for _ in range(30):
        a = clean.step(*sample).pose.copy()
        b = dirty.step(*sample).pose.copy()
        np.testing.assert_allclose(a, b, atol=1e-12)


@pytest.mark.parametrize("scale", [0.5, 0.3])
def test_translational_omct_gain_at_high_frequency_approaches_the_scale(scale: float) -> None:
    """The classical surge channel (commands only) at 20 rad/s: gain within 10 % of the configured scale, lower at 0.5 rad/s."""
    cue = dataclasses.replace(CONFIG.cueing, scale=np.full(6, scale))
    config = dataclasses.replace(CONFIG, cueing=cue)
    high, _ = omct_point(config, "classical", 0, 20.0, 1.0, plant=False)
    low, _ = omct_point(config, "classical", 0, 0.5, 1.0, plant=False)
    assert high == pytest.approx(scale, rel=0.10)
    assert low < 0.9 * high


def test_coordinated_turn_has_no_side_force_and_its_load_factor() -> None:
    """The shipped coordinated turn: lateral specific force ~0 throughout, vertical g / cos(25°) in the bank."""
    trace = coordinated_turn()
    assert np.abs(trace.specific_force[:, 1]).max() < 1e-6
    middle = trace.t.size // 2
    assert trace.specific_force[middle, 2] == pytest.approx(
        GRAVITY / math.cos(math.radians(25.0)), rel=1e-6
    )


def test_trace_csv_round_trip_and_errors(tmp_path: Path) -> None:
    """A scenario written as CSV reads back equal; a bad cell is reported with its line and column."""
    path = tmp_path / "braking.csv"
    write_csv(scenario("car-braking"), path)
    back = read_csv(path)
    np.testing.assert_allclose(
        back.specific_force, scenario("car-braking").specific_force, atol=1e-6
    )
    lines = path.read_text().splitlines()
    cells = lines[5].split(",")
    cells[2] = "nan"
    lines[5] = ",".join(cells)
    path.write_text("\n".join(lines))
    with pytest.raises(TraceError, match=r"braking\.csv:6: f_y = 'nan' is not finite"):
        read_csv(path)


def test_trace_mcap_round_trip_and_errors(tmp_path: Path) -> None:
    """A scenario written as MCAP reads back equal; a NaN field and a wrong count are named with
    the message and field; a file that is not MCAP is a TraceError."""
    from mcap.writer import Writer

    path = tmp_path / "lane.mcap"
    trace = scenario("lane-change").head(3.0)
    write_mcap(trace, path)
    back = read_mcap(path)
    np.testing.assert_allclose(back.t, trace.t, atol=1e-9)
    np.testing.assert_allclose(back.specific_force, trace.specific_force, atol=1e-12)
    np.testing.assert_allclose(back.angular_velocity, trace.angular_velocity, atol=1e-12)

    def write(samples: list[bytes]) -> Path:
        bad = tmp_path / "bad.mcap"
        with bad.open("wb") as stream:
            w = Writer(stream)
            w.start()
            channel = w.register_channel(topic="vehicle", message_encoding="json", schema_id=0)
            for k, data in enumerate(samples):
                w.add_message(channel, log_time=k * 10**7, publish_time=k * 10**7, data=data)
            w.finish()
        return bad

    good = [
        json.dumps({"t": k * 0.01, "specific_force": [0, 0, 9.81], "angular_velocity": [0, 0, 0]})
        for k in range(4)
    ]
    nan = [*good[:2], good[2].replace("9.81", "NaN"), *good[3:]]
    with pytest.raises(TraceError, match=r"message 3: specific_force\[2\] = nan is not finite"):
        read_mcap(write([g.encode() for g in nan]))
    short = [*good[:1], '{"t": 0.01, "specific_force": [0, 0], "angular_velocity": [0, 0, 0]}']
    with pytest.raises(TraceError, match=r"message 2: specific_force: expected 3 numbers"):
        read_mcap(write([g.encode() for g in short]))
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(TraceError, match=r"junk\.mcap"):
        read_mcap(junk)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.binary(max_size=200), cut=st.integers(0, 2000))
def test_mcap_trace_reader_rejects_any_bad_file_with_a_trace_error(
    tmp_path: Path, data: bytes, cut: int
) -> None:
    """Arbitrary bytes, and a valid trace file cut short at any point or with bytes appended,
    either read as a trace or raise TraceError (nothing else)."""
    path = tmp_path / "fuzz.mcap"
    write_mcap(scenario("step").head(0.2), path)
    whole = path.read_bytes()
    for content in (data, whole[: cut % (len(whole) + 1)], whole + data):
        path.write_bytes(content)
        with contextlib.suppress(TraceError):
            read_mcap(path)


def test_cueing_config_is_validated() -> None:
    """Config: an unknown algorithm and a negative scale are rejected by name; a _deg_s suffix converts."""
    with pytest.raises(ConfigError, match=r"cueing\.algorithm"):
        config_from_mapping({"cueing": {"algorithm": "mpc"}})
    with pytest.raises(ConfigError, match=r"cueing\.scale"):
        config_from_mapping({"cueing": {"scale": [0.5, 0.5, -0.5, 0.5, 0.5, 0.5]}})
    config = config_from_mapping({"cueing": {"tilt_rate_limit_deg_s": 2.0}})
    assert config.cueing.tilt_rate_limit == pytest.approx(math.radians(2.0))
    assert cueing_box_feasible(CONFIG)


def test_every_scenario_runs_through_both_options_without_the_plant() -> None:
    """Each shipped scenario (first 5 s), both options, commands only: scores are finite and commands stay in the box."""
    for name in SCENARIOS:
        trace = scenario(name).head(5.0)
        for algorithm in ("classical", "optimal"):
            result = scores(run_trace(CONFIG, trace, algorithm, plant=False))
            assert result["inside_box"]
            for channel in result["channels"].values():
                assert math.isfinite(channel["error_rms"])


def test_offline_cue_command_runs_a_shipped_scenario(tmp_path: Path) -> None:
    """`motiond cue step --duration 4 --json` on the simulated plant: a surge cue, stays engaged, inside the box, CSV written."""
    out = tmp_path / "series.csv"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "motiond.cli",
            "cue",
            "step",
            "--duration",
            "4",
            "--json",
            "--output",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["plant"] and result["stayed_engaged"] and result["inside_box"]
    surge = result["channels"]["f_x"]
    assert surge["cue"] and surge["correlation"] > 0.5
    assert out.read_text().splitlines()[0].startswith("t,vehicle_f_x")


def test_offline_cue_command_rejects_a_bad_trace(tmp_path: Path) -> None:
    """`motiond cue` on a CSV with a wrong header exits 2 with a one-line error naming the file."""
    bad = tmp_path / "bad.csv"
    bad.write_text("time,a,b\n0,1,2\n")
    proc = subprocess.run(
        [sys.executable, "-m", "motiond.cli", "cue", str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert "bad.csv: header must be" in proc.stderr


def test_vehicle_trace_head_keeps_the_period() -> None:
    """VehicleTrace.head(2 s) at 100 Hz keeps 201 samples at the same period."""
    trace = scenario("step").head(2.0)
    assert isinstance(trace, VehicleTrace)
    assert trace.t.size == 201 and trace.period == pytest.approx(0.01)


def test_cue_point_adds_the_centripetal_specific_force() -> None:
    """A vehicle yawing steadily at 0.5 rad/s, cue point 2 m ahead: f_x gains -w² r = -0.5 m/s², f_y the tangential term only at the onset."""
    from motiond.cueing.common import CuePoint

    point = CuePoint(np.array([2.0, 0.0, 0.0]), DT)
    w = np.array([0.0, 0.0, 0.5])
    point.specific_force(REST, w)
    f = point.specific_force(REST, w).copy()
    np.testing.assert_allclose(f, REST + np.array([-0.5, 0.0, 0.0]), atol=1e-12)


def test_head_reference_point_keeps_the_head_in_place_under_pitch() -> None:
    """With the head 0.8 m above the platform origin, a pure 5° pitch cue moves the origin so that the head does not translate."""
    from motiond.cueing.common import OutputStage
    from motiond.kinematics.rotation import rotation_matrix

    p = np.array([0.0, 0.0, 0.8])
    cue = dataclasses.replace(CONFIG.cueing, platform_reference_point=p)
    stage = OutputStage(dataclasses.replace(CONFIG, cueing=cue), DT)
    pitch = math.radians(5.0)
    out = stage.finish(np.array([0.0, 0.0, 0.0, 0.0, pitch, 0.0]))
    head = out.pose[:3] + rotation_matrix(0.0, pitch, 0.0) @ p
    np.testing.assert_allclose(head, p, atol=1e-12)
    assert abs(out.pose[0]) > 0.05  # the origin did move


def test_optimal_move_blocks_cover_the_horizon() -> None:
    """move_blocks: block lengths 1, 1, 2, 2, 4, 4, ... sum to the horizon; 20 intervals give 7 blocks."""
    from motiond.cueing.optimal import move_blocks

    for horizon in range(2, 60):
        blocks = move_blocks(horizon)
        assert sum(blocks) == horizon and min(blocks) >= 1
    assert move_blocks(20) == [1, 1, 2, 2, 4, 4, 6]


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_optimal_scenario_stays_in_the_envelope_with_its_rate_limits(name: str) -> None:
    """Each shipped scenario, whole length, through the optimal option: every pose inside the box and the workspace, tilt rate within 3°/s, roll and pitch rate within the vehicle's rate ± (3°/s + |vehicle rate|)."""
    trace = scenario(name)
    cueing = OptimalCueing(CONFIG, trace.period)
    geometry, limits = CONFIG.geometry.geometry(), CONFIG.workspace_limits()
    tilt_limit = CONFIG.cueing.tilt_rate_limit
    last_tilt = np.zeros(2)
    for f, w in zip(trace.specific_force, trace.angular_velocity, strict=True):
        out = cueing.step(f, w)
        assert np.all(np.abs(out.pose) <= BOX * (1.0 + 1e-9))
        assert is_feasible(geometry, limits, geometry.to_base(out.pose))
        assert np.all(np.abs(out.tilt_rate) <= tilt_limit * (1.0 + 1e-9))
        assert np.all(np.abs(out.tilt - last_tilt) <= tilt_limit * trace.period * (1.0 + 1e-6))
        last_tilt[:] = out.tilt
        for axis in (3, 4):  # roll (vehicle w_x), pitch (w_y)
            vehicle = float(w[axis - 3])
            false_rate = abs(float(out.velocity[axis]) - vehicle)
            assert false_rate <= tilt_limit + abs(vehicle) + 1e-6


@pytest.mark.parametrize("axis", [0, 1])
def test_optimal_sustained_force_washes_out_without_inversion(axis: int) -> None:
    """A 1 m/s² step (surge, then sway) held 40 s through the optimal option: translation returns within 1 cm of neutral and never crosses it by more than 1 mm after its peak; the tilt never points the other way."""
    cueing = OptimalCueing(CONFIG, DT)
    poses = []
    for k in range(round(41.0 / DT)):
        f = REST.copy()
        f[axis] += 1.0 if k >= 100 else 0.0
        poses.append(cueing.step(f, np.zeros(3)).pose.copy())
    p = np.array(poses)
    x = p[:, axis]
    peak = int(np.argmax(x))
    assert x[peak] > 0.05
    assert x[peak:].min() > -1e-3
    assert abs(x[-1]) < 0.01
    # surge is cued nose up (negative pitch), sway right side down (positive roll)
    tilt = -p[:, 4] if axis == 0 else p[:, 3]
    assert tilt.min() > -math.radians(0.05)
    assert tilt[-1] > math.radians(5.0)


def test_optimal_weights_and_prediction_keys_are_validated() -> None:
    """Config: seven optimal weights (the old count) and a negative prediction time are rejected by name."""
    with pytest.raises(ConfigError, match=r"cueing\.optimal_weights"):
        config_from_mapping({"cueing": {"optimal_weights": [1.0, 30.0, 2.0, 1.0, 2.0, 0.01, 0.01]}})
    with pytest.raises(ConfigError, match=r"cueing\.optimal_decay_time"):
        config_from_mapping({"cueing": {"optimal_decay_time": -0.1}})
    config = config_from_mapping({"cueing": {"optimal_split_time": 0.0}})
    assert config.cueing.optimal_split_time == 0.0
    OptimalCueing(config, DT).step(REST, np.zeros(3))  # held prediction still plans


@pytest.mark.parametrize("axis", [0, 1])
def test_optimal_released_pulse_returns_without_passing_neutral(axis: int) -> None:
    """A 1 m/s² pulse (surge, then sway) held 5 s and released, 40 s in all, through the optimal option: the tilt and the whole roll/pitch angle cue the force's side, never point the other way by more than 0.05°, and end within 0.1° of neutral."""
    cueing = OptimalCueing(CONFIG, DT)
    tilts, angles = [], []
    for k in range(round(40.0 / DT)):
        f = REST.copy()
        f[axis] += 1.0 if 100 <= k < 600 else 0.0
        out = cueing.step(f, np.zeros(3))
        # surge is cued nose up (negative pitch), sway right side down (positive roll)
        sign = -1.0 if axis == 0 else 1.0
        tilts.append(sign * float(out.tilt[1 if axis == 0 else 0]))
        angles.append(sign * float(out.pose[4 if axis == 0 else 3]))
    tilt, angle = np.array(tilts), np.array(angles)
    assert tilt.max() > math.radians(2.0)  # the pulse was cued by tilt
    assert tilt.min() > -math.radians(0.05)
    assert angle.min() > -math.radians(0.05)
    assert abs(angle[-1]) < math.radians(0.1)


def test_optimal_yaw_after_a_held_rate_returns_without_passing_neutral() -> None:
    """A 10°/s yaw rate held 2 s and stopped, 30 s in all, through the optimal option: yaw turns the rate's way, never the other way by more than 0.05°, and ends within 0.2° of neutral."""
    cueing = OptimalCueing(CONFIG, DT)
    yaws = []
    for k in range(round(30.0 / DT)):
        w = np.array([0.0, 0.0, math.radians(10.0) if 100 <= k < 300 else 0.0])
        yaws.append(float(cueing.step(REST, w).pose[5]))
    yaw = np.array(yaws)
    assert yaw.max() > math.radians(1.0)
    assert yaw.min() > -math.radians(0.05)
    assert abs(yaw[-1]) < math.radians(0.2)


@pytest.mark.parametrize("axis", [3, 4, 5])
def test_optimal_rotation_sine_is_cued_at_high_frequency(axis: int) -> None:
    """A 5°/s roll, pitch or yaw rate sine at 5 rad/s through the optimal option (commands only): the platform's rate gain is at least 0.3."""
    gain, _ = omct_point(CONFIG, "optimal", axis, 5.0, math.radians(5.0), plant=False)
    assert gain > 0.3
