"""Plants across the whole ball ``||beta||_inf <= B``: a training mixture, held-out families.

The paper's theorems speak of every ``beta`` with ``||beta||_inf <= B``, not of one family. A
learned operator that is to be used on the whole ball must be trained on plants that cover
it (:func:`ball_functions`) and tested on plants it never saw (:func:`held_out_functions`),
with labels far more accurate than the error it is said to reach
(:func:`label_refinement_error`).

The generators draw their random parameters from the seed alone, never from the grid, so the
same call on a finer grid returns the same functions there (which is what a label check by
grid refinement needs). Where a sup norm is not known in closed form, it is bounded from
above on a fixed reference grid plus the grid's worst case,
``max|f| <= max_grid |f| + h^2 / 8 max|f''|``, with ``max|f''|`` bounded analytically: the
functions are scaled by that bound, so their sup norm never exceeds the nominal one (and
falls short of it by less than 1e-3 relative).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..grids import FloatArray, check_grid
from .kernels import KernelMethod, solve_kernel

#: Sup-norm bound of the book's operators (the paper's ``B``).
BALL_BOUND = 6.0
#: Components of :func:`ball_functions` and their default weights.
BALL_COMPONENTS: dict[str, float] = {"paper": 0.3, "gp": 0.4, "polynomial": 0.3}
#: Held-out families of :func:`held_out_functions` and the sup-norm bound of each.
HELD_OUT_FAMILIES: dict[str, float] = {
    "published": 5.0,
    "chebyshev_signed": 6.0,
    "exponential": 6.0,
    "linear": 6.0,
    "bumps": 6.0,
    "steps": 6.0,
}
#: Frequency range of the paper's (and the published code's) Chebyshev family.
PAPER_GAMMA: tuple[float, float] = (2.0, 10.0)
#: Sup norms of the ``"gp"`` and ``"polynomial"`` components, as fractions of the bound: the
#: probabilities of exactly zero, of a tiny size (log-uniform in ``[1e-4, 1e-1]``) and of a
#: large one (uniform in ``[0.75, 1]``); the rest is uniform in ``[0, 1]``.
AMPLITUDE_MIX: dict[str, float] = {"zero": 0.02, "tiny": 0.08, "large": 0.4}
_REFERENCE = np.linspace(0.0, 1.0, 4097)
_GP_MODES = 40
_GP_LENGTH: tuple[float, float] = (0.04, 1.5)
_POLYNOMIAL_DEGREE = 12


@dataclass(frozen=True)
class PlantSample:
    """Recirculation coefficients drawn from a mixture or a family, with their origin.

    Attributes
    ----------
    beta : ndarray, shape (count, n)
        The functions on the grid.
    family : ndarray of str, shape (count,)
        The component or family each one comes from.
    sup_norm : ndarray, shape (count,)
        Its nominal sup norm over [0, 1] (never exceeded, reached to 1e-3 relative).
    """

    beta: FloatArray
    family: NDArray[np.str_]
    sup_norm: FloatArray

    def __len__(self) -> int:
        return int(self.sup_norm.size)


#: Largest number of float64 values a generator allocates (2 GiB).
MAX_VALUES = 2**28


def _check_count(count: int, points: int) -> int:
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
        raise ValueError(f"count must be a non-negative integer, got {count!r}")
    values = int(count) * (points + _REFERENCE.size)
    if values > MAX_VALUES:
        raise ValueError(
            f"{count:,} functions on {points:,} points need {8 * values / 2**30:.1f} GiB; "
            f"ask for at most {MAX_VALUES // (points + _REFERENCE.size):,} at a time"
        )
    return int(count)


def _check_seed(seed: int | np.random.Generator) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer or a Generator, got {seed!r}")
    return np.random.default_rng(int(seed))


def _scaled(
    values: FloatArray, reference: FloatArray, curvature: FloatArray, sup_norm: FloatArray
) -> FloatArray:
    """``values`` scaled so that the functions' sup norms are at most ``sup_norm``."""
    h = _REFERENCE[1] - _REFERENCE[0]
    upper = np.max(np.abs(reference), axis=-1) + h**2 / 8 * curvature
    scale = np.divide(sup_norm, upper, out=np.zeros_like(upper), where=upper > 0)
    return values * scale[:, None]


def _amplitudes(rng: np.random.Generator, count: int) -> FloatArray:
    """Sup norms as fractions of the bound, drawn from :data:`AMPLITUDE_MIX`."""
    kind = rng.uniform(size=count)
    uniform = rng.uniform(size=count)
    tiny = 10.0 ** rng.uniform(-4.0, -1.0, size=count)
    large = rng.uniform(0.75, 1.0, size=count)
    zero_end = AMPLITUDE_MIX["zero"]
    tiny_end = zero_end + AMPLITUDE_MIX["tiny"]
    large_end = tiny_end + AMPLITUDE_MIX["large"]
    fraction = np.where(kind < large_end, large, uniform)
    fraction = np.where(kind < tiny_end, tiny, fraction)
    return np.where(kind < zero_end, 0.0, fraction)


def _gp_series(
    grids: tuple[FloatArray, ...], rng: np.random.Generator, count: int
) -> tuple[list[FloatArray], FloatArray]:
    """Gaussian-process-like series ``sum_j s_j (a_j cos(j pi x) + b_j sin(j pi x))``.

    ``s_j = exp(-(j pi l)^2 / 4)`` is the square root of the squared-exponential spectrum of
    length scale ``l``, drawn log-uniformly per sample; ``a_j, b_j ~ N(0, 1)``.
    """
    low, high = np.log(_GP_LENGTH[0]), np.log(_GP_LENGTH[1])
    length = np.exp(rng.uniform(low, high, size=count))
    frequency = np.pi * np.arange(_GP_MODES)
    spectrum = np.exp(-((frequency[None, :] * length[:, None]) ** 2) / 4)
    cosine = rng.standard_normal((count, _GP_MODES)) * spectrum
    sine = rng.standard_normal((count, _GP_MODES)) * spectrum
    values = [
        cosine @ np.cos(frequency[:, None] * g[None, :])
        + sine @ np.sin(frequency[:, None] * g[None, :])
        for g in grids
    ]
    curvature = (np.abs(cosine) + np.abs(sine)) @ frequency**2
    return values, curvature


def _polynomial_series(
    grids: tuple[FloatArray, ...], rng: np.random.Generator, count: int
) -> tuple[list[FloatArray], FloatArray]:
    """Chebyshev series ``sum_{j <= d} c_j T_j(2x - 1)``, ``c_j ~ N(0, (1 + j)^-2r)``.

    The degree ``d`` is uniform in ``1..12`` and the decay ``r`` in ``[0.5, 2.5]``, per sample.
    """
    degree = rng.integers(1, _POLYNOMIAL_DEGREE + 1, size=count)
    decay = rng.uniform(0.5, 2.5, size=count)
    j = np.arange(_POLYNOMIAL_DEGREE + 1)
    coefficients = rng.standard_normal((count, j.size)) * (1.0 + j) ** -decay[:, None]
    coefficients[j[None, :] > degree[:, None]] = 0.0
    values = [
        coefficients @ np.polynomial.chebyshev.chebvander(2 * g - 1, _POLYNOMIAL_DEGREE).T
        for g in grids
    ]
    # |T_j''| <= j^2 (j^2 - 1) / 3 on [-1, 1]; the chain rule of 2x - 1 adds a factor 4
    curvature = np.abs(coefficients) @ (4 * j**2 * (j**2 - 1) / 3)
    return values, curvature


def _signs(rng: np.random.Generator, count: int) -> FloatArray:
    return np.where(rng.uniform(size=count) < 0.5, -1.0, 1.0)


def ball_functions(
    x: ArrayLike,
    count: int,
    *,
    bound: float = BALL_BOUND,
    seed: int | np.random.Generator = 0,
    components: dict[str, float] | None = None,
) -> PlantSample:
    """Random recirculation coefficients that cover the ball ``||beta||_inf <= bound``.

    A mixture of three components, in proportions ``components`` (default
    :data:`BALL_COMPONENTS`):

    ``"paper"``
        The paper's family ``+-bound cos(gamma arccos x)``, ``gamma ~ U(2, 10)``, both signs
        equally likely (for ``bound = 6`` exactly the paper's distribution, up to the sign).
    ``"gp"``
        Gaussian-process-like random series of squared-exponential spectrum, length scale
        log-uniform in ``[0.04, 1.5]`` (from nearly constant to several oscillations).
    ``"polynomial"``
        Random Chebyshev series in ``2x - 1`` of degree 1 to 12.

    The ``"gp"`` and ``"polynomial"`` samples are rescaled to a sup norm ``a * bound``, with
    ``a`` exactly 0 (2 %), log-uniform in ``[1e-4, 0.1]`` (8 %), uniform in ``[0.75, 1]``
    (40 %) or uniform in ``[0, 1]`` (50 %): every size from zero to the bound, with more
    weight on the large ones, whose kernels are hardest. The component of each sample is
    drawn independently. The Chebyshev shapes appear only at the full amplitude, so that
    Chebyshev plants of other amplitudes (the published code's ``5 cos(gamma arccos x)``)
    stay genuinely held out.

    Parameters
    ----------
    x : array_like, shape (n,)
        Uniform grid on [0, 1]. The random draws do not depend on it: the same ``count`` and
        ``seed`` give the same functions on any grid.
    count : int
        Number of functions (non-negative).
    bound : float
        The radius ``B`` of the ball (positive, finite).
    seed : int or numpy.random.Generator
        Seed of ``numpy.random.default_rng`` (non-negative), or a generator.
    components : dict, optional
        Weights of the components (non-negative, not all zero; normalized here).

    Returns
    -------
    PlantSample
        ``max |beta| <= sup_norm <= bound`` for every sample.

    Raises
    ------
    ValueError
        For a bad grid, count, bound or seed, an unknown component or bad weights, or a
        ``count`` that would need more than 2 GiB (checked before allocating).
    """
    grid, _ = check_grid(x)
    count = _check_count(count, grid.size)
    if not (np.isfinite(bound) and bound > 0):
        raise ValueError(f"bound must be positive and finite, got {bound!r}")
    weights = dict(BALL_COMPONENTS if components is None else components)
    unknown = sorted(set(weights) - set(BALL_COMPONENTS))
    if unknown:
        raise ValueError(
            f"unknown component(s) {', '.join(map(repr, unknown))}; choose from "
            f"{', '.join(BALL_COMPONENTS)}"
        )
    values = np.array([weights.get(name, 0.0) for name in BALL_COMPONENTS], dtype=np.float64)
    if not np.all(np.isfinite(values)) or np.any(values < 0) or values.sum() <= 0:
        raise ValueError(f"component weights must be non-negative and not all zero: {weights}")
    rng = _check_seed(seed)
    names = np.array(list(BALL_COMPONENTS))
    family = names[rng.choice(names.size, size=count, p=values / values.sum())]
    beta = np.zeros((count, grid.size))
    sup_norm = np.zeros(count)
    # Each component draws from its own stream, so the draws of one component do not depend
    # on how many samples the others got.
    streams = dict(zip(names, rng.spawn(names.size), strict=True))
    for name in names:
        rows = np.flatnonzero(family == name)
        stream = streams[name]
        if name == "paper":
            gamma = stream.uniform(*PAPER_GAMMA, size=rows.size)
            sign = _signs(stream, rows.size)
            beta[rows] = (sign * bound)[:, None] * np.cos(gamma[:, None] * np.arccos(grid))
            sup_norm[rows] = bound
            continue
        series = _gp_series if name == "gp" else _polynomial_series
        (on_grid, reference), curvature = series((grid, _REFERENCE), stream, rows.size)
        target = bound * _amplitudes(stream, rows.size)
        beta[rows] = _scaled(on_grid, reference, curvature, target)
        sup_norm[rows] = target
    return PlantSample(beta=beta, family=family, sup_norm=sup_norm)


def held_out_functions(
    x: ArrayLike, family: str, count: int, *, seed: int | np.random.Generator = 0
) -> PlantSample:
    """Test plants from families that :func:`ball_functions` never draws.

    Each family is inside the ball of radius 6; its sup bound is
    ``HELD_OUT_FAMILIES[family]``:

    ``"published"``
        The published code's default ``5 cos(gamma arccos x)``, ``gamma ~ U(2, 10)``.
    ``"chebyshev_signed"``
        ``A cos(gamma arccos x)`` with ``A ~ U(-6, 6)`` and ``gamma ~ U(2, 10)``
        (for example ``3 cos(5 arccos x)``).
    ``"exponential"``
        ``a e^{b x}``, ``b ~ U(-3, 3)``, sup norm ``|a| max(1, e^b) ~ U(0, 6)``, either sign:
        constants (``b = 0``) and growing and decaying exponentials. The kernel is
        ``-a e^{(a + b) x}``.
    ``"linear"``
        ``q x``, ``q ~ U(-6, 6)``; the kernel is ``-sqrt(q) sinh(sqrt(q) x)`` (a sine for
        ``q < 0``).
    ``"bumps"``
        Sums of one to three Gaussian bumps ``c exp(-(x - m)^2 / (2 w^2))``, ``m ~ U(0, 1)``,
        ``w`` log-uniform in ``[0.03, 0.3]``, ``c ~ N(0, 1)``, rescaled to a sup norm
        ``~ U(0, 6)``.
    ``"steps"``
        Smoothed steps ``tanh((x - m) / w) + r``, ``m ~ U(0.1, 0.9)``, ``w`` log-uniform in
        ``[0.02, 0.2]``, ``r ~ U(-1, 1)``, rescaled to a sup norm ``~ U(0, 6)``, either sign.

    Parameters
    ----------
    x : array_like, shape (n,)
        Uniform grid on [0, 1] (the draws do not depend on it).
    family : str
        A key of :data:`HELD_OUT_FAMILIES`.
    count : int
        Number of functions (non-negative).
    seed : int or numpy.random.Generator
        Seed (non-negative) or generator.

    Returns
    -------
    PlantSample

    Raises
    ------
    ValueError
        For a bad grid, count or seed, an unknown family, or a ``count`` that would need
        more than 2 GiB (checked before allocating).
    """
    grid, _ = check_grid(x)
    if family not in HELD_OUT_FAMILIES:
        raise ValueError(f"unknown family {family!r}; choose one of {', '.join(HELD_OUT_FAMILIES)}")
    count = _check_count(count, grid.size)
    rng = _check_seed(seed)
    bound = HELD_OUT_FAMILIES[family]
    if family in ("published", "chebyshev_signed"):
        gamma = rng.uniform(*PAPER_GAMMA, size=count)
        amplitude = (
            np.full(count, bound)
            if family == "published"
            else rng.uniform(-bound, bound, size=count)
        )
        beta = amplitude[:, None] * np.cos(gamma[:, None] * np.arccos(grid))
        sup_norm = np.abs(amplitude)
    elif family == "exponential":
        rate = rng.uniform(-3.0, 3.0, size=count)
        sup_norm = rng.uniform(0.0, bound, size=count)
        a = _signs(rng, count) * sup_norm / np.maximum(1.0, np.exp(rate))
        beta = a[:, None] * np.exp(rate[:, None] * grid)
    elif family == "linear":
        slope = rng.uniform(-bound, bound, size=count)
        beta = slope[:, None] * grid
        sup_norm = np.abs(slope)
    elif family == "bumps":
        bumps = rng.integers(1, 4, size=count)
        centre = rng.uniform(0.0, 1.0, size=(count, 3))
        width = np.exp(rng.uniform(np.log(0.03), np.log(0.3), size=(count, 3)))
        weight = rng.standard_normal((count, 3)) * (np.arange(3)[None, :] < bumps[:, None])
        sup_norm = rng.uniform(0.0, bound, size=count)

        def evaluate(g: FloatArray) -> FloatArray:
            shape = np.exp(
                -((g[None, None, :] - centre[..., None]) ** 2) / (2 * width[..., None] ** 2)
            )
            return np.einsum("bk,bkn->bn", weight, shape)

        # |d^2/dx^2 exp(-u^2 / 2)| = |u^2 - 1| e^{-u^2 / 2} / w^2 <= 1 / w^2
        curvature = np.sum(np.abs(weight) / width**2, axis=1)
        beta = _scaled(evaluate(grid), evaluate(_REFERENCE), curvature, sup_norm)
    else:  # steps: monotone, so the sup norm is attained at an end point
        centre = rng.uniform(0.1, 0.9, size=count)
        width = np.exp(rng.uniform(np.log(0.02), np.log(0.2), size=count))
        offset = rng.uniform(-1.0, 1.0, size=count)
        sup_norm = rng.uniform(0.0, bound, size=count)
        sign = _signs(rng, count)

        def step(g: FloatArray) -> FloatArray:
            return np.tanh((g[None, :] - centre[:, None]) / width[:, None]) + offset[:, None]

        ends = np.max(np.abs(step(np.array([0.0, 1.0]))), axis=1)
        beta = step(grid) * (sign * sup_norm / ends)[:, None]
    return PlantSample(
        beta=np.asarray(beta, dtype=np.float64),
        family=np.full(count, family),
        sup_norm=np.asarray(sup_norm, dtype=np.float64),
    )


def label_refinement_error(
    functions: Callable[[FloatArray], ArrayLike],
    x: ArrayLike,
    *,
    refine: int = 4,
    method: KernelMethod = "richardson",
) -> FloatArray:
    """Relative L2 error of kernel labels, measured against a ``refine`` times finer grid.

    ``functions(grid)`` must return the same plants on any grid (as the generators of this
    module do for a fixed seed). The labels ``solve_kernel(functions(x), x, method)`` are
    compared with the same solver on the grid refined ``refine`` times, restricted to ``x``:
    for a convergent method that difference is the labels' own error, up to the (smaller)
    error of the reference.

    Parameters
    ----------
    functions : callable
        ``grid -> beta``, shape ``(count, len(grid))``.
    x : array_like, shape (n,)
        The labels' grid.
    refine : int
        Refinement factor, at least 2.
    method : str
        Kernel solver (see :func:`~nobackstep_tutorial.transport.kernels.solve_kernel`).

    Returns
    -------
    ndarray, shape (count,)
        ``||k_x - k_fine|| / ||k_fine||`` per plant (zero for a zero kernel).

    Raises
    ------
    ValueError
        For a bad grid or ``refine``, or if ``functions`` returns arrays of the wrong shape
        or different plants on the two grids.
    """
    grid, _ = check_grid(x)
    if isinstance(refine, bool) or not isinstance(refine, int | np.integer) or refine < 2:
        raise ValueError(f"refine must be an integer of at least 2, got {refine!r}")
    fine = np.linspace(0.0, 1.0, int(refine) * (grid.size - 1) + 1)
    beta = np.atleast_2d(np.asarray(functions(grid), dtype=np.float64))
    beta_fine = np.atleast_2d(np.asarray(functions(fine), dtype=np.float64))
    if beta.shape[-1] != grid.size or beta_fine.shape != (beta.shape[0], fine.size):
        raise ValueError(
            f"functions must return shape (count, n) on each grid, got {beta.shape} and "
            f"{beta_fine.shape}"
        )
    if not np.allclose(beta_fine[:, :: int(refine)], beta, rtol=1e-12, atol=1e-12):
        raise ValueError("functions returned different plants on the finer grid")
    labels = solve_kernel(beta, grid, method)
    reference = solve_kernel(beta_fine, fine, method)[:, :: int(refine)]
    norm = np.linalg.norm(reference, axis=1)
    difference = np.linalg.norm(labels - reference, axis=1)
    return np.divide(difference, norm, out=np.zeros_like(norm), where=norm > 0)
