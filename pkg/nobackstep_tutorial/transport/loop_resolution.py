"""Whether a grid resolves a closed loop: the discretization error of the kernel residual.

The stability results of the book read the residual ``delta = k + beta - beta * k`` of the
kernel equation, computed on the grid with the trapezoid rule. That residual is a model: for
the trapezoid kernel itself it is zero to rounding, while the plant sees the continuous
functions. When the kernel is huge (``beta = 20 T_8`` has ``|k|`` up to ``2e8``), the
difference is far larger than anything the small-gain test tolerates, and the grid cannot tell
whether the loop is stable. :func:`residual_discretization_error` estimates that difference,
and :func:`check_loop_resolution` warns when it fills the small-gain budget; the certificates
(:mod:`nobackstep_tutorial.transport.stability`), the growth rate
(:func:`~nobackstep_tutorial.transport.spectrum.closed_loop_growth_rate`) and the simulator use
them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from ..grids import FloatArray, check_broadcast, check_grid, check_values, convolve, integrate
from ..validation import UnderResolvedWarning
from ..validation import warn as emit


def residual_discretization_error(beta: ArrayLike, kernel: ArrayLike, x: ArrayLike) -> FloatArray:
    """Estimated discretization error of the kernel equation's residual on the grid.

    The residual ``delta = k + beta - beta * k`` of a kernel given on the grid is computed with
    the trapezoid rule; it is zero (to rounding) for the trapezoid kernel itself. The plant,
    though, sees the continuous functions. This estimate refines the grid twice, with cubic
    splines through ``beta`` and ``k``, computes the residual there and returns
    ``4/3 (delta_{h/2} - delta_h)`` on the grid: Richardson's estimate of the error of the grid
    residual against the residual of the interpolants. Where it is not small next to 1 in
    the L1 norm (the small-gain budget of :mod:`nobackstep_tutorial.transport.stability`), the grid
    cannot tell whether the closed loop is stable.

    Parameters
    ----------
    beta, kernel : array_like, shape (..., n)
        Plant coefficient and kernel on the grid (leading shapes broadcast).
    x : array_like, shape (n,)
        Uniform grid on [0, 1].

    Returns
    -------
    ndarray, shape (..., n)
        The estimated error at every grid point.

    Raises
    ------
    ValueError
        For a bad grid or mismatched, complex or non-finite arrays.
    """
    grid, h = check_grid(x, min_points=4)
    b = check_values(beta, grid, "beta")
    k = check_values(kernel, grid, "kernel")
    check_broadcast(beta=b, kernel=k)
    b, k = np.broadcast_arrays(b, k)
    fine_x = np.linspace(0.0, 1.0, 2 * grid.size - 1)
    fine_b = CubicSpline(grid, b, axis=-1)(fine_x)
    fine_k = CubicSpline(grid, k, axis=-1)(fine_x)
    coarse = k + b - convolve(b, k, h)
    fine = (fine_k + fine_b - convolve(fine_b, fine_k, h / 2))[..., ::2]
    return 4.0 / 3.0 * (fine - coarse)


LOOP_RESOLUTION_LIMIT = 0.5
"""The L1 discretization error of the residual (a share of the small-gain budget 1) from which
the grid cannot tell the closed loop's stability."""


def check_loop_resolution(
    beta: FloatArray, kernel: FloatArray, x: FloatArray, what: str, *, warn: bool = True
) -> float:
    """Warn when the grid cannot resolve the closed loop of ``beta`` under ``kernel``.

    Returns the L1 norm of :func:`residual_discretization_error` and emits
    :class:`~nobackstep_tutorial.validation.UnderResolvedWarning` when it reaches
    :data:`LOOP_RESOLUTION_LIMIT` (unless ``warn=False``: the caller reports it).
    ``what`` names the answer that cannot be trusted.
    """
    grid, h = check_grid(x, min_points=4)
    with np.errstate(over="ignore", invalid="ignore"):
        error = float(integrate(np.abs(residual_discretization_error(beta, kernel, grid)), h))
    if not math.isfinite(error):  # beyond float64: certainly not resolved
        error = math.inf
    if warn and error >= LOOP_RESOLUTION_LIMIT:
        emit(
            f"the grid does not resolve this closed loop: the kernel-equation residual on "
            f"n = {grid.size} points has a discretization error of about {error:.3g} in L1 "
            f"(kernel values up to {float(np.max(np.abs(kernel))):.3g}), against a small-gain "
            f"budget of 1, so {what} need not hold for the PDE; refine the grid until this "
            "error is small",
            UnderResolvedWarning,
            stacklevel=3,
        )
    return error
