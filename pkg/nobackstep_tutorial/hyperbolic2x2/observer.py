"""The observer of the 2x2 plant from the measurement ``y(t) = u(1, t)``, and output feedback.

The observer copies the plant and injects the output error,

    uh_t + lam uh_x = c1 vh + p_u(x) (y - uh(1)),   vh_t - mu vh_x = c2 uh + p_v(x) (y - uh(1)),
    uh(0) = q vh(0),   vh(1) = U.

The error ``(eu, ev) = (u - uh, v - vh)`` is mapped onto a target that vanishes in finite time
by ``eu = a - int_x^1 P(x, xi) a(xi) dxi``, ``ev = b - int_x^1 R(x, xi) a(xi) dxi``, with the
target ``a_t + lam a_x = c1 b + int_x^1 g_1 b``, ``b_t - mu b_x = int_x^1 g_2 b``,
``a(0) = q b(0)``, ``b(1) = 0`` (``g_1``, ``g_2`` follow from ``P``, ``R``: no conditions).
Matching terms gives, on ``0 <= x <= xi <= 1``,

    lam(x) P_x + lam(xi) P_xi = c1(x) R - lam'(xi) P,
    mu(x) R_x - lam(xi) R_xi = lam'(xi) R - c2(x) P,
    R(x, x) = -c2(x) / (lam(x) + mu(x)),   P(0, xi) = q R(0, xi),

and the gains ``p_u(x) = -lam(1) P(x, 1)``, ``p_v(x) = -lam(1) R(x, 1)``. With the roles of
``x`` and ``xi`` swapped, the pair ``(R, P)`` solves a Goursat system of the controller's
kind on the lower triangle, and the same characteristic march
(:mod:`~nobackstep_tutorial.hyperbolic2x2.kernels`) solves it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..grids import FloatArray, check_grid
from .kernels import (
    MIN_POINTS,
    Coefficients2x2,
    Method2x2,
    check_coefficients,
    check_step,
    check_system_size,
    derivative,
)
from .march import GoursatSystem, solve_goursat
from .simulate import Scheme2x2, kernel_controller_2x2, prepare_run


def observer_system(c: Coefficients2x2, x: FloatArray) -> GoursatSystem:
    """The observer kernels' system with ``x`` and ``xi`` swapped (module notes)."""
    zero = np.zeros_like(c.lam)
    slope = -derivative(c.lam, x)
    return GoursatSystem(
        s1=c.lam,
        s2=c.mu,
        s3=c.lam,
        a11=slope,
        b11=zero,
        b12=c.c2,
        b21=c.c1,
        a22=slope,
        b22=zero,
        kd=-c.c2 / (c.lam + c.mu),
        r=c.q.copy(),
    )


def solve_2x2_observer_kernels(
    lam: ArrayLike,
    mu: ArrayLike,
    c1: ArrayLike,
    c2: ArrayLike,
    q: ArrayLike,
    x: ArrayLike,
    method: Method2x2 = "characteristics",
) -> tuple[FloatArray, FloatArray]:
    """The observer kernels ``(P, R)`` on the upper triangle ``x <= xi``.

    Returns
    -------
    P, R : ndarray, shape (..., n, n)
        ``P[..., i, j] = P(x_i, xi_j)`` for ``j >= i``, zero below the diagonal (module notes).

    Raises
    ------
    ValueError
        As :func:`~nobackstep_tutorial.hyperbolic2x2.kernels.solve_2x2_kernels`.
    """
    grid, h = check_grid(x, min_points=MIN_POINTS)
    c = check_coefficients(lam, mu, c1, c2, q, grid)
    check_system_size(c.lam.shape[0], grid.size, "the 2x2 observer kernels")
    system = observer_system(c, grid)
    check_step(system, h, grid)
    R_swapped, P_swapped = solve_goursat(system, grid, h, method)
    shape = (*c.batch, grid.size, grid.size)
    return (P_swapped.swapaxes(-1, -2).reshape(shape), R_swapped.swapaxes(-1, -2).reshape(shape))


def observer_gains_2x2(
    P: ArrayLike, R: ArrayLike, lam_at_1: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """The output-injection gains ``p_u = -lam(1) P(., 1)``, ``p_v = -lam(1) R(., 1)``."""
    speed = np.asarray(lam_at_1, dtype=float)[..., None]
    return -speed * np.asarray(P)[..., :, -1], -speed * np.asarray(R)[..., :, -1]


@dataclass(frozen=True)
class OutputFeedback2x2:
    """A run with the observer in the loop: plant ``u``, ``v``, estimates ``uh``, ``vh``."""

    t: FloatArray
    x: FloatArray
    u: FloatArray
    v: FloatArray
    uh: FloatArray
    vh: FloatArray
    U: FloatArray

    def norm(self, which: str = "state") -> FloatArray:
        """L2 norm in space of the state (``"state"``) or of the error (``"error"``)."""
        from ..grids import integrate

        h = float(self.x[1] - self.x[0])
        if which == "state":
            return np.sqrt(integrate(self.u**2 + self.v**2, h))
        return np.sqrt(integrate((self.u - self.uh) ** 2 + (self.v - self.vh) ** 2, h))


def simulate_2x2_output_feedback(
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
    kernels: tuple[ArrayLike, ArrayLike],
    observer_kernels: tuple[ArrayLike, ArrayLike],
    uh0: ArrayLike | None = None,
    vh0: ArrayLike | None = None,
    dt: float | None = None,
) -> OutputFeedback2x2:
    """The plant under the feedback of the observer's estimate, ``U = int K(1, .) (uh, vh)``.

    The plant and the error ``(u - uh, v - vh)`` are advanced by the characteristic scheme;
    the error's injection ``-p (u - uh)(1)`` at the new time enters linearly, through the
    response to a unit injection (computed once). Estimates start at zero by default.
    """
    grid, coefficients, qv, state_u, state_v, steps, step = prepare_run(
        lam, mu, c1, c2, q, x, u0, v0, t_end, dt
    )
    zero = np.zeros(grid.size)
    est_u = zero if uh0 is None else prepare_run(lam, mu, c1, c2, q, x, uh0, zero, 1, dt)[3]
    est_v = zero if vh0 is None else prepare_run(lam, mu, c1, c2, q, x, zero, vh0, 1, dt)[4]
    controller = kernel_controller_2x2(kernels[0], kernels[1], grid)
    p_u, p_v = observer_gains_2x2(*observer_kernels, coefficients[0][-1])
    plant = Scheme2x2(*coefficients, qv, grid, step)
    error = Scheme2x2(*coefficients, qv, grid, step, -p_u, -p_v)
    unit_u, unit_v = error.step(zero, zero, 0.0, (0.0, 1.0))  # response to a unit injection
    traj = {name: np.empty((steps + 1, grid.size)) for name in ("u", "v", "eu", "ev")}
    inputs = np.zeros(steps + 1)
    traj["u"][0], traj["v"][0] = state_u, state_v
    traj["eu"][0], traj["ev"][0] = state_u - est_u, state_v - est_v
    inputs[0] = controller(est_u, est_v)
    for k in range(steps):
        eu, ev = traj["eu"][k], traj["ev"][k]
        base_u, base_v = error.step(eu, ev, 0.0, (eu[-1], 0.0))
        measured = base_u[-1] / (1.0 - unit_u[-1])
        new_eu = base_u + measured * unit_u
        new_ev = base_v + measured * unit_v
        boundary = inputs[k]
        new_u, new_v = plant.step(traj["u"][k], traj["v"][k], boundary)
        boundary = plant.settle(
            new_u, new_v, boundary,
            lambda u, v, eu=new_eu, ev=new_ev: controller(u - eu, v - ev),
        )
        traj["u"][k + 1], traj["v"][k + 1] = new_u, new_v
        traj["eu"][k + 1], traj["ev"][k + 1] = new_eu, new_ev
        inputs[k + 1] = boundary
    times = step * np.arange(steps + 1)
    return OutputFeedback2x2(
        times, grid, traj["u"], traj["v"], traj["u"] - traj["eu"], traj["v"] - traj["ev"], inputs
    )
