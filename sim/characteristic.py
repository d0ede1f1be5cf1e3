"""Steady-state characteristics of one valve and cylinder (thesis §3.3, Figs. 3.26-3.29).

At a constant speed v the blind-end pressure is steady, so the continuity equation (4.84)
reduces to ``Qc(x, Pc) = A v`` and the force the actuator delivers is ``f = Pc A - Ps a``
(eq. 3.63), less ``B v`` when the viscous damping is counted. §3.3 draws the curves without B
(eqs. 3.66-3.67); the plant has B (Table 4.7), which costs ``B v`` of force at every speed.
Same orifice law as the plant (:func:`sim.hydraulics.valve_flows`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motiond.config.schema import Config
from sim import hydraulics as hy


@dataclass(frozen=True, slots=True)
class Cylinder:
    """What the steady state needs of the configured valve and cylinder (SI)."""

    area: float
    annulus: float
    k_orifice: float
    underlap: float
    stroke: float
    laminar: float
    damping: float

    @classmethod
    def from_config(cls, config: Config) -> Cylinder:
        """From the actuator, fluid and valve sections."""
        v, a = config.valve, config.actuators
        k = v.discharge_coefficient * v.port_width * float(np.sqrt(2.0 / config.fluid.density))
        return cls(
            a.piston_area, a.annulus_area, k, v.underlap, v.spool_stroke, v.laminar_pressure,
            a.viscous_damping,
        )  # fmt: skip


def _flow(cyl: Cylinder, fraction: float, pc: float, ps: float) -> float:
    q1, q2 = hy.valve_flows(
        fraction * cyl.stroke, pc, ps, 0.0, cyl.k_orifice, cyl.underlap, cyl.laminar
    )
    return float(q1 - q2)


def steady_speed(
    cyl: Cylinder, force: float, supply_pressure: float, fraction: float, *, damping: bool
) -> float:
    """Steady speed (m/s) at spool ``fraction`` against the delivered force ``force`` (N).

    Solves ``Qc(x, Pc(v)) = A v`` with ``Pc(v) = (force + B v + Ps a) / A`` by bisection
    (the left side falls and the right side rises with v, so the root is unique).
    """
    b = cyl.damping if damping else 0.0

    def residual(v: float) -> float:
        pc = (force + b * v + supply_pressure * cyl.annulus) / cyl.area
        return _flow(cyl, fraction, pc, supply_pressure) - cyl.area * v

    lo, hi = -20.0, 20.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if residual(mid) > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def steady_force(
    cyl: Cylinder, speed: float, supply_pressure: float, fraction: float, *, damping: bool
) -> float:
    """Force (N) delivered at a steady ``speed`` (m/s) and spool ``fraction`` (eqs. 3.66-3.67)."""
    lo, hi = -10.0 * supply_pressure, 10.0 * supply_pressure  # Pc bracket, Pa
    target = cyl.area * speed
    for _ in range(200):  # Qc falls as Pc rises
        mid = 0.5 * (lo + hi)
        if _flow(cyl, fraction, mid, supply_pressure) > target:
            lo = mid
        else:
            hi = mid
    pc = 0.5 * (lo + hi)
    b = cyl.damping if damping else 0.0
    return pc * cyl.area - supply_pressure * cyl.annulus - b * speed


def force_speed(
    config: Config, supply_pressure: float | None = None, points: int = 41
) -> dict[str, object]:
    """The full-spool force-speed characteristic as a JSON-ready dict (SI units).

    Extending speeds use the spool fully open to supply (+1), retracting speeds fully open to
    tank (-1). ``speed_at_force_limit`` gives the steady speeds at the actuator force limit
    (±4000 N by default), which §3.3 quotes as -1.3 .. 1.1 m/s at 2500 psi.
    """
    cyl = Cylinder.from_config(config)
    ps = config.power_unit.supply_pressure if supply_pressure is None else float(supply_pressure)
    limit = config.actuators.force_limit
    result: dict[str, object] = {
        "supply_pressure": ps,
        "piston_area": cyl.area,
        "annulus_area": cyl.annulus,
        "viscous_damping": cyl.damping,
        "force_limit": limit,
    }
    for label, damping in (("without_damping", False), ("with_damping", True)):
        v_ext = steady_speed(cyl, -ps * cyl.annulus, ps, 1.0, damping=damping)  # Pc = 0 end
        v_ret = steady_speed(cyl, ps * (cyl.area - cyl.annulus), ps, -1.0, damping=damping)
        speeds = np.linspace(v_ret, v_ext, points)
        forces = [
            steady_force(cyl, float(v), ps, 1.0 if v >= 0 else -1.0, damping=damping)
            for v in speeds
        ]
        result[label] = {
            "speeds": [float(v) for v in speeds],
            "forces": [float(f) for f in forces],
            "speed_at_force_limit": {
                "extend": steady_speed(cyl, limit, ps, 1.0, damping=damping),
                "retract": steady_speed(cyl, -limit, ps, -1.0, damping=damping),
            },
            "no_load_speed": {
                "extend": steady_speed(cyl, 0.0, ps, 1.0, damping=damping),
                "retract": steady_speed(cyl, 0.0, ps, -1.0, damping=damping),
            },
        }
    return result
