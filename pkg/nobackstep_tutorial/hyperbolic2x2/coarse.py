"""A cheap first answer for the learned 2x2 operators: the solver on two coarse grids.

The learned operators of Chapter 9 do not learn the kernels from nothing; they correct the
answer of the second-order march
(:func:`~nobackstep_tutorial.hyperbolic2x2.march.solve_goursat`, the solver of
:func:`~nobackstep_tutorial.hyperbolic2x2.kernels.solve_2x2_kernels`) on
:data:`GUESS_POINTS` points, and they learn the correction in the unit of that solve's
estimated error: the difference from the same solve on every second point is three times
the error where the solver is in its second-order regime (Richardson). :func:`coarse_guess`
makes both solves; :class:`CoarseGuess` carries the finer one to the caller's grid:

* the gains, the kernels' last rows, by a cubic spline;
* the kernels on the triangle by the least-squares fit of a polynomial of total degree
  :data:`KERNEL_DEGREE` in ``(x, xi)`` (Legendre products), evaluated on the fine triangle
  (:func:`prolong_kernels`): the kernels are smooth on the closed triangle, and a square
  spline would need values above the diagonal that the kernels do not have.

The same two solves, extrapolated, are the gains' run-time check
(:meth:`CoarseGuess.extrapolated_gains`): the check costs no solve of its own. Where the
solver's step bound refuses the coarser grid for a plant, that plant is solved on finer
pairs (``41`` and ``21`` points, ...), so that every plant has a guess.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre

from ..grids import FloatArray, spline_values
from .kernels import (
    MAX_STEP_WEIGHT,
    check_coefficients,
    check_step,
    controller_system,
    step_weights,
)
from .march import GoursatSystem, solve_goursat

#: Points of the finer coarse solve (at least; more where the step bound asks), and of the
#: coarse gains a correction network reads.
GUESS_POINTS = 21
#: Total degree of the polynomial that carries the coarse kernels to a finer triangle.
KERNEL_DEGREE = 12


@dataclass(frozen=True)
class GuessGroup:
    """The plants ``rows`` of a batch solved on one pair of grids.

    ``kernels``: ``(K_vu, K_vv)`` on the finer grid, ``(count, 2, m, m)``; ``coarse_gains``:
    the gains on the coarser grid of ``(m + 1) / 2`` points, ``(count, 2, (m + 1) / 2)``.
    """

    rows: np.ndarray
    kernels: FloatArray
    coarse_gains: FloatArray


@dataclass(frozen=True)
class CoarseGuess:
    """The two coarse solves of a batch of plants (module notes), and what they give.

    Attributes
    ----------
    groups : tuple of GuessGroup
        The plants, by the pair of grids they were solved on.
    gains : ndarray
        The finer solve's gains on :data:`GUESS_POINTS` points, ``(batch, 2, g)``.
    difference : ndarray
        The finer minus the coarser solve's gains there, ``(batch, 2, g)``: three times the
        finer solve's error where the solver is in its second-order regime (Richardson).
    scale : ndarray
        The root mean square of ``gains`` per plant, ``(batch,)``.
    error_scale : ndarray
        A third of the root mean square of ``difference`` per plant, ``(batch,)``: the
        estimated size of the finer solve's error, the unit of a correction network.
    """

    groups: tuple[GuessGroup, ...]
    gains: FloatArray
    difference: FloatArray
    scale: FloatArray
    error_scale: FloatArray

    @property
    def points(self) -> int:
        """Points of the finest grid solved on, over the batch."""
        return max(int(g.kernels.shape[-1]) for g in self.groups)

    def _assemble(self, parts: list[FloatArray], shape: tuple[int, ...]) -> FloatArray:
        out = np.empty((len(self.scale), 2, *shape))
        for group, part in zip(self.groups, parts, strict=True):
            out[group.rows] = part
        return out

    def prolonged_gains(self, n: int) -> FloatArray:
        """The finer solve's gains on ``linspace(0, 1, n)`` by a cubic spline,
        ``(batch, 2, n)``."""
        return self._assemble([spline_values(g.kernels[..., -1, :], n) for g in self.groups],
                              (n,))

    def prolonged_kernels(self, n: int) -> FloatArray:
        """The finer solve's kernels on the triangle of ``linspace(0, 1, n)``,
        ``(batch, 2, n, n)`` (:func:`prolong_kernels`)."""
        return self._assemble([prolong_kernels(g.kernels, n) for g in self.groups], (n, n))

    def extrapolated_gains(self, n: int) -> tuple[FloatArray, FloatArray]:
        """The Richardson extrapolation ``G_h + (G_h - G_2h) / 3`` of the two solves' gains
        on the finer grid (the coarser solve's by a cubic spline there), then by a cubic
        spline on ``linspace(0, 1, n)``, ``(batch, 2, n)``; and its estimated relative
        error, that of the finer solve alone (an overestimate where the solver is in its
        second-order regime; it leaves out the last spline's, of order ``h^4``),
        ``(batch,)``."""
        parts, errors = [], np.empty(len(self.scale))
        for group in self.groups:
            fine = group.kernels[..., -1, :]
            correction = (fine - spline_values(group.coarse_gains, fine.shape[-1])) / 3
            extrapolated = fine + correction
            size = np.sqrt(np.sum(extrapolated**2, axis=(1, 2)))
            distance = np.sqrt(np.sum(correction**2, axis=(1, 2)))
            errors[group.rows] = distance / np.maximum(size, 1e-300)
            parts.append(spline_values(extrapolated, n))
        return self._assemble(parts, (n,)), errors


def _resample(values: FloatArray, points: int) -> FloatArray:
    """``values (..., n)`` on ``linspace(0, 1, points)``: the grid's own points where they
    are among them, else the cubic spline."""
    n = values.shape[-1]
    if n == points:
        return values
    if (n - 1) % (points - 1) == 0:
        return values[..., :: (n - 1) // (points - 1)]
    return spline_values(values, points)


def _coarse_system(
    coefficients: tuple[FloatArray, ...], points: int
) -> tuple[GoursatSystem, FloatArray]:
    grid = np.linspace(0.0, 1.0, points)
    *functions, q = coefficients
    parts = [_resample(a, points) for a in functions]
    return controller_system(check_coefficients(*parts, q, grid), grid), grid


def _pair(
    coefficients: tuple[FloatArray, ...],
    rows: np.ndarray,
    coarse_points: int,
    coarse: tuple[GoursatSystem, FloatArray] | None = None,
) -> GuessGroup:
    """The solves of the plants ``rows`` on ``coarse_points`` and ``2 coarse_points - 1``
    points (the step bound checked on the coarser, the solver's ``ValueError`` where it
    fails); ``coarse``: the coarser system of these plants, when the caller has it."""
    part = tuple(a[rows] for a in coefficients)
    coarse_system, coarse_grid = coarse or _coarse_system(part, coarse_points)
    check_step(coarse_system, coarse_grid[1], coarse_grid)
    fine_system, fine_grid = _coarse_system(part, 2 * coarse_points - 1)
    K, L = solve_goursat(fine_system, fine_grid, fine_grid[1], "characteristics")
    Kc, Lc = solve_goursat(coarse_system, coarse_grid, coarse_grid[1], "characteristics")
    return GuessGroup(rows, np.stack([K, L], axis=1), np.stack([Kc[:, -1], Lc[:, -1]], axis=1))


def coarse_guess(
    lam: FloatArray, mu: FloatArray, c1: FloatArray, c2: FloatArray, q: FloatArray
) -> CoarseGuess:
    """The two coarse solves of a batch ``(batch, n)`` of checked coefficients on
    ``linspace(0, 1, n)`` (``q``: ``(batch,)``); module notes.

    Each plant is solved on ``m`` and ``(m + 1) / 2`` points, ``m = 21`` (the coarser grid:
    11 points) or, where the solver's step bound refuses the coarser grid, the smallest
    ``m = 20 k + 1`` it accepts; plants that need the same ``m`` are solved together. A
    plant that ``n`` points would not resolve gets the solver's ``ValueError``.
    """
    n = lam.shape[-1]
    coefficients = (lam, mu, c1, c2, q)
    half = (GUESS_POINTS + 1) // 2
    system, grid = _coarse_system(coefficients, half)
    weights = step_weights(system, grid[1])
    # the weight is h times a number that hardly moves with the grid: the steps it needs
    needed = np.ceil(np.maximum(weights / MAX_STEP_WEIGHT, 1.0))
    levels = np.minimum(needed, max(1.0, (n - 1) / (GUESS_POINTS - 1))).astype(int)
    groups = []
    for level in np.unique(levels):
        rows = np.flatnonzero(levels == level)
        coarse_points = level * (half - 1) + 1
        # the plants that need no finer grid reuse the system their weights came from
        known = None
        if level == 1:
            known = (system.plants(rows), grid)
        while True:
            try:
                groups.append(_pair(coefficients, rows, coarse_points, known))
                break
            except ValueError:  # the estimate was short by a little: one level more
                if 2 * coarse_points - 1 > max(n, GUESS_POINTS):
                    raise
                coarse_points, known = coarse_points + half - 1, None
    gains = np.empty((len(q), 2, GUESS_POINTS))
    difference = np.empty_like(gains)
    for group in groups:
        fine = _resample(group.kernels[..., -1, :], GUESS_POINTS)
        gains[group.rows] = fine
        difference[group.rows] = fine - spline_values(group.coarse_gains, GUESS_POINTS)
    scale = np.sqrt(np.mean(gains**2, axis=(1, 2)))
    error_scale = np.sqrt(np.mean(difference**2, axis=(1, 2))) / 3
    return CoarseGuess(tuple(groups), gains, difference, scale, error_scale)


@functools.lru_cache(maxsize=8)
def _legendre_values(points: int) -> FloatArray:
    """The Legendre polynomials up to :data:`KERNEL_DEGREE` on ``points`` points (read
    only), ``(points, d + 1)``."""
    values = legendre.legvander(2 * np.linspace(0.0, 1.0, points) - 1, KERNEL_DEGREE)
    values.flags.writeable = False
    return values


@functools.lru_cache(maxsize=1)
def _terms() -> tuple[np.ndarray, np.ndarray]:
    """The degrees ``(a, b)`` of the products ``P_a(x) P_b(xi)``, ``a + b <= d``."""
    pairs = [(a, b) for a in range(KERNEL_DEGREE + 1) for b in range(KERNEL_DEGREE + 1 - a)]
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])


@functools.lru_cache(maxsize=4)
def _fit(points: int) -> FloatArray:
    """The least-squares map from the triangle's values on ``points`` points to the
    products' coefficients, ``(terms, cells)`` (read only)."""
    values = _legendre_values(points)
    rows, cols = np.tril_indices(points)
    a, b = _terms()
    fit = np.linalg.pinv(values[rows][:, a] * values[cols][:, b])
    fit.flags.writeable = False
    return fit


def prolong_kernels(kernels: FloatArray, n: int) -> FloatArray:
    """The coarse kernels ``(batch, 2, m, m)`` on the triangle of ``linspace(0, 1, n)``,
    shape ``(batch, 2, n, n)``, zero above the diagonal (module notes).

    The fit's coefficients ``C[a, b]`` give ``P_a(x_i) C P_b(xi_j)``: two products with
    ``(n, d + 1)`` matrices, never a matrix of the fine triangle's size.
    """
    m = kernels.shape[-1]
    rows, cols = np.tril_indices(m)
    coefficients = kernels[..., rows, cols] @ _fit(m).T  # (batch, 2, terms)
    a, b = _terms()
    square = np.zeros((*kernels.shape[:-2], KERNEL_DEGREE + 1, KERNEL_DEGREE + 1))
    square[..., a, b] = coefficients
    fine = _legendre_values(n)
    return np.tril(fine @ square @ fine.T)
