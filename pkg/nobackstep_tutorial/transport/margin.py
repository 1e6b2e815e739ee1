"""The empirical stability margin: the smallest kernel error that destabilizes a given plant.

For a plant ``beta`` and a kernel error ``k_tilde = k - k_hat``, the residual is linear in
the error, ``delta = R k_tilde = -k_tilde + beta * k_tilde``, and so is the Laplace transform
that decides stability, ``D(lambda) = integral delta e^{-lambda s} ds = <a(lambda), k_tilde>``.
As the error grows from zero, the closed-loop roots come in from ``Re lambda = -inf``; the
loop first loses stability when a root reaches the imaginary axis, ``D(i omega) = 1`` for
some ``omega >= 0``. So the margin is

    eps_margin = min over omega of  min { ||k_tilde||_inf : <a(i omega), k_tilde> = 1 }.

For each ``omega`` the inner problem is a linear program in the sup norm with two real
constraints (real and imaginary parts). Its dual is one-dimensional:

    min ||k_tilde||_inf = 1 / G(omega),    G(omega) = min_t || Re a + t Im a ||_1,

and ``t -> ||Re a + t Im a||_1`` is convex and piecewise linear, minimized at a weighted
median of the breakpoints ``-Re a_j / Im a_j`` with weights ``|Im a_j|``. The minimizing
error is bang-bang, ``k_tilde = sign(Re a + t Im a) / G``, with one entry adjusted so that the
imaginary constraint holds exactly. The outer problem is a scan over ``omega`` with local
refinement. Beyond the scanned range ``G(omega) <= ||Re a||_1 <= 2 / pi + (pi + 2
||beta||_inf + TV(beta)) / omega``: ``a(y) = e^{-i omega y} (-1 + integral_0^{1-y} beta(r)
e^{-i omega r} dr)``, the mean of ``|cos|`` is ``2 / pi`` up to one partial period, and the
inner integral is ``O(1 / omega)`` by parts.

Everything is discrete and consistent with
:func:`~nobackstep_tutorial.transport.spectrum.closed_loop_growth_rate`: ``R`` is the trapezoid
convolution of the package and ``D`` the exact transform of the piecewise-linear ``delta``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..grids import FloatArray, check_grid, check_values
from ..validation import check_allocation, real_number
from .laplace import hat_center, hat_left

# The most frequencies a scan may visit (each costs one FFT of the grid's length).
MAX_FREQUENCIES = 2_000_000


def transform_weights(n: int, lam: ArrayLike) -> np.ndarray:
    """Weights ``W`` with ``D(lambda) = W @ delta`` for piecewise-linear ``delta``.

    Parameters
    ----------
    n : int
        Grid points.
    lam : array_like of complex, shape (m,)
        Where to evaluate.

    Returns
    -------
    ndarray of complex, shape (m, n)
    """
    lam = np.atleast_1d(np.asarray(lam, dtype=np.complex128))
    h = 1.0 / (n - 1)
    z = lam * h
    weights = h * hat_center(z)[:, None] * np.exp(-np.outer(lam, np.linspace(0.0, 1.0, n)))
    weights[:, 0] = h * hat_left(z)
    weights[:, -1] = h * np.exp(-lam) * hat_left(-z)
    return weights


def adjoint_residual(beta: FloatArray, weights: np.ndarray, h: float) -> np.ndarray:
    """``R^T W`` for ``R k = -k + convolve(beta, k, h)`` (rows of ``W`` are functionals).

    With ``T`` the lower-triangular Toeplitz matrix of ``beta``, the trapezoid convolution is
    ``C = h (T - beta e_0^T / 2 - beta_0 I / 2)``; ``T^T`` is a correlation, done by FFT.
    """
    n = beta.size
    size = 1 << (2 * n - 1).bit_length()
    reversed_weights = weights[:, ::-1]
    correlation = np.fft.ifft(np.fft.fft(beta, size) * np.fft.fft(reversed_weights, size))
    t_transpose = correlation[:, :n][:, ::-1]
    c_transpose = t_transpose - 0.5 * beta[0] * weights
    c_transpose[:, 0] -= 0.5 * (weights @ beta)
    return -weights + h * c_transpose


def _weighted_median_gain(real: FloatArray, imag: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Row-wise ``min_t ||real + t imag||_1`` and the minimizing ``t``."""
    scale = np.max(np.abs(real) + np.abs(imag), axis=1, keepdims=True)
    imag = np.where(np.abs(imag) <= 1e-12 * scale, 0.0, imag)  # rounding noise (omega = 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        breaks = np.where(imag != 0, -real / imag, 0.0)
    weight = np.abs(imag)
    order = np.argsort(breaks, axis=1)
    sorted_breaks = np.take_along_axis(breaks, order, axis=1)
    cumulative = np.cumsum(np.take_along_axis(weight, order, axis=1), axis=1)
    half = 0.5 * cumulative[:, -1:]
    index = np.minimum(np.argmax(cumulative >= half, axis=1), real.shape[1] - 1)
    t = np.take_along_axis(sorted_breaks, index[:, None], axis=1)
    t[half[:, 0] == 0] = 0.0
    gain = np.sum(np.abs(real + t * imag), axis=1)
    return gain, t[:, 0]


def _gain(
    beta: FloatArray, omegas: FloatArray, h: float
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    a = adjoint_residual(beta, transform_weights(beta.size, 1j * omegas), h)
    gain, t = _weighted_median_gain(a.real, a.imag)
    return gain, t, a


@dataclass(frozen=True)
class StabilityMargin:
    """The smallest destabilizing sup-norm kernel error for one plant.

    Attributes
    ----------
    epsilon : float
        ``min ||k - k_hat||_inf`` over errors that put a closed-loop root on the imaginary
        axis; every smaller error is stabilizing.
    omega : float
        Where that root sits, ``lambda = i omega``.
    kernel_error : ndarray, shape (n,)
        A minimizing error ``k_tilde`` (bang-bang, ``|k_tilde| = epsilon``); the destabilizing
        kernel is ``k_hat = k - kernel_error``.
    omegas, gains : ndarray
        The scan: ``G(omega) = 1 / (smallest error with a root at i omega)``.
    tail_bound : float
        Upper bound of ``G`` beyond the scanned range (below ``1 / epsilon``: the scan
        cannot have missed the minimum, up to the discretization of ``a``).
    """

    epsilon: float
    omega: float
    kernel_error: FloatArray
    omegas: FloatArray
    gains: FloatArray
    tail_bound: float


def stability_margin(
    beta: ArrayLike,
    x: ArrayLike,
    *,
    omega_step: float = 0.05,
    omega_limit: float = 2000.0,
) -> StabilityMargin:
    """Worst case over error shapes: the smallest ``||k_tilde||_inf`` that destabilizes.

    Parameters
    ----------
    beta : array_like, shape (n,)
        Plant coefficient.
    x : array_like, shape (n,)
        Uniform grid.
    omega_step : float
        Scan step of the crossing frequency (the maximum is refined locally afterwards).
    omega_limit : float
        The scan is extended in blocks of 25 until the tail bound
        ``2 / pi + (pi + 2 ||beta||_inf + TV(beta)) / omega`` drops below the largest ``G``
        found, but not beyond this frequency.

    Returns
    -------
    StabilityMargin

    Raises
    ------
    ValueError
        For a bad grid, bad ``beta``, a non-positive step, or a scan that could visit more
        than ``MAX_FREQUENCIES`` frequencies (``omega_limit / omega_step``).
    """
    grid, h = check_grid(x)
    b = check_values(beta, grid, "beta")
    if b.ndim != 1:
        raise ValueError(f"stability_margin takes one beta of shape (n,), got {b.shape}")
    omega_step = real_number(omega_step, "omega_step", positive=True)
    omega_limit = real_number(omega_limit, "omega_limit", positive=True)
    if not omega_step < omega_limit:
        raise ValueError(f"need omega_step < omega_limit, got {omega_step} and {omega_limit}")
    scanned = omega_limit / omega_step
    if scanned > MAX_FREQUENCIES:
        raise ValueError(
            f"omega_limit / omega_step = {omega_limit:.4g} / {omega_step:.4g} = {scanned:.3g} "
            f"frequencies could be scanned, more than the {MAX_FREQUENCIES:,} allowed (each one "
            f"FFT of length {2 * b.size}, and {scanned * 16 / 2**30:.3g} GiB for the scan "
            "itself): use a larger omega_step or a smaller omega_limit"
        )
    check_allocation((256, b.size), "one block of the frequency scan", "use a coarser grid", 16)
    reach = np.pi + 2 * float(np.max(np.abs(b))) + float(np.sum(np.abs(np.diff(b))))
    block = 25.0
    omegas = np.empty(0)
    gains = np.empty(0)
    omega_max = 0.0
    while True:
        start = omega_max + (omega_step if omegas.size else 0.0)
        new = np.arange(start, omega_max + block + omega_step / 2, omega_step)
        omega_max = float(new[-1])
        new_gain = np.concatenate(
            [_gain(b, new[i : i + 256], h)[0] for i in range(0, new.size, 256)]
        )
        omegas, gains = np.concatenate([omegas, new]), np.concatenate([gains, new_gain])
        tail = 2.0 / np.pi + reach / omega_max
        if tail < gains.max() or omega_max >= omega_limit:
            break
    best = float(omegas[np.argmax(gains)])
    width = omega_step
    for _ in range(3):
        local = np.clip(np.linspace(best - width, best + width, 81), 0.0, None)
        local_gain = _gain(b, local, h)[0]
        best = float(local[np.argmax(local_gain)])
        width /= 40
    _, t, a = _gain(b, np.array([best]), h)
    real, imag, t = a.real[0], a.imag[0], t[0]
    imag = np.where(np.abs(imag) <= 1e-12 * np.max(np.abs(a[0])), 0.0, imag)
    combined = real + t * imag
    signs = np.sign(combined)
    if np.any(imag):
        # The entry at the median breakpoint takes the value that zeroes the imaginary part.
        pivot = int(np.argmin(np.abs(combined) / np.maximum(np.abs(imag), 1e-300)))
        signs[pivot] = 0.0
        if imag[pivot] != 0:
            signs[pivot] = np.clip(-(imag @ signs) / imag[pivot], -1.0, 1.0)
    error = signs / float(real @ signs)
    return StabilityMargin(
        epsilon=float(np.max(np.abs(error))),
        omega=best,
        kernel_error=error,
        omegas=omegas,
        gains=gains,
        tail_bound=tail,
    )


def zero_frequency_margin(beta: ArrayLike, x: ArrayLike) -> float:
    """The smallest error that puts a root at ``lambda = 0``: ``1 / ||1 - B_1(1 - .)||_L1``.

    At ``omega = 0``, ``a(y) = -1 + integral_0^{1-y} beta``, so the best error is
    ``sign(a) / ||a||_1`` and ``eps_0 = 1 / integral_0^1 |1 - integral_0^x beta| dx``
    (cumulative trapezoid rule here). :func:`stability_margin` returns it whenever the
    worst crossing is real.
    """
    grid, h = check_grid(x)
    b = check_values(beta, grid, "beta")
    if b.ndim != 1:
        raise ValueError(f"zero_frequency_margin takes one beta of shape (n,), got {b.shape}")
    cumulative = np.concatenate([[0.0], np.cumsum(0.5 * h * (b[1:] + b[:-1]))])
    values = np.abs(1.0 - cumulative)
    return float(1.0 / (h * (values.sum() - 0.5 * (values[0] + values[-1]))))
