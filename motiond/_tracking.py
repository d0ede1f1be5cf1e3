"""The stream tracker's per-cycle arithmetic as scalar kernels (docs/trajectory.md).

:func:`hold_kernel` is the third-order hold of a streamed sample, :func:`track_kernel` one
period of the tracking law with its limit checks; :class:`~motiond.trajectory.StreamTracker`
keeps the decisions (fade, plan, box) and calls these for the arithmetic, which in numpy
costs ~1 µs per call on 6-vectors. Valid Python as written (the tests run them uncompiled
against the compiled ones); :func:`braking_distance` is the one the whole trajectory
module uses.

Arrays: ``hold`` and ``ref`` are 4 × 6 (pose, velocity, acceleration, jerk: m, m/s, m/s²,
m/s³ and rad for the angles, neutral-relative); ``limits`` is 4 × 6 (jerk, acceleration and
speed limits in force, the box's half-width).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from motiond._jit import KernelLoader

Array = NDArray[np.float64]

#: rows of ``limits``
JERK, ACCELERATION, VELOCITY, HIGH = 0, 1, 2, 3


def braking_distance(
    speed: float, acceleration: float, jerk: float, start_acceleration: float = 0.0
) -> float:
    """Distance (m or rad) to brake from ``speed`` to rest at zero acceleration.

    Time-optimal jerk-limited profile: the acceleration ramps at ``jerk`` to at most
    ``acceleration`` and back; the velocity curve is point-symmetric, so the distance is the
    mean speed ``v / 2`` times the braking time, ``2 sqrt(v/j)`` (triangular acceleration,
    ``v <= a^2/j``) or ``a/j + v/a`` (trapezoidal). A ``start_acceleration`` ``a0`` (same
    frame as ``speed``) that still speeds the motion up is ramped to zero first: ``t = a0/j``,
    ``v t + a0^3 / (3 j^2)`` on the way, the speed ``a0^2 / (2 j)`` higher after it (from rest
    the motion is ``a0``'s way). One that already slows it is ignored (an upper bound then).
    """
    v, a0 = abs(speed), start_acceleration  # a0 along the motion
    if speed < 0.0 or (speed == 0.0 and a0 < 0.0):
        a0 = -a0
    ramp = 0.0
    if a0 > 0.0:
        ramp = v * a0 / jerk + a0**3 / (3.0 * jerk * jerk)
        v += a0 * a0 / (2.0 * jerk)
    if v * jerk <= acceleration * acceleration:
        return ramp + v * math.sqrt(v / jerk)
    return ramp + v * v / (2.0 * acceleration) + v * acceleration / (2.0 * jerk)


def hold_kernel(hold: Array, tau: float, horizon: float, ref: Array) -> None:
    """The hold ``tau`` s after its sample: ``p + v h + a h²/2 + j h³/6`` with ``h`` = ``tau``
    within ±``horizon``, then a straight line at the velocity reached (acceleration and
    jerk 0)."""
    h = max(min(tau, horizon), -horizon)
    rest = tau - h if tau > horizon else 0.0
    for i in range(6):
        p, v, a, j = hold[0, i], hold[1, i], hold[2, i], hold[3, i]
        velocity = v + h * (a + (0.5 * h) * j)
        ref[0, i] = p + h * (v + (0.5 * h) * (a + (h / 3.0) * j))
        ref[1, i] = velocity
        if rest > 0.0:
            ref[0, i] += velocity * rest
            ref[2, i] = 0.0
            ref[3, i] = 0.0
        else:
            ref[2, i] = a + h * j
            ref[3, i] = j


def _speed_held(
    velocity: float, acceleration: float, toward: float, limit: float, jerk: float, dt: float
) -> float:
    """The next acceleration that holds the speed at ``limit`` (m/s or rad/s) instead of
    passing it: along the motion (the sign of ``toward``, the speed the law would reach),
    the largest ``a'`` within the jerk limit of ``a`` (``|a' - a| <= J dt``) with
    ``v + (a + a') dt/2 + max(a', 0)²/2J <= limit``; NaN if even ``a - J dt`` cannot keep it
    (never from a state whose ``|v| + a²/2J`` along the motion is within the limit: the jerk
    limit the other way keeps that sum)."""
    sign = 1.0 if toward > 0.0 else -1.0
    v, a = sign * velocity, sign * acceleration
    room = limit - v - 0.5 * a * dt  # what the next speed may add, (a + a') dt/2 - a dt/2 ...
    if room <= 0.0:
        held = 2.0 * room / dt
    else:
        held = jerk * (math.sqrt(0.25 * dt * dt + 2.0 * room / jerk) - 0.5 * dt)
    if held < a - jerk * dt * (1.0 + 1e-9):
        return math.nan
    return sign * min(held, a + jerk * dt)


def _advance(
    pose: Array,
    velocity: Array,
    acceleration: Array,
    u: Array,
    limits: Array,
    dt: float,
    clamp: bool,
    tolerance: float,
    work: Array,
) -> bool:
    """One period with the jerk ``u`` (clipped to the jerk limit) if the next state keeps the
    acceleration (an excess up to ``tolerance`` of it clamped when ``clamp``), the speed once
    the acceleration has ramped to 0 (``|v| + a²/2J``; an excess up to ``tolerance`` held at
    the limit when ``clamp``, :func:`_speed_held`) and the stop in the box; the state
    advanced in place (True) or left as it was (False)."""
    nxt_a, nxt_v, nxt_p = work[0], work[1], work[2]
    clamped = False
    for i in range(6):
        jerk = limits[JERK, i]
        alim = limits[ACCELERATION, i]
        u[i] = min(max(u[i], -jerk), jerk)
        a = u[i] * dt + acceleration[i]
        excess = abs(a) - alim
        if excess > 0.0:
            if not clamp or excess > tolerance * alim:
                return False
            a = math.copysign(alim, a)
            clamped = True
        nxt_a[i] = a
    for i in range(6):
        if clamped:  # the jerk that reaches the clamped acceleration (within the jerk limit)
            u[i] = (nxt_a[i] - acceleration[i]) / dt
        v = (acceleration[i] + nxt_a[i]) * (0.5 * dt) + velocity[i]
        a = nxt_a[i]
        jerk, vlim = limits[JERK, i], limits[VELOCITY, i]
        speed = abs(v) + (0.5 * a * a / jerk if a * v > 0.0 else 0.0)
        if not (speed <= vlim):
            if not clamp or not (speed <= (1.0 + tolerance) * vlim):
                return False
            a = _speed_held(velocity[i], acceleration[i], v, vlim, jerk, dt)
            if not (abs(a) <= limits[ACCELERATION, i]):  # NaN fails: beyond the jerk limit
                return False
            nxt_a[i] = a
            u[i] = (a - acceleration[i]) / dt
            v = (acceleration[i] + a) * (0.5 * dt) + velocity[i]
        p = pose[i] + dt * (velocity[i] + dt * (0.5 * acceleration[i] + (dt / 6.0) * u[i]))
        high = limits[HIGH, i]
        room = (high - p) if v >= 0.0 else (high + p)  # to the face ahead
        stop = braking_distance(v, limits[ACCELERATION, i], limits[JERK, i], a if v else 0.0)
        if not (stop + speed * dt <= room):
            return False
        nxt_v[i] = v
        nxt_p[i] = p
    for i in range(6):
        pose[i] = nxt_p[i]
        velocity[i] = nxt_v[i]
        acceleration[i] = nxt_a[i]
    return True


def track_kernel(
    ref: Array,
    pose: Array,
    velocity: Array,
    acceleration: Array,
    gains: Array,
    slowers: Array,
    tracking: bool,
    saturation: float,
    limits: Array,
    dt: float,
    tolerance: float,
    u: Array,
    work: Array,
) -> int:
    """One period of the tracking law ``u = j_r + k1 e_p + k2 e_v + k3 e_a`` (``gains`` k1, k2,
    k3; ``e`` = ``ref`` - state), at the bandwidth divided by each of ``slowers`` in turn
    (only the first unless ``tracking`` a moving reference), taken when ``max |u| / J`` is
    at most ``saturation`` and the state it reaches keeps the limits (:func:`_advance`;
    an acceleration excess clamped only while ``tracking``). Returns the index of the
    ``slowers`` entry that advanced the state (in place), or -1 (nothing changed).
    ``work``: 3 × 6 scratch."""
    moving = False
    for i in range(6):
        if abs(ref[1, i]) > 1e-6:
            moving = True
    tracking = tracking and moving
    tries = len(slowers) if tracking else 1
    for k in range(tries):
        slower = slowers[k]
        k1 = gains[0] / slower**3
        k2 = gains[1] / slower**2
        k3 = gains[2] / slower
        within = True
        for i in range(6):
            u[i] = (
                (ref[0, i] - pose[i]) * k1
                + (ref[1, i] - velocity[i]) * k2
                + (ref[2, i] - acceleration[i]) * k3
                + ref[3, i]
            )
            if not (abs(u[i]) / limits[JERK, i] <= saturation):  # NaN fails
                within = False
        if within and _advance(
            pose, velocity, acceleration, u, limits, dt, tracking, tolerance, work
        ):
            return k
    return -1


#: the compiled kernels (the plain ones without numba)
load_hold_kernel = KernelLoader(globals(), (), "hold_kernel")
load_track_kernel = KernelLoader(
    globals(), ("braking_distance", "_speed_held", "_advance"), "track_kernel"
)
