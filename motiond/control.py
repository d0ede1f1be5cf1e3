"""The per-actuator valve law (docs/control.md step 7; thesis §4.4).

``thesis``: x = Kp (l_d - l), eq. 4.105, fixed Kp, nothing else.

``full``: a velocity command per actuator, turned into a flow and then a spool position::

    v   = l̇_d + K_v (l_d - l)                         velocity feed-forward + position loop
    Q   = A v + (V/β) Ṗ_d - G (P_c - P_d)             flow feed-forward (continuity, eq. 4.84)
                                                      and pressure feedback (adds damping)
    x   = h^-1(Q; P_c, P_s)                           orifice inverse (eq. 4.90) at the
                                                      measured load pressure

P_d = (f_d + P_s a)/A (eq. 3.63), f_d the force the motion needs (eq. 4.78 with the moving
mass and B l̇_d: the caller's force feed-forward, or the static load). The loop gain is
scheduled per actuator: K_v = margin · 2 ξ_h ω_h (1 + (K_c + G) B/A²), the Routh-Hurwitz bound
of eq. 4.109 in velocity terms (K_v = Kp K_q / A), with ω_h and ξ_h of eq. 4.104 at the
actuator's length and load mass M_i (:meth:`ValveLaw.schedule`). G is chosen so that ξ_h
reaches ``target_damping``: pressure feedback acts as extra leakage K_c + G. With the orifice
inverse at the measured load pressure the valve's own K_c (eq. 4.102) is cancelled, so K_c = 0
there and G supplies all the damping beyond B's. Robustness terms (issue #13): PI position
loop, valve adaptation, design β and a flow disturbance observer on continuity (eq. 4.84),
documented at :func:`valve_law_kernel`. Each term is switchable. Units SI, arrays in
actuator order 1-6. See docs/control.md for the tuning.

The law is one scalar kernel, valid Python as written and compiled with numba; the tests
check it against the vectorised relations of :mod:`motiond.hydraulics`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from motiond._jit import KernelLoader
from motiond.hydraulics import MIN_DROP, ValveCylinder

Array = NDArray[np.float64]

# parameter vector layout of the kernel
(
    P_COEF,
    P_U,
    P_STROKE,
    P_A,
    P_AN,
    P_BETA,
    P_LMIN,
    P_VDEAD,
    P_B,
    P_PT,
    P_KP,
    P_MARGIN,
    P_KVMAX,
    P_XI,
    P_KI,
    P_ADAPT_RATE,
    P_ADAPT_FILTER,
    P_BETA_DESIGN,
    P_OBSERVER_FILTER,
) = range(19)
N_PARAMS = 19
# flag vector layout
F_FULL, F_VFF, F_QFF, F_LPC, F_PFB, F_ADAPT, F_OBSERVER = range(7)
# memory layout (per actuator blocks of 6 after the first slot)
M_HAVE = 0  # 1: previous P_d valid
M_PD = 1  # previous P_d
M_INT = 7  # integral of the length error (m s)
M_LPREV = 13  # previous measured length (m)
M_QPREV = 19  # last cycle's commanded flow (m^3/s)
M_QMF = 25  # filtered measured flow
M_QCF = 31  # filtered commanded flow
M_SCC = 37  # forgetting sums of the valve-flow regression
M_SC = 43
M_S1 = 49
M_SMC = 55
M_SM = 61
M_GAIN = 67  # adapted flow gain factor g (1 = the model's)
M_OFFSET = 73  # adapted flow offset q0 (m^3/s)
M_PPREV = 79  # previous measured P_c (Pa)
M_HAVE_L = 85  # 1: previous length and pressure valid
M_DQM = 86  # flow observer: filtered measured flow (m^3/s)
M_DQC = 92  # flow observer: filtered flow the valve was commanded
M_DQPREV = 98  # flow observer: last cycle's commanded flow, after the clip (m^3/s)
N_MEMORY = 104
#: the adapted gain factor's range and the offset's bound (leg speed, m/s)
ADAPT_GAIN_MIN, ADAPT_GAIN_MAX = 0.7, 1.3
ADAPT_OFFSET_SPEED = 0.05
#: the integral's bound: K_i x integral <= this leg speed (m/s)
INTEGRAL_SPEED = 0.05
#: the flow observer's correction is bounded to this leg speed (m/s) times A
OBSERVER_SPEED = 0.2


def _flow_gain(x: float, Pc: float, Ps: float, Pt: float, coef: float, U: float) -> float:
    """K_q (eq. 4.101, roots restored), m^2/s."""
    rs = math.sqrt(max(Ps - Pc, 0.0))
    rt = math.sqrt(max(Pc - Pt, 0.0))
    if x > U:
        return coef * rs
    if x < -U:
        return coef * rt
    return coef * (rs + rt)


def _flow_pressure_coefficient(
    x: float, Pc: float, Ps: float, Pt: float, coef: float, U: float
) -> float:
    """K_c (eq. 4.102), m^3/(s Pa)."""
    ds = max(Ps - Pc, MIN_DROP)
    dt = max(Pc - Pt, MIN_DROP)
    return coef * (
        max(U + x, 0.0) / (2.0 * math.sqrt(ds)) + max(U - x, 0.0) / (2.0 * math.sqrt(dt))
    )


def _spool_for_flow(Q: float, Pc: float, Ps: float, Pt: float, coef: float, U: float) -> float:
    """Inverse of eq. 4.90: the spool position (m) that passes Q at blind-end pressure Pc."""
    rs = math.sqrt(max(Ps - Pc, MIN_DROP))
    rt = math.sqrt(max(Pc - Pt, MIN_DROP))
    h = Q / coef
    if h >= 2.0 * U * rs:
        return h / rs - U
    if h <= -2.0 * U * rt:
        return U + h / rt
    return (h - U * (rs - rt)) / (rs + rt)


def _flow_for_spool(x: float, Pc: float, Ps: float, Pt: float, coef: float, U: float) -> float:
    """Eq. 4.90 as :func:`_spool_for_flow` inverts it: the flow (m^3/s) at spool x (m)."""
    rs = math.sqrt(max(Ps - Pc, MIN_DROP))
    rt = math.sqrt(max(Pc - Pt, MIN_DROP))
    if x >= U:
        return coef * (x + U) * rs
    if x <= -U:
        return coef * (x - U) * rt
    return coef * (x * (rs + rt) + U * (rs - rt))


def valve_law_kernel(
    p: Array,
    flags: NDArray[np.int64],
    lengths: Array,
    length_setpoints: Array,
    velocity_setpoints: Array,
    force_setpoints: Array,
    pressure_diff: Array,
    supply_pressure: float,
    period: float,
    load_mass: Array,
    memory: Array,
    spool: Array,
    position_gain: Array,
    damping_gain: Array,
    pressure_setpoint: Array,
) -> None:
    """One cycle of the law into ``spool`` (fraction of stroke, ±1) and the reported gains.

    ``memory``: the layout ``M_*`` above (previous P_d, the length-error integral, the valve
    adaptation's state); ``spool`` holds last cycle's command on entry (the linearisation
    point).

    Robustness terms (docs/control.md, "Identification and robustness"): with ``P_KI`` > 0 the
    position loop is PI, ``v += K_i ∫(l_d - l) dt`` with ``K_i = P_KI K_v²`` (the PI zero at
    ``P_KI K_v``), the integral bounded to ``INTEGRAL_SPEED``. With ``F_ADAPT`` each valve's
    flow gain g and offset q0 are fitted online, ``Q_measured ≈ g Q_commanded + q0`` with
    ``Q_measured = A l̇ + (V/β) Ṗ_c`` (eq. 4.84) from the measured lengths and pressures, both
    sides low-passed at ``P_ADAPT_FILTER`` rad/s, least squares with forgetting rate
    ``P_ADAPT_RATE`` 1/s and a prior at g = 1, q0 = 0; the law then commands ``(Q - q0) / g``.
    With ``P_BETA_DESIGN`` > 0 the gains K_v and G are scheduled on that bulk modulus (the
    lowest the oil is expected to have) instead of the model's; the flow feed-forward keeps β.
    With ``F_OBSERVER`` a flow disturbance observer closes the continuity equation (eq. 4.84):
    ``d = LPF(A l̇ + (V/β) Ṗ_c) - LPF(Q_commanded)`` over the last period, both low-passed at
    ``P_OBSERVER_FILTER`` rad/s, bounded to ``OBSERVER_SPEED`` A, and the law commands
    ``Q - d``: valve gain and offset errors, a supply the orifice inverse does not match and
    the oil's compliance beyond the model's β all read as such a flow, and the actuator then
    moves as the model says. The commanded flow is the clipped spool's (eq. 4.90), so a
    saturated valve does not wind the observer up; a non-finite measurement does not enter it.
    """
    stroke = p[P_STROKE]
    if flags[F_FULL] == 0:
        for i in range(6):
            s = p[P_KP] * (length_setpoints[i] - lengths[i]) / stroke
            spool[i] = min(max(s, -1.0), 1.0)
        return
    coef, U, A, an, beta, Bv, Pt = p[P_COEF], p[P_U], p[P_A], p[P_AN], p[P_BETA], p[P_B], p[P_PT]
    Ps = supply_pressure
    have_last = memory[0] > 0.5 and period > 0.0
    have_l = memory[M_HAVE_L] > 0.5 and period > 0.0
    adapt = flags[F_ADAPT] != 0 and period > 0.0
    a_f = 1.0 - math.exp(-p[P_ADAPT_FILTER] * period) if adapt else 0.0
    lam = math.exp(-p[P_ADAPT_RATE] * period) if adapt else 1.0
    n_eff = 1.0 / max(1.0 - lam, 1e-9)  # samples in the forgetting window
    prior_g = n_eff * (A * 0.01) ** 2  # the prior weighs like 0.01 m/s held over the window
    prior_q = 0.01 * n_eff
    observe = flags[F_OBSERVER] != 0 and period > 0.0
    a_o = 1.0 - math.exp(-p[P_OBSERVER_FILTER] * period) if observe else 0.0
    for i in range(6):
        Pc = pressure_diff[i] + Ps
        Pd = (force_setpoints[i] + Ps * an) / A
        Plin = Pc if flags[F_LPC] != 0 else Pd
        x_prev = spool[i] * stroke
        # the orifice inverse at the measured P_c cancels the valve's own K_c (eq. 4.102):
        # with it, the damping comes from B and G alone
        Kc = 0.0
        if flags[F_LPC] == 0:
            Kc = _flow_pressure_coefficient(x_prev, Plin, Ps, Pt, coef, U)
        M = load_mass[i]
        V = A * (lengths[i] - p[P_LMIN]) + p[P_VDEAD]
        V = max(V, p[P_VDEAD] * 0.1)
        # the schedule's bulk modulus: the lowest the oil may have (robust design), or beta
        bd = p[P_BETA_DESIGN] if p[P_BETA_DESIGN] > 0.0 else beta
        stiff = math.sqrt(bd * M / V)
        xi_b = Bv / (2.0 * A) * math.sqrt(V / (bd * M))
        G = 0.0
        if flags[F_PFB] != 0:
            G = max((p[P_XI] - xi_b) * 2.0 * A / stiff - Kc, 0.0)
        xi = xi_b + (Kc + G) / (2.0 * A) * stiff
        wh = A * math.sqrt(bd / (V * M))
        bound = 2.0 * xi * wh * (1.0 + (Kc + G) * Bv / (A * A))
        Kv = min(p[P_MARGIN] * bound, p[P_KVMAX])
        error = length_setpoints[i] - lengths[i]
        velocity = Kv * error
        if p[P_KI] > 0.0 and period > 0.0:
            Ki = p[P_KI] * Kv * Kv
            bound = INTEGRAL_SPEED / Ki
            memory[M_INT + i] = min(max(memory[M_INT + i] + error * period, -bound), bound)
            velocity += Ki * memory[M_INT + i]
        if flags[F_VFF] != 0:
            velocity += velocity_setpoints[i]
        Q = A * velocity
        if flags[F_QFF] != 0 and have_last:
            Q += V / beta * (Pd - memory[1 + i]) / period
        Q -= G * (Pc - Pd)
        if adapt:
            if have_l:
                q_meas = A * (lengths[i] - memory[M_LPREV + i]) / period
                q_meas += V / beta * (Pc - memory[M_PPREV + i]) / period
                memory[M_QMF + i] += a_f * (q_meas - memory[M_QMF + i])
                memory[M_QCF + i] += a_f * (memory[M_QPREV + i] - memory[M_QCF + i])
                qm, qc = memory[M_QMF + i], memory[M_QCF + i]
                memory[M_SCC + i] = lam * memory[M_SCC + i] + qc * qc
                memory[M_SC + i] = lam * memory[M_SC + i] + qc
                memory[M_S1 + i] = lam * memory[M_S1 + i] + 1.0
                memory[M_SMC + i] = lam * memory[M_SMC + i] + qm * qc
                memory[M_SM + i] = lam * memory[M_SM + i] + qm
                a11 = memory[M_SCC + i] + prior_g
                a12 = memory[M_SC + i]
                a22 = memory[M_S1 + i] + prior_q
                b1 = memory[M_SMC + i] + prior_g
                b2 = memory[M_SM + i]
                det = a11 * a22 - a12 * a12
                if det > 0.0:
                    g_fit = (b1 * a22 - a12 * b2) / det
                    q_fit = (a11 * b2 - a12 * b1) / det
                    q_cap = ADAPT_OFFSET_SPEED * A
                    memory[M_GAIN + i] = min(max(g_fit, ADAPT_GAIN_MIN), ADAPT_GAIN_MAX)
                    memory[M_OFFSET + i] = min(max(q_fit, -q_cap), q_cap)
            Q = (Q - memory[M_OFFSET + i]) / memory[M_GAIN + i]
            memory[M_QPREV + i] = Q
        if observe:
            if have_l:
                q_meas = A * (lengths[i] - memory[M_LPREV + i]) / period
                q_meas += V / beta * (Pc - memory[M_PPREV + i]) / period
                if math.isfinite(q_meas) and math.isfinite(memory[M_DQPREV + i]):
                    memory[M_DQM + i] += a_o * (q_meas - memory[M_DQM + i])
                    memory[M_DQC + i] += a_o * (memory[M_DQPREV + i] - memory[M_DQC + i])
            q_cap = OBSERVER_SPEED * A
            Q -= min(max(memory[M_DQM + i] - memory[M_DQC + i], -q_cap), q_cap)
        memory[M_LPREV + i] = lengths[i]
        memory[M_PPREV + i] = Pc
        Kq = 0.0
        if flags[F_LPC] != 0:
            x = _spool_for_flow(Q, Pc, Ps, Pt, coef, U)
        else:
            Kq = max(_flow_gain(x_prev, Plin, Ps, Pt, coef, U), 1e-9)
            x = Q / Kq
        spool[i] = min(max(x / stroke, -1.0), 1.0)
        if observe:  # the flow the clipped spool commands
            xc = spool[i] * stroke
            if flags[F_LPC] != 0:
                memory[M_DQPREV + i] = _flow_for_spool(xc, Pc, Ps, Pt, coef, U)
            else:
                memory[M_DQPREV + i] = Kq * xc
        position_gain[i] = Kv
        damping_gain[i] = G
        pressure_setpoint[i] = Pd
        memory[1 + i] = Pd
    memory[0] = 1.0
    memory[M_HAVE_L] = 1.0


#: the compiled :func:`valve_law_kernel` (or the plain one without numba)
load_kernel = KernelLoader(
    globals(),
    ("_flow_gain", "_flow_pressure_coefficient", "_spool_for_flow", "_flow_for_spool"),
    "valve_law_kernel",
)


class ValveLaw:
    """Spool commands (fraction of stroke, -1..1) from setpoints and measurements.

    ``position_gain`` (K_v, 1/s), ``damping_gain`` (G, m^3/(s Pa)), ``pressure_setpoint``
    (P_d, Pa) and ``load_mass`` (M_i, kg) are kept for inspection. ``reset()`` when the
    setpoint stream restarts (no Ṗ_d on the next cycle).
    """

    __slots__ = (
        "_flags",
        "_kernel",
        "_memory",
        "_params",
        "damping_gain",
        "law",
        "load_mass",
        "position_gain",
        "pressure_setpoint",
        "spool",
        "valve",
    )

    def __init__(
        self,
        valve: ValveCylinder,
        law: str = "full",
        proportional_gain: float = 0.025,
        gain_margin: float = 0.2,
        position_gain_max: float = 60.0,
        target_damping: float = 0.7,
        velocity_feedforward: bool = True,
        flow_feedforward: bool = True,
        load_pressure_compensation: bool = True,
        pressure_feedback: bool = True,
        position_integral: float = 0.0,
        valve_adaptation: bool = False,
        adaptation_time: float = 5.0,
        adaptation_filter_hz: float = 2.0,
        design_bulk_modulus: float = 0.0,
        flow_observer: bool = False,
        observer_filter_hz: float = 10.0,
        tank_pressure: float = 0.0,
        compiled: bool = True,
    ) -> None:
        if law not in ("full", "thesis"):
            raise ValueError(f"control.law: expected 'full' or 'thesis', got {law!r}")
        self.valve = valve
        self.law = law
        params = np.zeros(N_PARAMS)
        params[P_COEF] = valve.orifice_coefficient
        params[P_U] = valve.underlap
        params[P_STROKE] = valve.spool_stroke
        params[P_A] = valve.piston_area
        params[P_AN] = valve.annulus_area
        params[P_BETA] = valve.bulk_modulus
        params[P_LMIN] = valve.length_min
        params[P_VDEAD] = valve.dead_volume
        params[P_B] = valve.viscous_damping
        params[P_PT] = tank_pressure
        params[P_KP] = proportional_gain
        params[P_MARGIN] = gain_margin
        params[P_KVMAX] = position_gain_max
        params[P_XI] = target_damping
        params[P_KI] = position_integral
        params[P_ADAPT_RATE] = 1.0 / adaptation_time
        params[P_ADAPT_FILTER] = 2.0 * math.pi * adaptation_filter_hz
        params[P_BETA_DESIGN] = design_bulk_modulus
        params[P_OBSERVER_FILTER] = 2.0 * math.pi * observer_filter_hz
        self._params = params
        flags = (
            law == "full",
            velocity_feedforward,
            flow_feedforward,
            load_pressure_compensation,
            pressure_feedback,
            valve_adaptation,
            flow_observer,
        )
        self._flags = np.array(flags, dtype=np.int64)
        self._memory = np.zeros(N_MEMORY)
        self._memory[M_GAIN : M_GAIN + 6] = 1.0
        self._kernel = load_kernel() if compiled else valve_law_kernel
        self.spool = np.zeros(6)
        self.position_gain = np.zeros(6)
        self.damping_gain = np.zeros(6)
        self.pressure_setpoint = np.zeros(6)
        self.load_mass = np.full(6, 50.0)

    def reset(self) -> None:
        """Forget the previous pressure setpoint, spool command, length-error integral and the
        flow observer's state (the adapted valve gains and offsets are kept: they belong to
        the valves)."""
        self._memory[M_HAVE] = 0.0
        self._memory[M_HAVE_L] = 0.0
        self._memory[M_INT : M_INT + 6] = 0.0
        self._memory[M_QPREV : M_QPREV + 6] = 0.0
        self._memory[M_DQM : M_DQPREV + 6] = 0.0
        self.spool[:] = 0.0

    @property
    def valve_gain(self) -> Array:
        """The adapted flow-gain factor of each valve (1 = the model's)."""
        return self._memory[M_GAIN : M_GAIN + 6]

    @property
    def valve_offset(self) -> Array:
        """The adapted flow offset of each valve (m^3/s)."""
        return self._memory[M_OFFSET : M_OFFSET + 6]

    def schedule(self, load_mass: Array) -> None:
        """The load mass per actuator (kg) the gains are scheduled on."""
        self.load_mass[:] = load_mass

    def command(
        self,
        lengths: Array,
        length_setpoints: Array,
        velocity_setpoints: Array,
        force_setpoints: Array,
        pressure_diff: Array,
        supply_pressure: float,
        period: float,
    ) -> Array:
        """Spool commands for one cycle; ``pressure_diff`` = measured P_c - P_s (Pa)."""
        self._kernel(
            self._params,
            self._flags,
            lengths,
            length_setpoints,
            velocity_setpoints,
            force_setpoints,
            pressure_diff,
            float(supply_pressure),
            float(period),
            self.load_mass,
            self._memory,
            self.spool,
            self.position_gain,
            self.damping_gain,
            self.pressure_setpoint,
        )
        return self.spool
