"""The backstepping kernel ``k(x, y)`` of the reaction-diffusion PDE, its bound and residual.

The plant is ``u_t = u_xx + lam(x) u`` on (0, 1), ``u(0, t) = 0``, ``u(1, t) = U(t)``. The
transformation ``w = u - integral_0^x k(x, y) u(y) dy`` maps it onto the heat equation
``w_t = w_xx``, ``w(0) = w(1) = 0``, exactly when ``k`` solves the Goursat problem on the
triangle ``0 <= y <= x <= 1``

    k_xx - k_yy = lam(y) k,    k(x, 0) = 0,    k(x, x) = -1/2 integral_0^x lam(s) ds.   (G)

In the characteristic coordinates ``xi = x + y``, ``eta = x - y`` the operator becomes
``k_xx - k_yy = 4 G_{xi eta}`` for ``G(xi, eta) = k(x, y)``, so over any cell
``[xi0, xi1] x [eta0, eta1]`` of the characteristic lattice

    G(xi1, eta1) - G(xi1, eta0) - G(xi0, eta1) + G(xi0, eta0)
        = 1/4 integral integral lam((xi - eta) / 2) G dxi deta.

:func:`solve_rd_kernel` marches this identity over the lattice of spacing ``h`` in ``xi``
and ``eta`` (``h`` the grid spacing in ``x``). Its points are the grid points
``(x_i, y_j)`` and the cell centres ``(x_{i+1/2}, y_{j+1/2})``; ordered by ``x`` they form
levels ``x = s h / 2``, and each new point ``(x + h, y)`` follows from ``(x + h/2, y +- h/2)``
and ``(x, y)``. The double integral is the cell's area times ``lam`` at the cell centre
times the mean of ``G`` at the four corners (implicit in the new corner, a scalar division):
the box scheme, second order, with an error that expands in even powers of ``h`` (so
``method="richardson"`` is fourth order). ``lam`` between grid points and its integral on
the diagonal come from a cubic spline of the samples (fourth order). Each level is one
vectorized update over the level and the batch; the only Python loop runs over the ``n``
rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline
from scipy.special import iv, jv

from ..grids import FloatArray, check_grid, check_values
from ..pide.kernels import check_triangle, richardson_pide_kernel
from ..resolution import coarse_points, relative_change, warn_if_unresolved
from ..validation import as_real_array

RdMethod = Literal["box", "richardson"]
RD_METHODS: tuple[str, ...] = ("box", "richardson")
MIN_POINTS = 5
# The implicit corner divides by 1 - h^2 lam / 16; refuse grids where that is not small.
MAX_IMPLICIT_WEIGHT = 0.25
MAX_KERNEL_BYTES = 2 * 1024**3  # the (batch, n, n) output


def check_lambda(lam: ArrayLike, x: FloatArray) -> FloatArray:
    """Validate reaction coefficients on a checked grid; return them as float64 ``(..., n)``.

    Raises
    ------
    ValueError
        If the last axis does not match the grid or a value is not finite.
    """
    return check_values(lam, x, "lam")


def _level_data(lam: FloatArray, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``lam`` at the half points ``y_{j+1/2}`` and ``-1/2 integral_0^{s h/2} lam`` for all s."""
    spline = CubicSpline(x, lam, axis=-1)
    half_points = 0.5 * (x[1:] + x[:-1])
    levels = np.linspace(0.0, 1.0, 2 * x.size - 1)
    return spline(half_points), -0.5 * spline.antiderivative()(levels)


def _box_march(lam: FloatArray, lam_half: FloatArray, diagonal: FloatArray, h: float):
    """March the box scheme over the levels ``x = s h / 2``; return the grid rows."""
    n = lam.shape[-1]
    batch = lam.shape[:-1]
    kernel = np.zeros((*batch, n, n))
    # New corner = a (east + north) - south with a = (1 + c) / (1 - c), c = h^2 lam / 16 at
    # the cell centre: lam(y_j) for the points of grid rows, lam(y_{j+1/2}) for half rows.
    c, c_half = (h * h / 16.0) * lam, (h * h / 16.0) * lam_half
    amplify, amplify_half = (1.0 + c) / (1.0 - c), (1.0 + c_half) / (1.0 - c_half)
    even = np.zeros((*batch, 1))  # level 0: k(0, 0) = 0
    odd = diagonal[..., 1:2].copy()  # level 1: only the diagonal point (h/2, h/2)
    for i in range(n - 1):
        # Row x_{i+1}: y_j for j = 0..i+1 (zero at y = 0, the diagonal value at j = i + 1).
        row = np.empty((*batch, i + 2))
        row[..., 0] = 0.0
        row[..., i + 1] = diagonal[..., 2 * i + 2]
        if i >= 1:
            east_north = odd[..., 1 : i + 1] + odd[..., :i]
            row[..., 1 : i + 1] = amplify[..., 1 : i + 1] * east_north - even[..., 1 : i + 1]
        kernel[..., i + 1, : i + 2] = row
        if i < n - 2:
            # Half row x_{i+3/2}: y_{j+1/2} for j = 0..i+1 (the diagonal value at j = i + 1).
            half = np.empty((*batch, i + 2))
            half[..., i + 1] = diagonal[..., 2 * i + 3]
            east_north = row[..., 1 : i + 2] + row[..., : i + 1]
            half[..., : i + 1] = amplify_half[..., : i + 1] * east_north - odd
            odd = half
        even = row
    return kernel


def _solve_box(lam: FloatArray, x: FloatArray, h: float) -> FloatArray:
    lam_half, diagonal = _level_data(lam, x)
    return _box_march(lam, lam_half, diagonal, h)


def _solve_richardson(lam: FloatArray, x: FloatArray, h: float) -> FloatArray:
    # lam is known only on the grid: refine it by its cubic spline (fourth order).
    fine_x = np.linspace(0.0, 1.0, 2 * x.size - 1)
    fine = _solve_box(CubicSpline(x, lam, axis=-1)(fine_x), fine_x, h / 2)
    return richardson_pide_kernel(_solve_box(lam, x, h), fine)


def solve_rd_kernel(
    lam: ArrayLike, x: ArrayLike, method: RdMethod = "box", *, estimate: bool = True
) -> FloatArray:
    """The backstepping kernel of ``u_t = u_xx + lam(x) u``, ``u(0) = 0``, ``u(1) = U``.

    Parameters
    ----------
    lam : array_like, shape (n,) or (..., n)
        Reaction coefficient on the grid; leading axes are a batch, solved at once.
    x : array_like, shape (n,)
        ``np.linspace(0, 1, n)``, at least 5 points.
    method : {"box", "richardson"}
        ``"box"``: the box scheme on the characteristic lattice, second order (default);
        ``"richardson"``: the box scheme on the grid and on the grid refined twice (``lam``
        refined by its cubic spline), extrapolated: fourth order, about five times the cost.
    estimate : bool
        Estimate the discretization error (default) from the same method on every second
        point (a quarter of the cost or less; grids of an odd number of points) and warn with
        :class:`~nobackstep_tutorial.validation.UnderResolvedWarning` when it exceeds 1 % of
        the kernel's size (:func:`~nobackstep_tutorial.resolution.warn_if_unresolved`). Where
        every second point is too coarse to solve on (``h^2 max|lam| > 1``) or ``n`` is even,
        the error of the constant ``lam`` of the largest size is measured against its closed
        form instead. ``False`` for intermediate solves (Richardson levels).

    Returns
    -------
    ndarray, shape (..., n, n)
        ``K[..., i, j] = k(x_i, x_j)`` for ``j <= i``, zero above the diagonal.

    Raises
    ------
    ValueError
        For a bad grid, a ``lam`` that does not match it or is not finite, an unknown method,
        a grid too coarse for ``lam`` (``h^2 max|lam| / 16 > 1/4``), or an output above 2 GiB.

    Examples
    --------
    For constant ``lam`` the kernel is ``-lam y I_1(z) / z``, ``z = sqrt(lam (x^2 - y^2))``:

    >>> import numpy as np
    >>> x = np.linspace(0, 1, 201)
    >>> K = solve_rd_kernel(np.full(201, 14.0), x)
    >>> exact = rd_kernel_constant(14.0, x)
    >>> bool(np.abs(K - exact).max() < 1e-4 * np.abs(exact).max())
    True
    """
    grid, h = check_grid(x, min_points=MIN_POINTS)
    values = check_lambda(lam, grid)
    if method not in RD_METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(RD_METHODS)}")
    count = int(np.prod(values.shape[:-1], dtype=np.int64))
    size = count * grid.size**2 * 8 * (5 if method == "richardson" else 1)
    if size > MAX_KERNEL_BYTES:
        raise ValueError(
            f"{count} kernel(s) on {grid.size} points need {size / 1024**3:.1f} GiB, above "
            f"{MAX_KERNEL_BYTES / 1024**3:.0f} GiB: solve the batch in parts"
        )
    largest = float(np.max(np.abs(values))) if values.size else 0.0
    if h * h * largest / 16.0 > MAX_IMPLICIT_WEIGHT:
        raise ValueError(
            f"the grid is too coarse for max|lam| = {largest:.3g}: need h^2 max|lam| / 16 <= "
            f"{MAX_IMPLICIT_WEIGHT} (h = {h:.3g}); refine the grid"
        )
    solve = _solve_box if method == "box" else _solve_richardson
    kernel = solve(values, grid, h)
    if estimate:
        _estimate_error(kernel, values, grid, h, method, largest)
    return kernel


def _estimate_error(
    kernel: FloatArray, values: FloatArray, grid: FloatArray, h: float, method: str, largest: float
) -> None:
    """Warn when the grid does not resolve ``kernel`` (see :func:`solve_rd_kernel`)."""
    order = 2 if method == "box" else 4
    solve = _solve_box if method == "box" else _solve_richardson
    if coarse_points(grid.size, MIN_POINTS) and 4 * h * h * largest / 16.0 <= MAX_IMPLICIT_WEIGHT:
        coarse = solve(values[..., ::2], grid[::2], 2 * h)
        change = relative_change(kernel, coarse, order)
    else:  # the worst constant lam on this grid, against its closed form
        flat = values.reshape(-1, grid.size)
        if flat.shape[0] == 0:
            return
        extreme = float(flat.flat[np.argmax(np.abs(flat))])
        worst = solve(np.full(grid.size, extreme), grid, h)
        exact = rd_kernel_constant(extreme, grid)
        size = float(np.max(np.abs(exact)))
        change = np.array(float(np.max(np.abs(worst - exact))) / size if size > 0 else 0.0)
        source = f"measured for the constant lam = {extreme:.4g} against its closed form"
        warn_if_unresolved(
            change, grid.size, method, order, "reaction-diffusion kernel", source=source
        )
        return
    warn_if_unresolved(change, grid.size, method, order, "reaction-diffusion kernel")


def rd_kernel_first_term(lam: ArrayLike, x: ArrayLike) -> FloatArray:
    """The first successive approximation ``k0(x, y) = -1/2 integral_{(x-y)/2}^{(x+y)/2} lam``.

    ``k0`` is the part of the kernel linear in ``lam``; it satisfies both boundary conditions
    of (G) exactly (``k0(x, 0) = 0``, ``k0(x, x) = -1/2 integral_0^x lam``), and the rest,
    ``k - k0 = O(max|lam|^2)``, vanishes on both edges of the triangle. A learned operator
    that predicts ``k - k0`` (in a basis that vanishes on both edges) leaves no residual in
    the boundary conditions, so its certificate sees only the interior residual.

    Parameters
    ----------
    lam : array_like, shape (..., n)
        Reaction coefficient (batched).
    x : array_like, shape (n,)
        Uniform grid, at least 5 points.

    Returns
    -------
    ndarray, shape (..., n, n)
        Zero above the diagonal; the integrals are those of the solver's cubic spline.
    """
    grid, _ = check_grid(x, min_points=MIN_POINTS)
    values = check_lambda(lam, grid)
    _, diagonal = _level_data(values, grid)  # -1/2 integral_0^{s h / 2} lam, s = 0..2n-2
    i, j = np.tril_indices(grid.size)
    first = np.zeros((*values.shape[:-1], grid.size, grid.size))
    first[..., i, j] = diagonal[..., i + j] - diagonal[..., i - j]
    return first


def _prolongation(coarse: FloatArray, fine: FloatArray) -> FloatArray:
    """The cubic-spline interpolation matrix (fine, coarse) from ``coarse`` to ``fine`` nodes."""
    return CubicSpline(coarse, np.eye(coarse.size), axis=0)(fine)


def rd_coarse_remainder(lam: ArrayLike, x: ArrayLike, stride: int) -> FloatArray:
    """A cheap guess of ``k - k0``: the box scheme on every ``stride``-th point, interpolated.

    The box scheme runs on the coarse grid ``x[::stride]`` with ``lam``'s cubic spline (from
    all ``n`` samples) at the coarse cell centres and its exact antiderivative on the coarse
    diagonal; the first term ``k0`` (:func:`rd_kernel_first_term`) is subtracted on the coarse
    grid, and the remainder, which vanishes on both edges, is extended to the square by odd
    reflection across the diagonal (``R(x, y) = -R(y, x)``: continuous with its first
    derivatives) and interpolated to the fine grid by a tensor-product cubic spline. The
    interpolant is odd as well, so it vanishes on the fine diagonal and, ``y = 0`` being a
    node, on the fine edge ``y = 0``: ``k0 + rd_coarse_remainder`` keeps both boundary
    conditions of (G) exactly. Its error is the coarse box scheme's, ``O(H^2 max|lam|^2)``.

    Parameters
    ----------
    lam : array_like, shape (..., n)
        Reaction coefficient on ``x`` (batched).
    x : array_like, shape (n,)
        Uniform grid.
    stride : int
        Coarsening factor: it must divide ``n - 1`` and leave at least 5 coarse points.

    Returns
    -------
    ndarray, shape (..., n, n)
        The remainder guess on the triangle, zero on both edges and above the diagonal.

    Raises
    ------
    ValueError
        For a bad grid, ``lam`` or stride, or a coarse grid too coarse for ``lam``.
    """
    grid, _ = check_grid(x, min_points=MIN_POINTS)
    values = check_lambda(lam, grid)
    if isinstance(stride, bool) or not isinstance(stride, int | np.integer) or stride < 1:
        raise ValueError(f"stride must be a positive integer, got {stride!r}")
    if (grid.size - 1) % stride or (grid.size - 1) // stride + 1 < MIN_POINTS:
        raise ValueError(
            f"stride {stride} must divide n - 1 = {grid.size - 1} and leave at least "
            f"{MIN_POINTS} coarse points"
        )
    coarse = grid[::stride]
    step = float(coarse[1])
    largest = float(np.max(np.abs(values))) if values.size else 0.0
    if step * step * largest / 16.0 > MAX_IMPLICIT_WEIGHT:
        raise ValueError(
            f"the coarse grid (stride {stride}, H = {step:.3g}) is too coarse for max|lam| = "
            f"{largest:.3g}: need H^2 max|lam| / 16 <= {MAX_IMPLICIT_WEIGHT}; use a smaller "
            "stride, or solve_rd_kernel on the full grid"
        )
    spline = CubicSpline(grid, values, axis=-1)
    half = spline(0.5 * (coarse[1:] + coarse[:-1]))
    diagonal = -0.5 * spline.antiderivative()(np.linspace(0.0, 1.0, 2 * coarse.size - 1))
    kernel = _box_march(values[..., ::stride], half, diagonal, step)
    i, j = np.tril_indices(coarse.size, -1)
    remainder = np.zeros_like(kernel)
    remainder[..., i, j] = kernel[..., i, j] - (diagonal[..., i + j] - diagonal[..., i - j])
    odd = remainder - np.swapaxes(remainder, -1, -2)
    weights = _prolongation(coarse, grid)
    out = np.tril(weights @ odd @ weights.T, -1)
    out[..., :, 0] = 0.0
    return out


def rd_kernel_constant(lam: ArrayLike, x: ArrayLike) -> FloatArray:
    """The closed-form kernel for constant ``lam``: ``k = -(lam y / 2) f(lam (x^2 - y^2) / 4)``.

    ``f(q) = sum_m q^m / (m! (m+1)!)``, which is ``2 I_1(z) / z`` with ``z = 2 sqrt(q)`` for
    ``q > 0`` and ``2 J_1(z) / z`` with ``z = 2 sqrt(-q)`` for ``q < 0`` (``f(0) = 1``). For
    ``lam > 0`` this is ``-lam y I_1(z) / z``, ``z = sqrt(lam (x^2 - y^2))``.

    Parameters
    ----------
    lam : float or array_like, shape (batch,)
        The constant(s).
    x : array_like, shape (n,)
        Uniform grid.

    Returns
    -------
    ndarray, shape (n, n) or (batch, n, n)
        On the triangle ``j <= i``, zero above.

    Raises
    ------
    ValueError
        For a bad grid or non-finite constants.
    """
    grid, _ = check_grid(x)
    constants = as_real_array(lam, "lam")
    if constants.ndim > 1 or not np.all(np.isfinite(constants)):
        raise ValueError("lam must be a finite scalar or a one-dimensional array of constants")
    c = constants.reshape(-1, 1, 1)
    xs, ys = np.meshgrid(grid, grid, indexing="ij")
    q = c * np.maximum(xs * xs - ys * ys, 0.0) / 4.0
    kernel = -0.5 * c * ys * _bessel_ratio(q)
    kernel = np.tril(kernel)
    return kernel[0] if constants.ndim == 0 else kernel


def _bessel_ratio(q: FloatArray) -> FloatArray:
    """``f(q) = sum_m q^m / (m! (m+1)!)`` for real ``q`` (``2 I_1(z)/z`` or ``2 J_1(z)/z``)."""
    z = 2.0 * np.sqrt(np.abs(q))
    small = z < 1e-6
    safe = np.where(small, 1.0, z)
    ratio = np.where(q >= 0, 2.0 * iv(1, safe) / safe, 2.0 * jv(1, safe) / safe)
    return np.where(small, 1.0 + q / 2.0, ratio)


def rd_kernel_bound(lam_bar: float, x: ArrayLike) -> FloatArray:
    """The sharp bound ``|k(x, y)| <= lam_bar y I_1(z) / z``, ``z = sqrt(lam_bar (x^2 - y^2))``.

    Every ``lam`` with ``|lam| <= lam_bar`` has a kernel bounded pointwise by the kernel of
    the constant ``lam_bar`` (the successive approximations of the characteristic integral
    equation are dominated term by term), which attains the bound.

    Parameters
    ----------
    lam_bar : float
        A bound on ``sup |lam|``, non-negative.
    x : array_like, shape (n,)
        Uniform grid.

    Returns
    -------
    ndarray, shape (n, n)
        The bound on the triangle, zero above.
    """
    if not (np.isfinite(lam_bar) and lam_bar >= 0):
        raise ValueError(f"lam_bar must be finite and non-negative, got {lam_bar!r}")
    return -rd_kernel_constant(float(lam_bar), x)


def control_gain(kernel: ArrayLike, x: ArrayLike) -> FloatArray:
    """Trapezoid weights ``g`` with ``U = g @ u = integral_0^1 k(1, y) u(y) dy``.

    Parameters
    ----------
    kernel : array_like, shape (..., n, n)
        Kernel on the triangle (only its last row ``k(1, .)`` is used).
    x : array_like, shape (n,)
        Uniform grid.

    Returns
    -------
    ndarray, shape (..., n)
    """
    grid, h = check_grid(x, min_points=MIN_POINTS)
    values = check_triangle(kernel, grid, "kernel")
    gain = h * values[..., -1, :]
    gain[..., 0] *= 0.5
    gain[..., -1] *= 0.5
    return gain


def _triangle_weights(n: int, h: float) -> FloatArray:
    """Trapezoid weights in ``y`` on each row ``0 <= y <= x_i`` (row 0 is all zero)."""
    weights = np.tril(np.full((n, n), h))
    weights[np.arange(n), 0] = h / 2
    weights[np.arange(n), np.arange(n)] = h / 2
    weights[0, 0] = 0.0
    return weights


def rd_transform(kernel: ArrayLike, u: ArrayLike, x: ArrayLike) -> FloatArray:
    """``w(x) = u(x) - integral_0^x k(x, y) u(y) dy`` (trapezoid rule), batched over ``u``.

    Parameters
    ----------
    kernel : array_like, shape (n, n)
        Kernel on the triangle.
    u : array_like, shape (..., n)
        States, for example ``Trajectory.u``.
    x : array_like, shape (n,)
        Uniform grid.
    """
    grid, h = check_grid(x, min_points=MIN_POINTS)
    values = check_triangle(kernel, grid, "kernel")
    state = check_values(u, grid, "u")
    return state - state @ (values * _triangle_weights(grid.size, h)).T


def rd_inverse_transform(kernel: ArrayLike, w: ArrayLike, x: ArrayLike) -> FloatArray:
    """The state ``u`` with ``rd_transform(kernel, u, x) == w``: one triangular solve.

    The discrete Volterra operator ``I - K W`` (``W`` the trapezoid weights) is lower
    triangular with diagonal ``1 - h k(x, x) / 2``, so it is inverted exactly, for every
    ``w`` in the batch at once.
    """
    from scipy.linalg import solve_triangular

    grid, h = check_grid(x, min_points=MIN_POINTS)
    values = check_triangle(kernel, grid, "kernel")
    target = check_values(w, grid, "w")
    operator = np.eye(grid.size) - values * _triangle_weights(grid.size, h)
    flat = target.reshape(-1, grid.size).T
    return solve_triangular(operator, flat, lower=True).T.reshape(target.shape)


@dataclass(frozen=True)
class RdResidual:
    """How far a kernel is from solving (G); all zero for the exact kernel.

    Attributes
    ----------
    interior : ndarray, shape (..., n, n)
        ``k_xx - k_yy - lam(y) k`` by the five-point difference at the points
        ``1 <= j <= i - 1``, ``i <= n - 2``; zero elsewhere. With an approximate kernel this
        function is the perturbation ``delta_1`` of the target system.
    diagonal : ndarray, shape (..., n)
        ``lam(x) + 2 d/dx k(x, x)`` (second-order differences): the perturbation
        ``delta_0`` of the target system.
    diagonal_value : ndarray, shape (..., n)
        ``k(x, x) + 1/2 integral_0^x lam`` (trapezoid rule).
    boundary : ndarray, shape (..., n)
        ``k(x, 0)``.
    h : float
        The grid spacing.
    """

    interior: FloatArray
    diagonal: FloatArray
    diagonal_value: FloatArray
    boundary: FloatArray
    h: float

    @property
    def interior_l2(self) -> FloatArray:
        """``||delta_1||`` in ``L^2`` of the triangle (grid quadrature), shape (...)."""
        return np.sqrt(np.sum(self.interior**2, axis=(-2, -1)) * self.h * self.h)

    @property
    def diagonal_sup(self) -> FloatArray:
        """``sup |delta_0|``, shape (...)."""
        return np.max(np.abs(self.diagonal), axis=-1)

    @property
    def size(self) -> FloatArray:
        """``sup|delta_0| + ||delta_1||``: the perturbation's size (units of a decay rate)."""
        return self.diagonal_sup + self.interior_l2

    @property
    def value_sup(self) -> FloatArray:
        """``max(sup |k(x,x) + 1/2 int lam|, sup |k(x, 0)|)``, shape (...)."""
        return np.maximum(
            np.max(np.abs(self.diagonal_value), axis=-1), np.max(np.abs(self.boundary), axis=-1)
        )


def rd_kernel_residual(kernel: ArrayLike, lam: ArrayLike, x: ArrayLike) -> RdResidual:
    """The residual of the kernel equations (G) for a kernel on the grid: O(n^2), batched.

    Parameters
    ----------
    kernel : array_like, shape (..., n, n)
        Candidate kernel on the triangle (entries above the diagonal are ignored).
    lam : array_like, shape (..., n)
        Reaction coefficient (leading shapes broadcast with the kernel's).
    x : array_like, shape (n,)
        Uniform grid, at least 5 points.

    Returns
    -------
    RdResidual
        Zero to discretization accuracy (``O(h^2)``) for :func:`solve_rd_kernel`'s output.

    Raises
    ------
    ValueError
        For a bad grid or mismatched or non-finite arrays.
    """
    grid, h = check_grid(x, min_points=MIN_POINTS)
    k = check_triangle(kernel, grid, "kernel")
    values = check_lambda(lam, grid)
    n = grid.size
    interior = np.zeros(np.broadcast_shapes(k.shape, values[..., None, :].shape))
    centre = k[..., 1:-1, 1:-1]
    stencil = (k[..., 2:, 1:-1] + k[..., :-2, 1:-1] - k[..., 1:-1, 2:] - k[..., 1:-1, :-2]) / h**2
    inside = np.tril(np.ones((n - 2, n - 2), dtype=bool), -1)
    interior[..., 1:-1, 1:-1] = np.where(inside, stencil - values[..., None, 1:-1] * centre, 0.0)
    diag = np.diagonal(k, axis1=-2, axis2=-1)
    diagonal = values + 2.0 * np.gradient(diag, h, axis=-1, edge_order=2)
    cumulative = np.zeros_like(values)
    cumulative[..., 1:] = np.cumsum(0.5 * h * (values[..., 1:] + values[..., :-1]), axis=-1)
    return RdResidual(
        interior=interior,
        diagonal=diagonal,
        diagonal_value=diag + 0.5 * cumulative,
        boundary=k[..., :, 0].copy(),
        h=h,
    )
