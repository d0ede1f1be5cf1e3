"""The per-actuator valve law (SPEC §4 step 7; thesis §4.4).

``thesis``: x = Kp (l_d - l), eq. 4.105, fixed Kp, nothing else.

``full``: a velocity command per actuator, turned into a flow and then a spool position::

    v   = l̇_d + K_v (l_d - l)                         velocity feed-forward + position loop
    Q   = A v + (V/β) Ṗ_d - G (P_c - P_d)             flow feed-forward (continuity, eq. 4.84)
                                                      and pressure feedback (adds damping)
    x   = h^-1(Q; P_c, P_s)                           orifice inverse (eq. 4.90) at the
                                                      measured load pressure

P_d = (f_d + P_s a)/A (eq. 3.63) with f_d from the inverse dynamics (eq. 4.78 plus the moving
mass and B l̇_d) when force feed-forward is on, the static load otherwise. The loop gain is
scheduled per actuator: K_v = margin · 2 ξ_h ω_h (1 + K_c B/A²) (the Routh-Hurwitz bound of
eq. 4.109 in velocity terms, K_v = Kp K_q / A), with ω_h and ξ_h of eq. 4.104 at the actuator's
length and load mass M_i = m_a + (J^-T D J^-1)_ii, the platform's inertia reflected through J.
G is chosen so that ξ_h reaches ``target_damping`` (pressure feedback acts as extra leakage
K_c + G). Each term is switchable in config. Units SI, arrays in actuator order 1-6.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from motiond.hydraulics import ValveCylinder

Array = NDArray[np.float64]


class ValveLaw:
    """Computes spool commands (fraction of stroke, -1..1) from setpoints and measurements.

    Holds preallocated work arrays and the previous desired pressure (for Ṗ_d); ``reset()``
    when the setpoint stream restarts.
    """

    __slots__ = (
        "_have_last",
        "_last_pressure_setpoint",
        "damping_gain",
        "flow_feedforward",
        "gain_margin",
        "law",
        "load_mass",
        "load_pressure_compensation",
        "position_gain",
        "position_gain_max",
        "pressure_feedback",
        "pressure_setpoint",
        "proportional_gain",
        "spool",
        "target_damping",
        "valve",
        "velocity_feedforward",
    )

    def __init__(
        self,
        valve: ValveCylinder,
        law: str = "full",
        proportional_gain: float = 0.025,
        gain_margin: float = 0.5,
        position_gain_max: float = 60.0,
        target_damping: float = 0.7,
        velocity_feedforward: bool = True,
        flow_feedforward: bool = True,
        load_pressure_compensation: bool = True,
        pressure_feedback: bool = True,
    ) -> None:
        if law not in ("full", "thesis"):
            raise ValueError(f"control.law: expected 'full' or 'thesis', got {law!r}")
        self.valve = valve
        self.law = law
        self.proportional_gain = proportional_gain
        self.gain_margin = gain_margin
        self.position_gain_max = position_gain_max
        self.target_damping = target_damping
        self.velocity_feedforward = velocity_feedforward
        self.flow_feedforward = flow_feedforward
        self.load_pressure_compensation = load_pressure_compensation
        self.pressure_feedback = pressure_feedback
        self.spool = np.zeros(6)
        self.position_gain = np.zeros(6)  # K_v, 1/s (reported)
        self.damping_gain = np.zeros(6)  # G, m^3/(s Pa) (reported)
        self.load_mass = np.full(6, 50.0)  # M_i, kg
        self.pressure_setpoint = np.zeros(6)
        self._last_pressure_setpoint = np.zeros(6)
        self._have_last = False

    def reset(self) -> None:
        """Forget the previous pressure setpoint (no Ṗ_d on the next cycle)."""
        self._have_last = False

    def schedule(self, load_mass: Array) -> None:
        """Set the load mass per actuator (kg) the gains are scheduled on."""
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
        """Spool commands (fraction of stroke, clipped to ±1) for one cycle.

        ``force_setpoints``: f_d = P_c A - P_s a the motion needs (N). ``pressure_diff``:
        measured P_c - P_s (Pa). ``period``: s since the last call (for Ṗ_d).
        """
        v = self.valve
        error = length_setpoints - lengths
        if self.law == "thesis":
            np.multiply(error, self.proportional_gain / v.spool_stroke, out=self.spool)
            np.clip(self.spool, -1.0, 1.0, out=self.spool)
            return self.spool
        Ps = supply_pressure
        A = v.piston_area
        Pc = pressure_diff + Ps
        P_d = (force_setpoints + Ps * v.annulus_area) / A
        # linearisation at the operating point (spool near the underlap, measured load)
        Pc_lin = Pc if self.load_pressure_compensation else P_d
        Kq = v.flow_gain(self.spool * v.spool_stroke, Pc_lin, Ps)
        Kc = v.flow_pressure_coefficient(self.spool * v.spool_stroke, Pc_lin, Ps)
        M = self.load_mass
        V = v.volume(lengths)
        beta = v.bulk_modulus
        stiffness = np.sqrt(beta * M / V)
        if self.pressure_feedback:
            xi_b = v.viscous_damping / (2.0 * A) * np.sqrt(V / (beta * M))
            G = np.maximum((self.target_damping - xi_b) * 2.0 * A / stiffness - Kc, 0.0)
        else:
            G = np.zeros(6)
        self.damping_gain[:] = G
        xi = v.hydraulic_damping(lengths, M, Kc + G)
        wh = v.hydraulic_frequency(lengths, M)
        bound = 2.0 * xi * wh * (1.0 + (Kc + G) * v.viscous_damping / A**2)
        np.minimum(self.gain_margin * bound, self.position_gain_max, out=self.position_gain)
        velocity = self.position_gain * error
        if self.velocity_feedforward:
            velocity += velocity_setpoints
        flow = A * velocity
        if self.flow_feedforward and self._have_last and period > 0.0:
            flow += V / beta * (P_d - self._last_pressure_setpoint) / period
        if self.pressure_feedback:
            flow -= G * (Pc - P_d)
        self._last_pressure_setpoint[:] = P_d
        self.pressure_setpoint[:] = P_d
        self._have_last = True
        if self.load_pressure_compensation:
            x = v.spool_for_flow(flow, Pc, Ps)
        else:
            x = flow / np.maximum(Kq, 1e-9)
        np.clip(x / v.spool_stroke, -1.0, 1.0, out=self.spool)
        return self.spool
