"""The exact spectrum of the closed loop under an approximate kernel.

With the feedback ``U = (k_hat * u)(1)`` the outlet value ``y(t) = u(0, t) = w_hat(0, t)``
obeys, for ``t >= 1``, the renewal equation

    y(t) = integral_0^1 delta(s) y(t - s) ds,

where ``delta = k_hat + beta - beta * k_hat`` is the residual of the kernel equation. Its
solutions are sums of exponentials ``e^{lambda t}`` over the roots of the characteristic
function

    F(lambda) = 1 - D(lambda),    D(lambda) = integral_0^1 delta(s) e^{-lambda s} ds,

so the exponential growth rate of the closed loop is the largest real part of a root of ``F``
(the spectral abscissa). ``F`` is entire, real on the real axis (roots come in conjugate
pairs) and tends to 1 as ``Re lambda -> +inf``; for ``delta != 0`` it has infinitely many
roots, which drift to ``Re lambda -> -inf`` as ``|Im lambda|`` grows.

Method
------
``delta`` is known on the grid; ``D`` is evaluated *exactly* for its piecewise-linear
interpolant (a Filon-type rule: each hat function has a closed-form Laplace transform), so
``D`` is accurate for any ``|lambda|``, not only for ``|lambda| h << 1``. Then:

1. **A right bound.** ``|D(lambda)| <= integral |delta| e^{-Re(lambda) s} ds``, a decreasing
   function of ``Re lambda`` that equals 1 at ``sigma_up`` (:func:`small_gain_abscissa`).
   No root lies to the right of ``sigma_up``.
2. **A height bound.** Integrating by parts, ``|D(lambda)| <= Omega(a) / |lambda|`` for
   ``Re lambda >= a``, with ``Omega(a) = |delta(0)| + |delta(1)| e^{-a}
   + integral |delta'| e^{-a s} ds`` (:func:`height_bound`); every root with
   ``Re lambda >= a`` has ``|lambda| <= Omega(a)``.
3. **Candidates.** The renewal equation discretized by the trapezoid rule on ``m`` steps is
   a linear recurrence; the roots of its characteristic polynomial (companion-matrix
   eigenvalues, ``lambda = m log z``) approximate every root with ``|lambda| << m``. Each is
   polished by Newton's method on the exact ``F``.
4. **A certificate that none was missed.** The argument principle counts the roots of ``F``
   in the rectangle ``[sigma + tau, sigma_up + 1] x [-Y, Y]`` right of the rightmost root
   found, ``Y > Omega``. The contour is sampled adaptively with a rule that is rigorous for
   the piecewise-linear ``delta``: ``|F'| <= L`` on an edge, so a sampling interval with
   ``L * length < max(|F|)`` at its ends contains no zero and turns the phase by less than
   ``pi / 2``. If the count is not zero, the rectangle is bisected until every root in it is
   isolated and found by Newton's method, and the check is repeated.

The result is the spectral abscissa of the piecewise-linear ``delta`` to a tolerance
``tau`` (``1e-4 (1 + |sigma|)`` by default), up to rounding in ``F``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq

from .grids import FloatArray, check_grid, check_values

ComplexArray = np.ndarray


def _hat_left(z: ComplexArray) -> ComplexArray:
    """``integral_0^1 (1 - v) e^{-z v} dv = (z - 1 + e^{-z}) / z^2`` (series near 0)."""
    z = np.asarray(z, dtype=np.complex128)
    out = np.empty_like(z)
    small = np.abs(z) < 1e-2
    zs = z[small]
    out[small] = 0.5 - zs / 6 + zs**2 / 24 - zs**3 / 120 + zs**4 / 720
    zl = z[~small]
    out[~small] = (zl + np.expm1(-zl)) / zl**2
    return out


def _hat_center(z: ComplexArray) -> ComplexArray:
    """``integral_{-1}^1 (1 - |v|) e^{-z v} dv = (sinh(z/2) / (z/2))^2``."""
    z = np.asarray(z, dtype=np.complex128)
    half = z / 2
    out = np.ones_like(z)
    nonzero = np.abs(half) > 1e-300
    out[nonzero] = (np.sinh(half[nonzero]) / half[nonzero]) ** 2
    return out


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
            inner = np.exp(-np.outer(part, s[1:-1])) @ values[1:-1]
            out[start : start + chunk] = h * (
                _hat_left(zp) * values[0]
                + _hat_center(zp) * inner
                + np.exp(-part) * _hat_left(-zp) * values[-1]
            )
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
        omegas = bottom + step * np.arange(count + 1)
        omegas[-1] = top
        coefficients = np.zeros(size, dtype=np.complex128)
        coefficients[1 : values.size - 1] = values[1:-1] * np.exp(-(a + 1j * bottom) * s[1:-1])
        spectrum = np.fft.fft(coefficients)
        inner = spectrum[np.arange(count + 1) % size]
        lam = a + 1j * omegas
        z = lam * h
        inner[-1] = np.exp(-lam[-1] * s[1:-1]) @ values[1:-1]  # the last point is off-grid
        laplace = h * (
            _hat_left(z) * values[0]
            + _hat_center(z) * inner
            + np.exp(-lam) * _hat_left(-z) * values[-1]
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


def _check_delta(delta: ArrayLike) -> FloatArray:
    values = np.asarray(delta, dtype=np.float64)
    if values.ndim != 1:
        raise ValueError(f"delta must be one-dimensional, got shape {values.shape}")
    grid, _ = check_grid(np.linspace(0.0, 1.0, values.size))
    return check_values(values, grid, "delta")


def weighted_abs_integral(delta: FloatArray, sigma: float) -> float:
    """``integral_0^1 |delta|(s) e^{-sigma s} ds`` with ``|delta|`` interpolated linearly.

    The piecewise-linear interpolant of the nodal values ``|delta_j|`` lies above ``|delta|``
    of the interpolant of ``delta`` (equal where ``delta`` keeps its sign), so this is an upper
    bound of ``integral |delta| e^{-sigma s} ds``, exact for one-signed ``delta``.
    """
    return float(np.real(CharacteristicFunction(np.abs(delta)).laplace(np.array([sigma]))[0]))


def small_gain_abscissa(delta: ArrayLike) -> float:
    """The root ``sigma_up`` of ``integral_0^1 |delta(s)| e^{-sigma s} ds = 1``.

    No root of the characteristic function lies right of it, and the outlet signal, hence the
    state, decays (or grows) no faster than ``e^{sigma t}`` for every ``sigma > sigma_up``
    (a small-gain argument on the renewal equation). For ``delta >= 0`` it *is* the growth
    rate (the rightmost root is then real). ``-inf`` for ``delta = 0``.

    Parameters
    ----------
    delta : array_like, shape (n,)
        ``delta`` on ``np.linspace(0, 1, n)``.

    Returns
    -------
    float
    """
    values = _check_delta(delta)
    if not np.any(values):
        return -np.inf

    def excess(sigma: float) -> float:
        return np.log(weighted_abs_integral(values, sigma))

    low, high = -1.0, 1.0
    while excess(low) < 0:
        low *= 2
    while excess(high) > 0:
        high *= 2
    return float(brentq(excess, low, high, xtol=1e-13, rtol=1e-13))


def height_bound(delta: ArrayLike, a: float) -> float:
    """``Omega(a)``: every root with ``Re lambda >= a`` has ``|lambda| <= Omega(a)``.

    ``Omega(a) = |delta(0)| + |delta(1)| e^{-a} + integral_0^1 |delta'(s)| e^{-a s} ds`` for the
    piecewise-linear ``delta`` (integration by parts of ``D``).
    """
    values = _check_delta(delta)
    s = np.linspace(0.0, 1.0, values.size)
    jumps = np.abs(np.diff(values)) * np.maximum(np.exp(-a * s[:-1]), np.exp(-a * s[1:]))
    return float(abs(values[0]) + abs(values[-1]) * np.exp(-a) + jumps.sum())


def _newton(
    char: CharacteristicFunction, start: ComplexArray, iterations: int = 60
) -> tuple[ComplexArray, np.ndarray]:
    """Vectorized Newton's method; returns the iterates and a mask of converged ones."""
    lam = np.asarray(start, dtype=np.complex128).copy()
    done = np.zeros(lam.shape, dtype=bool)
    with np.errstate(all="ignore"):
        return _newton_loop(char, lam, done, iterations)


def _newton_loop(
    char: CharacteristicFunction, lam: ComplexArray, done: np.ndarray, iterations: int
) -> tuple[ComplexArray, np.ndarray]:
    for _ in range(iterations):
        active = ~done
        if not np.any(active):
            break
        current = lam[active]
        step = char(current) / char.derivative(current)
        step[~np.isfinite(step)] = np.nan
        current = current - step
        lam[active] = current
        finished = np.abs(step) <= 1e-13 * (1.0 + np.abs(current))
        bad = ~np.isfinite(current)
        index = np.flatnonzero(active)
        done[index[finished | bad]] = True
    good = np.isfinite(lam)
    if np.any(good):
        good[good] = np.abs(char(lam[good])) < 1e-9
    return lam, good & done


def companion_candidates(delta: FloatArray, size: int) -> ComplexArray:
    """Approximate roots from the trapezoid discretization of the renewal equation.

    With ``m = size`` steps of ``eta = 1 / m``, ``y_k = eta sum'' delta_j y_{k-j}`` has the
    characteristic polynomial ``(1 - eta delta_0 / 2) z^m - eta sum_{j=1}^{m-1} delta_j
    z^{m-j} - eta delta_m / 2``; ``lambda = m log z`` for each of its roots ``z``.
    """
    m = int(size)
    grid = np.linspace(0.0, 1.0, m + 1)
    coarse = np.interp(grid, np.linspace(0.0, 1.0, delta.size), delta)
    eta = 1.0 / m
    coefficients = -eta * coarse
    coefficients[0] = 1.0 - eta * coarse[0] / 2
    coefficients[-1] = -eta * coarse[-1] / 2
    if coefficients[-1] == 0.0:
        coefficients = np.trim_zeros(coefficients, "b")
    if coefficients.size < 2:
        return np.empty(0, dtype=np.complex128)
    z = np.roots(coefficients)
    z = z[np.abs(z) > 1e-300]
    return m * np.log(z.astype(np.complex128))


def _edge_winding(
    char: CharacteristicFunction, start: complex, end: complex, slope: float, max_points: int
) -> float:
    """Phase change of ``F`` along the segment ``start -> end`` (radians), rigorously sampled.

    ``slope`` bounds ``|F'|`` on the segment. An interval whose length times ``slope *
    |end - start|`` is below the larger ``|F|`` at its ends holds no zero and turns the
    phase by less than ``pi / 2``; intervals that fail the test are halved.
    """
    length = abs(end - start)
    lipschitz = slope * length
    if start.real == end.real and slope * length > 10.0:
        # A long vertical edge: sample it by FFT at a spacing that is safe wherever |F| > 0.3.
        low, high = sorted((start.imag, end.imag))
        omegas, values = char.on_vertical_line(start.real, low, high, 0.3 / slope)
        tau = (omegas - low) / (high - low)
        if end.imag < start.imag:
            tau, values = 1.0 - tau[::-1], values[::-1]
    else:
        tau = np.linspace(0.0, 1.0, 33)
        values = char(start + tau * (end - start))
    initial = tau.size
    while True:
        widths = np.diff(tau)
        safe = lipschitz * widths < np.maximum(np.abs(values[:-1]), np.abs(values[1:]))
        if np.all(safe):
            break
        if tau.size > initial + max_points:
            raise RuntimeError(
                "argument-principle contour passes too close to a root "
                f"(|F| down to {np.min(np.abs(values)):.2e}); shift the contour"
            )
        midpoints = 0.5 * (tau[:-1] + tau[1:])[~safe]
        new_values = char(start + midpoints * (end - start))
        tau = np.concatenate([tau, midpoints])
        values = np.concatenate([values, new_values])
        order = np.argsort(tau)
        tau, values = tau[order], values[order]
    return float(np.sum(np.angle(values[1:] / values[:-1])))


def count_roots(
    char: CharacteristicFunction,
    left: float,
    right: float,
    bottom: float,
    top: float,
    max_points: int = 200_000,
) -> int:
    """Number of roots of ``F`` inside the rectangle, by the argument principle.

    Raises
    ------
    RuntimeError
        If the contour passes (numerically) through a root.
    """
    slope = char.abs_moment_bound(left, power=1)
    corners = [complex(left, bottom), complex(right, bottom), complex(right, top)]
    corners += [complex(left, top), complex(left, bottom)]
    total = sum(
        _edge_winding(char, corners[i], corners[i + 1], slope, max_points) for i in range(4)
    )
    return round(total / (2 * np.pi))


def _roots_in_rectangle(
    char: CharacteristicFunction,
    box: tuple[float, float, float, float],
    count: int | None = None,
    depth: int = 0,
) -> list[complex]:
    """All roots in ``box = (left, right, bottom, top)``, by bisection and Newton.

    ``count`` is the number of roots inside, if already known. A cut that passes too close
    to a root is moved.
    """
    left, right, bottom, top = box
    if count is None:
        count = count_roots(char, left, right, bottom, top)
    if count == 0:
        return []
    if count == 1 or depth > 40:
        center = complex(0.5 * (left + right), 0.5 * (bottom + top))
        lam, ok = _newton(char, np.array([center]))
        root = lam[0]
        if ok[0] and left <= root.real <= right and bottom <= root.imag <= top:
            return [complex(root)]
        if depth > 40:
            raise RuntimeError(f"could not isolate the roots in the rectangle {box}")
    for fraction in (0.4993, 0.4717, 0.5281, 0.4409, 0.5617):
        if right - left >= top - bottom:
            cut = left + fraction * (right - left)
            halves = [(left, cut, bottom, top), (cut, right, bottom, top)]
        else:
            cut = bottom + fraction * (top - bottom)
            halves = [(left, right, bottom, cut), (left, right, cut, top)]
        try:
            first = count_roots(char, *halves[0])
        except RuntimeError:
            continue
        roots = _roots_in_rectangle(char, halves[0], first, depth + 1)
        return roots + _roots_in_rectangle(char, halves[1], count - first, depth + 1)
    raise RuntimeError(f"every cut of the rectangle {box} passes too close to a root")


def _deduplicate(roots: ComplexArray) -> ComplexArray:
    kept: list[complex] = []
    for root in sorted(roots, key=lambda r: (-r.real, abs(r.imag))):
        if all(abs(root - other) > 1e-7 * (1 + abs(root)) for other in kept):
            kept.append(complex(root))
    return np.array(kept, dtype=np.complex128)


@dataclass(frozen=True)
class Spectrum:
    """Roots of the closed-loop characteristic function found right of ``floor``.

    Attributes
    ----------
    roots : ndarray of complex
        Roots with ``Im >= 0`` (their conjugates are roots too), rightmost first.
    abscissa : float
        The largest real part (``-inf`` for ``delta = 0``).
    upper_bound : float
        The small-gain bound ``sigma_up`` (no root to its right).
    verified_right_of : float
        The argument principle showed that no root lies right of this abscissa other than
        those listed.
    """

    roots: ComplexArray
    abscissa: float
    upper_bound: float
    verified_right_of: float


def closed_loop_spectrum(
    delta: ArrayLike,
    *,
    companion_size: int = 128,
    polished: int = 12,
    tolerance: float | None = None,
) -> Spectrum:
    """The rightmost roots of ``1 = integral_0^1 delta(s) e^{-lambda s} ds``.

    Parameters
    ----------
    delta : array_like, shape (n,)
        The kernel-equation residual on ``np.linspace(0, 1, n)``.
    companion_size : int
        Steps of the discretization that supplies Newton's starting points (the result does
        not depend on it: a missed root is caught by the argument principle).
    polished : int
        How many of the rightmost candidates are refined by Newton's method (and listed in
        :attr:`Spectrum.roots`); again the abscissa does not depend on it.
    tolerance : float, optional
        Width ``tau`` of the strip right of the rightmost root that is not searched;
        default ``1e-4 (1 + |sigma|)``.

    Returns
    -------
    Spectrum

    Raises
    ------
    ValueError
        For a ``delta`` that is not one-dimensional, too short or not finite.
    """
    values = _check_delta(delta)
    sigma_up = small_gain_abscissa(values)
    if not np.isfinite(sigma_up):
        empty = np.empty(0, dtype=np.complex128)
        return Spectrum(empty, -np.inf, -np.inf, -np.inf)
    char = CharacteristicFunction(values)
    candidates = companion_candidates(values, min(companion_size, values.size - 1))
    floor = sigma_up - 60.0
    keep = (candidates.real > floor) & (candidates.imag >= -1e-9)
    keep &= np.abs(candidates) <= 2 * height_bound(values, floor) + 10
    candidates = candidates[keep]
    candidates = candidates[np.argsort(-candidates.real)[:polished]]
    lam, ok = _newton(char, candidates)
    found = lam[ok]
    found = found[found.real <= sigma_up + 1e-6]
    roots = list(found.real + 1j * np.abs(found.imag))
    # Real roots: bracket the sign changes of F on the real axis (cheap, and it spares the
    # argument principle a contour through a real root).
    sigmas = np.linspace(max(floor, sigma_up - 30.0), sigma_up, 301)
    on_axis = np.real(char(sigmas + 0j))
    on_axis[np.abs(on_axis) < 1e-13] = 0.0
    zeros = np.flatnonzero(on_axis == 0.0)
    changes = np.flatnonzero(np.sign(on_axis[:-1]) * np.sign(on_axis[1:]) < 0)
    if zeros.size and (not changes.size or zeros[-1] > changes[-1]):
        roots.append(complex(sigmas[zeros[-1]]))
    elif changes.size:
        i = changes[-1]
        real_part = lambda sigma: float(np.real(char(np.array([sigma + 0j]))[0]))  # noqa: E731
        roots.append(complex(brentq(real_part, sigmas[i], sigmas[i + 1], xtol=1e-14)))
    while True:
        current = _deduplicate(np.array(roots, dtype=np.complex128))
        sigma = float(current[0].real) if current.size else floor
        tau = tolerance if tolerance is not None else 1e-4 * (1.0 + abs(sigma))
        left = sigma + tau
        if left >= sigma_up + 1e-12:
            return Spectrum(current, sigma, sigma_up, left)
        missed = None
        for widen in (1.0, 3.0, 10.0):
            left = sigma + widen * tau
            if left >= sigma_up + 1e-12:
                return Spectrum(current, sigma, sigma_up, left)
            top = 1.05 * height_bound(values, left) + 1.0
            try:
                missed = _roots_in_rectangle(char, (left, sigma_up + 1.0, -0.013 * top, top))
                break
            except RuntimeError:
                continue
        if missed is None:
            raise RuntimeError("the argument-principle check failed on every contour tried")
        if not missed:
            if not current.size:
                raise RuntimeError(
                    f"no root found right of Re = {floor:.3g}; the growth rate is below it"
                )
            return Spectrum(current, sigma, sigma_up, left)
        roots += [complex(r.real, abs(r.imag)) for r in missed]


def growth_rate_of_residual(delta: ArrayLike, **options) -> float:
    """Largest real part of the closed-loop spectrum for the residual ``delta``.

    ``-inf`` when ``delta`` is identically zero (the loop then reaches zero in finite time).
    See :func:`closed_loop_spectrum` for the method and ``options``.
    """
    return closed_loop_spectrum(delta, **options).abscissa
