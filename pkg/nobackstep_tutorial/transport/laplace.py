"""The exact Laplace transform of piecewise-linear functions on ``np.linspace(0, 1, n)``.

A function known on the grid is taken to be its piecewise-linear interpolant, a sum of hat
functions; each hat has a closed-form transform (:func:`hat_left`, :func:`hat_center`,
:func:`hat_right`), so ``integral_0^1 delta(s) e^{-lambda s} ds`` is exact for the interpolant
at every ``lambda``, not only for ``|lambda| h << 1``. :class:`CharacteristicFunction` builds
the closed loop's characteristic function on it (:mod:`nobackstep_tutorial.transport.spectrum`), and
:mod:`nobackstep_tutorial.transport.margin` uses the same weights.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import logsumexp

from ..grids import FloatArray
from ..validation import check_allocation

ComplexArray = np.ndarray

# Below this abs(z) the hats' closed forms lose digits to cancellation; their Taylor series to
# z^4 is then exact to about 1e-13.
_SERIES_RADIUS = 1e-2


def _series_near_zero(
    z: ArrayLike,
    coefficients: tuple[float, ...],
    closed_form: Callable[[np.ndarray], np.ndarray],
) -> ComplexArray:
    """The series ``sum_j coefficients[j] z^j`` near zero, ``closed_form(z)`` elsewhere."""
    z = np.asarray(z, dtype=np.complex128)
    out = np.empty_like(z)
    small = np.abs(z) < _SERIES_RADIUS
    out[small] = np.polynomial.polynomial.polyval(z[small], coefficients)
    out[~small] = closed_form(z[~small])
    return out


def hat_left(z: ArrayLike) -> ComplexArray:
    """Laplace transform of the left half of a hat, ``integral_0^1 (1 - v) e^{-z v} dv``.

    Equals ``(z - 1 + e^{-z}) / z^2``, evaluated by its Taylor series near ``z = 0``, where the
    closed form cancels. With ``z = lambda h`` it is the transform, per unit ``h``, of the
    piecewise-linear hat of the first grid point; :func:`hat_right` is that of the last.

    Parameters
    ----------
    z : array_like of complex
        Where to evaluate.

    Returns
    -------
    ndarray of complex, shape of ``z``
    """
    return _series_near_zero(
        z,
        (0.5, -1 / 6, 1 / 24, -1 / 120, 1 / 720),
        lambda zl: (zl + np.expm1(-zl)) / zl**2,
    )


def hat_right(z: ArrayLike) -> ComplexArray:
    """``integral_0^1 v e^{-z v} dv = (1 - e^{-z} (1 + z)) / z^2 = e^{-z} hat_left(-z)``.

    The rising half of a hat; bounded by ``1/2`` for ``Re z >= 0``, where
    ``e^{-z} hat_left(-z)`` would overflow in its second factor.

    Parameters
    ----------
    z : array_like of complex
        Where to evaluate.

    Returns
    -------
    ndarray of complex, shape of ``z``
    """
    return _series_near_zero(
        z,
        (0.5, -1 / 3, 1 / 8, -1 / 30, 1 / 144),
        lambda zl: (1.0 - np.exp(-zl) * (1.0 + zl)) / zl**2,
    )


def hat_center(z: ArrayLike) -> ComplexArray:
    """Laplace transform of a whole hat, ``integral_{-1}^1 (1 - |v|) e^{-z v} dv``.

    Equals ``(sinh(z/2) / (z/2))^2``: the transform, per unit ``h`` and relative to its center,
    of the piecewise-linear hat of an interior grid point (``z = lambda h``).

    Parameters
    ----------
    z : array_like of complex
        Where to evaluate.

    Returns
    -------
    ndarray of complex, shape of ``z``
    """
    z = np.asarray(z, dtype=np.complex128)
    half = z / 2
    out = np.ones_like(z)
    nonzero = np.abs(half) > 1e-300
    out[nonzero] = (np.sinh(half[nonzero]) / half[nonzero]) ** 2
    return out


def _log_hats(z: float) -> tuple[float, float]:
    """``log hat_left(z)`` and ``log hat_right(z)`` for real ``z``, finite for every finite ``z``.

    For ``z < 0`` both are ``-z`` plus the logarithm of a bounded factor
    (``hat_left(z) = e^{-z} hat_right(-z)``), so neither overflows.
    """
    if abs(z) < 1e-3:
        return math.log(0.5 - z / 6 + z * z / 24), math.log(0.5 - z / 3 + z * z / 8)
    v = abs(z)
    rising = math.log(-math.expm1(-v) - v * math.exp(-v)) - 2.0 * math.log(v)
    falling = math.log(v + math.expm1(-v)) - 2.0 * math.log(v)
    return (falling, rising) if z > 0 else (v + rising, v + falling)


# Beyond this Re(lambda h) the node-by-node transform overflows in its hat factors: the
# interval-by-interval form (weights hat_left and hat_right, each bounded by 1/2) is used.
_LARGE_SHIFT = 300.0


@dataclass(frozen=True)
class CharacteristicFunction:
    """``F(lambda) = 1 - integral_0^1 delta(s) e^{-lambda s} ds`` for piecewise-linear ``delta``.

    Parameters
    ----------
    delta : ndarray, shape (n,)
        Samples of ``delta`` on ``s = np.linspace(0, 1, n)``.
    """

    delta: FloatArray

    @property
    def s(self) -> FloatArray:
        """The grid ``s_j``."""
        return np.linspace(0.0, 1.0, self.delta.size)

    @property
    def h(self) -> float:
        """Grid spacing."""
        return 1.0 / (self.delta.size - 1)

    def _transform(self, values: FloatArray, lam: ArrayLike) -> ComplexArray:
        # Far left (Re lambda << 0) the transform exceeds float64: inf there, no warning.
        with np.errstate(over="ignore", invalid="ignore"):
            return self._transform_unchecked(values, lam)

    def _transform_unchecked(self, values: FloatArray, lam: ArrayLike) -> ComplexArray:
        lam = np.asarray(lam, dtype=np.complex128)
        flat = lam.reshape(-1)
        h, s = self.h, self.s
        z = flat * h
        out = np.empty(flat.shape, dtype=np.complex128)
        # Chunks keep the (chunk, n) matrix of exponentials small.
        chunk = max(1, 2_000_000 // values.size)
        for start in range(0, flat.size, chunk):
            part = flat[start : start + chunk]
            zp = z[start : start + chunk]
            far = zp.real > _LARGE_SHIFT
            result = np.empty(part.shape, dtype=np.complex128)
            if np.any(~far):
                near, zn = part[~far], zp[~far]
                inner = np.exp(-np.outer(near, s[1:-1])) @ values[1:-1]
                result[~far] = h * (
                    hat_left(zn) * values[0]
                    + hat_center(zn) * inner
                    + np.exp(-near) * hat_left(-zn) * values[-1]
                )
            if np.any(far):
                # [s_j, s_j+1]: h e^{-lambda s_j} (delta_j hat_left + delta_{j+1} hat_right)
                remote, zr = part[far], zp[far]
                starts = np.exp(-np.outer(remote, s[:-1]))
                result[far] = h * (
                    hat_left(zr) * (starts @ values[:-1]) + hat_right(zr) * (starts @ values[1:])
                )
            out[start : start + chunk] = result
        return out.reshape(lam.shape)

    def on_vertical_line(
        self, a: float, bottom: float, top: float, max_step: float
    ) -> tuple[FloatArray, ComplexArray]:
        """``F(a + i omega)`` on a uniform grid of ``omega`` from ``bottom`` to ``top``, by FFT.

        The interior sum ``sum_j delta_j e^{-a s_j} e^{-i omega s_j}`` is a discrete Fourier
        transform in ``omega`` with period ``2 pi / h``; one zero-padded FFT of length ``P``
        gives it at the spacing ``2 pi / (P h) <= max_step``, and the hat factors are applied
        pointwise.

        Returns
        -------
        omegas : ndarray
            The grid (its last point is ``top``).
        values : ndarray of complex
            ``F`` there.
        """
        h, s, values = self.h, self.s, self.delta
        size = 1 << max(int(np.ceil(np.log2(2 * np.pi / (max_step * h)))), 1)
        size = max(size, 1 << int(np.ceil(np.log2(values.size))))
        step = 2 * np.pi / (size * h)
        count = int(np.ceil((top - bottom) / step))
        check_allocation((max(size, count + 1),), "F on a vertical line", "sample less", 16)
        omegas = bottom + step * np.arange(count + 1)
        omegas[-1] = top
        lam = a + 1j * omegas
        z = lam * h

        def sampled(coefficients: FloatArray, first: int) -> ComplexArray:
            """``sum_j c_j e^{-lambda s_j}`` over the nodes ``s_first, s_first+1, ...``."""
            nodes = s[first : first + coefficients.size]
            padded = np.zeros(size, dtype=np.complex128)
            padded[first : first + coefficients.size] = coefficients * np.exp(
                -(a + 1j * bottom) * nodes
            )
            spectrum = np.fft.fft(padded)[np.arange(count + 1) % size]
            spectrum[-1] = np.exp(-lam[-1] * nodes) @ coefficients  # the last point is off-grid
            return spectrum

        if a * h > _LARGE_SHIFT:  # interval by interval: the node form's hat factors overflow
            laplace = h * (
                hat_left(z) * sampled(values[:-1], 0) + hat_right(z) * sampled(values[1:], 0)
            )
            return omegas, 1.0 - laplace
        inner = sampled(values[1:-1], 1)
        laplace = h * (
            hat_left(z) * values[0]
            + hat_center(z) * inner
            + np.exp(-lam) * hat_left(-z) * values[-1]
        )
        return omegas, 1.0 - laplace

    def laplace(self, lam: ArrayLike) -> ComplexArray:
        """``D(lambda) = integral_0^1 delta(s) e^{-lambda s} ds``, exact for the interpolant."""
        return self._transform(self.delta, lam)

    def __call__(self, lam: ArrayLike) -> ComplexArray:
        """``F(lambda) = 1 - D(lambda)``."""
        return 1.0 - self.laplace(lam)

    def derivative(self, lam: ArrayLike) -> ComplexArray:
        """``F'(lambda) = integral s delta(s) e^{-lambda s} ds`` (``s delta`` interpolated)."""
        return self._transform(self.s * self.delta, lam)

    def abs_moment_bound(self, a: float, power: int = 0) -> float:
        """Upper bound of ``integral_0^1 s^power |delta(s)| e^{-a s} ds`` (piecewise linear)."""
        s = self.s
        peak = np.maximum(np.abs(self.delta[:-1]), np.abs(self.delta[1:]))
        weight = np.maximum(np.exp(-a * s[:-1]), np.exp(-a * s[1:])) * s[1:] ** power
        return float(self.h * np.sum(peak * weight))


def weighted_abs_integral(delta: FloatArray, sigma: float) -> float:
    """``integral_0^1 |delta|(s) e^{-sigma s} ds`` with ``|delta|`` interpolated linearly.

    The piecewise-linear interpolant of the nodal values ``|delta_j|`` lies above ``|delta|``
    of the interpolant of ``delta`` (equal where ``delta`` keeps its sign), so this is an upper
    bound of ``integral |delta| e^{-sigma s} ds``, exact for one-signed ``delta``.
    """
    return float(np.real(CharacteristicFunction(np.abs(delta)).laplace(np.array([sigma]))[0]))


def log_weighted_abs_integral(delta: FloatArray, sigma: float) -> float:
    """``log`` of :func:`weighted_abs_integral`, finite for every finite ``sigma``.

    Interval by interval the integral is ``h e^{-sigma s_j} (|delta_j| hat_left(sigma h) +
    |delta_{j+1}| hat_right(sigma h))``; the logarithms of these positive terms are summed
    with ``logsumexp``, so neither a huge ``delta`` nor a huge ``|sigma|`` overflows.
    ``-inf`` for ``delta = 0``.
    """
    magnitude = np.abs(np.asarray(delta, dtype=np.float64))
    h = 1.0 / (magnitude.size - 1)
    z = sigma * h
    log_left, log_right = _log_hats(z)
    s = np.linspace(0.0, 1.0, magnitude.size)
    with np.errstate(divide="ignore"):
        logs = np.log(magnitude)
    per_interval = np.logaddexp(logs[:-1] + log_left, logs[1:] + log_right)
    return float(math.log(h) + logsumexp(per_interval - sigma * s[:-1]))
