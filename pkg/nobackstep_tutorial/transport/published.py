"""The published code's kernel solvers and control, transcribed index for index, for comparison.

The paper's companion notebooks (repository ``lukebhan/NeuralOperatorsForGainKernels``, folders
``betaToK``, ``betauToU`` and ``fToK``) solve both kernel equations with rectangle rules in nested
Python loops. This module reproduces them exactly, conventions included, so that the book and
the benchmarks can measure the published scheme's speed and accuracy. The one-dimensional
notebooks differ from the book in four conventions:

* **the grid** is ``spatial = np.linspace(dx, 1, nx)`` with ``dx = 1 / nx``: the nodes are
  ``x_i = (i + 1) dx``, ``i = 0, ..., nx - 1``, and ``x = 0`` is not one of them
  (:func:`published_grid`); ``beta`` is sampled there, ``theta[i] = beta(x_i)``;
* **the loop** ``kappa[i] = sum_{j < i} kappa[i - j] theta[j] dx - theta[i]`` reads
  ``kappa[i]`` at ``j = 0`` before it is set (it is still zero), so it computes
  ``kappa_i = -theta_i + dx sum_{j=1}^{i-1} kappa_{i-j} theta_j``: compared with the
  left-rectangle rule it drops the terms ``theta_i kappa_0`` and ``theta_0 kappa_i``, which
  vanish only when ``beta`` vanishes near ``x = 0`` (:func:`rectangle_kernel_loops`);
* **the storage** is flipped, ``kernel = np.flip(kappa)``, so that ``kernel[i]`` multiplies
  ``u(x_i)`` in the control (it is the loop's value at ``x = 1 - x_i + dx``);
* **the control** is the rectangle rule ``U = dx sum_i kernel[i] u[i]``
  (:func:`published_control`).

All of it is first order, and the loops are slow: use
:func:`~nobackstep_tutorial.transport.kernels.solve_kernel` and
:func:`~nobackstep_tutorial.pide.kernels.solve_pide_kernel` instead. :func:`published_kernel`
computes
the loops' result for a whole batch in O(n log n) per kernel, for measurements on data sets.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..grids import FloatArray, causal_product
from .kernels import series_reciprocal


def published_grid(nx: int) -> FloatArray:
    """The grid of the published one-dimensional notebooks, ``np.linspace(dx, 1, nx)``.

    Parameters
    ----------
    nx : int
        Number of nodes (1000 in ``betaToK``, 100 in ``betauToU``); ``dx = 1 / nx``.

    Returns
    -------
    ndarray, shape (nx,)
        The nodes ``x_i = (i + 1) / nx``: the book's grid ``np.linspace(0, 1, nx + 1)``
        without its first node.

    Raises
    ------
    ValueError
        If ``nx`` is not an integer of at least 2.
    """
    if isinstance(nx, bool) or not isinstance(nx, (int, np.integer)) or nx < 2:
        raise ValueError(f"nx must be an integer of at least 2, got {nx!r}")
    return np.linspace(1.0 / nx, 1.0, int(nx))


def _check_theta(theta: ArrayLike, dx: float) -> FloatArray:
    values = np.asarray(theta, dtype=float)
    if values.ndim == 0 or values.shape[-1] < 1:
        raise ValueError(f"theta must hold at least one value per kernel, got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("theta contains non-finite values")
    if not (np.isfinite(dx) and dx > 0):
        raise ValueError(f"dx must be a positive number, got {dx!r}")
    return values


def rectangle_kernel_loops(theta: ArrayLike, dx: float, flip: bool = True) -> FloatArray:
    """The published ``solveKernelFunction``, transcribed index for index.

    Parameters
    ----------
    theta : array_like, shape (nx,)
        ``beta`` sampled on the published grid, ``theta[i] = beta((i + 1) dx)``.
    dx : float
        The grid spacing, ``1 / nx``.
    flip : bool, default True
        Return ``np.flip(kappa)`` as the notebooks do; ``False`` returns ``kappa`` itself,
        ``kappa[i]`` the loop's approximation of ``k((i + 1) dx)``.

    Returns
    -------
    ndarray, shape (nx,)
        The published kernel: O(nx^2) interpreter steps.
    """
    theta = _check_theta(theta, dx)
    if theta.ndim != 1:
        raise ValueError(f"theta must be one function, shape (nx,), got shape {theta.shape}")
    nx = theta.size
    kappa = np.zeros(nx)
    for i in range(0, nx):
        kernel_integral = 0.0
        for j in range(0, i):
            kernel_integral += (kappa[i - j] * theta[j]) * dx
        kappa[i] = kernel_integral - theta[i]
    return np.flip(kappa) if flip else kappa


def published_kernel(theta: ArrayLike, dx: float, flip: bool = True) -> FloatArray:
    """The result of :func:`rectangle_kernel_loops` for a batch, by one power-series division.

    With ``T(z) = sum_{j >= 1} theta_j z^j`` the loop reads
    ``K(z) = -Theta(z) + dx T(z) (K(z) + theta_0)``, so
    ``K = (-Theta + dx theta_0 T) / (1 - dx T)``.

    Parameters
    ----------
    theta : array_like, shape (nx,) or (batch, nx)
        ``beta`` on the published grid.
    dx : float
        The grid spacing.
    flip : bool, default True
        As in :func:`rectangle_kernel_loops`.

    Returns
    -------
    ndarray, the shape of ``theta``
        The published kernels, equal to the loops' to rounding.
    """
    theta = _check_theta(theta, dx)
    tail = theta.copy()
    tail[..., 0] = 0.0
    numerator = -theta + dx * theta[..., :1] * tail
    denominator = -dx * tail
    denominator[..., 0] = 1.0
    kappa = causal_product(numerator, series_reciprocal(denominator))
    return kappa[..., ::-1].copy() if flip else kappa


def published_control(kernel: ArrayLike, u: ArrayLike, dx: float) -> FloatArray:
    """The published ``solveControl``: ``U = dx sum_i kernel[i] u[i]`` (the rectangle rule).

    Parameters
    ----------
    kernel : array_like, shape (..., nx)
        A flipped kernel as the notebooks store it.
    u : array_like, shape (..., nx)
        The state on the published grid.
    dx : float
        The grid spacing.

    Returns
    -------
    ndarray, shape (...)
        The control, vectorized over leading axes.
    """
    kernel, u = np.asarray(kernel, dtype=float), np.asarray(u, dtype=float)
    if kernel.shape[-1] != u.shape[-1]:
        raise ValueError(f"kernel and u differ in length: {kernel.shape[-1]} and {u.shape[-1]}")
    return dx * np.sum(kernel * u, axis=-1)


def pide_kernel_loops(f: FloatArray, dx: float) -> FloatArray:
    """The PIDE kernel for ``g = 0`` by the published nested loops (``f`` as given).

    The published code passes ``f`` with a zero diagonal; with it, ``k(x, x) = 0``, which is
    why that scheme does not converge in the sup norm (see the book's PIDE chapter). Its grid
    is the book's, ``np.linspace(0, 1, nx)``.

    Parameters
    ----------
    f : ndarray, shape (n, n)
        ``f[i, j] = f(x_i, x_j)`` on a uniform grid.
    dx : float
        The grid spacing.

    Returns
    -------
    ndarray, shape (n, n)
        The kernel, ``kappa[i, j] ~ k(x_i, x_j)`` (zero above the diagonal): O(n^4) work.
    """
    n = f.shape[0]
    kappa = np.zeros((n, n))
    f_transposed = f.T
    for i in range(n):
        for j in range(n):
            kernel = 0.0
            if i - j > 0 and j != 0:
                kernel -= np.sum(np.diagonal(f, offset=j - i)[0:j]) * dx
                for k in range(j):
                    kernel += (
                        np.sum(f_transposed[k][k : k + i - j] * kappa[i - j + k][k : k + i - j])
                        * dx**2
                    )
            kappa[i][j] = kernel
    return kappa
