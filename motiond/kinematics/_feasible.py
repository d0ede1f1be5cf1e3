"""The feasibility test of :func:`motiond.kinematics.workspace.is_feasible` as a compiled kernel.

Same limits in the same order (envelope, lengths, joint angles, cond(J) of eq. 2.15), so the
clamping search (16 samples and ~20 bisections per infeasible command) costs tens of µs
instead of milliseconds. cond(J) = sqrt(λmax/λmin) of JᵀJ by cyclic Jacobi rotations, which
needs no LAPACK. Valid Python as written; the tests compare it with the numpy path.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from motiond._jit import KernelLoader
from motiond.kinematics._compiled import _leg, _rotation

Array = NDArray[np.float64]


def _condition_jtj(A: Array) -> float:
    """sqrt(λmax/λmin) of the symmetric 6x6 A (destroyed) by cyclic Jacobi; inf if singular."""
    for _sweep in range(60):
        off = 0.0
        diag = 0.0
        for p in range(6):
            diag += A[p, p] * A[p, p]
            for q in range(p + 1, 6):
                off += A[p, q] * A[p, q]
        if off <= 1e-30 * diag:
            break
        for p in range(5):
            for q in range(p + 1, 6):
                apq = A[p, q]
                if abs(apq) < 1e-300:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(6):
                    akp = A[k, p]
                    akq = A[k, q]
                    A[k, p] = c * akp - s * akq
                    A[k, q] = s * akp + c * akq
                for k in range(6):
                    apk = A[p, k]
                    aqk = A[q, k]
                    A[p, k] = c * apk - s * aqk
                    A[q, k] = s * apk + c * aqk
    lo = math.inf
    hi = 0.0
    for p in range(6):
        lo = min(lo, A[p, p])
        hi = max(hi, A[p, p])
    if lo <= 0.0:
        return math.inf
    return math.sqrt(hi / lo)


def feasible_kernel(
    base: Array,
    plat: Array,
    neutral: Array,
    pose: Array,
    length_min: float,
    length_max: float,
    envelope: Array,
    base_axes: Array,
    plat_axes: Array,
    joint_cos_min: float,
    condition_clamp: float,
    work: Array,
) -> bool:
    """True when the base-frame pose is inside every workspace limit. ``work``: >= 81 floats."""
    for k in range(6):
        rel = pose[k] - neutral[k]
        if not abs(rel) <= envelope[k]:  # NaN fails too
            return False
    R = work[0:9].reshape((3, 3))
    _rotation(pose, R)
    J = work[9:45].reshape((6, 6))
    for i in range(6):
        _, _, _, n0, n1, n2, length = _leg(base, plat, pose, R, i, J)
        if not (length >= length_min and length <= length_max):
            return False
        if n0 * base_axes[i, 0] + n1 * base_axes[i, 1] + n2 * base_axes[i, 2] < joint_cos_min:
            return False
        # platform mount axis turns with the platform: R u_i; the leg leaves it along -n
        u0 = R[0, 0] * plat_axes[i, 0] + R[0, 1] * plat_axes[i, 1] + R[0, 2] * plat_axes[i, 2]
        u1 = R[1, 0] * plat_axes[i, 0] + R[1, 1] * plat_axes[i, 1] + R[1, 2] * plat_axes[i, 2]
        u2 = R[2, 0] * plat_axes[i, 0] + R[2, 1] * plat_axes[i, 1] + R[2, 2] * plat_axes[i, 2]
        if -(n0 * u0 + n1 * u1 + n2 * u2) < joint_cos_min:
            return False
    return _condition(J, work[45:81].reshape((6, 6))) <= condition_clamp


def _condition(J: Array, A: Array) -> float:
    """cond(J) (eq. 2.15) as sqrt(λmax/λmin) of JᵀJ, built in the 6x6 scratch ``A``."""
    for r in range(6):
        for c in range(6):
            s = 0.0
            for k in range(6):
                s += J[k, r] * J[k, c]
            A[r, c] = s
    return _condition_jtj(A)


def condition_kernel(base: Array, plat: Array, pose: Array, work: Array) -> float:
    """cond(J) of eq. 2.15 at the base-frame ``pose`` (inf if singular). ``work``: >= 81 floats."""
    R = work[0:9].reshape((3, 3))
    _rotation(pose, R)
    J = work[9:45].reshape((6, 6))
    for i in range(6):
        _leg(base, plat, pose, R, i, J)
    return _condition(J, work[45:81].reshape((6, 6)))


_HELPERS = ("_rotation", "_leg", "_condition_jtj", "_condition")
#: the compiled :func:`feasible_kernel` (or the plain one without numba)
load_kernel = KernelLoader(globals(), _HELPERS, "feasible_kernel")
#: the compiled :func:`condition_kernel` (or the plain one without numba)
load_condition_kernel = KernelLoader(globals(), _HELPERS, "condition_kernel")
