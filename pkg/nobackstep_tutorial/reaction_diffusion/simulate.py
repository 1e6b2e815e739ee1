"""Simulation of the reaction-diffusion plant ``u_t = u_xx + lam(x) u``, open and closed loop.

The plant lives on (0, 1) with ``u(0, t) = 0`` and the control at the other end,
``u(1, t) = U(t)``. Space is discretized by the three-point Laplacian on the uniform grid
(second order); the interior values ``v = (u_1, ..., u_{n-2})`` obey

    v' = A v + e U / h^2,    A = D2 + diag(lam),

where ``e`` is the last unit vector. Time is integrated by Crank-Nicolson (second order,
A-stable), with a Rannacher-type start-up: the first steps are taken by an L-stable scheme,
which damps the high-frequency error that non-smooth or incompatible initial data
(``u0(1) != U(0)``) would otherwise leave undamped under Crank-Nicolson. The scheme is
extrapolated implicit Euler, ``2 E(dt/2)^2 - E(dt)``, second order too; its half steps use
Crank-Nicolson's matrix ``I - dt A / 2``, the full step ``I - dt A``.

The backstepping feedback ``U = integral_0^1 k(1, y) u(y) dy`` (trapezoid rule) is linear in
the state, including its own boundary value, so it is eliminated exactly: ``U = c . v`` with
``c = g_int / (1 - g_n)``. The closed loop is then ``v' = (A + e c^T / h^2) v``, a tridiagonal
matrix plus a rank-one term, solved by Sherman-Morrison: every step is implicit in the
control, too. A callable ``controller`` is called once per step with the state predicted with
the previous boundary value; the step is then corrected for the new value (exact for the
linear response of the interior to the boundary).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_banded

from ..grids import FloatArray, check_grid, check_values
from ..transport.simulate import Trajectory, select_controller
from ..validation import real_number, whole_number
from .kernels import MIN_POINTS, check_lambda, control_gain

Controller = Callable[[float, FloatArray], float]
STARTUP_STEPS = 2
DEFAULT_STEPS_PER_CELL = 4  # dt = h / 4 by default
MAX_TRAJECTORY_BYTES = 2 * 1024**3
MAX_RD_STEPS = 1_000_000  # about a minute here at any grid size: beyond, a larger dt
# The largest state the simulator accepts: beyond it products of states leave float64, so
# the loop is reported as diverging before NaN appears.
STATE_LIMIT = 1e150


def rd_time_step(dt: float | None, h: float, t_end: float, lam: FloatArray) -> tuple[float, int]:
    """Validate the final time and the step; return the step used and the number of steps.

    ``dt=None`` means ``h / 4``. Crank-Nicolson is stable for any step on the decaying modes,
    but on the plant's growing modes (rate below ``max lam``) its factor
    ``(1 + dt mu / 2) / (1 - dt mu / 2)`` is singular at ``dt mu = 2``, so the step must
    keep ``dt max(lam) < 1``.

    Raises
    ------
    ValueError
        For a non-positive or non-finite ``t_end`` or ``dt``, or ``dt max(lam) >= 1``.
    """
    t_end = real_number(t_end, "t_end", positive=True)
    step = h / DEFAULT_STEPS_PER_CELL if dt is None else real_number(dt, "dt", positive=True)
    largest = float(max(np.max(lam), 0.0))
    if step * largest >= 1.0:
        raise ValueError(
            f"dt = {step:.4g} is too large for max(lam) = {largest:.4g}: the implicit step "
            f"needs dt max(lam) < 1 (Crank-Nicolson is singular on a mode growing at 2 / dt)"
        )
    if t_end / step > MAX_RD_STEPS:
        raise ValueError(
            f"t_end = {t_end:.4g} with dt = {step:.3g} needs {t_end / step:.3g} time steps, "
            f"more than the {MAX_RD_STEPS:,} allowed: use a larger dt or a shorter t_end"
        )
    steps = max(1, math.ceil(t_end / step - 1e-9))
    return t_end / steps, steps


def _describe(value: object) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


def control_value(value: object, t: float) -> float:
    """A controller's answer as one finite float, or a ``ValueError`` naming the controller.

    Accepts a real number, or an array holding exactly one; refuses ``None``, strings,
    complex numbers, arrays of another size and non-finite values.
    """
    if value is None or isinstance(value, str | bytes | bool | np.bool_):
        raise ValueError(
            f"the controller must return one real number, got {_describe(value)} at t = {t:.4g}"
        )
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"the controller must return one real number, got {_describe(value)} at t = {t:.4g}"
        ) from error
    if array.dtype.kind not in "iuf" or array.size != 1:
        raise ValueError(
            f"the controller must return one real number, got {_describe(value)} at t = {t:.4g}"
        )
    number = float(array.reshape(()))
    if not math.isfinite(number):
        raise ValueError(f"the controller returned {number} at t = {t:.4g}")
    return number


def check_state(state: FloatArray, t: float, closed: bool) -> None:
    """Raise when the state has left the float range (or is about to)."""
    largest = float(np.max(np.abs(state), initial=0.0))
    if largest <= STATE_LIMIT:  # NaN fails this comparison too
        return
    loop = (
        "the closed loop is unstable, or the grid and step do not resolve it"
        if closed
        else "the open loop is unstable (lam exceeds what diffusion damps); add feedback or "
        "shorten t_end"
    )
    raise ValueError(
        f"the state left the float64 range at t = {t:.4g} (max |u| = {largest:.3g}): {loop}"
    )


class _ImplicitStage:
    """Solves with ``M = I - tau A`` (tridiagonal), or ``M - (tau / h^2) e c^T`` in closed loop.

    ``A`` is the interior Laplacian plus ``diag(lam)`` and ``e`` the last unit vector; the
    rank-one closed-loop term is handled by Sherman-Morrison. ``response = M^{-1} e`` gives
    the linear response of a step to the new boundary value.
    """

    def __init__(self, lam_interior: FloatArray, h: float, tau: float, row: FloatArray | None):
        m = lam_interior.size
        self.h2 = h * h
        self.tau = tau
        self.boundary_weight = tau / self.h2  # coefficient of U in the step
        self.diagonal_a = -2.0 / self.h2 + lam_interior
        self.banded = np.zeros((3, m))
        self.banded[0, 1:] = -self.boundary_weight
        self.banded[1] = 1.0 - tau * self.diagonal_a
        self.banded[2, :-1] = -self.boundary_weight
        unit = np.zeros(m)
        unit[-1] = 1.0
        self.unit = unit
        self.row = row
        self.response = self._solve_open(unit)
        if row is not None:
            self.denominator = 1.0 - self.boundary_weight * float(row @ self.response)
            if abs(self.denominator) < 1e-12:
                raise ValueError("the closed-loop implicit step is singular: change dt or h")

    def _solve_open(self, rhs: FloatArray) -> FloatArray:
        return solve_banded((1, 1), self.banded, rhs, check_finite=False)

    def solve(self, rhs: FloatArray) -> FloatArray:
        """``v`` with ``M v = rhs + (tau / h^2) e U`` and ``U = c . v`` in closed loop."""
        solution = self._solve_open(rhs)
        if self.row is not None:
            solution += self.response * (
                self.boundary_weight * float(self.row @ solution) / self.denominator
            )
        return solution

    def explicit(self, v: FloatArray, boundary: float) -> FloatArray:
        """``(I + tau A) v + (tau / h^2) e U`` (the explicit half of Crank-Nicolson)."""
        out = v + self.tau * self.diagonal_a * v
        out[:-1] += self.boundary_weight * v[1:]
        out[1:] += self.boundary_weight * v[:-1]
        out[-1] += self.boundary_weight * boundary
        return out


def rd_feedback_row(kernel: ArrayLike, x: ArrayLike) -> FloatArray:
    """``c`` with ``U = c . (u_1, ..., u_{n-2})``: the feedback with its boundary eliminated.

    The trapezoid rule ``U = sum_j g_j u_j`` contains ``u_{n-1} = U`` itself with the weight
    ``g_{n-1} = h k(1, 1) / 2``; solving for ``U`` gives ``c = g_interior / (1 - g_{n-1})``.
    """
    gain = control_gain(kernel, x)
    if gain.ndim != 1:
        raise ValueError(f"one kernel of shape (n, n) expected, got gain shape {gain.shape}")
    if abs(1.0 - gain[-1]) < 1e-12:
        raise ValueError("h k(1, 1) / 2 = 1: the feedback cannot be solved for U")
    return gain[1:-1] / (1.0 - gain[-1])


def rd_kernel_controller(kernel: ArrayLike, x: ArrayLike) -> Controller:
    """The backstepping feedback ``U = integral_0^1 k(1, y) u(y) dy`` as a controller.

    The returned ``controller(t, u)`` ignores ``u[-1]`` (the previous boundary value) and
    returns the value ``U`` consistent with itself, ``U = c . u[1:-1]``
    (:func:`rd_feedback_row`).
    """
    row = rd_feedback_row(kernel, x)

    def control(t: float, u: FloatArray) -> float:
        return float(row @ u[1:-1])

    return control


def simulate_rd(
    lam: ArrayLike,
    x: ArrayLike,
    u0: ArrayLike,
    t_end: float,
    *,
    kernel: ArrayLike | None = None,
    controller: Controller | None = None,
    dt: float | None = None,
    startup: int = STARTUP_STEPS,
) -> Trajectory:
    """Simulate ``u_t = u_xx + lam(x) u``, ``u(0, t) = 0``, ``u(1, t) = U(t)``.

    Parameters
    ----------
    lam : array_like, shape (n,)
        Reaction coefficient on the grid.
    x : array_like, shape (n,)
        Uniform grid on [0, 1], at least 5 points.
    u0 : array_like, shape (n,)
        Initial state (``u0[0]`` is replaced by the boundary value 0).
    t_end : float
        Final time.
    kernel : array_like, shape (n, n), optional
        Backstepping kernel: ``U(t) = integral_0^1 k(1, y) u(y, t) dy``, implicit in every step.
    controller : callable, optional
        ``controller(t, u) -> float``, called once per step with the new state predicted with
        the previous boundary value (``u[-1]``); for observers and learned feedback laws. If
        it also has a method ``observe(t, u)``, that is called with every state as stored
        (``t = 0`` included), after the step's control has been applied: a sensor at the
        actuated end reads its measurement there.
    dt : float, optional
        Time step, default ``h / 4``; ``dt max(lam) >= 1`` raises ``ValueError``.
    startup : int
        Number of initial steps taken by extrapolated implicit Euler,
        ``2 E(dt/2)^2 - E(dt)`` (second order and L-stable, a Rannacher-type start that damps
        what non-smooth data excite); 0 gives plain Crank-Nicolson from the start.

    Returns
    -------
    Trajectory
        ``u[i, -1] == U[i]``; with neither ``kernel`` nor ``controller`` the loop is open,
        ``U = 0``.

    Raises
    ------
    ValueError
        For a bad grid, mismatched or non-finite inputs, both feedback options at once, a
        ``startup`` that is not a non-negative whole number, a ``t_end`` or ``dt`` that is
        not a positive real number, a step the scheme cannot take, more than
        ``MAX_RD_STEPS`` steps or a trajectory above 2 GiB (all before allocating), a
        controller that does not return one finite real number, and a state that leaves the
        float64 range (``STATE_LIMIT``): the loop is unstable or under-resolved.
    """
    grid, h = check_grid(x, min_points=MIN_POINTS)
    values = check_lambda(lam, grid)
    state = check_values(u0, grid, "u0").copy()
    if values.ndim != 1 or state.ndim != 1:
        raise ValueError("simulate_rd takes one lam and one initial state, both of shape (n,)")
    startup = whole_number(startup, "startup", minimum=0)
    if np.max(np.abs(state)) > STATE_LIMIT:
        raise ValueError(
            f"u0 has values up to {np.max(np.abs(state)):.3g}, beyond the {STATE_LIMIT:.0e} "
            "the simulator accepts (products of such states leave float64)"
        )
    dt, steps = rd_time_step(dt, h, t_end, values)
    size = (steps + 1) * grid.size * 8
    if size > MAX_TRAJECTORY_BYTES:
        raise ValueError(
            f"{steps} steps on {grid.size} points need {size / 1024**3:.1f} GiB of trajectory, "
            f"above {MAX_TRAJECTORY_BYTES / 1024**3:.0f} GiB: use a larger dt or a shorter t_end"
        )
    row = None
    if kernel is not None:
        if controller is not None:
            raise ValueError("give either kernel or controller, not both")
        row = rd_feedback_row(kernel, grid)
    control = select_controller(None, controller, grid)
    closed = row is not None or control is not None

    lam_interior = values[1:-1]
    half_stage = _ImplicitStage(lam_interior, h, 0.5 * dt, row)  # Crank-Nicolson, half steps
    full_stage = _ImplicitStage(lam_interior, h, dt, row) if startup else None

    def crank_nicolson(v: FloatArray, boundary: float, guess: float) -> FloatArray:
        rhs = half_stage.explicit(v, boundary)
        if row is None:
            rhs[-1] += half_stage.boundary_weight * guess  # the new value, predicted
        return half_stage.solve(rhs)

    def extrapolated_euler(v: FloatArray, boundary: float, guess: float) -> FloatArray:
        """``2 E(dt/2)^2 v - E(dt) v`` (E: implicit Euler): second order, L-stable."""

        def forcing(stage: _ImplicitStage, value: float) -> FloatArray | float:
            return 0.0 if row is not None else stage.unit * (stage.boundary_weight * value)

        middle = half_stage.solve(v + forcing(half_stage, 0.5 * (boundary + guess)))
        halves = half_stage.solve(middle + forcing(half_stage, guess))
        return 2.0 * halves - full_stage.solve(v + forcing(full_stage, guess))

    # How the end of a step responds to the new boundary value (for the controller's
    # correction): Crank-Nicolson, and the extrapolated start-up step (whose middle half step
    # sees the mean of the old and new values).
    cn_response = half_stage.boundary_weight * half_stage.response
    if full_stage is not None:
        halves_response = half_stage.boundary_weight * (
            half_stage.response + 0.5 * half_stage._solve_open(half_stage.response)
        )
        startup_response = 2.0 * halves_response - full_stage.boundary_weight * full_stage.response

    times = np.linspace(0.0, dt * steps, steps + 1)
    states = np.empty((steps + 1, grid.size))
    states[0] = state
    states[0, 0] = 0.0
    interior = state[1:-1].copy()
    # The boundary value the first step starts from: u0(1) for a callable controller (its
    # prediction, corrected after the call), 0 in open loop; unused in closed loop.
    boundary = float(state[-1]) if control is not None else 0.0
    if row is not None:
        boundary = float(row @ interior)
    observe = getattr(control, "observe", None) if control is not None else None
    if observe is not None:
        observe(0.0, states[0].copy())
    for step in range(steps):
        starting = step < startup
        # A callable's new value is predicted as the previous one and corrected after the call.
        # (Linear extrapolation would make the predictor-corrector coupling unstable when the
        # feedback's own sensitivity to the boundary value is not small.)
        guess = boundary
        new = (extrapolated_euler if starting else crank_nicolson)(interior, boundary, guess)
        if row is not None:
            new_boundary = float(row @ new)
        elif control is None:
            new_boundary = 0.0
        else:
            predicted = np.concatenate(([0.0], new, [boundary]))
            new_boundary = control_value(control(times[step + 1], predicted), times[step + 1])
            new = new + (startup_response if starting else cn_response) * (new_boundary - guess)
        if not abs(new_boundary) <= STATE_LIMIT or not np.all(np.abs(new) <= STATE_LIMIT):
            check_state(np.append(new, new_boundary), times[step + 1], closed)
        states[step + 1, 0] = 0.0
        states[step + 1, 1:-1] = new
        states[step + 1, -1] = new_boundary
        interior, boundary = new, new_boundary
        if observe is not None:
            observe(float(times[step + 1]), states[step + 1].copy())
    return Trajectory(t=times, x=grid, u=states)
