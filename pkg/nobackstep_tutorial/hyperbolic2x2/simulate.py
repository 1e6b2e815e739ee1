"""The 2x2 hyperbolic plant, open or closed loop, on its characteristics.

Each time step follows the two families of characteristics back over ``dt``: ``u`` along
``dx/dt = lam(x)``, ``v`` along ``dx/dt = -mu(x)`` (feet by Heun's rule, values there by
cubic interpolation), and integrates the couplings along them by the trapezoid rule,
implicit in the new point (a 2x2 system per point, solved in closed form). With
``dt <= h / max(lam, mu)`` no foot leaves the domain except at the two boundary points,
which take the boundary conditions ``u(0) = q v(0)`` and ``v(1) = U``. The feedback ``U`` of
the new step depends on the new state only through its last point, with a weight of order
``h``; two fixed-point passes settle it. The scheme is second order in ``h`` and ``dt``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..grids import FloatArray, check_grid, check_values, integrate
from ..validation import check_allocation, real_number
from .kernels import MIN_POINTS, check_coefficients, gain_2x2, interpolate

Controller2x2 = Callable[[FloatArray, FloatArray], float]


@dataclass(frozen=True)
class Trajectory2x2:
    """A run of the 2x2 plant: times ``t (m,)``, states ``u``, ``v`` ``(m, n)``, input ``U``."""

    t: FloatArray
    x: FloatArray
    u: FloatArray
    v: FloatArray
    U: FloatArray

    @property
    def norm(self) -> FloatArray:
        """``(int_0^1 u^2 + v^2 dx)^(1/2)`` at each time (trapezoid rule)."""
        h = float(self.x[1] - self.x[0])
        return np.sqrt(integrate(self.u**2 + self.v**2, h))


def kernel_controller_2x2(K_vu: ArrayLike, K_vv: ArrayLike, x: ArrayLike) -> Controller2x2:
    """The backstepping feedback ``U = int_0^1 K_vu(1, xi) u + K_vv(1, xi) v dxi``."""
    grid, h = check_grid(x)
    gain_u, gain_v = gain_2x2(K_vu, K_vv)
    if gain_u.shape != (grid.size,):
        raise ValueError(f"the kernels must be one pair on the grid, got rows {gain_u.shape}")

    def controller(u: FloatArray, v: FloatArray) -> float:
        return float(integrate(gain_u * u + gain_v * v, h))

    return controller


def max_time_step(lam: FloatArray, mu: FloatArray, h: float) -> float:
    """The largest step at which no characteristic foot leaves the domain (CFL 1)."""
    return h / max(float(np.max(lam)), float(np.max(mu)))


class Scheme2x2:
    """One time step of the characteristic scheme (module notes) for one plant.

    ``step(u, v, boundary, injection)`` advances ``(u, v)`` by ``dt`` with ``v(1) = boundary``
    at the new time; ``injection = (e_old, e_new)`` adds ``p_u(x) e(t)`` and ``p_v(x) e(t)``
    to the two equations (the observer's output injection), integrated like the couplings.
    """

    def __init__(
        self,
        lam: FloatArray,
        mu: FloatArray,
        c1: FloatArray,
        c2: FloatArray,
        q: float,
        x: FloatArray,
        dt: float,
        p_u: FloatArray | None = None,
        p_v: FloatArray | None = None,
    ) -> None:
        self.h = float(x[1] - x[0])
        self.q, self.c1, self.c2 = q, c1, c2
        step = dt
        k1 = lam
        self.foot_u = np.clip(
            x - 0.5 * step * (k1 + self.at(lam, np.clip(x - step * k1, 0, 1))), 0, 1
        )
        k1 = mu
        self.foot_v = np.clip(
            x + 0.5 * step * (k1 + self.at(mu, np.clip(x + step * k1, 0, 1))), 0, 1
        )
        self.c1_fu, self.c2_fv = self.at(c1, self.foot_u), self.at(c2, self.foot_v)
        self.half = 0.5 * step
        self.det = 1.0 - self.half * self.half * c1 * c2
        zero = np.zeros_like(x)
        self.p_u = zero if p_u is None else p_u
        self.p_v = zero if p_v is None else p_v
        self.p_u_foot, self.p_v_foot = (
            self.at(self.p_u, self.foot_u),
            self.at(self.p_v, self.foot_v),
        )

    def at(self, values: FloatArray, points: FloatArray) -> FloatArray:
        """``values`` on the grid interpolated at ``points`` (cubic)."""
        return interpolate(values[None, :], points[None, :] / self.h)[0]

    def step(
        self,
        u: FloatArray,
        v: FloatArray,
        boundary: float,
        injection: tuple[float, float] = (0.0, 0.0),
    ) -> tuple[FloatArray, FloatArray]:
        """The state one step later, with ``v(1) = boundary`` there."""
        half, c1, c2 = self.half, self.c1, self.c2
        old, new = injection
        # [time step]
        a = self.at(u, self.foot_u) + half * self.c1_fu * self.at(v, self.foot_u)
        b = self.at(v, self.foot_v) + half * self.c2_fv * self.at(u, self.foot_v)
        if old or new:
            a += half * (self.p_u_foot * old + self.p_u * new)
            b += half * (self.p_v_foot * old + self.p_v * new)
        new_u = (a + half * c1 * b) / self.det
        new_v = (b + half * c2 * a) / self.det
        new_v[0] = b[0] / (1.0 - half * c2[0] * self.q)
        new_u[0] = self.q * new_v[0]
        new_v[-1] = boundary
        new_u[-1] = a[-1] + half * c1[-1] * boundary
        # [end time step]
        return new_u, new_v

    def settle(
        self,
        new_u: FloatArray,
        new_v: FloatArray,
        boundary: float,
        feedback: Callable[[FloatArray, FloatArray], float],
    ) -> float:
        """Settle ``v(1) = feedback(u, v)`` on a new state made with ``v(1) = boundary``, in
        place, and return it. The feedback depends on the new state only through its last
        point, with a weight of order ``h``: two fixed-point passes settle it."""
        for _ in range(2):
            updated = feedback(new_u, new_v)
            new_u[-1] += self.half * self.c1[-1] * (updated - boundary)
            new_v[-1] = boundary = updated
        return boundary


def prepare_run(
    lam: ArrayLike,
    mu: ArrayLike,
    c1: ArrayLike,
    c2: ArrayLike,
    q: float,
    x: ArrayLike,
    u0: ArrayLike,
    v0: ArrayLike,
    t_end: float,
    dt: float | None,
) -> tuple[FloatArray, tuple[FloatArray, ...], float, FloatArray, FloatArray, int, float]:
    """Check a run's arguments; return ``(grid, (lam, mu, c1, c2), q, u0, v0, steps, dt)``."""
    grid, h = check_grid(x, min_points=MIN_POINTS)
    c = check_coefficients(lam, mu, c1, c2, q, grid)
    if c.batch != ():
        raise ValueError(f"the simulators run one plant; the coefficients have batch {c.batch}")
    state_u = check_values(u0, grid, "u0")
    state_v = check_values(v0, grid, "v0")
    for name, state in (("u0", state_u), ("v0", state_v)):
        if state.shape != (grid.size,):
            raise ValueError(f"{name} must have shape ({grid.size},), got {state.shape}")
    t_end = real_number(t_end, "t_end", positive=True)
    limit = max_time_step(c.lam, c.mu, h)
    step = limit if dt is None else real_number(dt, "dt", positive=True)
    if step > limit * (1 + 1e-12):
        raise ValueError(f"dt = {step:.4g} exceeds h / max(lam, mu) = {limit:.4g}")
    steps = int(np.ceil(t_end / step - 1e-9))
    check_allocation((4, steps + 1, grid.size), f"a trajectory of {steps:,} steps", "raise dt")
    coefficients = (c.lam[0], c.mu[0], c.c1[0], c.c2[0])
    return grid, coefficients, float(c.q[0]), state_u, state_v, steps, t_end / steps


def simulate_2x2(
    lam: ArrayLike,
    mu: ArrayLike,
    c1: ArrayLike,
    c2: ArrayLike,
    q: float,
    x: ArrayLike,
    u0: ArrayLike,
    v0: ArrayLike,
    t_end: float,
    *,
    kernels: tuple[ArrayLike, ArrayLike] | None = None,
    controller: Controller2x2 | None = None,
    dt: float | None = None,
) -> Trajectory2x2:
    """Simulate ``u_t + lam u_x = c1 v``, ``v_t - mu v_x = c2 u``, ``u(0) = q v(0)``, ``v(1) = U``.

    Parameters
    ----------
    lam, mu, c1, c2 : array_like, shape (n,)
        One plant's coefficients on the grid (speeds positive).
    q : float
        Boundary coupling.
    x : array_like, shape (n,)
        ``np.linspace(0, 1, n)``.
    u0, v0 : array_like, shape (n,)
        Initial state.
    t_end : float
        Final time, positive.
    kernels : pair of arrays (n, n), optional
        ``(K_vu, K_vv)``: close the loop with their last rows (the backstepping feedback).
    controller : callable, optional
        ``U = controller(u, v)`` from the state on the grid; instead of ``kernels``.
        Open loop (``U = 0``) when both are ``None``.
    dt : float, optional
        Time step, at most ``h / max(lam, mu)`` (the default).

    Returns
    -------
    Trajectory2x2

    Raises
    ------
    ValueError
        For bad coefficients, states or grid, a batch of coefficients, both ``kernels`` and
        ``controller``, a ``dt`` above the limit or not positive, a non-positive ``t_end``,
        or a trajectory above the memory limit.
    """
    grid, coefficients, qv, state_u, state_v, steps, step = prepare_run(
        lam, mu, c1, c2, q, x, u0, v0, t_end, dt
    )
    if kernels is not None and controller is not None:
        raise ValueError("give kernels or controller, not both")
    if kernels is not None:
        controller = kernel_controller_2x2(kernels[0], kernels[1], grid)
    scheme = Scheme2x2(*coefficients, qv, grid, step)
    u_traj = np.empty((steps + 1, grid.size))
    v_traj = np.empty((steps + 1, grid.size))
    inputs = np.zeros(steps + 1)
    u_traj[0], v_traj[0] = state_u, state_v
    if controller is not None:
        inputs[0] = controller(state_u, state_v)
    for k in range(steps):
        boundary = inputs[k]
        new_u, new_v = scheme.step(u_traj[k], v_traj[k], boundary)
        if controller is not None:
            boundary = scheme.settle(new_u, new_v, boundary, controller)
        u_traj[k + 1], v_traj[k + 1], inputs[k + 1] = new_u, new_v, boundary
    times = step * np.arange(steps + 1)
    return Trajectory2x2(times, grid, u_traj, v_traj, inputs)
