"""The load identifier's per-cycle work in two compiled kernels (motiond/identification.py).

:func:`identify_step_kernel`: the state-variable filter of the measured pose and leg forces
(every cycle) and, on a sample cycle, the inverse-dynamics regressor of eqs. 4.72-4.80 with
its measured side, accumulated into the normal equations with forgetting.
:func:`identify_solve_kernel`: the posterior ``(Φ^T Φ / σ² + prior)^-1`` (N_THETA², Gauss-Jordan),
the estimate and the residual sum of squares. Plain numpy spends 0.1-0.3 ms per sample in
call overhead on arrays this small; compiled it is a few µs. Valid Python as written (the tests run
it uncompiled against the numpy reference of :class:`~motiond.identification.LoadIdentifier`).
Units SI; poses base frame; actuators 1-6.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from motiond._jit import KernelLoader
from motiond.kinematics._compiled import _leg, _rotation

Array = NDArray[np.float64]

#: parameters θ = [m, s_x, s_y, s_z, f_c, f_u, I_x, I_y, I_z]: f_c the Coulomb friction of
#: the legs whose motion supports it, f_u that of the others (a nuisance parameter, never
#: reported: it keeps their friction out of the load and out of f_c), I the principal inertia
#: about the centre of mass (platform frame)
N_THETA = 9
#: layout of ``params``: filter angular frequency (rad/s), the mass (kg) and centre of mass
#: (m, platform frame) of the second-order moment term (the last accepted load), moving mass
#: per actuator, gravity, viscous damping B,
#: platform radius (the moment rows' scale), friction speed scale v_c, the leg-rate filter's
#: angular frequency (rad/s), the excitation window (s), the least leg speed RMS (m/s) and
#: stroke RMS (m) that support friction
PARAMS_SIZE = 14
#: layout of ``filt``: filtered pose, its rate, its acceleration, forces, their rate (6 each,
#: 0-29); per leg: last length (30), fast length rate (36), the friction's smooth sign of that
#: rate through the pose filter and its rate (42, 48), the reference length (54), windowed sums
#: of rate², length and length² (60, 66, 72, both from the reference); the window's weight (78)
#: and whether the lengths are primed (79)
FILTER_SIZE = 80
#: offsets into ``filt``
F_LENGTH, F_RATE, F_SIGN, F_SIGN_RATE, F_REF = 30, 36, 42, 48, 54
F_SPEED2, F_STROKE1, F_STROKE2, F_WEIGHT, F_PRIMED = 60, 66, 72, 78, 79
#: scratch floats the kernels need
WORK_SIZE = 120


def _finite6(x: Array) -> bool:
    """All six finite (a NaN fails the comparison); a loop, as numba compiles no generator."""
    for k in range(6):  # noqa: SIM110
        if not (abs(x[k]) < math.inf):
            return False
    return True


def identify_step_kernel(
    base: Array,
    plat: Array,
    params: Array,
    filt: Array,
    pose: Array,
    forces: Array,
    h: float,
    sample: bool,
    lam: float,
    info: Array,
    b: Array,
    sums: Array,
    phi: Array,
    y: Array,
    work: Array,
) -> int:
    """One cycle: filter ``pose`` (base frame, m, rad) and ``forces`` (hydraulic, N) by ``h`` s
    (x'' = w² (u - x) - 2 w x', semi-implicit); the legs' lengths at ``pose`` (eq. 2.5),
    their rate (difference, first-order low-pass at ``params[10]``), the friction's smooth sign
    ``tanh(l̇ / v_c)`` of that rate through the same filter as the forces (so the friction
    column carries the forces' lag), and the legs' windowed speed and stroke (the
    excitation). With ``sample``, the regressor ``phi`` (6 x N_THETA) and measured side ``y``
    (6) at the filtered state, then ``info = lam info + phi^T phi``, ``b = lam b + phi^T y``,
    ``sums = [lam yy + y.y, lam n + 6]``. A leg's friction enters column 4 (f_c) when its
    speed RMS and stroke RMS over the window reach ``params[12]``, ``params[13]``, column 5
    (f_u) otherwise.

    Returns -1 (pose not finite or a leg of zero length: nothing changed), -2 (forces not
    finite: nothing changed), 0 (filtered), 1 (filtered and sampled), 2 (filtered; the sample
    was not finite or J was singular: not accumulated).
    """
    if not _finite6(pose):
        return -1
    if not _finite6(forces):
        return -2
    R = work[0:9].reshape((3, 3))
    J = work[9:45].reshape((6, 6))
    lengths = work[84:90]
    _rotation(pose, R)
    for i in range(6):
        length = _leg(base, plat, pose, R, i, J)[6]
        if not (length > 0.0):
            return -1
        lengths[i] = length
    w = params[0]
    for k in range(6):
        a = (pose[k] - filt[k]) * (w * w) - (2.0 * w) * filt[6 + k]
        filt[12 + k] = a
        filt[6 + k] += h * a
        filt[k] += h * filt[6 + k]
        filt[24 + k] += h * (w * w * (forces[k] - filt[18 + k]) - 2.0 * w * filt[24 + k])
        filt[18 + k] += h * filt[24 + k]
    vc = params[9]
    if filt[F_PRIMED] == 0.0:  # the first cycle: the legs at rest, the window empty
        for i in range(6):
            filt[F_LENGTH + i] = lengths[i]
            filt[F_REF + i] = lengths[i]
            filt[F_RATE + i] = 0.0
            filt[F_SIGN + i] = 0.0
            filt[F_SIGN_RATE + i] = 0.0
            filt[F_SPEED2 + i] = 0.0
            filt[F_STROKE1 + i] = 0.0
            filt[F_STROKE2 + i] = 0.0
        filt[F_WEIGHT] = 0.0
        filt[F_PRIMED] = 1.0
    wh = params[10] * h
    smooth = wh / (1.0 + wh)
    decay = math.exp(-h / params[11])
    filt[F_WEIGHT] = decay * filt[F_WEIGHT] + 1.0
    for i in range(6):
        rate = filt[F_RATE + i] + smooth * (
            (lengths[i] - filt[F_LENGTH + i]) / h - filt[F_RATE + i]
        )
        filt[F_RATE + i] = rate
        filt[F_LENGTH + i] = lengths[i]
        sign = math.tanh(rate / vc)
        filt[F_SIGN_RATE + i] += h * (
            w * w * (sign - filt[F_SIGN + i]) - 2.0 * w * filt[F_SIGN_RATE + i]
        )
        filt[F_SIGN + i] += h * filt[F_SIGN_RATE + i]
        d = lengths[i] - filt[F_REF + i]
        filt[F_SPEED2 + i] = decay * filt[F_SPEED2 + i] + rate * rate
        filt[F_STROKE1 + i] = decay * filt[F_STROKE1 + i] + d
        filt[F_STROKE2 + i] = decay * filt[F_STROKE2 + i] + d * d
    if not sample:
        return 0
    ma, g, visc, radius = params[5], params[6], params[7], params[8]
    speed_min, stroke_min = params[12], params[13]
    weight = filt[F_WEIGHT]
    p = filt[0:6]
    _rotation(p, R)
    cp, sp = math.cos(p[4]), math.sin(p[4])
    cy, sy = math.cos(p[5]), math.sin(p[5])
    rd, pd, yd = filt[9], filt[10], filt[11]
    ra, pa, ya = filt[15], filt[16], filt[17]
    # omega and alpha from the angle rates (eqs. 2.8, 2.22)
    wx = cp * cy * rd - sy * pd
    wy = cp * sy * rd + cy * pd
    wz = -sp * rd + yd
    ax = cp * cy * ra - sy * pa + (-sp * cy * pd - cp * sy * yd) * rd - cy * yd * pd
    ay = cp * sy * ra + cy * pa + (-sp * sy * pd + cp * cy * yd) * rd - sy * yd * pd
    az = -sp * ra + ya - cp * pd * rd
    vx, vy, vz = filt[6], filt[7], filt[8]
    lx, ly, lz = filt[12], filt[13], filt[14] + g  # a + g e_z
    transmitted = work[45:51]
    tanh_v = work[51:57]
    supported = work[90:96]
    for i in range(6):
        r0, r1, r2, n0, n1, n2, length = _leg(base, plat, p, R, i, J)
        if not (length > 0.0):
            return 2
        # ȧ = v + ω × Rp, l̇ = n · ȧ, (J̇ twist) = n · (ω × (ω × Rp)) + (|ȧ|² - l̇²) / l
        c0 = wy * r2 - wz * r1
        c1 = wz * r0 - wx * r2
        c2 = wx * r1 - wy * r0
        d0, d1, d2 = vx + c0, vy + c1, vz + c2
        ld = n0 * d0 + n1 * d1 + n2 * d2
        e0 = wy * c2 - wz * c1
        e1 = wz * c0 - wx * c2
        e2 = wx * c1 - wy * c0
        jdt = n0 * e0 + n1 * e1 + n2 * e2 + (d0 * d0 + d1 * d1 + d2 * d2 - ld * ld) / length
        l_ddot = (
            jdt
            + J[i, 0] * filt[12]
            + J[i, 1] * filt[13]
            + J[i, 2] * filt[14]
            + J[i, 3] * ax
            + J[i, 4] * ay
            + J[i, 5] * az
        )
        # the force the leg transmits, less the unknown friction (eq. 4.85, moving mass)
        transmitted[i] = filt[18 + i] - visc * ld - ma * (l_ddot + g * n2)
        tanh_v[i] = filt[F_SIGN + i]
        mean = filt[F_STROKE1 + i] / weight
        stroke2 = filt[F_STROKE2 + i] / weight - mean * mean
        supported[i] = (
            1.0
            if filt[F_SPEED2 + i] / weight >= speed_min * speed_min
            and stroke2 >= stroke_min * stroke_min
            else 0.0
        )
    for r in range(6):
        s = 0.0
        t = 0.0
        u = 0.0
        for i in range(6):
            s += J[i, r] * transmitted[i]
            t += J[i, r] * tanh_v[i] * supported[i]
            u += J[i, r] * tanh_v[i] * (1.0 - supported[i])
        y[r] = s
        phi[r, 4] = t
        phi[r, 5] = u
    # y[3:] -= m c × (α × c + ω × (ω × c)), c = R c_p: the moment's term of second order in
    # the centre of mass, from the last accepted load (the first-order one is in θ)
    m_known = params[1]
    c0 = R[0, 0] * params[2] + R[0, 1] * params[3] + R[0, 2] * params[4]
    c1 = R[1, 0] * params[2] + R[1, 1] * params[3] + R[1, 2] * params[4]
    c2 = R[2, 0] * params[2] + R[2, 1] * params[3] + R[2, 2] * params[4]
    q0 = wy * c2 - wz * c1  # ω × c
    q1 = wz * c0 - wx * c2
    q2 = wx * c1 - wy * c0
    t0 = ay * c2 - az * c1 + wy * q2 - wz * q1  # α × c + ω × (ω × c)
    t1 = az * c0 - ax * c2 + wz * q0 - wx * q2
    t2 = ax * c1 - ay * c0 + wx * q1 - wy * q0
    y[3] -= m_known * (c1 * t2 - c2 * t1)
    y[4] -= m_known * (c2 * t0 - c0 * t2)
    y[5] -= m_known * (c0 * t1 - c1 * t0)
    # inertia columns: I_b α + ω × I_b ω with I_b = R diag(I) R^T is, for each principal
    # axis r_k = R e_k, I_k [r_k (r_k · α) + (r_k · ω) (ω × r_k)]
    for k in range(3):
        r0, r1, r2 = R[0, k], R[1, k], R[2, k]
        ra_ = r0 * ax + r1 * ay + r2 * az
        rw = r0 * wx + r1 * wy + r2 * wz
        phi[0, 6 + k] = 0.0
        phi[1, 6 + k] = 0.0
        phi[2, 6 + k] = 0.0
        phi[3, 6 + k] = r0 * ra_ + rw * (wy * r2 - wz * r1)
        phi[4, 6 + k] = r1 * ra_ + rw * (wz * r0 - wx * r2)
        phi[5, 6 + k] = r2 * ra_ + rw * (wx * r1 - wy * r0)
    # force rows [a + g e_z, ([α]x + [ω]x²) R], moment rows [0, -[a + g e_z]x R]
    K = work[66:75].reshape((3, 3))  # [α]x + [ω]x² = [α]x + ω ω^T - |ω|² I
    ww = wx * wx + wy * wy + wz * wz
    K[0, 0] = wx * wx - ww
    K[0, 1] = -az + wx * wy
    K[0, 2] = ay + wx * wz
    K[1, 0] = az + wy * wx
    K[1, 1] = wy * wy - ww
    K[1, 2] = -ax + wy * wz
    K[2, 0] = -ay + wz * wx
    K[2, 1] = ax + wz * wy
    K[2, 2] = wz * wz - ww
    L = work[75:84].reshape((3, 3))  # -[a + g e_z]x
    L[0, 0] = 0.0
    L[0, 1] = lz
    L[0, 2] = -ly
    L[1, 0] = -lz
    L[1, 1] = 0.0
    L[1, 2] = lx
    L[2, 0] = ly
    L[2, 1] = -lx
    L[2, 2] = 0.0
    phi[0, 0] = lx
    phi[1, 0] = ly
    phi[2, 0] = lz
    for r in range(3):
        phi[3 + r, 0] = 0.0
        for c in range(3):
            phi[r, 1 + c] = K[r, 0] * R[0, c] + K[r, 1] * R[1, c] + K[r, 2] * R[2, c]
            phi[3 + r, 1 + c] = L[r, 0] * R[0, c] + L[r, 1] * R[1, c] + L[r, 2] * R[2, c]
    inv_radius = 1.0 / radius
    for r in range(3, 6):
        y[r] *= inv_radius
        for c in range(N_THETA):
            phi[r, c] *= inv_radius
    finite = True
    for r in range(6):
        if not (abs(y[r]) < math.inf):
            finite = False
        for c in range(N_THETA):
            if not (abs(phi[r, c]) < math.inf):
                finite = False
    if not finite:
        return 2
    yy = 0.0
    for r in range(6):
        yy += y[r] * y[r]
    for r in range(N_THETA):
        s = 0.0
        for k in range(6):
            s += phi[k, r] * y[k]
        b[r] = lam * b[r] + s
        for c in range(N_THETA):
            s = 0.0
            for k in range(6):
                s += phi[k, r] * phi[k, c]
            info[r, c] = lam * info[r, c] + s
    sums[0] = lam * sums[0] + yy
    sums[1] = lam * sums[1] + 6.0
    return 1


def identify_solve_kernel(
    info: Array,
    b: Array,
    sums: Array,
    prior_info: Array,
    prior_mean: Array,
    noise: float,
    theta: Array,
    cov0: Array,
    work: Array,
) -> float:
    """The posterior mean ``theta`` and covariance ``cov0 = (info / noise² + diag(prior_info))^-1``
    (N_THETA x N_THETA, Gauss-Jordan with partial pivoting), ``rhs = b / noise² + prior_info prior_mean``.

    Returns the residual sum of squares ``yy - 2 θ·b + θ^T info θ`` (N²), or -1.0 when the
    matrix is singular (theta and cov0 then undefined).
    """
    n = N_THETA
    inv_n2 = 1.0 / (noise * noise)
    A = work[0 : n * n].reshape((n, n))
    rhs = work[n * n : n * n + n]
    for r in range(n):
        for c in range(n):
            A[r, c] = info[r, c] * inv_n2
            cov0[r, c] = 1.0 if r == c else 0.0
        A[r, r] += prior_info[r]
        rhs[r] = b[r] * inv_n2 + prior_info[r] * prior_mean[r]
    for col in range(n):
        piv = col
        best = abs(A[col, col])
        for r in range(col + 1, n):
            if abs(A[r, col]) > best:
                best = abs(A[r, col])
                piv = r
        if not (best > 1e-300):
            return -1.0
        if piv != col:
            for k in range(n):
                A[col, k], A[piv, k] = A[piv, k], A[col, k]
                cov0[col, k], cov0[piv, k] = cov0[piv, k], cov0[col, k]
        d = 1.0 / A[col, col]
        for k in range(n):
            A[col, k] *= d
            cov0[col, k] *= d
        for r in range(n):
            if r != col:
                f = A[r, col]
                if f != 0.0:
                    for k in range(n):
                        A[r, k] -= f * A[col, k]
                        cov0[r, k] -= f * cov0[col, k]
    for r in range(n):
        s = 0.0
        for c in range(n):
            s += cov0[r, c] * rhs[c]
        theta[r] = s
    rss: float = sums[0]
    for r in range(n):
        rss -= 2.0 * theta[r] * b[r]
        s = 0.0
        for c in range(n):
            s += info[r, c] * theta[c]
        rss += theta[r] * s
    if not (abs(rss) < math.inf):
        return -1.0
    return rss


#: the compiled kernels (or the plain ones without numba)
load_step_kernel = KernelLoader(
    globals(), ("_rotation", "_leg", "_finite6"), "identify_step_kernel"
)
load_solve_kernel = KernelLoader(globals(), (), "identify_solve_kernel")
