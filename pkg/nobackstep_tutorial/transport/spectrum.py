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

from ..grids import FloatArray, check_grid, check_values, convolve
from ..validation import as_real_array, real_number, whole_number
from .laplace import CharacteristicFunction, ComplexArray, log_weighted_abs_integral
from .loop_resolution import check_loop_resolution

# The most samples of F that the argument-principle check may take along one edge.
MAX_CONTOUR_SAMPLES = 5e7


def _check_delta(delta: ArrayLike) -> FloatArray:
    values = as_real_array(delta, "delta")
    if values.ndim != 1:
        raise ValueError(f"delta must be one-dimensional, got shape {values.shape}")
    grid, _ = check_grid(np.linspace(0.0, 1.0, values.size))
    return check_values(values, grid, "delta")


def small_gain_abscissa(delta: ArrayLike) -> float:
    """The root ``sigma_up`` of ``integral_0^1 |delta(s)| e^{-sigma s} ds = 1``.

    No root of the characteristic function lies right of it, and the outlet signal, hence the
    state, decays (or grows) no faster than ``e^{sigma t}`` for every ``sigma > sigma_up``
    (a small-gain argument on the renewal equation). For ``delta >= 0`` it *is* the growth
    rate (the rightmost root is then real). ``-inf`` for ``delta = 0``. The equation is solved
    for the logarithm of the integral, which stays finite for residuals of any size.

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
        return log_weighted_abs_integral(values, sigma)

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
    a = real_number(a, "a")
    s = np.linspace(0.0, 1.0, values.size)
    with np.errstate(over="ignore"):  # far left the bound is inf, which is still a bound
        weights = np.maximum(np.exp(-a * s[:-1]), np.exp(-a * s[1:]))
        jumps = np.abs(np.diff(values)) * weights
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
        For a ``delta`` that is not one-dimensional, too short or not finite, a
        ``companion_size`` below 2, a ``polished`` below 1 or a ``tolerance`` that is not
        positive.
    """
    values = _check_delta(delta)
    companion_size = whole_number(companion_size, "companion_size", minimum=2)
    polished = whole_number(polished, "polished")
    if tolerance is not None:
        tolerance = real_number(tolerance, "tolerance", positive=True)
    sigma_up = small_gain_abscissa(values)
    if not np.isfinite(sigma_up):
        empty = np.empty(0, dtype=np.complex128)
        return Spectrum(empty, -np.inf, -np.inf, -np.inf)
    char = CharacteristicFunction(values)
    candidates = companion_candidates(values, min(companion_size, values.size - 1))
    floor = sigma_up - 60.0
    for _ in range(3):
        try:
            found = _search(char, values, sigma_up, floor, candidates, polished, tolerance)
        except (ValueError, RuntimeError) as error:  # a contour beyond the memory limit
            raise ValueError(
                f"the closed-loop spectrum of this residual (max|delta| = "
                f"{float(np.max(np.abs(values))):.3g}) cannot be verified: {error}. No root lies "
                f"right of the small-gain bound sigma_up = {sigma_up:.6g}"
            ) from error
        if found is not None:
            return found
        # Nothing within 60 of the bound: start again below the rightmost candidate left of
        # the floor (a huge residual can put its roots far left of sigma_up), if there is one.
        lower = candidates.real[candidates.real <= floor]
        if not lower.size:
            break
        floor = float(np.max(lower)) - 60.0
    raise ValueError(
        f"no root of the characteristic function found right of Re = {floor:.6g} "
        f"({sigma_up - floor:.3g} left of the small-gain bound sigma_up = {sigma_up:.6g}); the "
        "growth rate lies below it"
    )


def _search(
    char: CharacteristicFunction,
    values: FloatArray,
    sigma_up: float,
    floor: float,
    candidates: ComplexArray,
    polished: int,
    tolerance: float | None,
) -> Spectrum | None:
    """The rightmost roots right of ``floor``, verified; ``None`` if there are none."""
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
            samples = char.abs_moment_bound(left, power=1) * 1.013 * top / 0.3
            if samples > MAX_CONTOUR_SAMPLES:  # the left edge alone: refuse before trying
                raise ValueError(
                    f"the argument-principle contour right of Re = {left:.4g} would need about "
                    f"{samples:.2g} samples of F, more than the {MAX_CONTOUR_SAMPLES:.0e} allowed"
                )
            try:
                missed = _roots_in_rectangle(char, (left, sigma_up + 1.0, -0.013 * top, top))
                break
            except RuntimeError:
                continue
        if missed is None:
            raise RuntimeError("the argument-principle check failed on every contour tried")
        if not missed:
            return Spectrum(current, sigma, sigma_up, left) if current.size else None
        roots += [complex(r.real, abs(r.imag)) for r in missed]


def growth_rate_of_residual(delta: ArrayLike, **options) -> float:
    """Largest real part of the closed-loop spectrum for the residual ``delta``.

    ``-inf`` when ``delta`` is identically zero (the loop then reaches zero in finite time).
    See :func:`closed_loop_spectrum` for the method and ``options``.
    """
    return closed_loop_spectrum(delta, **options).abscissa


def closed_loop_growth_rate(
    beta: ArrayLike,
    kernel_hat: ArrayLike,
    x: ArrayLike,
    *,
    zero_tolerance: float | None = None,
    **options,
) -> float:
    """Exact exponential growth rate of the plant under the feedback ``U = (k_hat * u)(1)``.

    The largest real part of a root of ``1 = integral_0^1 delta(s) e^{-lambda s} ds``, with
    ``delta`` the kernel-equation residual
    (:func:`~nobackstep_tutorial.transport.stability.kernel_residual`); negative means exponentially
    stable with that rate. The roots are found and certified as described in
    :mod:`nobackstep_tutorial.transport.spectrum`.

    Parameters
    ----------
    beta : array_like, shape (n,)
        Recirculation coefficient.
    kernel_hat : array_like, shape (n,)
        The feedback kernel.
    x : array_like, shape (n,)
        Uniform grid.
    zero_tolerance : float, optional
        A residual with ``max |delta|`` at or below it counts as zero; default
        ``1e-10 (1 + max |beta|) (1 + max |k_hat|)``, above the rounding error of the
        residual. Pass 0 to analyse even a rounding-level residual.
    **options
        Passed to :func:`~nobackstep_tutorial.transport.spectrum.closed_loop_spectrum`.

    Returns
    -------
    float
        The spectral abscissa; ``-inf`` when ``delta`` is zero (the exact kernel of the
        discrete equation: the loop then reaches zero in finite time, ``t = 1``). A kernel
        exact only to ``O(h^2)`` gives a large negative finite rate instead.

    Raises
    ------
    ValueError
        For a bad grid, mismatched, complex, non-finite or batched inputs, or a
        ``zero_tolerance`` that is not a non-negative number.

    Warns
    -----
    UnderResolvedWarning
        When the residual's discretization error
        (:func:`~nobackstep_tutorial.transport.loop_resolution.residual_discretization_error`) is
        comparable to the small-gain budget: the rate is then that of the grid's model, not
        of the PDE.
    """
    grid, h = check_grid(x)
    b = check_values(beta, grid, "beta")
    k_hat = check_values(kernel_hat, grid, "kernel_hat")
    if b.ndim != 1 or k_hat.ndim != 1:
        raise ValueError("closed_loop_growth_rate takes one beta and one kernel of shape (n,)")
    if zero_tolerance is not None:
        zero_tolerance = real_number(zero_tolerance, "zero_tolerance", nonnegative=True)
    delta = k_hat + b - convolve(b, k_hat, h)  # stability.kernel_residual
    if grid.size >= 4:
        check_loop_resolution(b, k_hat, grid, "this growth rate")
    if zero_tolerance is None:
        zero_tolerance = 1e-10 * (1 + np.max(np.abs(b))) * (1 + np.max(np.abs(k_hat)))
    if np.max(np.abs(delta)) <= zero_tolerance:
        return -np.inf
    return growth_rate_of_residual(delta, **options)
