"""A ball of 2x2 plants for the learned operators, held-out families, and checked labels.

The kernel equations (:mod:`~nobackstep_tutorial.hyperbolic2x2.kernels`) do not change when
``lam``, ``mu``, ``c1`` and ``c2`` are multiplied by one positive number ``s`` (a change of
the unit of time: every term of both transport equations scales by ``s``, and so does the
diagonal value ``-c2 / (lam + mu)``'s numerator and denominator). The kernels depend on the
coefficients only through the *normalized* ones, divided by the mean speed
``s = int_0^1 (lam + mu) / 2 dx`` (:func:`normalize_2x2`). The ball is a set of normalized
plants; a plant in seconds and metres (the ARZ traffic model) enters it after that division.

The ball (:data:`BALL_2X2`), in normalized units:

* speeds ``lam = sqrt(r) exp(a f_lam)``, ``mu = exp(a f_mu) / sqrt(r)`` before the
  normalization, with ``r`` log-uniform in ``[1/2.5, 2.5]``, ``a = 0.25`` and ``f`` random
  Chebyshev series of degree 5 with sup norm uniform in ``[0, 1]``
  (:func:`~nobackstep_tutorial.plants.random_smooth_functions`): after the normalization
  ``0.2 <= lam, mu <= 2.5``, and by Markov's inequality ``|(log lam)'| <= 2 * 5^2 * 0.25``;
* couplings ``c1``, ``c2``: random Chebyshev series of degree 7 with sup norms uniform in
  ``[0, 1.5]`` (``c2``: in ``[0.15, 1.5]``, :data:`MIN_C2_SHARE`; ``|c'| <= 2 * 7^2 * 1.5``
  by Markov's inequality, far smaller in practice);
* ``q`` uniform in ``[-2.5, 2.5]``.

Held-out families (:data:`HELD_OUT_2X2`), none of them drawn by the training sampler:
constant coefficients, single Chebyshev polynomials ``A T_k(2x - 1)`` (``k = 1..3``),
Gaussian bumps, and linearized Aw-Rascle-Zhang traffic plants with their physical
parameters drawn around those of :class:`~nobackstep_tutorial.hyperbolic2x2.examples`'s
congested freeway.

Labels (:func:`label_2x2`) are solved on ``LABEL_POINTS = 201`` points and on every second,
fourth and eighth, extrapolated, and restricted to the coarser grids the networks are
trained on; their error is estimated from the next extrapolations with the observed order.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..grids import FloatArray, check_grid, integrate
from ..plants import random_smooth_functions
from ..validation import whole_number
from .kernels import solve_2x2_kernels

#: Points of the grid the labels are solved on.
LABEL_POINTS = 201
#: The ball's bounds in normalized units (module notes); the operators warn outside them.
BALL_2X2: dict[str, float] = {
    "speed_min": 0.2,
    "speed_max": 2.5,
    "log_speed_slope": 2 * 5**2 * 0.25,
    "coupling": 1.5,
    "q": 2.5,
}
SPEED_RATIO = 2.5
SPEED_AMPLITUDE = 0.25
SPEED_DEGREE = 5
COUPLING_DEGREE = 7
#: The held-out families, in the order of :func:`held_out_2x2`.
HELD_OUT_2X2: tuple[str, ...] = ("constant", "chebyshev", "bumps", "arz")
#: ``sup |c2|`` is at least this share of the coupling bound: with ``c2 = 0`` the kernels
#: vanish, and a relative error of nearly vanishing kernels measures nothing.
MIN_C2_SHARE = 0.1
# The solve of the labels runs in parts of this many plants (4 (count, n, n) arrays).
_CHUNK = 200


@dataclass(frozen=True)
class Plants2x2:
    """A sample of normalized plants on a grid.

    Attributes
    ----------
    x : ndarray, shape (n,)
    lam, mu, c1, c2 : ndarray, shape (count, n)
    q : ndarray, shape (count,)
    family : ndarray of str, shape (count,)
    """

    x: FloatArray
    lam: FloatArray
    mu: FloatArray
    c1: FloatArray
    c2: FloatArray
    q: FloatArray
    family: NDArray[np.str_]

    def __len__(self) -> int:
        return int(self.q.size)

    def subset(self, rows: NDArray) -> Plants2x2:
        """The plants of ``rows``."""
        return Plants2x2(
            self.x, self.lam[rows], self.mu[rows], self.c1[rows], self.c2[rows],
            self.q[rows], self.family[rows],
        )


def time_scale(lam: FloatArray, mu: FloatArray, x: FloatArray) -> FloatArray:
    """The mean speed ``s = int_0^1 (lam + mu) / 2 dx`` (trapezoid rule), shape (batch,)."""
    _, h = check_grid(x)
    return np.asarray(integrate(0.5 * (lam + mu), h), dtype=float)


def normalize_2x2(
    lam: FloatArray, mu: FloatArray, c1: FloatArray, c2: FloatArray, x: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The coefficients divided by their mean speed (module notes): the kernels do not change."""
    s = time_scale(lam, mu, x)[..., None]
    return lam / s, mu / s, c1 / s, c2 / s


def _plants(x, lam, mu, c1, c2, q, family) -> Plants2x2:
    lam, mu, c1, c2 = normalize_2x2(lam, mu, c1, c2, x)
    return Plants2x2(x, lam, mu, c1, c2, np.asarray(q, float), np.asarray(family, dtype=str))


def ball_2x2(x: FloatArray, count: int, seed: int) -> Plants2x2:
    """``count`` plants drawn from the training ball (module notes), from a fixed seed.

    The same seed gives the same functions on any grid up to the sup-norm normalization of
    the random series, which is taken on the grid itself.
    """
    grid, _ = check_grid(x)
    count = whole_number(count, "count")
    rng = np.random.default_rng(seed)
    ratio = np.exp(rng.uniform(-np.log(SPEED_RATIO), np.log(SPEED_RATIO), count))
    f_lam, f_mu = (
        random_smooth_functions(grid, count, rng.uniform(0, 1, count), rng,
                                n_modes=SPEED_DEGREE + 1)
        for _ in range(2)
    )
    lam = np.sqrt(ratio)[:, None] * np.exp(SPEED_AMPLITUDE * f_lam)
    mu = np.exp(SPEED_AMPLITUDE * f_mu) / np.sqrt(ratio)[:, None]
    bound = BALL_2X2["coupling"]
    c1, c2 = (
        random_smooth_functions(grid, count, rng.uniform(low * bound, bound, count), rng,
                                n_modes=COUPLING_DEGREE + 1, smoothness=1.5)
        for low in (0.0, MIN_C2_SHARE)
    )
    q = rng.uniform(-BALL_2X2["q"], BALL_2X2["q"], count)
    # c1, c2 are drawn in normalized units: scale them back before the normalization
    s = time_scale(lam, mu, grid)[:, None]
    return _plants(grid, lam, mu, c1 * s, c2 * s, q, np.full(count, "ball"))


def _speeds(rng: np.random.Generator, count: int, grid: FloatArray, shape: str):
    ratio = np.exp(rng.uniform(-np.log(2.0), np.log(2.0), count))[:, None]
    if shape == "constant":
        return np.sqrt(ratio) * np.ones_like(grid), np.ones_like(grid) / np.sqrt(ratio)
    slope_l, slope_m = rng.uniform(-0.2, 0.2, (2, count, 1))
    return (np.sqrt(ratio) * (1 + slope_l * (2 * grid - 1)),
            (1 + slope_m * (2 * grid - 1)) / np.sqrt(ratio))


def held_out_2x2(x: FloatArray, family: str, count: int, seed: int) -> Plants2x2:
    """``count`` plants of a held-out family (module notes), normalized.

    Raises
    ------
    ValueError
        For an unknown family.
    """
    grid, _ = check_grid(x)
    count = whole_number(count, "count")
    if family not in HELD_OUT_2X2:
        raise ValueError(f"unknown family {family!r}; choose one of {', '.join(HELD_OUT_2X2)}")
    rng = np.random.default_rng(seed)
    c_max = 0.9 * BALL_2X2["coupling"]
    q = rng.uniform(-0.9 * BALL_2X2["q"], 0.9 * BALL_2X2["q"], count)
    if family == "arz":
        return _arz_family(grid, count, rng)
    lam, mu = _speeds(rng, count, grid, "constant" if family == "constant" else "linear")
    s = time_scale(lam, mu, grid)[:, None]
    amplitude = rng.uniform(-c_max, c_max, (2, count, 1))
    low = MIN_C2_SHARE * BALL_2X2["coupling"]
    amplitude[1] = np.sign(amplitude[1]) * np.maximum(np.abs(amplitude[1]), low)
    if family == "constant":
        c1, c2 = amplitude * np.ones_like(grid)
    elif family == "chebyshev":
        degree = rng.integers(1, 4, (2, count, 1))
        c1, c2 = amplitude * np.cos(degree * np.arccos(2 * grid - 1))
    else:  # bumps
        centre = rng.uniform(0.0, 1.0, (2, count, 1))
        width = rng.uniform(0.15, 0.3, (2, count, 1))
        c1, c2 = amplitude * np.exp(-0.5 * ((grid - centre) / width) ** 2)
    return _plants(grid, lam, mu, c1 * s, c2 * s, q, np.full(count, family))


def _arz_family(grid: FloatArray, count: int, rng: np.random.Generator) -> Plants2x2:
    """Linearized ARZ plants: density 100-120 veh/km, gamma 0.45-0.5, tau 55-90 s,
    a segment of 300-500 m, v_max 30-45 m/s (as in ``examples.arz_coefficients``)."""
    rho = rng.uniform(0.10, 0.12, count)
    gamma = rng.uniform(0.45, 0.5, count)
    tau = rng.uniform(55.0, 90.0, count)
    length = rng.uniform(300.0, 500.0, count)
    v_max = rng.uniform(30.0, 45.0, count)
    pressure = v_max * np.sqrt(rho / 0.16) ** (2 * gamma)
    speed = v_max - pressure
    upstream = gamma * pressure - speed
    ones = np.ones_like(grid)
    lam = (speed / length)[:, None] * ones
    mu = (upstream / length)[:, None] * ones
    c2 = -np.exp(-(length / (tau * speed))[:, None] * grid) / tau[:, None]
    return _plants(grid, lam, mu, 0 * lam, c2, -upstream / speed, np.full(count, "arz"))


@dataclass(frozen=True)
class Labels2x2:
    """Gains and kernels of a sample of plants, extrapolated, with their estimated error.

    Attributes
    ----------
    plants : Plants2x2
        On ``LABEL_POINTS`` points.
    gains : ndarray
        ``K_vu(1, .)`` and ``K_vv(1, .)`` on every second label point, shape
        ``(count, 2, g)`` with ``g = (LABEL_POINTS + 1) // 2``.
    kernels : ndarray of float32
        ``K_vu`` and ``K_vv`` on every fourth label point, shape ``(count, 2, m, m)`` with
        ``m = (LABEL_POINTS + 3) // 4``.
    error : ndarray, shape (count,)
        Estimated relative L2 error of each plant's kernels (module notes of
        :func:`label_2x2`).
    """

    plants: Plants2x2
    gains: FloatArray
    kernels: NDArray[np.float32]
    error: FloatArray


def _relative(a: FloatArray, b: FloatArray) -> FloatArray:
    axes = tuple(range(1, a.ndim))
    return np.sqrt(np.sum((a - b) ** 2, axis=axes) / np.maximum(np.sum(b**2, axis=axes), 1e-300))


def label_2x2(plants: Plants2x2) -> Labels2x2:
    """Solve the kernels of ``plants`` on their grid and on every second, fourth and eighth
    point.

    The labels are the Richardson extrapolation ``E_h = (4 K_h - K_2h) / 3`` of the two
    finer solves, on every second point. Their error is estimated from the next two
    extrapolations, ``E_2h`` and ``E_4h``, compared on every eighth point: with
    ``d_1 = |E_2h - E_h|`` and ``d_2 = |E_4h - E_2h|`` the observed order is
    ``p = log2(d_2 / d_1)``, clipped to ``[1, 4]`` (the extrapolation is fourth order
    where the kernels are smooth and the grids resolve them), and the error of ``E_h`` is
    ``d_1 / (2^p - 1)``: the standard Richardson estimate, and ``d_1`` itself where no
    order is observed.
    """
    n = plants.x.size
    if n % 8 != 1:
        raise ValueError(f"the plants' grid must have 8 k + 1 points, got {n}")
    m2, m4 = (n + 1) // 2, (n + 3) // 4
    gains = np.empty((len(plants), 2, m2))
    kernels = np.empty((len(plants), 2, m4, m4), np.float32)
    error = np.empty(len(plants))
    for start in range(0, len(plants), _CHUNK):
        rows = np.arange(start, min(start + _CHUNK, len(plants)))
        p = plants.subset(rows)
        levels = [
            np.stack(solve_2x2_kernels(p.lam[:, ::s], p.mu[:, ::s], p.c1[:, ::s], p.c2[:, ::s],
                                       p.q, plants.x[::s], estimate=False), axis=1)
            for s in (1, 2, 4, 8)
        ]
        extrapolated = [(4 * fine[..., ::2, ::2] - coarse) / 3
                        for fine, coarse in itertools.pairwise(levels)]
        fine = extrapolated[0]
        gains[rows] = fine[..., -1, :]
        kernels[rows] = fine[..., ::2, ::2]
        on_eighth = [e[..., :: 4 // 2**k, :: 4 // 2**k] for k, e in enumerate(extrapolated)]
        first = _relative(np.tril(on_eighth[1]), np.tril(on_eighth[0]))
        second = _relative(np.tril(on_eighth[2]), np.tril(on_eighth[1]))
        with np.errstate(divide="ignore", invalid="ignore"):
            order = np.clip(np.nan_to_num(np.log2(second / first), nan=1.0), 1.0, 4.0)
        error[rows] = first / (2.0**order - 1)
    return Labels2x2(plants, gains, kernels, error)
