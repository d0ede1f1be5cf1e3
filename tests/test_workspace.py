"""Workspace limits and clamping (motiond.kinematics.workspace) against an independent model.

The reference below recomputes every limit from the thesis's joint angles with plain trig:
elementary rotations multiplied out, the eq. 2.15 form ``((b_i - d) × R p_i) / l_i`` of the
jacobian, joint angles by atan2 of |cross| and dot, so that a shared mistake is unlikely.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from motiond.config import Config
from motiond.kinematics.stewart import Geometry
from motiond.kinematics.workspace import (
    WorkspaceLimits,
    check_pose,
    clamp_pose,
    is_feasible,
)

Array = NDArray[np.float64]

GEOMETRY = Geometry.from_thesis()
LIMITS = WorkspaceLimits.for_geometry(GEOMETRY)
DEG = math.pi / 180.0
OFFSETS = (0.0, 120.0, 120.0, -120.0, -120.0, 0.0)
SIGNS = (1.0, -1.0, 1.0, -1.0, 1.0, -1.0)  # g, 120-g, 120+g, -120-g, -120+g, -g (Appendix C)
H = 2.5  # nominal height, Table 1.1


def _joint(radius: float, gamma_deg: float, i: int) -> Array:
    a = (OFFSETS[i] + SIGNS[i] * gamma_deg) * DEG
    return np.array([radius * math.cos(a), radius * math.sin(a), 0.0])


BASE = [_joint(1.0, 51.25, i) for i in range(6)]
PLATFORM = [_joint(0.5, 8.0, i) for i in range(6)]


def _rot(axis: int, angle: float) -> Array:
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (0, 2), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[j, j] = c, c
    R[i, j], R[j, i] = (-s, s) if axis != 1 else (s, -s)
    return R


def _angle(u: Array, v: Array) -> float:
    return math.atan2(float(np.linalg.norm(np.cross(u, v))), float(np.dot(u, v)))


def _reference(relative: list[float], clamp: float = 30.0) -> dict[tuple[str, int | None], float]:
    """Violations ``{(limit, index): excess}`` of a neutral-relative pose (m, deg), by hand."""
    x, y, z, roll, pitch, yaw = relative
    R = _rot(2, yaw * DEG) @ _rot(1, pitch * DEG) @ _rot(0, roll * DEG)
    d = np.array([x, y, z - H])
    out: dict[tuple[str, int | None], float] = {}
    rows = []
    for i in range(6):
        rp = R @ PLATFORM[i]
        leg = rp + d - BASE[i]
        length = float(np.linalg.norm(leg))
        if length < 1.778:
            out[("length_min", i + 1)] = 1.778 - length
        if length > 3.150:
            out[("length_max", i + 1)] = length - 3.150
        inward = -BASE[i][:2] / np.linalg.norm(BASE[i][:2])
        mount = np.array(
            [inward[0] * math.sin(45 * DEG), inward[1] * math.sin(45 * DEG), -0.7071067811865476]
        )
        base_angle = _angle(leg, mount)
        if base_angle > 45 * DEG:
            out[("base_joint", i + 1)] = base_angle - 45 * DEG
        platform_angle = _angle(-leg, R @ np.array([0.0, 0.0, 1.0]))
        if platform_angle > 45 * DEG:
            out[("platform_joint", i + 1)] = platform_angle - 45 * DEG
        rows.append(np.concatenate([leg, np.cross(BASE[i] - d, rp)]) / length)
    for k, (value, half) in enumerate(zip(relative, (1, 1, 1, 45, 45, 45), strict=True)):
        if abs(value) > half:
            out[("envelope", k)] = (abs(value) - half) * (DEG if k >= 3 else 1.0)
    s = np.linalg.svd(np.array(rows), compute_uv=False)
    if s[0] / s[-1] > clamp:
        out[("singularity", None)] = s[0] / s[-1] - clamp
    return out


def _base(relative: list[float]) -> Array:
    r = np.array(relative, dtype=np.float64)
    r[3:] *= DEG
    return GEOMETRY.to_base(r)


def test_defaults_keep_every_leg_well_inside_the_joints_at_neutral() -> None:
    check = check_pose(GEOMETRY, LIMITS, GEOMETRY.neutral)
    assert check.feasible
    # by hand: horizontal offset of each leg from the law of cosines (43.25° between b_i and
    # p_i), platform joint angle = angle of the leg from vertical
    offset = math.sqrt(1.0 + 0.25 - 2 * 0.5 * math.cos(43.25 * DEG))
    assert check.lengths == pytest.approx([math.hypot(offset, H)] * 6, abs=1e-12)
    assert check.platform_joint_angles == pytest.approx([math.atan2(offset, H)] * 6, abs=1e-12)
    leg = PLATFORM[0] + np.array([0.0, 0.0, -H]) - BASE[0]
    inward = -BASE[0][:2]
    mount = np.array([*(inward * math.sin(45 * DEG)), -math.cos(45 * DEG)])
    assert check.base_joint_angles == pytest.approx([_angle(leg, mount)] * 6, abs=1e-12)
    # 31.6° and 16.1° against a 45° limit: at least 10° of margin at both ends
    assert np.all(check.base_joint_angles < 35 * DEG)
    assert np.all(check.platform_joint_angles < 20 * DEG)
    assert check.condition < LIMITS.condition_clamp / 3


@pytest.mark.parametrize(
    ("relative", "limit"),
    [
        ([0, 0, -0.6, 0, 0, 0], "length_max"),  # heave down: legs sqrt(0.522 + 3.1^2) > 3.15
        ([0, 0, 0.9, 0, 0, 0], "length_min"),  # heave up: sqrt(0.522 + 1.6^2) < 1.778
        ([0, 0, 0, 0, 0, 50], "envelope"),  # yaw beyond Table 1.2's 45°
        ([0, 0, 0, 0, 0, -50], "envelope"),
        ([0.8, 0, 0, 0, 0, 0], "base_joint"),  # surge: legs 1 and 6 lean out of their mounts
        ([0, -0.7, 0, 0, 0, 0], "base_joint"),
        ([0, 0, 0, 30, 0, 0], "platform_joint"),  # roll tilts the platform mounts
        ([0, 0, 0, 0, -35, 0], "platform_joint"),
    ],
)
def test_each_limit_is_detected_with_index_and_excess(relative: list[float], limit: str) -> None:
    expected = _reference(relative)
    assert any(key[0] == limit for key in expected), "the pose was chosen to violate this limit"
    check = check_pose(GEOMETRY, LIMITS, _base(relative))
    got = {(v.limit, v.index): v.excess for v in check.violations}
    assert got.keys() == expected.keys()
    for key, excess in expected.items():
        assert got[key] == pytest.approx(excess, abs=1e-9), key
        assert got[key] > 0
    assert not check.feasible
    assert not is_feasible(GEOMETRY, LIMITS, _base(relative))


def test_violation_values_and_bounds() -> None:
    check = check_pose(GEOMETRY, LIMITS, _base([0, 0, 0, 0, 0, -50]))
    (v,) = check.violations
    assert (v.limit, v.index) == ("envelope", 5)
    assert v.value == pytest.approx(-50 * DEG) and v.bound == pytest.approx(-45 * DEG)
    assert v.label == "envelope[yaw]"
    heave = check_pose(GEOMETRY, LIMITS, _base([0, 0, -0.6, 0, 0, 0])).violations[0]
    assert heave.bound == 3.150 and heave.value == pytest.approx(heave.bound + heave.excess)
    assert "actuator 1" in heave.describe()


def test_singularity_margin() -> None:
    # cond(J) at neutral is ~7.3 (reference); a clamp margin below it must flag only that
    tight = WorkspaceLimits.for_geometry(GEOMETRY, condition_clamp=7.0)
    expected = _reference([0, 0, 0, 0, 0, 0], clamp=7.0)
    check = check_pose(GEOMETRY, tight, GEOMETRY.neutral)
    assert [(v.limit, v.index) for v in check.violations] == [("singularity", None)]
    assert check.violations[0].excess == pytest.approx(expected[("singularity", None)], rel=1e-9)
    # near the yaw singularity (Fig. 2.7) with the envelope and joints out of the way
    wide = WorkspaceLimits.for_geometry(
        GEOMETRY, envelope=np.array([1, 1, 1, 1.6, 1.6, 1.6]), joint_angle_max=math.pi / 2
    )
    check = check_pose(GEOMETRY, wide, _base([0, 0, 0, 0, 0, 80]))
    (v,) = check.violations
    assert v.limit == "singularity"
    assert v.excess == pytest.approx(
        _reference([0, 0, 0, 0, 0, 80])[("singularity", None)], rel=1e-9
    )


def test_non_finite_and_degenerate_poses_are_reported_not_raised() -> None:
    pose = GEOMETRY.neutral.copy()
    pose[4] = math.nan
    pose[0] = math.inf
    check = check_pose(GEOMETRY, LIMITS, pose)
    assert [(v.limit, v.index) for v in check.violations] == [("finite", 0), ("finite", 4)]
    assert not check.feasible and not is_feasible(GEOMETRY, LIMITS, pose)
    assert np.all(np.isnan(check.lengths))
    # platform joint 1 on base joint 1: a leg of zero length has no direction
    touching = np.concatenate([BASE[0] - PLATFORM[0], np.zeros(3)])
    check = check_pose(GEOMETRY, LIMITS, touching)
    assert ("length_min", 1) in {(v.limit, v.index) for v in check.violations}
    assert check.lengths[0] == pytest.approx(0.0, abs=1e-15)
    assert check.condition == math.inf


def test_config_builds_the_limits() -> None:
    config = Config()
    limits = config.workspace_limits()
    # commands keep the stroke margin clear of both stroke ends
    margin = config.limits.stroke_margin
    assert limits.length_min == pytest.approx(config.actuators.length_min + margin)
    assert limits.length_max == pytest.approx(config.actuators.length_max - margin)
    assert limits.envelope == pytest.approx([1, 1, 1, 45 * DEG, 45 * DEG, 45 * DEG])
    assert limits.joint_angle_max == config.geometry.joint_angle_max
    assert (limits.condition_clamp, limits.condition_trip) == (30.0, 60.0)
    for axis, b in zip(limits.base_mount_axes, BASE, strict=True):
        assert np.linalg.norm(axis) == pytest.approx(1.0)
        assert _angle(axis, np.array([0.0, 0.0, -1.0])) == pytest.approx(45 * DEG)
        # tilted toward the centre axis: horizontal part antiparallel to the joint's radius
        assert _angle(axis * [1, 1, 0], -b) == pytest.approx(0.0, abs=1e-7)
    assert np.allclose(limits.platform_mount_axes, [[0, 0, 1]] * 6)


def test_limits_validate() -> None:
    axes = np.tile([0.0, 0.0, 1.0], (6, 1))
    with pytest.raises(ValueError, match="length range"):
        WorkspaceLimits(axes, axes, length_min=3.0, length_max=2.0)
    with pytest.raises(ValueError, match="base_mount_axes"):
        WorkspaceLimits(np.zeros((6, 3)), axes)
    with pytest.raises(ValueError, match="condition"):
        WorkspaceLimits(axes, axes, condition_clamp=70.0, condition_trip=60.0)


# ------------------------------------------------------------------------------ clamp


def test_feasible_target_passes_unchanged() -> None:
    target = _base([0.1, -0.1, 0.2, 5, -5, 10])
    result = clamp_pose(GEOMETRY, LIMITS, GEOMETRY.neutral, target)
    assert not result.clamped and result.violations == ()
    assert np.array_equal(result.pose, target)


def test_clamp_stops_on_the_boundary() -> None:
    current = GEOMETRY.neutral
    target = _base([0.9, 0, 0, 0, 0, 0])  # inside the envelope, beyond base joints 1 and 6
    result = clamp_pose(GEOMETRY, LIMITS, current, target)
    assert result.clamped
    assert {(v.limit, v.index) for v in result.violations} == {("base_joint", 1), ("base_joint", 6)}
    check = check_pose(GEOMETRY, LIMITS, result.pose)
    assert check.feasible
    step = target - current
    s = (result.pose[0] - current[0]) / step[0]
    assert np.allclose(result.pose, current + s * step, atol=1e-15)
    assert 0.5 < s < 1.0
    # on the boundary: joint 1 at its limit, and a slightly longer step is infeasible
    assert check.base_joint_angles[0] == pytest.approx(45 * DEG, abs=1e-5)
    assert not is_feasible(GEOMETRY, LIMITS, current + (s + 2e-6) * step)
    assert _reference([float(result.pose[0]), 0, 0, 0, 0, 0]) == {}


def test_clamp_clips_to_the_envelope_first() -> None:
    target = _base([0, 0, 0, 0, 0, 60])  # yaw 60°: only the envelope is in the way
    result = clamp_pose(GEOMETRY, LIMITS, GEOMETRY.neutral, target)
    assert result.clamped
    assert [v.label for v in result.violations] == ["envelope[yaw]"]
    assert result.pose[5] == pytest.approx(45 * DEG, rel=1e-11)
    assert np.array_equal(result.pose[:5], GEOMETRY.neutral[:5])
    assert check_pose(GEOMETRY, LIMITS, result.pose).feasible


def test_clamp_never_moves_from_an_infeasible_current_pose() -> None:
    current = _base([0.85, 0, 0, 0, 0, 0])
    result = clamp_pose(GEOMETRY, LIMITS, current, _base([0.95, 0, 0, 0, 0, 0]))
    assert result.clamped
    assert np.array_equal(result.pose, current)
    assert {v.limit for v in result.current_violations} == {"base_joint"}


def test_clamp_of_a_non_finite_target_stays() -> None:
    target = GEOMETRY.neutral.copy()
    target[2] = math.nan
    result = clamp_pose(GEOMETRY, LIMITS, GEOMETRY.neutral, target)
    assert result.clamped and np.array_equal(result.pose, GEOMETRY.neutral)
    assert [v.label for v in result.violations] == ["finite[z]"]


def _relative_pose(translation: float, rotation_deg: float) -> st.SearchStrategy[list[float]]:
    t = st.floats(-translation, translation)
    r = st.floats(-rotation_deg, rotation_deg)
    return st.tuples(t, t, t, r, r, r).map(list)


@settings(deadline=None, max_examples=60)
@given(current=_relative_pose(0.3, 15.0), target=_relative_pose(2.0, 90.0))
def test_clamp_result_is_feasible_and_on_the_segment(
    current: list[float], target: list[float]
) -> None:
    start = _base(current)
    assume(is_feasible(GEOMETRY, LIMITS, start))
    goal = _base(target)
    result = clamp_pose(GEOMETRY, LIMITS, start, goal)
    assert check_pose(GEOMETRY, LIMITS, result.pose).feasible
    assert result.clamped == (not is_feasible(GEOMETRY, LIMITS, goal))
    if not result.clamped:
        assert np.array_equal(result.pose, goal)
        return
    half = np.array([1, 1, 1, 45 * DEG, 45 * DEG, 45 * DEG])
    clipped = GEOMETRY.to_base(np.clip(GEOMETRY.to_relative(goal), -half, half))
    step = clipped - start
    k = int(np.argmax(np.abs(step)))
    s = (result.pose[k] - start[k]) / step[k]
    assert -1e-12 <= s <= 1.0 + 1e-12
    assert np.allclose(result.pose, start + s * step, atol=1e-9)


@settings(deadline=None, max_examples=30)
@given(current=_relative_pose(1.5, 80.0), target=_relative_pose(2.0, 90.0))
def test_clamp_holds_an_infeasible_current_pose(current: list[float], target: list[float]) -> None:
    start, goal = _base(current), _base(target)
    assume(not is_feasible(GEOMETRY, LIMITS, start) and not is_feasible(GEOMETRY, LIMITS, goal))
    result = clamp_pose(GEOMETRY, LIMITS, start, goal)
    assert result.clamped and result.current_violations
    assert np.array_equal(result.pose, start)


@settings(deadline=None, max_examples=80)
@given(pose=_relative_pose(1.2, 60.0))
def test_is_feasible_agrees_with_check_pose(pose: list[float]) -> None:
    base = _base(pose)
    assert is_feasible(GEOMETRY, LIMITS, base) == check_pose(GEOMETRY, LIMITS, base).feasible
    assert check_pose(GEOMETRY, LIMITS, base).feasible == (_reference(pose) == {})
