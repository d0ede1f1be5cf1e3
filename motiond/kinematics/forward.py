"""Forward kinematics by Newton's method (eqs. 2.30-2.34) with the correct derivative.

The thesis iterates with the twist jacobian J as if it were d l / d pose; the true derivative
is ``J · diag(I, B)`` (B of eq. 2.8), and with it Newton converges quadratically. Each update
is line-searched on the residual (it never increases ``||g||``, which also keeps a warm start
on the assembly mode it started on), and a Levenberg-Marquardt step takes over where J is
singular. ``g_i(x) = ||R p_i + d - b_i|| - l_i`` (eq. 2.32); the residual reported is
``max |g_i|`` (m).

Two implementations: :func:`solve_forward` (plain numpy, the reference the tests compare
against) and :class:`ForwardKinematics` (the loop's solver: preallocated, warm-started,
optionally predicted from the last velocity, and compiled with numba when available).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from motiond.kinematics.stewart import Geometry, inverse_kinematics, jacobian, pose_jacobian

Array = NDArray[np.float64]

DEFAULT_TOLERANCE = 1e-10  # m, largest leg-length error accepted as converged
DEFAULT_MAX_ITERATIONS = 30
LINE_SEARCH_STEPS = 8  # halvings of a Newton step before the damped fallback
DAMPING_START = 1e-6  # Levenberg-Marquardt lambda (relative to ||J^T J||)


@dataclass(slots=True)
class FKSolution:
    """Result of one forward-kinematics solve.

    ``pose``: base-frame ``[x, y, z, roll, pitch, yaw]`` (m, rad); ``iterations``: Newton
    updates applied; ``residual``: largest leg-length error ``max |g_i|`` (m); ``converged``:
    residual <= tolerance.
    """

    pose: Array
    iterations: int
    residual: float
    converged: bool


def _damped_step(Jx: Array, g: Array, damping: float) -> Array:
    """Levenberg-Marquardt step ``-(Jx^T Jx + lambda I)^-1 Jx^T g``."""
    JtJ = Jx.T @ Jx
    scale = float(np.trace(JtJ)) / 6.0 or 1.0
    return np.asarray(np.linalg.solve(JtJ + damping * scale * np.eye(6), -(Jx.T @ g)))


def solve_forward(
    geometry: Geometry,
    lengths: Array,
    guess: Array,
    tolerance: float = DEFAULT_TOLERANCE,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
) -> FKSolution:
    """Newton FK in plain numpy from a base-frame guess; the reference implementation."""
    lengths = np.asarray(lengths, dtype=np.float64)
    x = np.array(guess, dtype=np.float64)
    g = inverse_kinematics(geometry, x) - lengths
    cost = float(g @ g)
    iterations = 0
    damping = DAMPING_START
    while float(np.max(np.abs(g))) > tolerance and iterations < max_iterations:
        Jx = pose_jacobian(geometry, x)
        try:
            step = np.linalg.solve(Jx, -g)
        except np.linalg.LinAlgError:
            step = _damped_step(Jx, g, damping)
        accepted = False
        for _ in range(2):
            alpha = 1.0
            for _ in range(LINE_SEARCH_STEPS):
                x_new = x + alpha * step
                g_new = inverse_kinematics(geometry, x_new) - lengths
                cost_new = float(g_new @ g_new)
                if np.isfinite(cost_new) and cost_new < cost:
                    accepted = True
                    break
                alpha *= 0.5
            if accepted:
                break
            damping *= 100.0
            step = _damped_step(Jx, g, damping)
        if not accepted:
            break
        x, g, cost = x_new, g_new, cost_new
        iterations += 1
    residual = float(np.max(np.abs(g)))
    return FKSolution(x, iterations, residual, residual <= tolerance)


def solve_forward_thesis(
    geometry: Geometry,
    lengths: Array,
    guess: Array,
    tolerance: float = DEFAULT_TOLERANCE,
    max_iterations: int = 100,
) -> FKSolution:
    """The thesis's iteration (eq. 2.34): Newton with J alone, no line search.

    Kept as the baseline the benchmark measures against; it converges only linearly once
    rotations combine.
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    x = np.array(guess, dtype=np.float64)
    g = inverse_kinematics(geometry, x) - lengths
    iterations = 0
    while float(np.max(np.abs(g))) > tolerance and iterations < max_iterations:
        x = x - np.linalg.solve(jacobian(geometry, x), g)
        g = inverse_kinematics(geometry, x) - lengths
        iterations += 1
    residual = float(np.max(np.abs(g)))
    return FKSolution(x, iterations, residual, bool(residual <= tolerance))


class ForwardKinematics:
    """The control loop's FK: warm-started from the last pose, optionally predicted.

    ``solve(lengths)`` starts from the last solution (plus ``last - previous`` when
    ``predict`` is set: the last velocity times one period) and returns a reused
    :class:`FKSolution` that the next call overwrites. ``compiled`` selects the numba kernel
    (:mod:`motiond.kinematics._compiled`); without numba it falls back to the numpy path.
    """

    __slots__ = (
        "_base",
        "_guess",
        "_kernel",
        "_last",
        "_platform",
        "_previous",
        "_solution",
        "_valid_history",
        "geometry",
        "max_iterations",
        "predict",
        "tolerance",
    )

    def __init__(
        self,
        geometry: Geometry,
        tolerance: float = DEFAULT_TOLERANCE,
        max_iterations: int = DEFAULT_MAX_ITERATIONS,
        predict: bool = True,
        compiled: bool = True,
    ) -> None:
        self.geometry = geometry
        self.tolerance = tolerance
        self.max_iterations = max_iterations
        self.predict = predict
        self._base = np.ascontiguousarray(geometry.base_joints)
        self._platform = np.ascontiguousarray(geometry.platform_joints)
        self._last = np.array(geometry.neutral, dtype=np.float64)
        self._previous = self._last.copy()
        self._guess = self._last.copy()
        self._valid_history = 0
        self._solution = FKSolution(self._last.copy(), 0, 0.0, True)
        self._kernel = None
        if compiled:
            from motiond.kinematics import _compiled

            self._kernel = _compiled.load_kernel()

    @property
    def last_pose(self) -> Array:
        """The last converged pose (base frame); read-only view, overwritten by the next solve."""
        return self._last

    @property
    def compiled(self) -> bool:
        """True when the numba kernel is in use."""
        return self._kernel is not None

    def reset(self, pose: Array) -> None:
        """Forget the history and warm-start the next solve from ``pose`` (base frame)."""
        self._last[:] = pose
        self._previous[:] = pose
        self._valid_history = 0

    def solve(self, lengths: Array, guess: Array | None = None) -> FKSolution:
        """Solve for the base-frame pose from six lengths (m); reuses the returned object."""
        if guess is not None:
            self._guess[:] = guess
        elif self.predict and self._valid_history >= 2:
            np.subtract(self._last, self._previous, out=self._guess)
            self._guess += self._last
        else:
            self._guess[:] = self._last
        sol = self._solution
        if self._kernel is not None:
            sol.pose[:] = self._guess
            iterations, residual = self._kernel(
                self._base,
                self._platform,
                np.asarray(lengths, dtype=np.float64),
                sol.pose,
                self.tolerance,
                self.max_iterations,
            )
            sol.iterations = int(iterations)
            sol.residual = float(residual)
        else:
            ref = solve_forward(
                self.geometry, lengths, self._guess, self.tolerance, self.max_iterations
            )
            sol.pose[:] = ref.pose
            sol.iterations = ref.iterations
            sol.residual = ref.residual
        sol.converged = sol.residual <= self.tolerance
        if sol.converged:
            self._previous[:] = self._last
            self._last[:] = sol.pose
            self._valid_history = min(self._valid_history + 1, 2)
        else:
            self._valid_history = 0
        return sol
