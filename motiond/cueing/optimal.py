"""Optimal-control cueing: a model-predictive controller per channel (docs/cueing.md).

Four decoupled channels, each a small linear model solved as a box-constrained QP with osqp
at every vehicle sample:

- surge with pitch, sway with roll: platform displacement ``p`` (double integrator of the
  acceleration input ``a``), tilt angle ``theta_t`` (input: tilt rate ``q_t``), rotation angle
  ``theta_r`` (input ``q_r``); perceived specific force ``a + s g (theta_t + theta_r)``
  (``s`` = -1 for pitch, +1 for roll: gravity in the platform frame, eq. 2.4, small angles)
  and perceived rate ``q_t + q_r``;
- heave: ``p`` with the acceleration input; yaw: ``theta_r`` with its rate input.

The cost is the otolith and canal models (:mod:`motiond.cueing.vestibular`) applied to the
*difference* between platform and vehicle signals (the models are linear), the direct
(unfiltered) differences, washout terms on displacement, velocity and rotation angle (again
at the horizon's end), and small input terms. The vehicle is predicted as its low-passed
signals (``optimal_split_time``) held plus the rest decaying (``optimal_decay_time``). The
horizon is ``optimal_horizon`` intervals of ``optimal_step`` (ZOH), move-blocked
(:func:`move_blocks`); the first input is applied for one input period and the plan is made
again (warm start; osqp ``update`` of the linear cost and the bounds only).

Constraints (hard): displacement, velocity and acceleration boxes, the tilt angle and the tilt
rate (``tilt_rate_limit``), roll/pitch/yaw within ``rotation_limit``, and the false-rotation
band: roll and pitch rate within the vehicle's rate +/- (``tilt_rate_limit`` + |vehicle
rate|). The side rule: the tilt stays on the side of the low-passed vehicle force it cues, the
rotation angle on the side of the vehicle's rate now; with none, each only returns towards
neutral (no inversion past centre). Whatever the solver returns, the applied input then
passes a governor that keeps every axis able to stop inside its box with the acceleration
limit (``p + v|v| / 2A <= P``, an invariant set of the double integrator), the tilt rate, the
band and the side rule, so the output never leaves the box by construction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import osqp
from numpy.typing import NDArray
from scipy import sparse

from motiond.config.schema import Config
from motiond.cueing.common import GRAVITY, CueOutput, CuePoint, OutputStage, check_sample
from motiond.cueing.lti import discretise, state_space
from motiond.cueing.vestibular import PUBLISHED

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ChannelLimits:
    """Bounds of one channel (SI); zero where the channel has no such part."""

    position: float
    velocity: float
    acceleration: float
    tilt: float
    tilt_rate: float
    angle: float
    rate: float


class Channel:
    """One MPC channel: model, condensed QP, osqp workspace, internal state."""

    __slots__ = (
        "Ad0",
        "Bd0",
        "Ed0",
        "G_w",
        "G_x",
        "_l",
        "_q",
        "_u",
        "band",
        "band_center",
        "band_decay",
        "blocks",
        "cons_w",
        "cons_x",
        "dt",
        "gravity_sign",
        "has_rotation",
        "has_tilt",
        "has_translation",
        "held",
        "i_a",
        "i_qr",
        "i_qt",
        "limits",
        "lower0",
        "m",
        "n",
        "reference",
        "s_p",
        "s_r",
        "s_t",
        "s_v",
        "sided",
        "sides",
        "solved",
        "solver",
        "split",
        "state",
        "u",
        "upper0",
    )

    def __init__(
        self,
        *,
        translation: bool,
        tilt: bool,
        rotation: bool,
        gravity_sign: float,
        limits: ChannelLimits,
        weights: Array,
        dt: float,
        step: float,
        horizon: int,
        split_time: float = 0.0,
        decay_time: float = 0.0,
        exact_first: bool = False,
    ) -> None:
        self.has_translation, self.has_tilt, self.has_rotation = translation, tilt, rotation
        self.gravity_sign = gravity_sign
        self.limits = limits
        self.dt = dt
        # --- state layout
        idx = 0
        self.s_p = self.s_v = self.s_t = self.s_r = -1
        if translation:
            self.s_p, self.s_v = 0, 1
            idx = 2
        if tilt:
            self.s_t = idx
            idx += 1
        if rotation:
            self.s_r = idx
            idx += 1
        Ao, Bo, Co, _ = state_space(*PUBLISHED.otolith())
        Ac, Bc, Cc, _ = state_space(*PUBLISHED.canal())
        s_o = idx if translation else -1
        if translation:
            idx += Ao.shape[0]
        s_c = idx if (rotation or tilt) else -1
        if rotation or tilt:
            idx += Ac.shape[0]
        n = idx
        # --- input layout
        self.i_a = self.i_qt = self.i_qr = -1
        m = 0
        if translation:
            self.i_a, m = 0, 1
        if tilt:
            self.i_qt, m = m, m + 1
        if rotation:
            self.i_qr, m = m, m + 1
        self.n, self.m = n, m
        r = 2  # disturbance: vehicle specific force, vehicle angular rate
        A = np.zeros((n, n))
        B = np.zeros((n, m))
        E = np.zeros((n, r))
        Q = np.zeros((n, n))
        w_f, w_w, w_p, w_v, w_rot, r_a, r_q, w_fd, w_wd = (float(v) for v in weights)
        if translation:
            A[self.s_p, self.s_v] = 1.0
            B[self.s_v, self.i_a] = 1.0
            no = Ao.shape[0]
            sl = slice(s_o, s_o + no)
            A[sl, sl] = Ao
            # otolith input: a + s g (theta_t + theta_r) - f_vehicle
            B[sl, self.i_a] = Bo[:, 0]
            if tilt:
                A[sl, self.s_t] += gravity_sign * GRAVITY * Bo[:, 0]
            if rotation:
                A[sl, self.s_r] += gravity_sign * GRAVITY * Bo[:, 0]
            E[sl, 0] = -Bo[:, 0]
            Q[sl, sl] += w_f * (Co.T @ Co)
            Q[self.s_p, self.s_p] += w_p
            Q[self.s_v, self.s_v] += w_v
        if tilt:
            B[self.s_t, self.i_qt] = 1.0
        if rotation:
            B[self.s_r, self.i_qr] = 1.0
            Q[self.s_r, self.s_r] += w_rot
        if rotation or tilt:
            nc = Ac.shape[0]
            sl = slice(s_c, s_c + nc)
            A[sl, sl] = Ac
            if tilt:
                B[sl, self.i_qt] = Bc[:, 0]
            if rotation:
                B[sl, self.i_qr] = Bc[:, 0]
            E[sl, 1] = -Bc[:, 0]
            Q[sl, sl] += w_w * (Cc.T @ Cc)
        R = np.zeros((m, m))
        if translation:
            R[self.i_a, self.i_a] = r_a
        if tilt:
            R[self.i_qt, self.i_qt] = r_q
        if rotation:
            R[self.i_qr, self.i_qr] = r_q
        # --- discretisation: first interval dt, then `step`
        BE = np.hstack([B, E])
        Ad0, BEd0 = discretise(A, BE, dt)
        Ad1, BEd1 = discretise(A, BE, step)
        self.Ad0, self.Bd0, self.Ed0 = Ad0, BEd0[:, :m], BEd0[:, m:]
        N = horizon
        blocks = move_blocks(N)
        nb = len(blocks)
        self.blocks = nb
        nv = nb * m
        block_of = [j for j, length in enumerate(blocks) for _ in range(length)]
        block_end = np.cumsum(blocks) - 1
        Phi = np.zeros((N, n, n))
        Gam = np.zeros((N, n, nv))
        # predicted vehicle signals: the low-passed part held, the rest decaying (see module)
        rp = 2 * r
        starts = np.array([0.0] + [dt if exact_first else step] * (N - 1))
        starts[1:] = np.cumsum([dt if exact_first else step] + [step] * (N - 2))
        decay = np.exp(-(starts + 0.5 * step) / decay_time) if decay_time > 0.0 else np.ones(N)
        decay_start = np.exp(-starts / decay_time) if decay_time > 0.0 else np.ones(N)
        Lam = np.zeros((N, n, rp))
        x_phi, x_gam, x_lam = np.eye(n), np.zeros((n, nv)), np.zeros((n, rp))
        for k in range(N):
            j = block_of[k]
            Ad, BEd = (Ad0, BEd0) if k == 0 and exact_first else (Ad1, BEd1)
            x_phi = Ad @ x_phi
            x_gam = Ad @ x_gam
            x_gam[:, j * m : (j + 1) * m] += BEd[:, :m]
            x_lam = Ad @ x_lam
            x_lam[:, :r] += BEd[:, m:]
            x_lam[:, r:] += decay[k] * BEd[:, m:]
            Phi[k], Gam[k], Lam[k] = x_phi, x_gam, x_lam
        H = np.zeros((nv, nv))
        G_x = np.zeros((nv, n))
        G_w = np.zeros((nv, rp))
        # direct (unfiltered) differences at each interval's start, platform minus vehicle:
        # z = Cz x + Dz u + Ez w (force a + s g (theta_t + theta_r) - f, rate q_t + q_r - w)
        z_rows: list[tuple[Array, Array, Array, float]] = []
        if translation:
            cz, dz, ez = np.zeros(n), np.zeros(m), np.array([-1.0, 0.0])
            dz[self.i_a] = 1.0
            if tilt:
                cz[self.s_t] = gravity_sign * GRAVITY
            if rotation:
                cz[self.s_r] = gravity_sign * GRAVITY
            z_rows.append((cz, dz, ez, w_fd))
        if tilt or rotation:
            cz, dz, ez = np.zeros(n), np.zeros(m), np.array([0.0, -1.0])
            if tilt:
                dz[self.i_qt] = 1.0
            if rotation:
                dz[self.i_qr] = 1.0
            z_rows.append((cz, dz, ez, w_wd))
        for k in range(N):
            j = block_of[k]
            Ps = Phi[k - 1] if k else np.eye(n)
            Gs = Gam[k - 1] if k else np.zeros((n, nv))
            Ls = Lam[k - 1] if k else np.zeros((n, rp))
            for cz, dz, ez2, weight in z_rows:
                if weight <= 0.0:
                    continue
                ez = np.concatenate([ez2, decay_start[k] * ez2])
                Mz = cz @ Gs
                Mz[j * m : (j + 1) * m] += dz
                H += step * weight * np.outer(Mz, Mz)
                G_x += step * weight * np.outer(Mz, cz @ Ps)
                G_w += step * weight * np.outer(Mz, cz @ Ls + ez)
        for k in range(N):
            WQ = step * Q
            H += Gam[k].T @ WQ @ Gam[k]
            G_x += Gam[k].T @ WQ @ Phi[k]
            G_w += Gam[k].T @ WQ @ Lam[k]
            j = block_of[k]
            H[j * m : (j + 1) * m, j * m : (j + 1) * m] += step * R
        # terminal cost: the washout terms over the whole horizon again, at its end (without
        # it the plan "accelerates now and stops after the horizon")
        Q_end = np.zeros((n, n))
        if translation:
            Q_end[self.s_p, self.s_p] = w_p * N * step
            Q_end[self.s_v, self.s_v] = w_v * N * step
        if rotation:
            Q_end[self.s_r, self.s_r] = w_rot * N * step
        G_end = Gam[N - 1]
        H += G_end.T @ Q_end @ G_end
        G_x += G_end.T @ Q_end @ Phi[N - 1]
        G_w += G_end.T @ Q_end @ Lam[N - 1]
        H = 0.5 * (H + H.T) + 1e-9 * np.eye(nv)
        self.G_x, self.G_w = G_x, G_w
        # --- constraints: inputs, then selected states at the end of every block
        u_hi = np.zeros(m)
        if translation:
            u_hi[self.i_a] = limits.acceleration
        if tilt:
            u_hi[self.i_qt] = limits.tilt_rate
        if rotation:
            u_hi[self.i_qr] = limits.rate
        rows: list[Array] = []
        bounds: list[float] = []
        if translation:
            rows += [np.eye(n)[self.s_p], np.eye(n)[self.s_v]]
            bounds += [limits.position, limits.velocity]
        # the side rule (step, _side): the row of the tilt and of the rotation angle alone
        sided: list[tuple[int, int, float, int]] = []  # (state, kind, bound, row)
        if tilt:
            sided.append((self.s_t, 0, limits.tilt, len(rows)))
            rows.append(np.eye(n)[self.s_t])
            bounds.append(limits.tilt)
        if tilt or rotation:
            if rotation and not tilt:  # yaw: the angle row is the rotation angle's
                sided.append((self.s_r, 1, limits.angle, len(rows)))
            angle = np.zeros(n)
            if tilt:
                angle[self.s_t] = 1.0
            if rotation:
                angle[self.s_r] = 1.0
            rows.append(angle)
            bounds.append(limits.angle)
        if rotation and tilt:  # the rotation angle alone gets rows of its own
            sided.append((self.s_r, 1, limits.angle, len(rows)))
            rows.append(np.eye(n)[self.s_r])
            bounds.append(limits.angle)
        Sel = np.array(rows)
        self.sided = [
            (s_x, kind, bound, nv + row + len(rows) * np.arange(nb))
            for s_x, kind, bound, row in sided
        ]
        self.sides = np.zeros(2)
        cons_u = np.eye(nv)
        cons_s = np.vstack([Sel @ Gam[k] for k in block_end])
        # false rotation: the roll/pitch rate (tilt + rotation) within the vehicle's rate
        # w +/- (tilt_rate_limit + |w|) in every block (bounds set per plan, see step)
        self.band = nb if (tilt and rotation) else 0
        band = np.zeros((self.band, nv))
        for j in range(self.band):
            band[j, j * m + self.i_qt] = band[j, j * m + self.i_qr] = 1.0
        first = np.concatenate([[0], np.cumsum(blocks)[:-1]])
        self.band_decay = np.exp(-first * step / decay_time) if decay_time > 0.0 else np.ones(nb)
        self.band_center = np.zeros(self.band)
        zx, zw = np.zeros((self.band, n)), np.zeros((self.band, rp))
        self.cons_x = np.vstack([np.zeros((nv, n))] + [Sel @ Phi[k] for k in block_end] + [zx])
        self.cons_w = np.vstack([np.zeros((nv, rp))] + [Sel @ Lam[k] for k in block_end] + [zw])
        hi = np.concatenate([np.tile(u_hi, nb), np.tile(np.array(bounds), nb), np.zeros(self.band)])
        self.upper0, self.lower0 = hi, -hi
        self._l = np.empty_like(hi)
        self._u = np.empty_like(hi)
        self._q = np.zeros(nv)
        self.solver = osqp.OSQP()
        self.solver.setup(
            P=sparse.csc_matrix(np.triu(H)),
            q=np.zeros(nv),
            A=sparse.csc_matrix(np.vstack([cons_u, cons_s, band])),
            l=self.lower0.copy(),
            u=self.upper0.copy(),
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=1e-4,
            eps_rel=1e-4,
            max_iter=200,
        )
        self.split = 1.0 - math.exp(-dt / split_time) if split_time > 0.0 else 1.0
        self.held = np.zeros(r)
        self.reference = np.zeros(rp)
        self.state = np.zeros(n)
        self.u = np.zeros(m)
        self.solved = True

    def step(self, w: Array) -> Array:
        """Plan from the current state for vehicle signals ``w``, apply the first input, return it."""
        x = self.state
        held, ref = self.held, self.reference
        held += self.split * (w - held)
        ref[:2] = held
        ref[2:] = w - held
        q, lo, hi = self._q, self._l, self._u
        np.dot(self.G_x, x, out=q)
        q += self.G_w @ ref
        np.dot(self.cons_x, x, out=lo)
        lo += self.cons_w @ ref
        np.subtract(self.upper0, lo, out=hi)
        np.subtract(self.lower0, lo, out=lo)
        if self.band:
            center = self.band_center
            np.multiply(self.band_decay, ref[3], out=center)
            center += ref[1]
            half = self.limits.tilt_rate + np.abs(center)
            lo[-self.band :] = center - half
            hi[-self.band :] = center + half
        for s_x, kind, bound, rows in self.sided:
            # stay on the side of the vehicle's sustained force (tilt) or its rate (rotation),
            # or return to neutral: the angle at every block end >= min(angle, 0), or mirrored
            side, angle = self._side(kind), float(x[s_x])
            self.sides[kind] = side  # the governor keeps the same side
            if side >= 0.0:
                lo[rows] += bound + min(angle, 0.0)
            if side <= 0.0:
                hi[rows] -= bound - max(angle, 0.0)
        self.solver.update(q=q, l=lo, u=hi)
        result = self.solver.solve(raise_error=False)
        u = self.u
        ok = result.info.status_val in (1, 2)  # solved, solved inaccurate
        self.solved = ok
        if ok and result.x is not None and np.all(np.isfinite(result.x[: self.m])):
            u[:] = result.x[: self.m]
        else:
            u[:] = 0.0
        self._govern(u, float(w[1]))
        self.state[:] = self.Ad0 @ x + self.Bd0 @ u + self.Ed0 @ w
        return u

    def _side(self, kind: int) -> float:
        """The side the tilt (``kind`` 0) or the rotation angle (1) may take: the sign
        of ``s f_low`` (the vehicle's low-passed specific force, m/s², which ``s g theta_t``
        cues) or of the vehicle's angular rate now (rad/s); 0 within ``SIDE_DEADBAND`` of none
        (then it only returns towards neutral)."""
        if kind == 0:
            value = self.gravity_sign * float(self.held[0])
        else:
            value = float(self.reference[1] + self.reference[3])
        dead = SIDE_DEADBAND[kind]
        return 1.0 if value > dead else -1.0 if value < -dead else 0.0

    def _govern(self, u: Array, rate: float) -> None:
        """Clip the first input so that every axis can still stop inside its box (see module).

        ``rate``: the vehicle's angular rate of this channel now (rad/s), for the false-rotation
        band of roll and pitch. The tilt and the rotation angle keep the sides :meth:`step` took
        (:meth:`_side`).
        """
        lim, dt, x = self.limits, self.dt, self.state
        if self.has_translation:
            p, v = float(x[self.s_p]), float(x[self.s_v])
            A = lim.acceleration
            hi = min(_brake_bound(p, v, dt, A, lim.position), (lim.velocity - v) / dt, A)
            lo = max(-_brake_bound(-p, -v, dt, A, lim.position), (-lim.velocity - v) / dt, -A)
            if lo <= hi:
                u[self.i_a] = min(max(float(u[self.i_a]), lo), hi)
            else:  # cannot happen from inside the invariant set; brake
                u[self.i_a] = -A if v > 0.0 else A
        theta_t = float(x[self.s_t]) if self.has_tilt else 0.0
        if self.has_tilt:
            q_hi = min(lim.tilt_rate, (lim.tilt - theta_t) / dt)
            q_lo = max(-lim.tilt_rate, (-lim.tilt - theta_t) / dt)
            q_lo, q_hi = _keep_side(float(self.sides[0]), theta_t, dt, q_lo, q_hi)
            u[self.i_qt] = min(max(float(u[self.i_qt]), q_lo), q_hi)
        if self.has_rotation:
            angle = theta_t + float(x[self.s_r])
            q_t = float(u[self.i_qt]) if self.has_tilt else 0.0
            q_hi = min(lim.rate, (lim.angle - angle) / dt - q_t)
            q_lo = max(-lim.rate, (-lim.angle - angle) / dt - q_t)
            if self.band:
                half = lim.tilt_rate + abs(rate)
                q_hi = min(q_hi, rate + half - q_t)
                q_lo = max(q_lo, rate - half - q_t)
            q_lo, q_hi = _keep_side(float(self.sides[1]), float(x[self.s_r]), dt, q_lo, q_hi)
            u[self.i_qr] = min(max(float(u[self.i_qr]), q_lo), q_hi) if q_lo <= q_hi else -q_t

    def position(self) -> tuple[float, float]:
        """Displacement and velocity (m, m/s), or zeros."""
        if not self.has_translation:
            return 0.0, 0.0
        return float(self.state[self.s_p]), float(self.state[self.s_v])

    def angles(self) -> tuple[float, float]:
        """Tilt and total angle (rad)."""
        tilt = float(self.state[self.s_t]) if self.has_tilt else 0.0
        rot = float(self.state[self.s_r]) if self.has_rotation else 0.0
        return tilt, tilt + rot


SIDE_DEADBAND = (1e-3, 1e-4)
"""What counts as no vehicle force (m/s²) and no vehicle rate (rad/s, 0.006°/s) for the side
rule: a trace's rounding (a rate of 1e-15 after a turn) must not pick a side."""


def _keep_side(side: float, angle: float, dt: float, lo: float, hi: float) -> tuple[float, float]:
    """Rate bounds (rad/s) narrowed so that ``angle + q dt`` does not cross neutral against
    ``side`` (+1: stays >= min(angle, 0); -1: <= max(angle, 0); 0: both, towards neutral)."""
    if side >= 0.0:
        lo = max(lo, (min(angle, 0.0) - angle) / dt)
    if side <= 0.0:
        hi = min(hi, (max(angle, 0.0) - angle) / dt)
    return lo, hi


def move_blocks(horizon: int) -> list[int]:
    """Lengths (intervals) of the plan's input blocks: 1, 1, 2, 2, 4, 4, ... summing to ``horizon``.

    Move blocking: the input is held over each block, so the QP has one input per block
    instead of one per interval (7 instead of 20 for the default horizon).
    """
    blocks: list[int] = []
    length, left = 1, horizon
    while left > 0:
        for _ in range(2):
            if left <= 0:
                break
            take = min(length, left)
            blocks.append(take)
            left -= take
        length *= 2
    return blocks


def _brake_bound(p: float, v: float, dt: float, A: float, P: float) -> float:
    """Largest acceleration over ``dt`` after which ``p1 + max(v1, 0)^2 / 2A <= P``."""
    c2 = dt * dt / (2.0 * A)
    c1 = dt * dt / 2.0 + v * dt / A
    c0 = p + v * dt + v * v / (2.0 * A) - P
    disc = c1 * c1 - 4.0 * c2 * c0
    if not (disc >= 0.0):
        return -A
    a = (-c1 + math.sqrt(disc)) / (2.0 * c2)
    if v + a * dt < 0.0:  # ends moving back: only the position bound matters
        a = 2.0 * (P - p - v * dt) / (dt * dt)
    return a


class OptimalCueing:
    """MPC cueing, one step per vehicle sample (see the module docstring)."""

    __slots__ = (
        "_cue_point",
        "_has_cue_point",
        "_head",
        "_output",
        "_w",
        "channels",
        "config",
        "dt",
    )

    def __init__(self, config: Config, dt: float) -> None:
        cue = config.cueing
        self.config, self.dt = config, dt
        weights = np.asarray(cue.optimal_weights, dtype=np.float64)

        def channel(
            translation: bool,
            tilt: bool,
            rotation: bool,
            sign: float,
            lim: ChannelLimits,
            exact_first: bool = False,
        ) -> Channel:
            return Channel(
                translation=translation,
                tilt=tilt,
                rotation=rotation,
                gravity_sign=sign,
                limits=lim,
                weights=weights,
                dt=dt,
                step=cue.optimal_step,
                horizon=cue.optimal_horizon,
                split_time=cue.optimal_split_time,
                decay_time=cue.optimal_decay_time,
                exact_first=exact_first,
            )

        def limits(axis: int, rot_axis: int) -> ChannelLimits:
            return ChannelLimits(
                position=float(cue.translation_limit[axis]) if axis >= 0 else 0.0,
                velocity=float(cue.velocity_limit[axis]) if axis >= 0 else 0.0,
                acceleration=float(cue.acceleration_limit[axis]) if axis >= 0 else 0.0,
                tilt=min(cue.tilt_limit, float(cue.rotation_limit[rot_axis]))
                if rot_axis >= 0
                else 0.0,
                tilt_rate=cue.tilt_rate_limit,
                angle=float(cue.rotation_limit[rot_axis]) if rot_axis >= 0 else 0.0,
                rate=min(
                    config.envelope.angular_velocity, float(cue.angular_velocity_limit[rot_axis])
                )
                if rot_axis >= 0
                else 0.0,
            )

        self.channels = (
            channel(True, True, True, -1.0, limits(0, 1)),  # surge + pitch
            channel(True, True, True, 1.0, limits(1, 0)),  # sway + roll
            channel(True, False, False, 0.0, limits(2, -1), exact_first=True),  # heave
            channel(False, False, True, 0.0, limits(-1, 2)),  # yaw
        )
        self._cue_point = CuePoint(cue.vehicle_reference_point, dt)
        self._has_cue_point = bool(np.any(cue.vehicle_reference_point))
        self._w = np.zeros(2)
        self._head = np.zeros(6)
        self._output = OutputStage(config, dt)

    def step(self, specific_force: Array, angular_velocity: Array) -> CueOutput:
        """The pose for one vehicle sample; :class:`CueingInputError` leaves the state as it was."""
        f, w = check_sample(specific_force, angular_velocity)
        f_r = self._cue_point.specific_force(f, w) if self._has_cue_point else f
        surge, sway, heave, yaw = self.channels
        out = self._output.out
        ref = self._w
        # surge + pitch (vehicle pitch rate w_y), sway + roll (w_x), heave, yaw
        for channel, force, rate in (
            (surge, f_r[0], w[1]),
            (sway, f_r[1], w[0]),
            (heave, f_r[2] - GRAVITY, 0.0),
            (yaw, 0.0, w[2]),
        ):
            ref[0], ref[1] = force, rate
            u = channel.step(ref)
            if channel.has_tilt:
                out.tilt_rate[1 if channel is surge else 0] = u[channel.i_qt]
        head = self._head
        head[0], _ = surge.position()
        head[1], _ = sway.position()
        head[2], _ = heave.position()
        tilt_pitch, head[4] = surge.angles()
        tilt_roll, head[3] = sway.angles()
        _, head[5] = yaw.angles()
        out.tilt[0], out.tilt[1] = tilt_roll, tilt_pitch
        return self._output.finish(head)
