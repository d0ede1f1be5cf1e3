"""The FK Newton kernel of :mod:`motiond.kinematics.forward`, in scalar loops for numba.

Same algorithm, tolerances and step rules as :func:`~motiond.kinematics.forward.solve_forward`
(the tests check they agree). Plain numpy spends ~90-140 µs per warm solve on this machine in
call overhead on 6x3 arrays; compiled, one solve is a few µs. The functions are also valid
plain Python, which is how the tests exercise them without the compiler.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from motiond._jit import KernelLoader

Array = NDArray[np.float64]

LINE_SEARCH_STEPS = 8
DAMPING_START = 1e-6


def _rotation(x: Array, R: Array) -> None:
    """Eq. 2.4 into R (3x3)."""
    cr, sr = math.cos(x[3]), math.sin(x[3])
    cp, sp = math.cos(x[4]), math.sin(x[4])
    cy, sy = math.cos(x[5]), math.sin(x[5])
    R[0, 0] = cp * cy
    R[0, 1] = sr * sp * cy - cr * sy
    R[0, 2] = cr * sp * cy + sr * sy
    R[1, 0] = cp * sy
    R[1, 1] = sr * sp * sy + cr * cy
    R[1, 2] = cr * sp * sy - sr * cy
    R[2, 0] = -sp
    R[2, 1] = sr * cp
    R[2, 2] = cr * cp


def _leg(
    base: Array, plat: Array, x: Array, R: Array, i: int, J: Array
) -> tuple[float, float, float, float, float, float, float]:
    """Leg i at pose x with R of eq. 2.4: row i of J (eq. 2.15) into J; returns
    (R p_i, n_i, l_i) as seven floats (n_i = 0 for a zero-length leg)."""
    r0 = R[0, 0] * plat[i, 0] + R[0, 1] * plat[i, 1] + R[0, 2] * plat[i, 2]
    r1 = R[1, 0] * plat[i, 0] + R[1, 1] * plat[i, 1] + R[1, 2] * plat[i, 2]
    r2 = R[2, 0] * plat[i, 0] + R[2, 1] * plat[i, 1] + R[2, 2] * plat[i, 2]
    a0 = r0 + x[0] - base[i, 0]
    a1 = r1 + x[1] - base[i, 1]
    a2 = r2 + x[2] - base[i, 2]
    length = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    inv = 1.0 / length if length > 0.0 else 0.0
    n0, n1, n2 = a0 * inv, a1 * inv, a2 * inv
    J[i, 0] = n0
    J[i, 1] = n1
    J[i, 2] = n2
    J[i, 3] = r1 * n2 - r2 * n1
    J[i, 4] = r2 * n0 - r0 * n2
    J[i, 5] = r0 * n1 - r1 * n0
    return r0, r1, r2, n0, n1, n2, length


def _residual(base: Array, plat: Array, lengths: Array, x: Array, R: Array, g: Array) -> float:
    """g_i = ||R p_i + d - b_i|| - l_i (eq. 2.32) into g; returns sum g_i^2."""
    _rotation(x, R)
    cost = 0.0
    for i in range(6):
        s = 0.0
        for k in range(3):
            a = (
                R[k, 0] * plat[i, 0]
                + R[k, 1] * plat[i, 1]
                + R[k, 2] * plat[i, 2]
                + x[k]
                - base[i, k]
            )
            s += a * a
        g[i] = math.sqrt(s) - lengths[i]
        cost += g[i] * g[i]
    return cost


def _pose_jacobian(base: Array, plat: Array, x: Array, R: Array, Jx: Array) -> None:
    """J · diag(I, B) (eqs. 2.15, 2.8) into Jx (6x6)."""
    _rotation(x, R)
    cp, sp = math.cos(x[4]), math.sin(x[4])
    cy, sy = math.cos(x[5]), math.sin(x[5])
    # B of eq. 2.8, columns: d omega / d roll, d pitch, d yaw
    b00, b01 = cp * cy, -sy
    b10, b11 = cp * sy, cy
    b20 = -sp
    for i in range(6):
        r0 = R[0, 0] * plat[i, 0] + R[0, 1] * plat[i, 1] + R[0, 2] * plat[i, 2]
        r1 = R[1, 0] * plat[i, 0] + R[1, 1] * plat[i, 1] + R[1, 2] * plat[i, 2]
        r2 = R[2, 0] * plat[i, 0] + R[2, 1] * plat[i, 1] + R[2, 2] * plat[i, 2]
        a0 = r0 + x[0] - base[i, 0]
        a1 = r1 + x[1] - base[i, 1]
        a2 = r2 + x[2] - base[i, 2]
        length = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        # a zero-length leg (degenerate guess) has no direction: a zero row, so the damped step
        # takes over instead of a ZeroDivisionError (numba raises it like Python)
        inv = 1.0 / length if length > 0.0 else 0.0
        n0, n1, n2 = a0 * inv, a1 * inv, a2 * inv
        c0 = r1 * n2 - r2 * n1
        c1 = r2 * n0 - r0 * n2
        c2 = r0 * n1 - r1 * n0
        Jx[i, 0] = n0
        Jx[i, 1] = n1
        Jx[i, 2] = n2
        Jx[i, 3] = c0 * b00 + c1 * b10 + c2 * b20
        Jx[i, 4] = c0 * b01 + c1 * b11
        Jx[i, 5] = c2


def _solve6(A: Array, b: Array, out: Array) -> bool:
    """Gaussian elimination with partial pivoting of A out = b (A, b destroyed)."""
    n = 6
    for col in range(n):
        piv = col
        best = abs(A[col, col])
        for r in range(col + 1, n):
            if abs(A[r, col]) > best:
                best = abs(A[r, col])
                piv = r
        if not (best > 1e-300):  # NaN reads singular
            return False
        if piv != col:
            for k in range(n):
                A[col, k], A[piv, k] = A[piv, k], A[col, k]
            b[col], b[piv] = b[piv], b[col]
        for r in range(col + 1, n):
            f = A[r, col] / A[col, col]
            if f != 0.0:
                for k in range(col, n):
                    A[r, k] -= f * A[col, k]
                b[r] -= f * b[col]
    for r in range(n - 1, -1, -1):
        s = b[r]
        for k in range(r + 1, n):
            s -= A[r, k] * out[k]
        out[r] = s / A[r, r]
    return bool(np.all(np.isfinite(out)))


def _damped_step(Jx: Array, g: Array, damping: float, A: Array, rhs: Array, step: Array) -> bool:
    """Levenberg-Marquardt step -(Jx^T Jx + lambda s I)^-1 Jx^T g into step."""
    trace = 0.0
    for r in range(6):
        for c in range(6):
            s = 0.0
            for k in range(6):
                s += Jx[k, r] * Jx[k, c]
            A[r, c] = s
        trace += A[r, r]
        t = 0.0
        for k in range(6):
            t -= Jx[k, r] * g[k]
        rhs[r] = t
    scale = trace / 6.0 if trace > 0.0 else 1.0
    for r in range(6):
        A[r, r] += damping * scale
    return _solve6(A, rhs, step)


def fk_newton(
    base: Array, plat: Array, lengths: Array, x: Array, tolerance: float, max_iterations: int
) -> tuple[int, float]:
    """Newton FK in place on x (base-frame pose); returns (updates, max |g_i|)."""
    R = np.empty((3, 3))
    g = np.empty(6)
    g_new = np.empty(6)
    Jx = np.empty((6, 6))
    A = np.empty((6, 6))
    rhs = np.empty(6)
    step = np.empty(6)
    x_new = np.empty(6)
    cost = _residual(base, plat, lengths, x, R, g)
    iterations = 0
    damping = DAMPING_START
    while iterations < max_iterations:
        worst = 0.0
        for i in range(6):
            worst = max(worst, abs(g[i]))
        if math.isnan(cost):
            worst = cost  # max() skips NaN: a NaN leg error must not read as converged
        if worst <= tolerance:
            break
        _pose_jacobian(base, plat, x, R, Jx)
        for r in range(6):
            for c in range(6):
                A[r, c] = Jx[r, c]
            rhs[r] = -g[r]
        ok = _solve6(A, rhs, step)
        if not ok:
            ok = _damped_step(Jx, g, damping, A, rhs, step)
        accepted = False
        for _attempt in range(2):
            alpha = 1.0
            for _ in range(LINE_SEARCH_STEPS):
                for k in range(6):
                    x_new[k] = x[k] + alpha * step[k]
                cost_new = _residual(base, plat, lengths, x_new, R, g_new)
                if ok and math.isfinite(cost_new) and cost_new < cost:
                    accepted = True
                    break
                alpha *= 0.5
            if accepted:
                break
            damping *= 100.0
            ok = _damped_step(Jx, g, damping, A, rhs, step)
        if not accepted:
            break
        for k in range(6):
            x[k] = x_new[k]
            g[k] = g_new[k]
        cost = cost_new
        iterations += 1
    worst = 0.0
    for i in range(6):
        worst = max(worst, abs(g[i]))
    if math.isnan(cost):
        worst = cost
    return iterations, worst


#: the compiled :func:`fk_newton`, or None without numba (the numpy path is faster then)
load_kernel = KernelLoader(
    globals(),
    ("_rotation", "_residual", "_pose_jacobian", "_solve6", "_damped_step"),
    "fk_newton",
    plain_fallback=False,
)
