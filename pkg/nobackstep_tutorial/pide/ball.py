"""Plants of the PIDE across a whole ball of coefficients ``(g, f)``: training and test sets.

The paper's Theorem 4 holds for every ``g`` and ``f`` inside bounds on ``|g|, |g'|, |f|,
|f_x|``, not for one family. A learned operator ``(g, f) -> k`` meant for that whole set
must be trained on coefficients that cover it (:func:`pide_ball_functions`), tested on
families it never saw (:func:`pide_held_out_functions`), with labels far more accurate than
the error it is said to reach (:func:`pide_kernel_labels`, :func:`pide_label_refinement_error`).

Every ``f`` here is a finite sum of products ``sum_r a_r(x) b_r(y)`` (one term for the
paper's family, two for a sum of products, up to 47 for a random cosine series), drawn from
the seed alone: the same call on a finer grid returns the same functions there, which is what
a label check by grid refinement needs. Where the sup norm over the triangle
``T = {0 <= y <= x <= 1}`` is not known in closed form it is bounded from above on a
reference grid of 513 points per axis (spacing ``H``) plus the worst case between its
points: linear interpolation on the grid's right triangles is off by at most
``H^2 / 4 (|f_xx| + |f_xy| + |f_yy|)`` (the radius of their circumcircle is ``H / sqrt(2)``),
with the second derivatives bounded analytically. The functions are scaled by that bound, so
their sup norm over ``T`` never exceeds the nominal one, on any grid. The one-dimensional
``g`` is bounded the same way (``h^2 / 8 |g''|`` on 4097 points).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..grids import FloatArray, check_grid
from ..plants import PIDE_AMPLITUDE
from .kernels import MIN_POINTS, richardson_pide_kernel, solve_pide_kernel
from .triangle_functions import (
    DEGREES,
    TRIG,
    chebyshev_shape,
    gaussian_bumps,
    legendre_product,
    normalized,
    random_series,
    random_signs,
    scaled_on_triangle,
    scaled_series,
    se_spectrum,
    series_product,
    size_fractions,
    smoothed_steps,
)

#: Sup-norm bound of ``f`` on the triangle in the training ball: the paper's family
#: ``beta1(x) beta2(y)`` with factors of amplitude 4 reaches it at ``x = y = 1``.
PIDE_BALL_BOUND = PIDE_AMPLITUDE**2
#: Sup-norm bound of ``g`` in the training ball.
PIDE_G_BOUND = 4.0
#: Components of :func:`pide_ball_functions` and their default weights.
PIDE_BALL_COMPONENTS: dict[str, float] = {"paper": 0.2, "product": 0.25, "sum": 0.2, "smooth": 0.35}
#: Held-out families of :func:`pide_held_out_functions`: bounds on ``sup |f|`` and ``sup |g|``.
PIDE_HELD_OUT_FAMILIES: dict[str, tuple[float, float]] = {
    "signed_products": (16.0, 0.0),
    "sums_of_products": (16.0, 0.0),
    "polynomial": (8.0, 0.0),
    "bumps": (8.0, 0.0),
    "exponential": (8.0, 0.0),
    "bumps_with_g": (8.0, 4.0),
    "g_only": (0.0, 4.0),
}
#: Frequency range of the Chebyshev factors of the paper's published data.
PIDE_PAPER_GAMMA: tuple[float, float] = (3.0, 6.0)
#: Fraction of the non-paper training samples with ``g = 0`` exactly (the paper's setting).
G_ZERO_FRACTION = 0.5
#: Largest number of float64 values a generator returns at once (2 GiB).
MAX_VALUES = 2**28
#: Largest data set of :func:`pide_ball_functions`: it draws the parameters of every sample
#: (up to about 60 kB each), whatever the subset.
MAX_BALL_COUNT = 50_000


@dataclass(frozen=True)
class PidePlantSample:
    """Coefficients ``(g, f)`` of the PIDE drawn from a mixture or a family.

    Attributes
    ----------
    f : ndarray, shape (count, n, n)
        ``F[s, i, j] = f(x_i, x_j)`` for ``j <= i``, zero above the diagonal.
    g : ndarray, shape (count, n)
        The coefficient of ``u(0, t)``.
    family : ndarray of str, shape (count,)
        The component or family of each sample.
    f_sup, g_sup : ndarray, shape (count,)
        Upper bounds on ``sup_T |f|`` and ``sup |g|`` over the continuous domains (never
        exceeded on any grid; see each family for how closely they are reached).
    """

    f: FloatArray
    g: FloatArray
    family: NDArray[np.str_]
    f_sup: FloatArray
    g_sup: FloatArray

    def __len__(self) -> int:
        return int(self.f_sup.size)


# ------------------------------------------------------------------------ validation


def _check_count(count: int) -> int:
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
        raise ValueError(f"count must be a non-negative integer, got {count!r}")
    return int(count)


def _check_subset(subset: slice | ArrayLike | None, count: int, points: int) -> NDArray:
    if subset is None:
        rows = np.arange(count)
    elif isinstance(subset, slice):
        rows = np.arange(count)[subset]
    else:
        rows = np.asarray(subset)
        if rows.ndim != 1 or rows.dtype.kind not in "iu" or np.any((rows < 0) | (rows >= count)):
            raise ValueError(f"subset must be a slice or integer indices below count {count}")
    values = rows.size * points * (points + 1)
    if values > MAX_VALUES:
        raise ValueError(
            f"{rows.size:,} samples on {points:,} points need {8 * values / 2**30:.1f} GiB; "
            f"ask for at most {MAX_VALUES // (points * (points + 1)):,} at a time (subset=...)"
        )
    return rows


def _check_seed(seed: int | np.random.Generator) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer or a Generator, got {seed!r}")
    return np.random.default_rng(int(seed))


def _check_bound(value: float, name: str, allow_zero: bool = False) -> float:
    if not (np.isfinite(value) and (value >= 0 if allow_zero else value > 0)):
        kind = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{name} must be {kind} and finite, got {value!r}")
    return float(value)


# ------------------------------------------------------------------ the training ball


def pide_ball_functions(
    x: ArrayLike,
    count: int,
    *,
    bound: float = PIDE_BALL_BOUND,
    g_bound: float = PIDE_G_BOUND,
    amplitude: float = PIDE_AMPLITUDE,
    seed: int | np.random.Generator = 0,
    components: dict[str, float] | None = None,
    g_zero: float = G_ZERO_FRACTION,
    subset: slice | ArrayLike | None = None,
) -> PidePlantSample:
    """Random PIDE coefficients ``(g, f)`` that cover the ball ``|f| <= bound, |g| <= g_bound``.

    A mixture of four components, in proportions ``components`` (default
    :data:`PIDE_BALL_COMPONENTS`):

    ``"paper"``
        The paper's family ``+-amplitude^2 cos(gamma1 arccos x) cos(gamma2 arccos y)``,
        ``gamma_i ~ U(3, 6)``, both signs equally likely, ``g = 0`` (for the default
        amplitude 4 the published data set, up to the sign); sup norm ``amplitude^2``,
        reached at ``x = y = 1``.
    ``"product"``
        ``a(x) b(y)`` with random smooth factors: half Gaussian-process-like cosine and sine
        series (squared-exponential spectrum, length scale log-uniform in ``[0.05, 1.5]``),
        half Chebyshev series in ``2x - 1`` of degree 1 to 12.
    ``"sum"``
        ``a1(x) b1(y) + w a2(x) b2(y)`` with such factors and ``w ~ U(-1, 1)``.
    ``"smooth"``
        A random cosine and sine series in both variables with a separable
        squared-exponential spectrum (length scales log-uniform in ``[0.05, 1.5]``, drawn
        independently for ``x`` and ``y``): a Gaussian-process-like function on ``T``.

    The last three are scaled to a sup norm ``a * bound`` on ``T``, with ``a`` exactly 0
    (2 %), log-uniform in ``[1e-4, 0.1]`` (8 %), uniform in ``[0.75, 1]`` (40 %) or uniform in
    ``[0, 1]`` (50 %), and come with ``g = 0`` with probability ``g_zero``, otherwise a random
    series of the ``"product"`` factors' kind scaled to a sup norm ``a' * g_bound`` (``a'``
    drawn the same way). Chebyshev factors appear only in ``"paper"``, at the full amplitude,
    so that the Chebyshev products of other amplitudes in :func:`pide_held_out_functions`
    stay genuinely held out.

    Parameters
    ----------
    x : array_like, shape (n,)
        Uniform grid on [0, 1], at least 5 points. The draws do not depend on it: the same
        ``count`` and ``seed`` give the same functions on any grid.
    count : int
        Number of samples in the data set (non-negative).
    bound : float
        Sup-norm bound of ``f`` on the triangle (positive).
    g_bound : float
        Sup-norm bound of ``g`` (non-negative).
    amplitude : float
        Amplitude of each Chebyshev factor of ``"paper"``; ``amplitude^2 <= bound``.
    seed : int or numpy.random.Generator
        Seed of ``numpy.random.default_rng`` (non-negative), or a generator.
    components : dict, optional
        Weights of the components (non-negative, not all zero; normalized here).
    g_zero : float
        Probability of ``g = 0`` outside ``"paper"``, in ``[0, 1]``.
    subset : slice or array of int, optional
        Evaluate only these samples of the data set (all parameters are drawn for ``count``
        samples, so a subset equals the same rows of the whole set).

    Returns
    -------
    PidePlantSample
        ``sup_T |f| <= f_sup <= bound`` and ``sup |g| <= g_sup <= g_bound`` for every sample.

    Raises
    ------
    ValueError
        For a bad grid, count (more than :data:`MAX_BALL_COUNT` too), subset, bound,
        amplitude, seed or ``g_zero``, an unknown component or bad weights, or a request for
        more than 2 GiB (checked before allocating).
    """
    grid, _ = check_grid(x, min_points=MIN_POINTS)
    count = _check_count(count)
    if count > MAX_BALL_COUNT:
        raise ValueError(
            f"count {count:,} exceeds {MAX_BALL_COUNT:,}: the parameters of every sample are "
            "drawn (up to 60 kB each); build a larger set from several seeds"
        )
    bound = _check_bound(bound, "bound")
    g_bound = _check_bound(g_bound, "g_bound", allow_zero=True)
    amplitude = _check_bound(amplitude, "amplitude")
    if amplitude**2 > bound * (1 + 1e-12):
        raise ValueError(f"amplitude^2 = {amplitude**2:g} exceeds the bound {bound:g}")
    if not (np.isfinite(g_zero) and 0 <= g_zero <= 1):
        raise ValueError(f"g_zero must be a probability in [0, 1], got {g_zero!r}")
    weights = dict(PIDE_BALL_COMPONENTS if components is None else components)
    unknown = sorted(set(weights) - set(PIDE_BALL_COMPONENTS))
    if unknown:
        raise ValueError(
            f"unknown component(s) {', '.join(map(repr, unknown))}; choose from "
            f"{', '.join(PIDE_BALL_COMPONENTS)}"
        )
    values = np.array([weights.get(k, 0.0) for k in PIDE_BALL_COMPONENTS], dtype=np.float64)
    if not np.all(np.isfinite(values)) or np.any(values < 0) or values.sum() <= 0:
        raise ValueError(f"component weights must be non-negative and not all zero: {weights}")
    rows = _check_subset(subset, count, grid.size)
    rng = _check_seed(seed)
    names = np.array(list(PIDE_BALL_COMPONENTS))
    family = names[rng.choice(names.size, size=count, p=values / values.sum())]
    f_sup, g_sup = np.zeros(count), np.zeros(count)
    f = np.zeros((rows.size, grid.size, grid.size))
    g = np.zeros((rows.size, grid.size))
    # Every component draws from its own stream, and draws its parameters for all of its
    # samples, so that neither the other components nor the subset change them.
    streams = dict(zip(names, rng.spawn(names.size), strict=True))
    for name in names:
        members = np.flatnonzero(family == name)
        stream = streams[name]
        wanted = np.flatnonzero(np.isin(rows, members))  # positions in the output
        local = np.searchsorted(members, rows[wanted])  # positions among the members
        if name == "paper":
            gamma = stream.uniform(*PIDE_PAPER_GAMMA, size=(2, members.size))
            sign = random_signs(stream, members.size)
            f_sup[members] = amplitude**2
            factor = (sign * amplitude**2)[local, None, None]
            outer = (
                chebyshev_shape(grid, gamma[0, local])[:, :, None]
                * chebyshev_shape(grid, gamma[1, local])[:, None, :]
            )
            f[wanted] = np.tril(factor * outer)
            continue
        if name == "smooth":
            basis = np.zeros((members.size, TRIG, TRIG + DEGREES.size))
            basis[:, np.arange(TRIG), np.arange(TRIG)] = se_spectrum(stream, members.size)
            weights_y = stream.standard_normal((members.size, TRIG, TRIG))
            right = np.zeros_like(basis)
            right[:, :, :TRIG] = weights_y * se_spectrum(stream, members.size)[:, None, :]
            separable = series_product(basis, right)
        else:
            terms = 1 if name == "product" else 2
            left = normalized(random_series(stream, members.size * terms))
            right = normalized(random_series(stream, members.size * terms))
            left = left.reshape(members.size, terms, TRIG + DEGREES.size)
            right = right.reshape(members.size, terms, TRIG + DEGREES.size)
            if terms == 2:
                right[:, 1] *= stream.uniform(-1.0, 1.0, size=(members.size, 1))
            separable = series_product(left, right)
        f_sup[members] = bound * size_fractions(stream, members.size)
        g_coefficients = random_series(stream, members.size)
        g_sup[members] = np.where(
            stream.uniform(size=members.size) < g_zero,
            0.0,
            g_bound * size_fractions(stream, members.size),
        )
        f[wanted] = scaled_on_triangle(separable, grid, local, f_sup[members])
        g[wanted] = scaled_series(g_coefficients, grid, local, g_sup[members])
    return PidePlantSample(f=f, g=g, family=family[rows], f_sup=f_sup[rows], g_sup=g_sup[rows])


# --------------------------------------------------------------- held-out families


def pide_held_out_functions(
    x: ArrayLike,
    family: str,
    count: int,
    *,
    seed: int | np.random.Generator = 0,
    subset: slice | ArrayLike | None = None,
) -> PidePlantSample:
    """Test coefficients ``(g, f)`` from families that :func:`pide_ball_functions` never draws.

    Bounds on ``sup_T |f|`` and ``sup |g|`` are ``PIDE_HELD_OUT_FAMILIES[family]``;
    ``g = 0`` unless stated, and ``C_gamma(x) = cos(gamma arccos x)``:

    ``"signed_products"``
        ``A1 A2 C_gamma1(x) C_gamma2(y)``, ``A_i ~ U(-4, 4)``, ``gamma_i ~ U(3, 6)``: the
        paper's shapes at every amplitude and sign. ``f_sup = |A1 A2|``, reached at (1, 1).
    ``"sums_of_products"``
        ``A1 C_gamma1(x) C_gamma2(y) + A2 C_gamma3(x) C_gamma4(y)``, ``gamma_i ~ U(3, 6)``,
        ``|A1| = w s``, ``|A2| = (1 - w) s``, ``s ~ U(0, 16)``, ``w ~ U(0, 1)``, independent
        signs. ``f_sup = s``, reached at (1, 1) when the signs agree.
    ``"polynomial"``
        A bivariate Legendre series ``sum_{p+q <= d} c_pq P_p(2x-1) P_q(2y-1)``, ``d`` uniform
        in 2..8, ``c_pq ~ N(0, (1 + p + q)^-2r)``, ``r ~ U(0.5, 2)``, scaled to
        ``f_sup ~ U(0, 8)`` (reached to about 1 %).
    ``"bumps"``
        One to three Gaussian bumps ``c e^{-(x-m_x)^2 / 2 w_x^2 - (y-m_y)^2 / 2 w_y^2}`` with
        centres in the triangle, ``w`` log-uniform in ``[0.05, 0.3]``, ``c ~ N(0, 1)``,
        scaled to ``f_sup ~ U(0, 8)`` (reached to about 1 %).
    ``"exponential"``
        ``a e^{b x + c y}``, ``b, c ~ U(-2, 2)``, ``f_sup = |a| max(1, e^b, e^{b+c}) ~ U(0, 8)``
        (reached at a corner), either sign.
    ``"bumps_with_g"``
        ``f`` as in ``"bumps"``, and ``g = s (tanh((x - m) / w) + r) / max_end``, ``m ~ U(0.1,
        0.9)``, ``w`` log-uniform in ``[0.02, 0.2]``, ``r ~ U(-1, 1)``, ``g_sup = |s| ~ U(0, 4)``.
    ``"g_only"``
        ``f = 0`` and ``g = A C_gamma(x)``, ``A ~ U(-4, 4)``, ``gamma ~ U(2, 6)``; the kernel
        is the one-dimensional kernel of ``g`` along ``x - y``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Uniform grid on [0, 1], at least 5 points (the draws do not depend on it).
    family : str
        A key of :data:`PIDE_HELD_OUT_FAMILIES`.
    count : int
        Number of samples in the set (non-negative).
    seed : int or numpy.random.Generator
        Seed (non-negative) or generator.
    subset : slice or array of int, optional
        Evaluate only these samples of the set.

    Returns
    -------
    PidePlantSample

    Raises
    ------
    ValueError
        For a bad grid, count, subset or seed, an unknown family, or a request for more than
        2 GiB (checked before allocating).
    """
    grid, _ = check_grid(x, min_points=MIN_POINTS)
    if family not in PIDE_HELD_OUT_FAMILIES:
        raise ValueError(
            f"unknown family {family!r}; choose one of {', '.join(PIDE_HELD_OUT_FAMILIES)}"
        )
    count = _check_count(count)
    rows = _check_subset(subset, count, grid.size)
    rng = _check_seed(seed)
    f_bound, g_bound = PIDE_HELD_OUT_FAMILIES[family]
    f = np.zeros((rows.size, grid.size, grid.size))
    g = np.zeros((rows.size, grid.size))
    f_sup, g_sup = np.zeros(count), np.zeros(count)
    if family == "signed_products":
        amplitude = rng.uniform(-4.0, 4.0, size=(2, count))
        gamma = rng.uniform(*PIDE_PAPER_GAMMA, size=(2, count))
        f_sup = np.abs(amplitude[0] * amplitude[1])
        left = (amplitude[0] * amplitude[1])[rows, None] * chebyshev_shape(grid, gamma[0, rows])
        f = np.tril(left[:, :, None] * chebyshev_shape(grid, gamma[1, rows])[:, None, :])
    elif family == "sums_of_products":
        f_sup = rng.uniform(0.0, f_bound, size=count)
        share = rng.uniform(size=count)
        signs = random_signs(rng, 2 * count).reshape(2, -1)
        amplitude = np.stack([share, 1.0 - share]) * f_sup * signs
        gamma = rng.uniform(*PIDE_PAPER_GAMMA, size=(2, 2, count))
        for term in range(2):
            left = amplitude[term, rows, None] * chebyshev_shape(grid, gamma[term, 0, rows])
            f += left[:, :, None] * chebyshev_shape(grid, gamma[term, 1, rows])[:, None, :]
        f = np.tril(f)
    elif family in ("polynomial", "bumps", "bumps_with_g"):
        separable = (legendre_product if family == "polynomial" else gaussian_bumps)(rng, count)
        f_sup = rng.uniform(0.0, f_bound, size=count)
        f = scaled_on_triangle(separable, grid, rows, f_sup)
        if family == "bumps_with_g":
            values, g_sup = smoothed_steps(rng, count, grid, g_bound)
            g = values[rows]
    elif family == "exponential":
        rate = rng.uniform(-2.0, 2.0, size=(2, count))
        f_sup = rng.uniform(0.0, f_bound, size=count)
        corner = np.max(np.exp([np.zeros(count), rate[0], rate[0] + rate[1]]), axis=0)
        a = (random_signs(rng, count) * f_sup / corner)[rows]
        f = np.tril(
            a[:, None, None]
            * np.exp(rate[0, rows, None, None] * grid[:, None] + rate[1, rows, None, None] * grid)
        )
    else:  # g_only
        amplitude = rng.uniform(-g_bound, g_bound, size=count)
        gamma = rng.uniform(2.0, 6.0, size=count)
        g_sup = np.abs(amplitude)
        g = amplitude[rows, None] * chebyshev_shape(grid, gamma[rows])
    return PidePlantSample(
        f=np.asarray(f, dtype=np.float64),
        g=np.asarray(g, dtype=np.float64),
        family=np.full(rows.size, family),
        f_sup=np.asarray(f_sup, dtype=np.float64)[rows],
        g_sup=np.asarray(g_sup, dtype=np.float64)[rows],
    )


# ------------------------------------------------------------------------- labels

#: ``plants(grid, rows)``: the same samples (rows of one data set) on any grid.
Plants = Callable[[FloatArray, NDArray], PidePlantSample]


def pide_kernel_labels(
    plants: Plants, x: ArrayLike, count: int, *, levels: int = 3, chunk: int = 25
) -> FloatArray:
    """Kernel labels by Romberg extrapolation of the trapezoid solver on refined grids.

    For every chunk of samples, ``plants`` is evaluated on ``n``, ``2n - 1``, ...,
    ``2^(levels-1) (n - 1) + 1`` points, :func:`~nobackstep_tutorial.pide.kernels.solve_pide_kernel`
    solves each, and :func:`~nobackstep_tutorial.pide.kernels.richardson_pide_kernel` combines them:
    order ``2 levels`` for smooth coefficients.

    Parameters
    ----------
    plants : callable
        ``plants(grid, rows) -> PidePlantSample``, the samples ``rows`` of one data set on
        ``grid`` (for example ``lambda grid, rows: pide_ball_functions(grid, count,
        seed=1, subset=rows)``).
    x : array_like, shape (n,)
        The labels' grid.
    count : int
        Number of samples.
    levels : int
        Number of grids, at least 1 (1: the plain second-order solver).
    chunk : int
        Samples solved at once (bounds the memory), at least 1.

    Returns
    -------
    ndarray, shape (count, n, n)

    Raises
    ------
    ValueError
        For a bad grid, count, ``levels`` or ``chunk``, or if ``plants`` returns arrays of
        the wrong shape or different plants on the refined grids.
    """
    grid, _ = check_grid(x, min_points=MIN_POINTS)
    count = _check_count(count)
    _check_subset(None, count, grid.size)
    for name, value in (("levels", levels), ("chunk", chunk)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    grids = [np.linspace(0.0, 1.0, (grid.size - 1) * 2**level + 1) for level in range(levels)]
    labels = np.empty((count, grid.size, grid.size))
    for start in range(0, count, chunk):
        rows = np.arange(start, min(count, start + chunk))
        solutions, first = [], None
        for level, points in enumerate(grids):
            sample = plants(points, rows)
            if sample.f.shape != (rows.size, points.size, points.size) or sample.g.shape != (
                rows.size,
                points.size,
            ):
                raise ValueError(
                    f"plants must return f of shape ({rows.size}, {points.size}, {points.size}) "
                    f"and g of shape ({rows.size}, {points.size}), got {sample.f.shape} and "
                    f"{sample.g.shape}"
                )
            if first is None:
                first = sample
            else:
                step = 2**level
                same_f = np.allclose(sample.f[:, ::step, ::step], first.f, rtol=1e-12, atol=1e-12)
                same_g = np.allclose(sample.g[:, ::step], first.g, rtol=1e-12, atol=1e-12)
                if not (same_f and same_g):
                    raise ValueError("plants returned different plants on the refined grid")
            solutions.append(solve_pide_kernel(sample.f, points, g=sample.g, estimate=False))
        labels[rows] = richardson_pide_kernel(*solutions) if levels > 1 else solutions[0]
    return labels


def pide_label_refinement_error(
    plants: Plants, x: ArrayLike, count: int, *, levels: int = 3
) -> FloatArray:
    """Relative L2 error of :func:`pide_kernel_labels` on ``x``, measured by refinement.

    The same labels computed on the grid refined by two (``2n - 1`` points, the same number
    of levels) serve as the reference, restricted to ``x``: for a convergent scheme their
    difference is the labels' error, up to the (smaller) error of the reference.

    Parameters
    ----------
    plants : callable
        ``plants(grid, rows) -> PidePlantSample``, as for :func:`pide_kernel_labels`.
    x : array_like, shape (n,)
        The labels' grid.
    count : int
        Number of samples.
    levels : int
        Number of Romberg levels.

    Returns
    -------
    ndarray, shape (count,)
        ``||k_x - k_ref|| / ||k_ref||`` over the triangle per sample (zero for a zero kernel).

    Raises
    ------
    ValueError
        As :func:`pide_kernel_labels`.
    """
    grid, _ = check_grid(x, min_points=MIN_POINTS)
    labels = pide_kernel_labels(plants, grid, count, levels=levels)
    fine = np.linspace(0.0, 1.0, 2 * grid.size - 1)
    reference = pide_kernel_labels(plants, fine, count, levels=levels)[:, ::2, ::2]
    rows, cols = np.tril_indices(grid.size)
    norm = np.linalg.norm(reference[:, rows, cols], axis=1)
    difference = np.linalg.norm((labels - reference)[:, rows, cols], axis=1)
    return np.divide(difference, norm, out=np.zeros_like(norm), where=norm > 0)
