"""Output feedback for the reaction-diffusion plant: a backstepping observer of the boundary flux.

The plant ``u_t = u_xx + lam(x) u``, ``u(0) = 0``, ``u(1) = U`` is measured at the end opposite
to the actuator (anti-collocated): ``y(t) = u_x(0, t)``. The observer copies the plant and
injects the output error,

    u_hat_t = u_hat_xx + lam(x) u_hat + p1(x) (y - u_hat_x(0, t)),  u_hat(0) = 0,  u_hat(1) = U,

so the error ``e = u - u_hat`` obeys ``e_t = e_xx + lam e - p1(x) e_x(0)``, ``e(0) = e(1) = 0``.
The transformation ``e = e_w - integral_0^x p(x, y) e_w(y) dy`` maps it onto the heat equation
``e_w,t = e_w,xx`` (decay rate ``pi^2``) exactly when

    p_xx - p_yy = -lam(x) p,   p(1, y) = 0,   p(x, x) = -1/2 integral_x^1 lam,   p1(x) = -p(x, 0).

Reflecting the triangle, ``p(x, y) = k~(1 - y, 1 - x)`` where ``k~`` is the controller kernel
of the reflected coefficient ``lam~(s) = lam(1 - s)``: the observer's kernel is the dual of
the controller's, computed by the same solver, and ``p1(x) = -k~(1, 1 - x)``.

:class:`RdObserver` integrates the observer with the scheme of
:func:`~nobackstep_tutorial.reaction_diffusion.simulate.simulate_rd` (three-point Laplacian,
Crank-Nicolson
with an extrapolated implicit-Euler start), with its own feedback ``U = integral k(1, y)
u_hat(y) dy`` and the output injection both implicit, and returns that control: the plant's
full state is never used, only ``y`` (by a second-order one-sided difference at ``x = 0``).

:class:`RdCollocatedObserver` measures at the actuated end instead, ``y(t) = u_x(1, t)``, and
injects ``p1(x) (y - u_hat_x(1, t))``. The error ``e = e_w - integral_x^1 p(x, y) e_w(y) dy``
(an upper Volterra map) follows the heat equation when

    p_xx - p_yy = -lam(x) p  (x <= y),   p(0, y) = 0,   p(x, x) = -1/2 integral_0^x lam,
    p1(x) = p(x, 1),

which the transposed controller kernel solves: ``p(x, y) = k(y, x)``, so ``p1(x) = k(1, x)``,
the last row of the controller's own kernel for the same ``lam``. No second solve, no
reflection: a kernel from a learned ``lam -> k`` operator gives both gains.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import lu_factor, lu_solve

from ..grids import FloatArray, check_grid, check_values
from ..pide.kernels import check_triangle
from ..validation import real_number
from .kernels import MIN_POINTS, check_lambda, solve_rd_kernel
from .simulate import DEFAULT_STEPS_PER_CELL, STARTUP_STEPS, rd_feedback_row

MAX_OBSERVER_POINTS = 1001  # the observer's step matrices are dense


def rd_observer_kernel(lam: ArrayLike, x: ArrayLike, method: str = "box") -> FloatArray:
    """The observer kernel ``P[i, j] = p(x_i, x_j)`` (``j <= i``): ``k~(1 - y, 1 - x)``.

    Parameters
    ----------
    lam : array_like, shape (..., n)
        Reaction coefficient (batched like
        :func:`~nobackstep_tutorial.reaction_diffusion.kernels.solve_rd_kernel`).
    x : array_like, shape (n,)
        Uniform grid.
    method : str
        Passed to :func:`~nobackstep_tutorial.reaction_diffusion.kernels.solve_rd_kernel`.

    Returns
    -------
    ndarray, shape (..., n, n)
        Zero above the diagonal, ``p(1, y) = 0`` on the last row.
    """
    grid, _ = check_grid(x, min_points=MIN_POINTS)
    values = check_lambda(lam, grid)
    reflected = solve_rd_kernel(values[..., ::-1], grid, method)  # type: ignore[arg-type]
    return np.swapaxes(reflected[..., ::-1, ::-1], -1, -2)


def rd_observer_gain(lam: ArrayLike, x: ArrayLike, method: str = "box") -> FloatArray:
    """The output-injection gain ``p1(x) = -p(x, 0) = -k~(1, 1 - x)``, shape (..., n).

    ``p1(0) = 1/2 integral_0^1 lam`` and ``p1(1) = 0``.
    """
    grid, _ = check_grid(x, min_points=MIN_POINTS)
    values = check_lambda(lam, grid)
    reflected = solve_rd_kernel(values[..., ::-1], grid, method)  # type: ignore[arg-type]
    return -reflected[..., -1, ::-1]


def boundary_flux(u: ArrayLike, h: float) -> FloatArray:
    """``u_x(0) ~ (-3 u_0 + 4 u_1 - u_2) / (2 h)`` over the last axis (second order)."""
    values = np.asarray(u, dtype=np.float64)
    return (-3.0 * values[..., 0] + 4.0 * values[..., 1] - values[..., 2]) / (2.0 * h)


class RdObserver:
    """Observer-based backstepping controller from the flux measurement ``y = u_x(0, t)``.

    Use it as the ``controller`` of
    :func:`~nobackstep_tutorial.reaction_diffusion.simulate.simulate_rd`
    with the same ``dt``: it reads only ``u[0..2]`` (the measurement) of the state it is given.

    Parameters
    ----------
    lam : array_like, shape (n,)
        Reaction coefficient (known to the observer).
    x : array_like, shape (n,)
        Uniform grid, 5 to 1001 points.
    kernel : array_like, shape (n, n)
        Controller kernel, applied to the estimate: ``U = integral k(1, y) u_hat(y) dy``.
    gain : array_like, shape (n,), optional
        Output-injection gain ``p1``; default :func:`rd_observer_gain` (pass an approximate
        one, for example a learned one, to study its effect).
    dt : float, optional
        The simulation's time step (default ``h / 4``, the simulator's default).
    initial_guess : array_like, shape (n,), optional
        ``u_hat(x, 0)``, default zero.
    initial_measurement : float, optional
        ``y(0)``, which a simulation does not pass to its controller; by default the first
        measurement stands in for it (it matters for the first step only).
    startup : int
        Extrapolated implicit-Euler steps at the start (as in the simulator).

    Attributes
    ----------
    gain : ndarray, shape (n,)
        The output-injection gain in use. The estimates are :attr:`estimates` at the
        :attr:`times`.

    Raises
    ------
    ValueError
        For a bad grid, mismatched arrays, a non-positive ``dt``, or calls that are not at
        consecutive steps ``dt, 2 dt, ...``.
    """

    def __init__(
        self,
        lam: ArrayLike,
        x: ArrayLike,
        kernel: ArrayLike,
        *,
        gain: ArrayLike | None = None,
        dt: float | None = None,
        initial_guess: ArrayLike | None = None,
        initial_measurement: float | None = None,
        startup: int = STARTUP_STEPS,
    ) -> None:
        grid, h = check_grid(x, min_points=MIN_POINTS)
        if grid.size > MAX_OBSERVER_POINTS:
            raise ValueError(
                f"RdObserver uses dense step matrices: at most {MAX_OBSERVER_POINTS} grid "
                f"points, got {grid.size}"
            )
        values = check_lambda(lam, grid)
        if values.ndim != 1:
            raise ValueError(f"RdObserver takes one lam of shape (n,), got {values.shape}")
        step = h / DEFAULT_STEPS_PER_CELL if dt is None else float(dt)
        if not (math.isfinite(step) and step > 0):
            raise ValueError(f"dt must be positive and finite, got {dt}")
        count = real_number(startup, "startup", nonnegative=True)
        if isinstance(startup, bool) or count != int(count):
            raise ValueError(f"startup must be a non-negative integer, got {startup!r}")
        if initial_measurement is not None:
            initial_measurement = real_number(initial_measurement, "initial_measurement")
        self.h, self.dt, self.startup = h, step, int(count)
        self.gain = (
            self._default_gain(values, grid, kernel)
            if gain is None
            else check_values(gain, grid, "gain").copy()
        )
        if self.gain.ndim != 1:
            raise ValueError(f"gain must have shape ({grid.size},), got {self.gain.shape}")
        self.row = rd_feedback_row(kernel, grid)
        guess = (
            np.zeros_like(grid)
            if initial_guess is None
            else check_values(initial_guess, grid, "initial_guess")
        )
        self._generator = self._observer_matrix(values[1:-1], h)
        m = grid.size - 2
        self._half = lu_factor(np.eye(m) - 0.5 * step * self._generator)
        self._full = lu_factor(np.eye(m) - step * self._generator) if startup else None
        self._injection = self.gain[1:-1]
        self._initial_guess = guess
        self._initial_measurement = initial_measurement
        self.reset()

    @staticmethod
    def _default_gain(values: FloatArray, grid: FloatArray, kernel: ArrayLike) -> FloatArray:
        """:func:`rd_observer_gain` of the plant's ``lam``."""
        return rd_observer_gain(values, grid)

    def _flux_row(self, h: float) -> FloatArray:
        """``d`` with ``u_hat_x(0) ~ d . u_hat[1:-1]`` (``u_hat(0) = 0``)."""
        flux = np.zeros(self.row.size)
        flux[:2] = np.array([4.0, -1.0]) / (2.0 * h)
        return flux

    def _observer_matrix(self, lam_interior: FloatArray, h: float) -> FloatArray:
        """``A + e c^T / h^2 - p1 d^T``: plant, own feedback, and output injection."""
        m = lam_interior.size
        generator = (
            np.diag(-2.0 / h**2 + lam_interior)
            + np.diag(np.full(m - 1, 1.0 / h**2), 1)
            + np.diag(np.full(m - 1, 1.0 / h**2), -1)
        )
        generator[-1] += self.row / h**2
        generator -= np.outer(self.gain[1:-1], self._flux_row(h))
        return generator

    def reset(self) -> None:
        """Back to time 0 and the initial guess."""
        self._step = 0
        self._estimate = self._initial_guess[1:-1].copy()
        self._measurement = self._initial_measurement
        first = np.concatenate(([0.0], self._estimate, [float(self.row @ self._estimate)]))
        self._history = [first]

    def _check_next_time(self, t: float) -> None:
        """Refuse a call at any time but the next step's (a different ``dt``, a skipped step)."""
        step = self._step + 1
        if abs(t - step * self.dt) > 1e-9 * max(1.0, t):
            raise ValueError(
                f"the observer expects the next step t = {step * self.dt:.6g}, got t = {t:.6g}"
                " (same dt as the simulation? call reset() to start over)"
            )

    def __call__(self, t: float, u: FloatArray) -> float:
        """Measure ``y = u_x(0, t)`` in the state given, advance the estimate, return ``U(t)``."""
        self._check_next_time(t)
        y_new = float(boundary_flux(u, self.h))
        y_old = y_new if self._measurement is None else self._measurement
        v, p, dt = self._estimate, self._injection, self.dt
        if self._step < self.startup:  # 2 E(dt/2)^2 - E(dt)
            middle = lu_solve(self._half, v + 0.25 * dt * p * (y_old + y_new))
            halves = lu_solve(self._half, middle + 0.5 * dt * p * y_new)
            new = 2.0 * halves - lu_solve(self._full, v + dt * p * y_new)
        else:  # Crank-Nicolson
            rhs = v + 0.5 * dt * (self._generator @ v) + 0.5 * dt * p * (y_old + y_new)
            new = lu_solve(self._half, rhs)
        control = float(self.row @ new)
        self._estimate, self._measurement, self._step = new, y_new, self._step + 1
        self._history.append(np.concatenate(([0.0], new, [control])))
        return control

    @property
    def times(self) -> FloatArray:
        """Times of the stored estimates, ``0, dt, ..., (steps) dt``."""
        return self.dt * np.arange(len(self._history))

    @property
    def estimates(self) -> FloatArray:
        """``u_hat`` at :attr:`times`, shape (len(times), n)."""
        return np.array(self._history)


class RdCollocatedObserver(RdObserver):
    """Observer-based backstepping controller from the collocated flux ``y = u_x(1, t)``.

    Sensor and actuator at the same end. The output-injection gain is the controller
    kernel's last row, ``p1(x) = k(1, x)``, for the same ``lam``: the observer kernel is the
    transposed controller kernel, ``p(x, y) = k(y, x)``. The estimate's flux
    ``u_hat_x(1) = (3 U - 4 u_hat_{n-2} + u_hat_{n-3}) / (2 h)``, with ``U`` its own feedback,
    is implicit in each step. The measurement of the state at the end of a step depends on
    the control of that step, so it is read after the step (``observe``, which
    :func:`~nobackstep_tutorial.reaction_diffusion.simulate.simulate_rd` calls with every stored
    state) and
    enters the next step extrapolated linearly from the last two readings (second order).

    Parameters
    ----------
    lam, x, kernel, dt, initial_guess, startup
        As in :class:`RdObserver`.
    gain : array_like, shape (n,), optional
        Output-injection gain; default ``kernel[-1]`` (``k(1, x)``).
    initial_measurement : float, optional
        Not used: the first reading comes from ``observe(0, u0)``.

    Raises
    ------
    ValueError
        As :class:`RdObserver`, and when a step is asked for before a measurement was read.
    """

    @staticmethod
    def _default_gain(values: FloatArray, grid: FloatArray, kernel: ArrayLike) -> FloatArray:
        """``k(1, x)``, the kernel's last row."""
        return check_triangle(kernel, grid, "kernel")[-1].copy()

    def _flux_row(self, h: float) -> FloatArray:
        """``d`` with ``u_hat_x(1) ~ d . u_hat[1:-1]``, ``u_hat(1) = c . u_hat[1:-1]``."""
        flux = 3.0 * self.row / (2.0 * h)
        flux[-1] -= 4.0 / (2.0 * h)
        flux[-2] += 1.0 / (2.0 * h)
        return flux

    def reset(self) -> None:
        """Back to time 0, the initial guess and no measurement."""
        super().reset()
        self._readings: list[float] = []

    def observe(self, t: float, u: FloatArray) -> None:
        """Read ``y = u_x(1, t)`` from a stored state (``t`` the time of the latest step)."""
        if abs(t - self._step * self.dt) > 1e-9 * max(1.0, t):
            raise ValueError(
                f"the observer reads the state at t = {self._step * self.dt:.6g}, got t = {t:.6g}"
            )
        values = np.asarray(u, dtype=np.float64)
        reading = (3.0 * values[-1] - 4.0 * values[-2] + values[-3]) / (2.0 * self.h)
        self._readings = [*self._readings[-1:], float(reading)]

    def _reading_at(self, fraction: float) -> float:
        """``y`` at ``t + fraction dt``, extrapolated from the last two readings."""
        latest = self._readings[-1]
        previous = self._readings[0]
        return latest + fraction * (latest - previous)

    def __call__(self, t: float, u: FloatArray) -> float:
        """Advance the estimate with the readings so far and return ``U(t)``."""
        self._check_next_time(t)
        if len(self._readings) == 0:
            raise ValueError("no measurement read yet: call observe(t, u) with the state at t")
        v, p, dt = self._estimate, self._injection, self.dt
        if self._step < self.startup:  # 2 E(dt/2)^2 - E(dt)
            middle = lu_solve(self._half, v + 0.5 * dt * p * self._reading_at(0.5))
            halves = lu_solve(self._half, middle + 0.5 * dt * p * self._reading_at(1.0))
            new = 2.0 * halves - lu_solve(self._full, v + dt * p * self._reading_at(1.0))
        else:  # Crank-Nicolson, the injection at the midpoint
            rhs = v + 0.5 * dt * (self._generator @ v) + dt * p * self._reading_at(0.5)
            new = lu_solve(self._half, rhs)
        control = float(self.row @ new)
        self._estimate, self._step = new, self._step + 1
        self._history.append(np.concatenate(([0.0], new, [control])))
        return control
