"""Plant coefficients: the paper's Chebyshev family and its two-dimensional products.

The paper studies ``beta(x) = A cos(gamma arccos x)``: for integer ``gamma`` these are the
Chebyshev polynomials ``A T_gamma(x)``, and a single parameter sweeps from slowly varying to
strongly oscillating recirculation. The paper's text uses ``A = 6``; its published code used
``A = 5``. This package defaults to the text's 6.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .grids import FloatArray, check_grid

PAPER_AMPLITUDE = 6.0
PIDE_AMPLITUDE = 4.0


def _gamma_column(gamma: ArrayLike) -> tuple[FloatArray, bool]:
    values = np.asarray(gamma, dtype=np.float64)
    if values.ndim > 1:
        raise ValueError(f"gamma must be a scalar or one-dimensional, got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("gamma contains non-finite values")
    return values.reshape(-1, 1), values.ndim == 0


def chebyshev_beta(
    x: ArrayLike, gamma: ArrayLike, amplitude: float = PAPER_AMPLITUDE
) -> FloatArray:
    """The recirculation coefficient ``amplitude * cos(gamma * arccos(x))``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Uniform grid on [0, 1].
    gamma : float or array_like, shape (batch,)
        Frequency parameter(s).
    amplitude : float
        The sup norm of ``beta`` (reached at ``x = 1``).

    Returns
    -------
    ndarray, shape (n,) for scalar ``gamma``, else (batch, n)

    Raises
    ------
    ValueError
        For a bad grid or non-finite parameters.
    """
    grid, _ = check_grid(x)
    if not np.isfinite(amplitude):
        raise ValueError("amplitude must be finite")
    gammas, scalar = _gamma_column(gamma)
    beta = amplitude * np.cos(gammas * np.arccos(grid))
    return beta[0] if scalar else beta


def pide_f(
    x: ArrayLike, gamma1: ArrayLike, gamma2: ArrayLike, amplitude: float = PIDE_AMPLITUDE
) -> FloatArray:
    """The PIDE coefficient ``f(x, y) = beta1(x) beta2(y)`` on the triangle ``y <= x``.

    ``beta1`` and ``beta2`` are :func:`chebyshev_beta` with the given amplitude. Entries above
    the diagonal (``y > x``) are zero; the diagonal itself keeps its value.

    Parameters
    ----------
    x : array_like, shape (n,)
        Uniform grid on [0, 1].
    gamma1, gamma2 : float or array_like, shape (batch,)
        Frequencies of the two factors (same shape).
    amplitude : float
        Amplitude of each factor.

    Returns
    -------
    ndarray, shape (n, n) or (batch, n, n)
        ``F[..., i, j] = f(x_i, x_j)`` for ``j <= i``, zero above.

    Raises
    ------
    ValueError
        For a bad grid, non-finite parameters or mismatched ``gamma1`` and ``gamma2``.
    """
    if np.shape(gamma1) != np.shape(gamma2):
        raise ValueError(
            "gamma1 and gamma2 must have the same shape, "
            f"got {np.shape(gamma1)} and {np.shape(gamma2)}"
        )
    beta1 = chebyshev_beta(x, gamma1, amplitude)
    beta2 = chebyshev_beta(x, gamma2, amplitude)
    product = beta1[..., :, None] * beta2[..., None, :]
    return np.tril(product)
