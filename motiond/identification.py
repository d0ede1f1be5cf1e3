"""Online identification of the moving load: mass, centre of mass, inertia and Coulomb friction.

The platform's Newton-Euler equations (eqs. 4.72-4.80) are linear in the mass m and in the
first moment s = m c (c the centre of mass from the platform origin, platform frame). With
the hydraulic leg forces measured through the pressures, ``f = P_c A - P_s a`` (eq. 3.63),
the force each leg transmits to the platform is

    F = f - B l̇ - m_a (l̈ + g n_z) - f_c tanh(l̇ / v_c)          (eq. 4.85, the moving mass)

and ``J^T F = D acc + E`` (eq. 4.78) gives six equations per sample in θ = [m, s_x, s_y,
s_z, f_c, f_u, I_x, I_y, I_z] (docs/control.md, "Identification and robustness"):

    [a + g e_z ,  ([α]x + [ω]x²) R ,  J^T (σ e),  J^T (σ (1 - e)),  0  ]     force rows (N)
    [0         , -[a + g e_z]x R   ,  ...                         ,  Γ  ] θ = J^T F_known - m c × (α × c + ω × (ω × c))

(moment rows, divided by the platform radius to be in N like the force rows), Γ's column k
``r_k (r_k · α) + (r_k · ω) (ω × r_k)`` with r_k = R e_k: I_b α + ω × I_b ω for I_b = R diag(I)
R^T, the principal inertia about the centre of mass in the platform frame. The moment's term
of second order in the centre of mass (c = R c_p, base frame) comes from the last accepted
load. The inertia needs angular acceleration (the identify maneuver's ~1 rad/s²; the tour's
~0.01 rad/s² leave it at its prior): it is **identified** when its standard deviations are
below INERTIA_STD_LIMIT of it, otherwise the applied inertia is the configured shape scaled
with the mass. f_c is one Coulomb friction for all six legs.
σ_i is leg i's smooth sign tanh(l̇_i / v_c) of a fast leg rate (the length difference through
a LEG_RATE_HZ low-pass) passed through the same filter as the forces (tanh of the filtered
rate does not commute with the filter and biased f_c low at 1-3 Hz). e_i is 1 while leg i's
speed RMS and stroke RMS over EXCITATION_TIME reach FRICTION_SPEED_MIN and
FRICTION_STROKE_MIN: only those legs inform f_c; the others' friction goes to f_u, a nuisance
parameter never reported, so that it biases neither the load nor f_c.

Pose, twist and acceleration come from the measured pose (forward kinematics) through a
second-order state-variable filter (``cutoff_hz``, critically damped), and the forces through
the same filter, so that both sides carry the same lag. Every ``decimation`` cycles one sample
enters recursive least squares in information form (normal equations with exponential
forgetting, time constant ``memory_s``) with a Gaussian prior at the configured load; every
``SOLVE_EVERY`` samples it is solved, on a cycle of its own. The
estimate is **accepted** only when the data support it, **rejected** with the reason otherwise:

- excitation too low: a posterior standard deviation above its limit (mass, horizontal centre
  of mass, friction). At rest the legs do not move, friction cannot be told apart from the
  load (a real seal sticks anywhere within ±f_c), and the friction's column is zero: rejected.
  The friction's limit rejects only while no friction has been accepted yet; after one, the
  friction is **held** (``LoadEstimate.friction_status``) and the load can still be accepted;
- residual too large: the RMS of the equations' residual above ``RESIDUAL_LIMIT`` N (a leg on
  a stop, a fault, a load the model does not describe);
- implausible: a mass outside 0.3-3 x the configured one or a centre of mass beyond 0.3 m.

The covariance is ``σ² (Φ^T Φ + prior)^-1`` with σ² the measured residual variance (at least
the assumed noise) times the samples' correlation length (the filter makes neighbouring samples
alike: ``sample rate / (2 cutoff)``); a standard deviation is never reported above the prior's
(a parameter the data do not inform keeps its prior). Units SI; poses base frame; actuators 1-6.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from motiond import _identification as _kernels
from motiond.kinematics.dynamics import RigidBody, _leg_rates
from motiond.kinematics.rotation import euler_rate_matrix, euler_rate_matrix_dot
from motiond.kinematics.stewart import Geometry, jacobian_from_legs, leg_state

Array = NDArray[np.float64]

#: the parameters, in order (the last: the friction of the legs whose motion does not
#: support an estimate, a nuisance parameter never reported)
PARAMETERS = (
    "mass", "first_moment_x", "first_moment_y", "first_moment_z", "friction",
    "friction_unsupported", "inertia_x", "inertia_y", "inertia_z",
)  # fmt: skip
N_THETA = _kernels.N_THETA
#: assumed noise of one equation (N): pressure noise through J^T, acceleration noise
NOISE = 30.0
#: the RMS residual (N) above which the model is taken not to fit
RESIDUAL_LIMIT = 150.0
#: accepted when the standard deviations are below these: mass (fraction), c_x and c_y (m),
#: friction (N)
MASS_STD_LIMIT = 0.012
COM_STD_LIMIT = 0.006
FRICTION_STD_LIMIT = 60.0
#: the principal inertia is identified (applied instead of the scaled configured one) when
#: each standard deviation is below this fraction of its value and each value is within
#: INERTIA_PLAUSIBLE times the configured one
INERTIA_STD_LIMIT = 0.10
INERTIA_PLAUSIBLE = (0.3, 3.0)
#: the least time (s) of samples before any verdict
MIN_TIME = 0.5
#: samples between two solutions
SOLVE_EVERY = 5
#: speed scale (m/s) of the friction's smooth sign in the regressor
FRICTION_VELOCITY = 0.005
#: the leg rate for the friction's sign: the difference of the lengths through a first-order
#: low-pass at this frequency (Hz; 3° of lag at 3 Hz)
LEG_RATE_HZ = 50.0
#: a leg's friction is estimated (column f_c) only while its speed RMS and its stroke RMS
#: over the last EXCITATION_TIME s (exponential window) reach these (m/s, m): below them a
#: seal's friction is not what tanh(l̇/v_c) says (sticking, the smooth sign's linear part)
EXCITATION_TIME = 1.0
FRICTION_SPEED_MIN = 0.02
FRICTION_STROKE_MIN = 0.002


#: why an estimate is not accepted (``LoadEstimate.reason_code``); 0: accepted
REASONS = (
    "",
    "not enough data yet",
    "singular information matrix",
    "residual too large",
    "excitation too low: friction",
    "excitation too low: mass",
    "excitation too low: centre of mass",
    "implausible",
)


def reason_text(code: int, value: float, mass: float, com: Array) -> str:
    """The words of reason ``code`` with the number it names (``value``: N, kg or m) and
    the estimate (``mass`` kg, ``com`` m, platform frame) for ``implausible``."""
    if code == 3:
        return (
            f"residual too large: {value:.0f} N RMS > {RESIDUAL_LIMIT:.0f} N "
            "(the model does not fit the data)"
        )
    if code == 4:
        return (
            f"excitation too low: friction ±{value:.0f} N > ±{FRICTION_STD_LIMIT:.0f} N (the "
            "legs have not moved enough to tell friction from load)"
        )
    if code == 5:
        return f"excitation too low: mass ±{value:.1f} kg"
    if code == 6:
        return f"excitation too low: centre of mass ±{100 * value:.1f} cm"
    if code == 7:
        c = [round(float(x), 3) for x in com]
        return f"implausible: {mass:.0f} kg, centre of mass {c} m"
    return REASONS[code] if 0 <= code < len(REASONS) else "unknown"


#: what ``LoadEstimate.friction_status`` can be
FRICTION_STATUSES = ("none", "estimated", "held")


def friction_text(status: str, friction_std: float, speed: Array, stroke: Array) -> str:
    """``status`` (FRICTION_STATUSES) with why this solution's friction is not accepted (not
    for ``estimated``): its one-sigma ``friction_std`` (N) against FRICTION_STD_LIMIT and the
    legs whose speed RMS (``speed``, m/s) or stroke RMS (``stroke``, m) over the excitation
    window is below what supports friction (NaN speeds: no solution yet)."""
    if status == "estimated" or not (friction_std > FRICTION_STD_LIMIT):
        return status
    words = f"{status}: friction ±{friction_std:.0f} N > ±{FRICTION_STD_LIMIT:.0f} N"
    low = [
        i for i in range(6)
        if not (speed[i] >= FRICTION_SPEED_MIN and stroke[i] >= FRICTION_STROKE_MIN)
        and math.isfinite(speed[i]) and math.isfinite(stroke[i])
    ]  # fmt: skip
    if low:
        slow = min(low, key=lambda i: float(speed[i]))
        words += (
            f"; legs {', '.join(str(i + 1) for i in low)} below "
            f"{1e3 * FRICTION_SPEED_MIN:.0f} mm/s or {1e3 * FRICTION_STROKE_MIN:.0f} mm RMS "
            f"over {EXCITATION_TIME:g} s (leg {slow + 1}: {1e3 * speed[slow]:.1f} mm/s, "
            f"{1e3 * stroke[slow]:.1f} mm)"
        )
    return words


def _skew(v: Array) -> Array:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@dataclass(slots=True)
class LoadEstimate:
    """The identifier's latest solution and verdict (SI; centre of mass in the platform frame).

    ``status``: ``collecting``, ``accepted`` or ``rejected``; ``reason`` says why when not
    accepted. ``mass_std`` etc. are one standard deviation. ``accepted_*``: the last accepted
    values (what the controller applies), the configured ones until the first acceptance.
    """

    status: str = "collecting"
    reason: str = "not enough data yet"
    reason_code: int = 1  # index into REASONS (reason is reason_text of it)
    reason_value: float = math.nan  # the number the reason names
    mass: float = math.nan
    mass_std: float = math.nan
    com: Array = field(default_factory=lambda: np.full(3, math.nan))
    com_std: Array = field(default_factory=lambda: np.full(3, math.nan))
    friction: float = math.nan
    friction_std: float = math.nan
    residual: float = math.nan
    samples: int = 0
    accepted_mass: float = math.nan
    accepted_com: Array = field(default_factory=lambda: np.zeros(3))
    accepted_friction: float = 0.0
    accepted_at: float = math.nan  # s of samples when first accepted
    #: principal inertia about the centre of mass (kg m², platform frame) and its one sigma
    inertia: Array = field(default_factory=lambda: np.full(3, math.nan))
    inertia_std: Array = field(default_factory=lambda: np.full(3, math.nan))
    #: the last identified inertia; NaN until one is (the configured shape scaled with the
    #: mass applies until then)
    accepted_inertia: Array = field(default_factory=lambda: np.full(3, math.nan))
    #: one of FRICTION_STATUSES: ``none`` (no friction estimate accepted yet), ``estimated``
    #: (the accepted friction is from data that support it), ``held`` (the recent data do not
    #: support a new one: the last accepted friction stays)
    friction_status: str = "none"
    #: each leg's speed RMS (m/s) and stroke RMS (m) over the excitation window, at the solve
    leg_speed: Array = field(default_factory=lambda: np.full(6, math.nan))
    leg_stroke: Array = field(default_factory=lambda: np.full(6, math.nan))

    @property
    def friction_text(self) -> str:
        """``friction_status``, with ``: <why>`` unless ``estimated``."""
        return friction_text(self.friction_status, self.friction_std, self.leg_speed,
                             self.leg_stroke)  # fmt: skip


class LoadIdentifier:
    """Recursive least squares on the inverse-dynamics regressor (see the module docstring).

    ``update(pose, forces, dt, moving)`` once per control cycle with the measured base-frame
    pose and hydraulic forces ``P_c A - P_s a``; ``moving`` False (isolation closed, a failed
    FK) skips the sample and restarts the filter. ``reset()`` forgets everything (a new
    occupant: after parking).
    """

    __slots__ = (
        "_acc",
        "_b",
        "_base",
        "_body",
        "_cov0",
        "_cycle",
        "_damping",
        "_decimation",
        "_elapsed",
        "_f",
        "_filt",
        "_fv",
        "_geometry",
        "_have",
        "_info",
        "_lambda",
        "_p",
        "_params",
        "_pending",
        "_phi",
        "_plat",
        "_prior_diag",
        "_prior_info",
        "_prior_mean",
        "_prior_sd",
        "_pv",
        "_radius",
        "_solve_kernel",
        "_step_kernel",
        "_sums",
        "_theta",
        "_w",
        "_work",
        "_y",
        "compiled",
        "cutoff_hz",
        "estimate",
        "period",
    )

    def __init__(
        self,
        geometry: Geometry,
        body: RigidBody,
        viscous_damping: float,
        period: float,
        *,
        cutoff_hz: float = 5.0,
        decimation: int = 10,
        memory_s: float = 30.0,
        platform_radius: float = 0.5,
        compiled: bool = True,
    ) -> None:
        """``compiled``: the kernels of :mod:`motiond._identification` (compiled by numba where
        it is installed); False: the numpy reference (the same arithmetic, 0.1-0.3 ms per
        sample in call overhead), kept for the tests and the benchmark."""
        self._geometry = geometry
        self._body = body
        self._damping = viscous_damping
        self.period = period
        self.cutoff_hz = cutoff_hz
        self._w = 2.0 * math.pi * cutoff_hz
        self._decimation = max(int(decimation), 1)
        self._lambda = math.exp(-self._decimation * period / memory_s)
        self._radius = platform_radius
        m = body.mass
        inertia = np.asarray(body.inertia, dtype=np.float64)
        self._prior_mean = np.array([m, *(m * body.com_offset), 0.0, 0.0, *inertia])
        # prior (1 sigma): ±50 % of the mass, ±0.2 m of centre of mass, ±1000 N of friction,
        # ±50 % of the configured inertia
        self._prior_sd = np.array(
            [0.5 * m, 0.2 * m, 0.2 * m, 0.2 * m, 1000.0, 1000.0, *(0.5 * inertia)]
        )
        self._prior_diag = 1.0 / self._prior_sd**2
        self._prior_info = np.diag(self._prior_diag)
        # filter state: pose, its rate and acceleration, forces and their rate (views of one
        # array, which the kernel works on)
        self._filt = np.zeros(_kernels.FILTER_SIZE)
        self._p = self._filt[0:6]
        self._pv = self._filt[6:12]
        self._acc = self._filt[12:18]
        self._f = self._filt[18:24]
        self._fv = self._filt[24:30]
        self._info = np.zeros((N_THETA, N_THETA))
        self._b = np.zeros(N_THETA)
        self._sums = np.zeros(2)  # forgotten sums of y.y and of the number of equations
        self._phi = np.zeros((6, N_THETA))
        self._y = np.zeros(6)
        self._theta = np.zeros(N_THETA)
        self._cov0 = np.zeros((N_THETA, N_THETA))
        self._work = np.zeros(_kernels.WORK_SIZE)
        self._base = np.ascontiguousarray(geometry.base_joints, dtype=np.float64)
        self._plat = np.ascontiguousarray(geometry.platform_joints, dtype=np.float64)
        self._params = np.array(
            [self._w, m, *body.com_offset, body.moving_mass, body.gravity, viscous_damping,
             platform_radius, FRICTION_VELOCITY, 2.0 * math.pi * LEG_RATE_HZ, EXCITATION_TIME,
             FRICTION_SPEED_MIN, FRICTION_STROKE_MIN]
        )  # fmt: skip
        self.compiled = compiled
        self._step_kernel = _kernels.load_step_kernel() if compiled else None
        self._solve_kernel = _kernels.load_solve_kernel() if compiled else None
        self._have = False
        self._pending = False
        self._cycle = 0
        self._elapsed = 0.0
        self.estimate = LoadEstimate()
        self.estimate.accepted_mass = m
        self.estimate.accepted_com[:] = body.com_offset

    @property
    def solve_period(self) -> float:
        """Seconds between two solutions."""
        return SOLVE_EVERY * self._decimation * self.period

    def reset(self) -> None:
        """Forget the data and the accepted estimate (back to the configured load)."""
        self._info[:] = 0.0
        self._b[:] = 0.0
        self._sums[:] = 0.0
        self._have = False
        self._pending = False
        self._elapsed = 0.0
        self.estimate = LoadEstimate()
        self.estimate.accepted_mass = self._body.mass
        self.estimate.accepted_com[:] = self._body.com_offset
        self._params[1] = self._body.mass
        self._params[2:5] = self._body.com_offset

    def update(self, pose: Array, forces: Array, dt: float, moving: bool) -> bool:
        """One cycle; returns True when a new solution was computed (every ``SOLVE_EVERY``
        samples, i.e. every ``SOLVE_EVERY x decimation`` cycles). A pose or force that is
        not finite is never used: a bad pose restarts the filter, bad forces skip the cycle."""
        kernel = self._step_kernel
        if kernel is None:
            return self._update_numpy(pose, forces, dt, moving)
        if not moving or not (dt > 0.0):
            self._have = False
            return False
        if not self._have:
            return self._start(pose, forces)
        h = min(dt, 0.1)
        cycle = self._cycle + 1
        elapsed = self._elapsed + h
        phase = cycle % self._decimation
        solve = phase == self._decimation // 2 and self._pending
        # the filter's start transient (~2.5 time constants) is not used
        sample = not solve and phase == 0 and elapsed >= 5.0 / self.cutoff_hz / 2.0
        code = kernel(
            self._base, self._plat, self._params, self._filt, pose, forces, h, sample,
            self._lambda, self._info, self._b, self._sums, self._phi, self._y, self._work,
        )  # fmt: skip
        if code == -1:
            self._have = False
            return False
        if code == -2:
            return False
        self._cycle, self._elapsed = cycle, elapsed
        if solve:
            # the solution on a cycle of its own, half a sample period after every
            # SOLVE_EVERY-th sample: the two costs never fall in the same cycle
            self._pending = False
            self._solve()
            return True
        if code == 1:
            self.estimate.samples += 1
            if self.estimate.samples % SOLVE_EVERY == 0:
                self._pending = True
        return False

    def _start(self, pose: Array, forces: Array) -> bool:
        """The filter starts at the first finite pose and forces, at rest."""
        if not np.all(np.isfinite(pose)) or not np.all(np.isfinite(forces)):
            return False
        self._p[:] = pose
        self._pv[:] = 0.0
        self._f[:] = forces
        self._fv[:] = 0.0
        self._filt[_kernels.F_PRIMED] = 0.0  # the legs' rates and window start next cycle
        self._have = True
        self._cycle = 0
        return False

    def _update_numpy(self, pose: Array, forces: Array, dt: float, moving: bool) -> bool:
        """:meth:`update` in numpy (the reference the kernel is tested against)."""
        if not moving or not (dt > 0.0) or not np.all(np.isfinite(pose)):
            self._have = False
            return False
        if not np.all(np.isfinite(forces)):
            return False
        if not self._have:
            return self._start(pose, forces)
        lengths = leg_state(self._geometry, pose).lengths
        if not np.all(lengths > 0.0):
            self._have = False
            return False
        # critically damped second-order filter: x'' = w^2 (u - x) - 2 w x' (semi-implicit)
        w = self._w
        h = min(dt, 0.1)
        self._acc[:] = pose
        self._acc -= self._p
        self._acc *= w * w
        self._acc -= (2.0 * w) * self._pv
        self._pv += h * self._acc
        self._p += h * self._pv
        self._fv += h * (w * w * (forces - self._f) - 2.0 * w * self._fv)
        self._f += h * self._fv
        self._legs(lengths, h)
        self._cycle += 1
        self._elapsed += h
        phase = self._cycle % self._decimation
        if phase == self._decimation // 2 and self._pending:
            self._pending = False
            self._solve()
            return True
        if phase != 0 or self._elapsed < 5.0 / self.cutoff_hz / 2.0:
            return False
        y = self._sample()
        if y is None:
            return False
        lam = self._lambda
        phi = self._phi
        self._info *= lam
        self._info += phi.T @ phi
        self._b *= lam
        self._b += phi.T @ y
        self._sums[0] = lam * self._sums[0] + float(y @ y)
        self._sums[1] = lam * self._sums[1] + 6.0
        self.estimate.samples += 1
        if self.estimate.samples % SOLVE_EVERY == 0:
            self._pending = True
        return False

    def _legs(self, lengths: Array, h: float) -> None:
        """The legs' rate (difference through a first-order low-pass at LEG_RATE_HZ), the
        friction's smooth sign of it through the pose filter, and the excitation window's
        sums (numpy reference of the kernel's part)."""
        k, f, w = _kernels, self._filt, self._w
        if f[k.F_PRIMED] == 0.0:
            f[k.F_RATE : k.F_WEIGHT + 1] = 0.0
            f[k.F_LENGTH : k.F_LENGTH + 6] = lengths
            f[k.F_REF : k.F_REF + 6] = lengths
            f[k.F_PRIMED] = 1.0
        wh = 2.0 * math.pi * LEG_RATE_HZ * h
        decay = math.exp(-h / EXCITATION_TIME)
        f[k.F_WEIGHT] = decay * f[k.F_WEIGHT] + 1.0
        rate = f[k.F_RATE : k.F_RATE + 6]
        rate += wh / (1.0 + wh) * ((lengths - f[k.F_LENGTH : k.F_LENGTH + 6]) / h - rate)
        f[k.F_LENGTH : k.F_LENGTH + 6] = lengths
        sign, sign_rate = f[k.F_SIGN : k.F_SIGN + 6], f[k.F_SIGN_RATE : k.F_SIGN_RATE + 6]
        sign_rate += h * (w * w * (np.tanh(rate / FRICTION_VELOCITY) - sign) - 2.0 * w * sign_rate)
        sign += h * sign_rate
        d = lengths - f[k.F_REF : k.F_REF + 6]
        for start, value in ((k.F_SPEED2, rate * rate), (k.F_STROKE1, d), (k.F_STROKE2, d * d)):
            f[start : start + 6] *= decay
            f[start : start + 6] += value

    def excitation(self) -> tuple[Array, Array]:
        """Each leg's speed RMS (m/s) and stroke RMS (m) over the excitation window."""
        k, f = _kernels, self._filt
        weight = max(float(f[k.F_WEIGHT]), 1.0)
        speed = np.sqrt(f[k.F_SPEED2 : k.F_SPEED2 + 6] / weight)
        mean = f[k.F_STROKE1 : k.F_STROKE1 + 6] / weight
        stroke = np.sqrt(np.maximum(f[k.F_STROKE2 : k.F_STROKE2 + 6] / weight - mean * mean, 0.0))
        return speed, stroke

    def _supported(self) -> Array:
        """1 for each leg whose motion supports a friction estimate (kernel's comparison)."""
        k, f = _kernels, self._filt
        weight = f[k.F_WEIGHT]
        mean = f[k.F_STROKE1 : k.F_STROKE1 + 6] / weight
        stroke2 = f[k.F_STROKE2 : k.F_STROKE2 + 6] / weight - mean * mean
        speed2 = f[k.F_SPEED2 : k.F_SPEED2 + 6] / weight
        ok = (speed2 >= FRICTION_SPEED_MIN**2) & (stroke2 >= FRICTION_STROKE_MIN**2)
        return np.asarray(ok, dtype=np.float64)

    def _sample(self) -> Array | None:
        """The regressor into ``_phi`` and the measured side; None if J is singular."""
        body, p, v, a = self._body, self._p, self._pv, self._acc
        legs = leg_state(self._geometry, p)
        J = jacobian_from_legs(legs)
        R = legs.rotation
        Bm = euler_rate_matrix(p[3], p[4], p[5])
        omega = Bm @ v[3:]
        alpha = Bm @ a[3:] + euler_rate_matrix_dot(p[3], p[4], p[5], v[4], v[5]) @ v[3:]
        twist = np.concatenate([v[:3], omega])
        acc = np.concatenate([a[:3], alpha])
        _, l_dot, jdot_twist = _leg_rates(legs, twist)
        l_ddot = J @ acc + jdot_twist
        g = body.gravity
        transmitted = (
            self._f - self._damping * l_dot - body.moving_mass * (l_ddot + g * legs.units[:, 2])
        )
        y = J.T @ transmitted
        c = R @ self._params[2:5]  # the last accepted centre of mass, base frame
        y[3:] -= self._params[1] * np.cross(
            c, np.cross(alpha, c) + np.cross(omega, np.cross(omega, c))
        )
        lin = a[:3].copy()
        lin[2] += g
        phi = self._phi
        phi[:3, 0] = lin
        phi[3:, 0] = 0.0
        wx = _skew(omega)
        phi[:3, 1:4] = (_skew(alpha) + wx @ wx) @ R
        phi[3:, 1:4] = -_skew(lin) @ R
        sign = self._filt[_kernels.F_SIGN : _kernels.F_SIGN + 6]
        supported = self._supported()
        phi[:, 4] = J.T @ (sign * supported)
        phi[:, 5] = J.T @ (sign * (1.0 - supported))
        phi[:3, 6:9] = 0.0
        for k in range(3):
            r = R[:, k]
            phi[3:, 6 + k] = r * float(r @ alpha) + float(r @ omega) * np.cross(omega, r)
        phi[3:] /= self._radius
        y[3:] /= self._radius
        if not np.all(np.isfinite(phi)) or not np.all(np.isfinite(y)):
            return None
        return np.asarray(y)

    def _solve(self) -> None:
        est = self.estimate
        theta, cov0 = self._theta, self._cov0
        if self._solve_kernel is not None:
            rss = float(
                self._solve_kernel(
                    self._info, self._b, self._sums, self._prior_diag, self._prior_mean,
                    NOISE, theta, cov0, self._work,
                )
            )  # fmt: skip
            if rss == -1.0:
                self._verdict(2, math.nan)
                return
        else:
            info = self._info / NOISE**2 + self._prior_info
            rhs = self._b / NOISE**2 + self._prior_info @ self._prior_mean
            try:
                cov0[:] = np.linalg.inv(info)
            except np.linalg.LinAlgError:
                self._verdict(2, math.nan)
                return
            theta[:] = cov0 @ rhs
            rss = (
                float(self._sums[0])
                - 2.0 * float(theta @ self._b)
                + float(theta @ self._info @ theta)
            )
        dof = max(float(self._sums[1]) - N_THETA, 1.0)
        variance = max(rss / dof, 0.0)
        residual = math.sqrt(variance)
        correlation = max(1.0 / (self._decimation * self.period) / (2.0 * self.cutoff_hz), 1.0)
        scale = max(variance / NOISE**2, 1.0) * correlation
        # one sigma, never above the prior's: the correlation scale is the data's, and a
        # parameter the data do not inform keeps its prior
        std = [
            min(math.sqrt(max(float(cov0[k, k]) * scale, 0.0)), float(self._prior_sd[k]))
            for k in range(N_THETA)
        ]
        mass = float(theta[0])
        est.mass, est.mass_std = mass, std[0]
        safe_mass = mass if mass > 1e-6 else 1e-6
        for k in range(3):
            est.com[k] = theta[1 + k] / safe_mass
            est.com_std[k] = std[1 + k] / safe_mass
        est.friction, est.friction_std = float(theta[4]), std[4]
        est.inertia[:] = theta[6:9]
        est.inertia_std[:] = std[6:9]
        est.residual = residual
        est.leg_speed[:], est.leg_stroke[:] = self.excitation()
        configured = self._body.mass
        com_std = max(est.com_std[0], est.com_std[1])
        friction_ok = est.friction_std <= FRICTION_STD_LIMIT
        code, value = 0, math.nan
        if self._elapsed < MIN_TIME:
            code = 1
        elif not (residual <= RESIDUAL_LIMIT):
            code, value = 3, residual
        elif not friction_ok and est.friction_status == "none":
            # nothing to hold: the load cannot be told from friction
            code, value = 4, est.friction_std
        elif not (est.mass_std <= MASS_STD_LIMIT * abs(safe_mass)):
            code, value = 5, est.mass_std
        elif not (com_std <= COM_STD_LIMIT):
            code, value = 6, com_std
        elif not (0.3 * configured <= mass <= 3.0 * configured) or not (
            math.sqrt(est.com[0] ** 2 + est.com[1] ** 2 + est.com[2] ** 2) <= 0.3
        ):
            code = 7
        self._verdict(code, value, friction_ok)

    def _verdict(self, code: int, value: float, friction_ok: bool = False) -> None:
        est = self.estimate
        est.reason_code, est.reason_value = code, value
        if not friction_ok and code not in (1, 2) and est.friction_status == "estimated":
            est.friction_status = "held"
        if code == 0:
            if est.status != "accepted" and math.isnan(est.accepted_at):
                est.accepted_at = self._elapsed
            est.status, est.reason = "accepted", ""
            est.accepted_mass = est.mass
            est.accepted_com[:] = est.com
            self._params[1] = est.mass  # the second-order moment term of the next samples
            self._params[2:5] = est.com
            lo, hi = INERTIA_PLAUSIBLE
            configured = self._body.inertia
            if np.all(est.inertia_std <= INERTIA_STD_LIMIT * np.abs(est.inertia)) and np.all(
                (lo * configured <= est.inertia) & (est.inertia <= hi * configured)
            ):
                est.accepted_inertia[:] = est.inertia
            if friction_ok:
                est.accepted_friction = max(est.friction, 0.0)
                est.friction_status = "estimated"
            return
        est.status = "collecting" if code == 1 else "rejected"
        est.reason = reason_text(code, value, est.mass, est.com)


#: the identification maneuver (``identify``): per axis x, y, z, roll, pitch, yaw, the
#: amplitude (m, rad) and frequency (Hz) of a sine, all together under a sin² window of
#: MANEUVER_DURATION s (from neutral at rest, back to neutral at rest). Distinct frequencies
#: so that no two axes stay in phase; the tilts move gravity's moment arm (c_x, c_y), the
#: translations give the mass and c_z; leg speeds reach ~0.1 m/s, so friction separates.
MANEUVER_AXES = (
    (0.08, 0.55),
    (0.08, 0.45),
    (0.04, 0.65),
    (math.radians(4.0), 0.5),
    (math.radians(4.0), 0.6),
    (math.radians(6.0), 0.4),
)
MANEUVER_DURATION = 4.0


def maneuver(t: float) -> tuple[Array, Array]:
    """Pose (neutral-relative, m, rad) and its rate of the identification maneuver at ``t`` s
    after its start; neutral at rest before 0 and after MANEUVER_DURATION."""
    pose, rate = np.zeros(6), np.zeros(6)
    if not (0.0 < t < MANEUVER_DURATION):
        return pose, rate
    k = math.pi / MANEUVER_DURATION
    s = math.sin(k * t)
    ds = k * math.cos(k * t)
    for axis, (amplitude, frequency) in enumerate(MANEUVER_AXES):
        w = 2.0 * math.pi * frequency
        pose[axis] = amplitude * math.sin(w * t) * s * s
        rate[axis] = amplitude * (w * math.cos(w * t) * s * s + math.sin(w * t) * 2.0 * s * ds)
    return pose, rate
