"""How far from the exact gains a 2x2 feedback may be: a small-gain margin from ``t_F``.

With gains ``K_hat(1, .)`` in place of the exact ``K(1, .)``, the feedback is the exact one
plus ``w(t) = int_0^1 delta_u u + delta_v v dxi``, ``delta = K_hat(1, .) - K(1, .)``: the
exact closed loop driven at ``x = 1`` by ``w``. That loop reaches zero in ``t_F``
whatever its state, so its state at ``t`` depends only on ``w`` over ``[t - t_F, t]``:
``||X(t)|| <= gamma ||w||_{L2(t - t_F, t)}``, with the *window gain* ``gamma`` of the plant
(:func:`window_gain_2x2`). With ``|w| <= ||delta|| ||X||`` (Cauchy-Schwarz), the largest
``||X||^2`` over a window is at most ``rho = (gamma ||delta||)^2 t_F`` times that over the
window before, so ``||delta|| < 1 / (gamma sqrt(t_F))`` (:func:`gain_margin_2x2`) makes the
loop exponentially stable, the norm falling by ``sqrt(rho)`` per ``t_F`` at least.

The window gain is computed from one run: by linearity and time invariance, the state at
``t_F`` for an input sampled at the steps is the sum of the samples times the responses to
one unit sample at the first step, observed ``t_F - t_k`` later; ``gamma`` is the largest
singular value of that map between the ``L2`` norms of input and state.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..grids import FloatArray, check_grid, integrate, trapezoid_weights
from .examples import finite_time
from .kernels import gain_2x2
from .simulate import Scheme2x2, prepare_run


def window_operator_2x2(
    lam: ArrayLike,
    mu: ArrayLike,
    c1: ArrayLike,
    c2: ArrayLike,
    q: float,
    x: ArrayLike,
    kernels: tuple[ArrayLike, ArrayLike],
    *,
    dt: float | None = None,
) -> FloatArray:
    """The map from an input at ``x = 1`` over ``[0, t_F]`` to the state at ``t_F`` of the
    exact closed loop from the zero state, as a matrix between the ``L2`` norms: ``(2 n,
    steps)``, rows the trapezoid-weighted ``(u, v)``, columns the input's samples at the
    time steps (divided by the square root of the step); module notes. Its largest
    singular value is the window gain, its first left singular vector the state the
    inputs excite most (unweighted: divide by the square roots of the weights).

    Parameters
    ----------
    lam, mu, c1, c2 : array_like, shape (n,)
        One plant's coefficients on the grid (speeds positive).
    q : float
        Boundary coupling.
    x : array_like, shape (n,)
        ``np.linspace(0, 1, n)``.
    kernels : pair of arrays (n, n)
        The plant's exact kernels ``(K_vu, K_vv)`` (the solver's).
    dt : float, optional
        Time step, at most ``h / max(lam, mu)`` (the default).

    Raises
    ------
    ValueError
        As :func:`~nobackstep_tutorial.hyperbolic2x2.simulate.simulate_2x2`, and for kernels
        that are not one pair on the grid.
    """
    grid, h = check_grid(x)
    t_final = finite_time(lam, mu, grid)
    zero = np.zeros(grid.size)
    grid, coefficients, qv, u, v, steps, step = prepare_run(
        lam, mu, c1, c2, q, grid, zero, zero, t_final, dt
    )
    gain_u, gain_v = gain_2x2(*kernels)
    if gain_u.shape != (grid.size,):
        raise ValueError(
            f"the kernels must be one pair on the grid of {grid.size} points, got rows "
            f"{gain_u.shape}"
        )
    scheme = Scheme2x2(*coefficients, qv, grid, step)
    responses = np.empty((steps, 2 * grid.size))
    boundary = 0.0
    for k in range(steps):
        pulse = 1.0 if k == 0 else 0.0  # one unit sample of the input, at the first step
        u, v = scheme.step(u, v, boundary)
        boundary = scheme.settle(
            u, v, boundary, lambda a, b, p=pulse: float(integrate(gain_u * a + gain_v * b, h)) + p
        )
        responses[k] = np.concatenate([u, v])
    weights = np.sqrt(np.tile(trapezoid_weights(grid.size, h), 2))
    # column j: the state at t_F for a unit sample at step j + 1 (time invariance)
    return (responses * weights).T / np.sqrt(step)


def window_gain_2x2(
    lam: ArrayLike,
    mu: ArrayLike,
    c1: ArrayLike,
    c2: ArrayLike,
    q: float,
    x: ArrayLike,
    kernels: tuple[ArrayLike, ArrayLike],
    *,
    dt: float | None = None,
) -> float:
    """The window gain ``gamma`` of the exact closed loop (module notes): ``sup ||X(t_F)|| /
    ||w||_{L2(0, t_F)}`` over inputs ``w`` at ``x = 1`` from the zero state, in the units
    of the coefficients (``X = (u, v)``, ``L2`` norms in ``x`` on ``[0, 1]`` and in time).
    Arguments and errors of :func:`window_operator_2x2`."""
    operator = window_operator_2x2(lam, mu, c1, c2, q, x, kernels, dt=dt)
    return float(np.linalg.svd(operator, compute_uv=False)[0])


def gain_margin_2x2(
    lam: ArrayLike,
    mu: ArrayLike,
    c1: ArrayLike,
    c2: ArrayLike,
    q: float,
    x: ArrayLike,
    kernels: tuple[ArrayLike, ArrayLike],
    *,
    dt: float | None = None,
) -> float:
    """``1 / (gamma sqrt(t_F))``: gains whose error ``delta = (delta_u, delta_v)`` has an
    ``L2`` norm below it stabilize the plant (module notes; arguments of
    :func:`window_gain_2x2`)."""
    gamma = window_gain_2x2(lam, mu, c1, c2, q, x, kernels, dt=dt)
    return 1.0 / (gamma * np.sqrt(finite_time(lam, mu, x)))


def gain_error_norm(
    gains: tuple[ArrayLike, ArrayLike], exact: tuple[ArrayLike, ArrayLike], x: ArrayLike
) -> float:
    """``||delta|| = (int_0^1 delta_u^2 + delta_v^2 dxi)^(1/2)`` of a pair of gains against
    the exact pair (trapezoid rule): what :func:`gain_margin_2x2` bounds."""
    _, h = check_grid(x)
    delta = [np.asarray(g, float) - np.asarray(e, float) for g, e in zip(gains, exact,
                                                                        strict=True)]
    return float(np.sqrt(integrate(delta[0] ** 2 + delta[1] ** 2, h)))
