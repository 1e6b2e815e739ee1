"""The backstepping kernels of the 2x2 hyperbolic system, marched along characteristics.

The plant on ``0 <= x <= 1``, with speeds ``lam(x) > 0`` and ``mu(x) > 0``, is

    u_t + lam(x) u_x = c1(x) v,    v_t - mu(x) v_x = c2(x) u,
    u(0, t) = q v(0, t),           v(1, t) = U(t).

Sign convention (that of Coron, Vazquez, Krstic and Bastin 2013): the transformation is

    alpha = u,    beta = v - int_0^x K_vu(x, xi) u(xi) + K_vv(x, xi) v(xi) dxi,

with a *minus* sign in front of the integral, and the feedback is
``U = int_0^1 K_vu(1, xi) u(xi) + K_vv(1, xi) v(xi) dxi``. It maps the plant onto
``beta_t - mu beta_x = 0``, ``beta(1) = 0`` (and an ``alpha`` equation driven by ``beta``
only) exactly when, on the triangle ``0 <= xi <= x <= 1``,

    mu(x) K_x - lam(xi) K_xi = lam'(xi) K + c2(xi) L,        K(x, x) = -c2(x) / (lam + mu),
    mu(x) L_x + mu(xi) L_xi  = c1(xi) K - mu'(xi) L,         L(x, 0) = q lam(0) / mu(0) K(x, 0),

for ``K = K_vu`` and ``L = K_vv``. ``K`` travels from the diagonal along ``dx = mu(x) ds``,
``dxi = -lam(xi) ds``; ``L`` from the side ``xi = 0`` along ``dx = mu(x) ds``,
``dxi = mu(xi) ds`` (the diagonal is one of them).

The scheme
----------
:func:`solve_2x2_kernels` fills the triangle row after row. The value at a new point
``(x_{i+1}, xi_j)`` is the value at the foot of its characteristic plus the integral of
the right-hand side along it, by the trapezoid rule (implicit in the new point: a 2x2
system per point, solved in closed form). The foot lies on the previous row (found by
Heun's rule in ``x``, values there by cubic interpolation) or, near the diagonal and the
side ``xi = 0``, on the boundary, where the boundary condition gives the value. The arc
``ds = dx / mu(x)`` is exact in ``x`` (the antiderivative of the cubic spline of
``1 / mu``). Local errors are ``O(h^3)``, so the kernels are second order.

Nothing of this geometry depends on the kernels' values: the feet, the interpolation nodes
and weights, the arcs, the coefficients at the feet and the inverses of the 2x2 systems
depend only on the coefficients and the grid. They are computed first, vectorized over
blocks of rows and the batch (``march._plan``); each row of the march is then a gather of
the values at the feet, a weighted sum and a few products (``march._run_plan``).
``method="successive"`` solves the same discrete equations by the successive
approximations of the existence proof (``K`` from the previous ``L``, then ``L`` from that
``K``), each a decoupled march on the same plan, until they stop changing; it converges
to the same kernels at the cost of dozens of sweeps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from ..grids import FloatArray, check_grid, check_values, integrate, spline_values
from ..resolution import coarse_points, relative_change, warn_if_unresolved
from ..validation import as_real_array, check_allocation
from .march import GoursatSystem, solve_goursat

Method2x2 = Literal["characteristics", "successive"]
METHODS_2X2: tuple[str, ...] = ("characteristics", "successive")
MIN_POINTS = 5
# The trapezoid step is implicit: refuse grids where h / min(speed) times the couplings is
# not small (the 2x2 systems would be near-singular and the kernels meaningless).
MAX_STEP_WEIGHT = 0.5


@dataclass(frozen=True)
class Coefficients2x2:
    """The checked coefficients, flattened to a batch ``(B, n)`` (``q``: ``(B,)``)."""

    lam: FloatArray
    mu: FloatArray
    c1: FloatArray
    c2: FloatArray
    q: FloatArray
    batch: tuple[int, ...]


def check_coefficients(
    lam: ArrayLike, mu: ArrayLike, c1: ArrayLike, c2: ArrayLike, q: ArrayLike, x: FloatArray
) -> Coefficients2x2:
    """Validate the plant's coefficients on a checked grid; broadcast their batch axes.

    Raises
    ------
    ValueError
        Naming the argument: a last axis that does not match the grid, non-finite values,
        speeds that are not positive, a ``q`` that is not finite or does not broadcast, or
        batch axes that do not broadcast.
    """
    arrays = {}
    for name, value in (("lam", lam), ("mu", mu), ("c1", c1), ("c2", c2)):
        arrays[name] = check_values(value, x, name)
    for name in ("lam", "mu"):
        if not np.all(arrays[name] > 0):
            low = float(np.min(arrays[name]))
            raise ValueError(f"{name} must be positive (a speed), got a minimum of {low:.4g}")
    q_array = as_real_array(q, "q")
    if not np.all(np.isfinite(q_array)):
        raise ValueError("q contains non-finite values (NaN or inf)")
    try:
        batch = np.broadcast_shapes(*(a.shape[:-1] for a in arrays.values()), q_array.shape)
    except ValueError as error:
        shapes = ", ".join(f"{k} {v.shape}" for k, v in arrays.items())
        raise ValueError(
            f"the batch axes of {shapes} and q {q_array.shape} do not broadcast"
        ) from error
    count = int(np.prod(batch, dtype=np.int64))
    flat = {
        k: np.broadcast_to(v, (*batch, x.size)).reshape(count, x.size) for k, v in arrays.items()
    }
    q_flat = np.broadcast_to(q_array, batch).reshape(count)
    return Coefficients2x2(flat["lam"], flat["mu"], flat["c1"], flat["c2"], q_flat, batch)


def interpolate(values: FloatArray, t: FloatArray) -> FloatArray:
    """Cubic Lagrange interpolation of rows ``values (B, m)`` at index positions ``t (B, k)``.

    Node ``j`` of a row sits at index ``j``; each point uses the four nodes around it (fewer
    where the row has fewer), so the error is ``O(h^4)`` for smooth data.
    """
    count, m = values.shape
    if m == 1:
        return np.broadcast_to(values[:, :1], t.shape).copy()
    degree = min(3, m - 1)
    start = np.floor(t).astype(np.int64) - (degree - 1) // 2
    np.minimum(np.maximum(start, 0, out=start), m - 1 - degree, out=start)
    s = t - start
    flat = values.ravel()
    base = start + (np.arange(count) * m)[:, None]
    if degree == 3:
        s1, s2, s3 = s - 1.0, s - 2.0, s - 3.0
        a, b = s * s1, s2 * s3
        return (
            (-b * s1 / 6.0) * flat[base]
            + (0.5 * s * b) * flat[base + 1]
            - (0.5 * a * s3) * flat[base + 2]
            + (a * s2 / 6.0) * flat[base + 3]
        )
    result = np.zeros(t.shape)
    for node in range(degree + 1):
        weight = np.ones(t.shape)
        for other in range(degree + 1):
            if other != node:
                weight *= (s - other) / (node - other)
        result += weight * flat[base + node]
    return result


def derivative(values: FloatArray, x: FloatArray) -> FloatArray:
    """The derivative of the cubic spline through ``values (..., n)`` at the grid points
    ``x = linspace(0, 1, n)`` (:func:`~nobackstep_tutorial.grids.spline_values`)."""
    return spline_values(values, x.size, 1)


def controller_system(c: Coefficients2x2, x: FloatArray) -> GoursatSystem:
    """The controller kernels' system (module notes)."""
    zero = np.zeros_like(c.lam)
    return GoursatSystem(
        s1=c.mu,
        s2=c.lam,
        s3=c.mu,
        a11=zero,
        b11=derivative(c.lam, x),
        b12=c.c2,
        b21=c.c1,
        a22=zero,
        b22=-derivative(c.mu, x),
        kd=-c.c2 / (c.lam + c.mu),
        r=c.q * c.lam[:, 0] / c.mu[:, 0],
    )


def step_weights(system: GoursatSystem, h: float) -> FloatArray:
    """``h / min(s1)`` times the largest source coefficient, per plant ``(B,)``: the
    implicit steps' weight (each plant of a batch is marched on its own)."""
    sources = [system.a11 + system.b11, system.b12, system.b21, system.a22 + system.b22]
    largest = np.max([np.max(np.abs(s), axis=-1, initial=0.0) for s in sources], axis=0)
    return h / np.min(system.s1, axis=-1) * largest


def check_system_size(count: int, n: int, what: str) -> None:
    """Refuse kernels whose ``(count, n, n)`` pairs would exceed the memory limit."""
    check_allocation(
        (4, count, n, n), f"{what} for {count} plant(s) on {n} points", "solve the batch in parts"
    )


def check_step(system: GoursatSystem, h: float, grid: FloatArray) -> None:
    """Refuse a grid on which the implicit steps' weight (:func:`step_weights`) exceeds
    ``MAX_STEP_WEIGHT`` for a plant of the batch, naming the plant and the grid it
    needs."""
    weights = step_weights(system, h)
    if np.all(weights <= MAX_STEP_WEIGHT):
        return
    worst = int(np.argmax(weights))
    weight = float(weights[worst])
    needed = int(np.ceil((grid.size - 1) * weight / MAX_STEP_WEIGHT)) + 1
    which = f" (plant {worst} of the batch)" if weights.size > 1 else ""
    raise ValueError(
        f"the grid is too coarse for these coefficients{which}: h / min(speed) times the "
        f"largest coupling is {weight:.3g} > {MAX_STEP_WEIGHT}; use at least n = {needed} "
        "points"
    )


def solve_2x2_kernels(
    lam: ArrayLike,
    mu: ArrayLike,
    c1: ArrayLike,
    c2: ArrayLike,
    q: ArrayLike,
    x: ArrayLike,
    method: Method2x2 = "characteristics",
    *,
    gains_only: bool = False,
    estimate: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """The backstepping kernels ``(K_vu, K_vv)`` of the 2x2 hyperbolic plant.

    Parameters
    ----------
    lam, mu : array_like, shape (n,) or (..., n)
        The speeds, positive; leading axes of all coefficients are a batch (broadcast).
    c1, c2 : array_like, shape (n,) or (..., n)
        The in-domain couplings (``c1`` multiplies ``v`` in the ``u`` equation).
    q : float or array_like, shape (...)
        The boundary coupling ``u(0) = q v(0)``.
    x : array_like, shape (n,)
        ``np.linspace(0, 1, n)``, at least 5 points.
    method : {"characteristics", "successive"}
        The row march of the module notes (default), or the successive approximations,
        which converge to the same discrete kernels.
    gains_only : bool
        Return the control gains ``(K_vu(1, .), K_vv(1, .))``, shape ``(..., n)``, instead.
    estimate : bool
        Estimate the discretization error from the same solve on every second point (a
        quarter of the cells but half the rows, so a third to a half of the solve's cost at
        a few hundred points; odd ``n``) and warn with
        :class:`~nobackstep_tutorial.validation.UnderResolvedWarning` above 1 %.

    Returns
    -------
    K_vu, K_vv : ndarray, shape (..., n, n)
        ``K[..., i, j]`` at ``(x_i, xi_j)`` for ``j <= i``, zero above the diagonal; the
        sign convention of the module notes (``beta = v - int K_vu u + K_vv v``).

    Raises
    ------
    ValueError
        For a bad grid, coefficients that do not match it, are not finite or do not
        broadcast, speeds that are not positive, an unknown method, a grid too coarse for
        the couplings, or kernels above the memory limit.

    Examples
    --------
    With ``c2 = 0`` the kernels vanish (nothing couples ``u`` into ``v``):

    >>> import numpy as np
    >>> x = np.linspace(0, 1, 21)
    >>> one = np.ones(21)
    >>> K, L = solve_2x2_kernels(one, one, one, 0 * one, 1.0, x)
    >>> float(np.abs(K).max() + np.abs(L).max())
    0.0
    """
    grid, h = check_grid(x, min_points=MIN_POINTS)
    c = check_coefficients(lam, mu, c1, c2, q, grid)
    if method not in METHODS_2X2:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS_2X2)}")
    check_system_size(c.lam.shape[0], grid.size, "the 2x2 kernels")
    system = controller_system(c, grid)
    check_step(system, h, grid)
    K, L = solve_goursat(system, grid, h, method)  # (B, n, n), views of the march's storage
    if estimate:
        _estimate(system, grid, h, method, K, L, "2x2 kernel")
    if gains_only:  # the last rows only: no copy of the triangles
        return tuple(k[:, -1].reshape(*c.batch, grid.size).copy() for k in (K, L))
    shape = (*c.batch, grid.size, grid.size)
    return np.ascontiguousarray(K).reshape(shape), np.ascontiguousarray(L).reshape(shape)


def _estimate(
    system: GoursatSystem,
    grid: FloatArray,
    h: float,
    method: str,
    K: FloatArray,
    L: FloatArray,
    what: str,
) -> None:
    too_coarse = np.any(step_weights(system, 2 * h) > MAX_STEP_WEIGHT)
    if not coarse_points(grid.size, MIN_POINTS) or too_coarse:
        return
    coarse = GoursatSystem(
        *(
            getattr(system, f)[..., ::2] if f != "r" else system.r
            for f in system.__dataclass_fields__
        )
    )
    K2, L2 = solve_goursat(coarse, grid[::2], 2 * h, method)
    change = np.maximum(relative_change(K, K2, 2), relative_change(L, L2, 2))
    warn_if_unresolved(change, grid.size, method, 2, what, stacklevel=4)


def gain_2x2(K_vu: ArrayLike, K_vv: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The control gains, the kernels' last rows ``(K_vu(1, .), K_vv(1, .))``.

    Raises
    ------
    ValueError
        If the kernels are not square on their last two axes, differ in shape, or hold
        non-finite values.
    """
    pair = []
    for name, value in (("K_vu", K_vu), ("K_vv", K_vv)):
        array = as_real_array(value, name)
        if array.ndim < 2 or array.shape[-1] != array.shape[-2]:
            raise ValueError(f"{name} must be square on its last two axes, got {array.shape}")
        if not np.all(np.isfinite(array[..., -1, :])):
            raise ValueError(f"{name} contains non-finite values (NaN or inf) on its last row")
        pair.append(array)
    if pair[0].shape != pair[1].shape:
        raise ValueError(f"K_vu {pair[0].shape} and K_vv {pair[1].shape} differ in shape")
    return pair[0][..., -1, :].copy(), pair[1][..., -1, :].copy()


def control_2x2(
    gain_u: ArrayLike, gain_v: ArrayLike, u: ArrayLike, v: ArrayLike, x: ArrayLike
) -> FloatArray | float:
    """The feedback ``U = int_0^1 gain_u u + gain_v v dxi`` by the trapezoid rule."""
    grid, h = check_grid(x)
    arrays = [
        check_values(a, grid, name)
        for name, a in (("gain_u", gain_u), ("gain_v", gain_v), ("u", u), ("v", v))
    ]
    result = integrate(arrays[0] * arrays[2] + arrays[1] * arrays[3], h)
    return float(result) if np.ndim(result) == 0 else result
