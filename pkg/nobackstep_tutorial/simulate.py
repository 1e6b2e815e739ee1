"""Simulation of the transport PDE with recirculation, open and closed loop.

The plant is

    u_t(x, t) = u_x(x, t) + beta(x) u(0, t),    u(1, t) = U(t),

transport from ``x = 1`` towards ``x = 0`` at unit speed, with the outlet value ``u(0, t)``
fed back into the whole domain. Along a characteristic ``x + t = const`` the state changes
only through that source term, which suggests the scheme used here:

* the state at ``(x_i, t + dt)`` comes from the foot of its characteristic, ``x_i + dt`` at
  time ``t``: quadratic interpolation from the upwind points (exact when ``dt = dx``, the
  default, because the foot is then a grid point);
* the source ``integral beta(x_i + t + dt - s) u(0, s) ds`` over the step is integrated by
  the trapezoid rule, implicitly in the new outlet value ``u(0, t + dt)``, which is a scalar
  equation solved in closed form.

Both parts are second-order accurate, and the step is stable for ``dt <= dx``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .grids import FloatArray, check_grid, check_values, integrate, trapezoid_weights

Controller = Callable[[float, FloatArray], float]


@dataclass(frozen=True)
class Trajectory:
    """A simulated solution on a space-time grid.

    Attributes
    ----------
    t : ndarray, shape (nt,)
        Time instants, from 0 to the final time.
    x : ndarray, shape (n,)
        Spatial grid.
    u : ndarray, shape (nt, n)
        State, ``u[i, j] = u(x_j, t_i)``.
    """

    t: FloatArray
    x: FloatArray
    u: FloatArray

    @property
    def U(self) -> FloatArray:  # noqa: N802 - the paper's symbol for the control
        """Boundary control ``U(t_i) = u(1, t_i)``, shape (nt,)."""
        return self.u[:, -1]

    def l2(self) -> FloatArray:
        """Spatial L2 norm ``||u(t_i)||`` at every time, shape (nt,)."""
        return np.sqrt(integrate(self.u**2, float(self.x[1] - self.x[0])))


def _upwind_interpolation(n: int, courant: float) -> tuple[FloatArray, FloatArray]:
    """Weights that interpolate grid values at the feet ``x_i + courant * dx``, ``i < n - 1``.

    Returns the index array of the first stencil point and the (n - 1, 3) weight array of a
    quadratic through three consecutive points: ``i, i+1, i+2`` inside and
    ``n-3, n-2, n-1`` for the last interior point.
    """
    starts = np.minimum(np.arange(n - 1), n - 3)
    offsets = np.arange(n - 1) - starts + courant  # foot position relative to the stencil start
    weights = np.stack(
        [
            (offsets - 1.0) * (offsets - 2.0) / 2.0,
            -offsets * (offsets - 2.0),
            offsets * (offsets - 1.0) / 2.0,
        ],
        axis=-1,
    )
    return starts, weights


def check_time_step(dt: float | None, h: float, t_end: float) -> tuple[float, int]:
    """Validate the final time and the step; return the step used and the number of steps.

    Parameters
    ----------
    dt : float or None
        Requested step; ``None`` means ``dt = dx`` (exact transport along characteristics).
    h : float
        Grid spacing.
    t_end : float
        Final time, positive.

    Returns
    -------
    dt : float
        The step, shrunk slightly if needed so that it divides ``t_end``.
    steps : int
        Number of steps.

    Raises
    ------
    ValueError
        If ``t_end`` is not positive and finite, or ``dt`` is not positive or exceeds ``dx``
        (Courant number above one, where the scheme is unstable).
    """
    if not (math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"t_end must be positive and finite, got {t_end}")
    step = h if dt is None else float(dt)
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"dt must be positive and finite, got {dt}")
    if step > h * (1 + 1e-12):
        raise ValueError(
            f"dt = {step:.4g} exceeds the grid spacing dx = {h:.4g}: the Courant number "
            f"dt/dx = {step / h:.3g} is above 1, where the characteristic scheme is unstable"
        )
    steps = max(1, math.ceil(t_end / step - 1e-9))
    return t_end / steps, steps


def kernel_controller(kernel: ArrayLike, x: ArrayLike) -> Controller:
    """The backstepping feedback ``U = integral_0^1 k(1 - y) u(y) dy`` as a controller.

    Parameters
    ----------
    kernel : array_like, shape (n,)
        Gain kernel on the grid.
    x : array_like, shape (n,)
        Uniform grid.

    Returns
    -------
    callable
        ``controller(t, u) -> float``, the trapezoid rule with precomputed weights.
    """
    grid, h = check_grid(x)
    gain = check_values(kernel, grid, "kernel")
    if gain.ndim != 1:
        raise ValueError(f"kernel must be one-dimensional, got shape {gain.shape}")
    weights = trapezoid_weights(grid.size, h) * gain[::-1]

    def control(t: float, u: FloatArray) -> float:
        return float(weights @ u)

    return control


def select_controller(
    kernel: ArrayLike | None,
    controller: Controller | None,
    x: FloatArray,
    make_kernel_controller: Callable[[ArrayLike, FloatArray], Controller] = kernel_controller,
) -> Controller | None:
    """The feedback a simulator uses: from a kernel, a callable, or none (open loop).

    Shared by :func:`simulate` and the PIDE simulator, which passes its own
    ``make_kernel_controller``.

    Raises
    ------
    ValueError
        If both a kernel and a controller are given, or the controller is not callable.
    """
    if kernel is not None and controller is not None:
        raise ValueError("give either kernel or controller, not both")
    if kernel is not None:
        return make_kernel_controller(kernel, x)
    if controller is not None and not callable(controller):
        raise ValueError("controller must be callable as controller(t, u) -> float")
    return controller


def simulate(
    beta: ArrayLike,
    x: ArrayLike,
    u0: ArrayLike,
    t_end: float,
    *,
    kernel: ArrayLike | None = None,
    controller: Controller | None = None,
    dt: float | None = None,
) -> Trajectory:
    """Simulate ``u_t = u_x + beta(x) u(0, t)``, ``u(1, t) = U(t)``.

    Parameters
    ----------
    beta : array_like, shape (n,)
        Recirculation coefficient on the grid.
    x : array_like, shape (n,)
        Uniform grid on [0, 1].
    u0 : array_like, shape (n,)
        Initial state.
    t_end : float
        Final time.
    kernel : array_like, shape (n,), optional
        Backstepping gain: ``U(t) = integral_0^1 k(1 - y) u(y, t) dy``.
    controller : callable, optional
        ``controller(t, u) -> float``, called at every new time with the new interior state
        (its last entry is still the previous boundary value). Use it for learned feedback
        laws and observers.
    dt : float, optional
        Time step; default ``dx``. Steps above ``dx`` raise ``ValueError``.

    Returns
    -------
    Trajectory
        With neither ``kernel`` nor ``controller`` the loop is open, ``U = 0``.

    Raises
    ------
    ValueError
        For a bad grid, mismatched or non-finite inputs, both feedback options at once, or an
        unstable ``dt``.
    """
    grid, h = check_grid(x)
    beta = check_values(beta, grid, "beta")
    state = check_values(u0, grid, "u0").copy()
    if beta.ndim != 1 or state.ndim != 1:
        raise ValueError("simulate takes one beta and one initial state, both of shape (n,)")
    control = select_controller(kernel, controller, grid)
    dt, steps = check_time_step(dt, h, t_end)
    if dt * beta[0] / 2 >= 1:
        raise ValueError(
            f"dt = {dt:.4g} is too large for beta(0) = {beta[0]:.4g}: need dt beta(0) < 2"
        )

    starts, weights = _upwind_interpolation(grid.size, dt / h)
    stencil = starts[:, None] + np.arange(3)

    def at_feet(values: FloatArray) -> FloatArray:
        return np.einsum("ij,ij->i", weights, values[stencil])

    beta_feet = at_feet(beta)
    times = np.linspace(0.0, dt * steps, steps + 1)
    states = np.empty((steps + 1, grid.size))
    states[0] = state
    half = dt / 2
    for step in range(steps):
        transported = at_feet(state)
        outlet = (transported[0] + half * beta_feet[0] * state[0]) / (1.0 - half * beta[0])
        new = np.empty_like(state)
        new[:-1] = transported + half * (beta_feet * state[0] + beta[:-1] * outlet)
        new[0] = outlet
        new[-1] = state[-1]
        new[-1] = 0.0 if control is None else control(times[step + 1], new)
        states[step + 1] = new
        state = new
    return Trajectory(t=times, x=grid, u=states)
