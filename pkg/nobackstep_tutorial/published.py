"""The published code's kernel solvers, transcribed loop for loop, for comparison only.

The paper's companion code solves both kernel equations with the left-rectangle rule in
nested Python loops. These transcriptions reproduce its numerics exactly (the tests compare
them with the vectorized ``method="rectangle"`` solvers of the package) so that the book and
the benchmarks can measure the published scheme's speed and accuracy. They are first order,
and slow: use :func:`~nobackstep_tutorial.kernels.solve_kernel` and
:func:`~nobackstep_tutorial.pide.solve_pide_kernel` instead.
"""

from __future__ import annotations

import numpy as np

from .grids import FloatArray


def rectangle_kernel_loops(beta: FloatArray, dx: float) -> FloatArray:
    """The 1-D kernel ``k = -beta + beta * k`` by the left-rectangle rule, in Python loops.

    Parameters
    ----------
    beta : ndarray, shape (n,)
        The recirculation coefficient on a uniform grid.
    dx : float
        The grid spacing.

    Returns
    -------
    ndarray, shape (n,)
        ``k_i = -beta_i + dx * sum_{j < i} beta_{i - j} k_j``: O(n^2) interpreter steps.
    """
    n = beta.size
    kernel = np.zeros(n)
    for i in range(n):
        total = 0.0
        for j in range(i):
            total += beta[i - j] * kernel[j]
        kernel[i] = -beta[i] + dx * total
    return kernel


def pide_kernel_loops(f: FloatArray, dx: float) -> FloatArray:
    """The PIDE kernel for ``g = 0`` by the published nested loops (``f`` as given).

    The published code passes ``f`` with a zero diagonal; with it, ``k(x, x) = 0``, which is
    why that scheme does not converge in the sup norm (see the book's PIDE chapter).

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
