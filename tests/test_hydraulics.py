"""The controller's valve/cylinder relations against each other and the thesis numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motiond.config import load_config

VALVE = load_config(None).valve_cylinder()
PS = load_config(None).power_unit.supply_pressure


@settings(deadline=None, max_examples=200)
@given(
    x=st.floats(-3.6e-3, 3.6e-3),
    pc=st.floats(0.05, 0.95),
)
def test_spool_for_flow_inverts_flow(x: float, pc: float) -> None:
    """h(x, Pc) of eq. 4.90 is invertible: x -> Q -> x, across the underlap."""
    Pc = np.array([pc * PS])
    q = VALVE.flow(np.array([x]), Pc, PS)
    back = VALVE.spool_for_flow(q, Pc, PS)
    assert back[0] == pytest.approx(x, abs=1e-12)


@settings(deadline=None, max_examples=100)
@given(x=st.floats(-3.0e-3, 3.0e-3), pc=st.floats(0.1, 0.9))
def test_gains_are_the_derivatives(x: float, pc: float) -> None:
    """K_q = dQ/dx (eq. 4.101, roots restored) and K_c = -dQ/dPc (eq. 4.102)."""
    U = VALVE.underlap
    if min(abs(x - U), abs(x + U)) < 2e-6:  # not differentiable at x = ±U (thesis remark)
        return
    Pc = pc * PS
    hx, hp = 1e-7, 10.0
    q = lambda xx, pp: float(VALVE.flow(np.array([xx]), np.array([pp]), PS)[0])  # noqa: E731
    dq_dx = (q(x + hx, Pc) - q(x - hx, Pc)) / (2 * hx)
    dq_dp = (q(x, Pc + hp) - q(x, Pc - hp)) / (2 * hp)
    assert VALVE.flow_gain(np.array([x]), np.array([Pc]), PS)[0] == pytest.approx(dq_dx, rel=1e-5)
    assert VALVE.flow_pressure_coefficient(np.array([x]), np.array([Pc]), PS)[0] == pytest.approx(
        -dq_dp, rel=1e-4
    )


def test_table_3_6_flow_at_1_5_m_s() -> None:
    """Table 3.6: a 1.5 in bore at 1.5 m/s takes 27 gpm (rounded)."""
    gpm = VALVE.piston_area * 1.5 / (3.785411784e-3 / 60.0)
    assert gpm == pytest.approx(27.0, abs=0.5)


def test_full_stroke_speeds_bracket_the_thesis_range() -> None:
    """§3.3: -1.3 .. 1.1 m/s at ±4000 N and 2500 psi, from the valve alone (no B)."""
    ps = 2500 * 6894.757
    A, a = VALVE.piston_area, VALVE.annulus_area
    x = np.array([VALVE.spool_stroke])
    pc_extend = np.array([(4000.0 + ps * a) / A])  # pushing 4000 N while extending
    pc_retract = np.array([(-4000.0 + ps * a) / A])  # pulling 4000 N while retracting
    v_ext = VALVE.flow(x, pc_extend, ps)[0] / A
    v_ret = VALVE.flow(-x, pc_retract, ps)[0] / A
    assert v_ext == pytest.approx(1.1, abs=0.1)
    assert v_ret == pytest.approx(-1.3, abs=0.1)


def test_hydraulic_frequency_and_routh_hurwitz_bound() -> None:
    """Eq. 4.104/4.109 with the thesis's numbers: ξ_h of 0.1-0.3 and a Kp bound above 0.02-0.03."""
    length = np.array([97 * 0.0254])  # mid-stroke, 97 in (Fig. 4.44 range)
    mass = np.array([60.0])  # moving mass plus a reflected platform share, kg
    Pc = np.array([7.2e6])
    Kc = VALVE.flow_pressure_coefficient(np.zeros(1), Pc, PS)
    Kq = VALVE.flow_gain(np.zeros(1), Pc, PS)
    wh = VALVE.hydraulic_frequency(length, mass)[0]
    xi = VALVE.hydraulic_damping(length, mass, Kc)[0]
    assert 2 * math.pi * 10 < wh < 2 * math.pi * 60
    assert 0.1 <= xi <= 0.4
    bound = VALVE.routh_hurwitz_gain(length, mass, Kc, Kq)[0]
    assert bound > 0.03
    # the ramp-error design of eq. 4.113 inverts the ramp error of eq. 4.112
    kp = VALVE.ramp_error_gain(0.01, Kc, Kq)[0]
    e_ss = (Kc[0] * VALVE.viscous_damping / VALVE.piston_area**2 + 1) / (
        kp * Kq[0] / VALVE.piston_area
    )
    assert e_ss == pytest.approx(0.01)
