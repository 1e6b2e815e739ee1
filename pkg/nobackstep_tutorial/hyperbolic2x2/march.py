"""The march of a Goursat system along its characteristics: the numerical core of the 2x2 kernels.

:mod:`~nobackstep_tutorial.hyperbolic2x2.kernels` (module notes) states the scheme: each new
value is the value at the foot of its characteristic plus the trapezoid rule along it. The
geometry of that scheme does not depend on the kernels' values, so ``_plan`` computes it
first, vectorized over blocks of rows and the batch, and ``_run_plan`` runs the rows.
:func:`solve_goursat` is the entry point: the controller's kernels
(:func:`~nobackstep_tutorial.hyperbolic2x2.kernels.solve_2x2_kernels`) and the observer's
(:mod:`~nobackstep_tutorial.hyperbolic2x2.observer`) are two systems of the same kind,
:class:`GoursatSystem`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from ..grids import FloatArray

MAX_ITERATIONS_2X2 = 200


@dataclass(frozen=True)
class GoursatSystem:
    """A Goursat system of the kind of the module notes, on the triangle ``xi <= x``.

    ``K``: ``s1(x) K_x - s2(xi) K_xi = (a11(x) + b11(xi)) K + b12(xi) L``, ``K(x, x) = kd``;
    ``L``: ``s1(x) L_x + s3(xi) L_xi = b21(xi) K + (a22(x) + b22(xi)) L``, ``L(x, 0) = r K``.
    All arrays ``(B, n)`` on the grid but ``r`` ``(B,)``.
    """

    s1: FloatArray
    s2: FloatArray
    s3: FloatArray
    a11: FloatArray
    b11: FloatArray
    b12: FloatArray
    b21: FloatArray
    a22: FloatArray
    b22: FloatArray
    kd: FloatArray
    r: FloatArray

    def plants(self, rows: slice | np.ndarray) -> GoursatSystem:
        """The system of the plants ``rows`` of the batch (every field's first axis)."""
        return GoursatSystem(*(getattr(self, name)[rows] for name in self.__dataclass_fields__))


# Above this size of the precomputed plan (bytes per chunk of the batch), a batch is marched in
# chunks: the plan holds about 400 n^2 bytes per plant.
PLAN_BYTES = 256 * 2**20
PLAN_BYTES_PER_CELL = 400
# The march's plan is built for blocks of rows of about this many cells times plants: small
# temporaries are reused by the allocator, where large ones cost page faults on every use.
PLAN_BLOCK = 2**15


def _lagrange(t: FloatArray, m: ArrayLike) -> tuple[np.ndarray, FloatArray]:
    """First node and weights ``(4, ...)`` of the interpolation of :func:`interpolate`.

    ``t`` are index positions on rows of ``m`` nodes (``m`` broadcasts with ``t``); the
    weights of a row with fewer than four nodes are padded with zeros.
    """
    m = np.asarray(m)
    degree = np.minimum(3, m - 1)
    start = np.floor(t).astype(np.intp) - (degree - 1) // 2
    start = np.minimum(np.maximum(start, 0), m - 1 - degree)
    s = t - start
    s1, s2, s3 = s - 1.0, s - 2.0, s - 3.0
    a, b = s * s1, s2 * s3
    weights = np.stack([-b * s1 / 6.0, 0.5 * s * b, -0.5 * a * s3, a * s2 / 6.0])
    if s.size == 0 or np.min(m) >= 4:
        return start, weights
    low = np.broadcast_to(degree < 3, s.shape)
    if np.any(low):
        # rows of one to three nodes: constant, linear or quadratic through them
        s_low, d_low = s[low], np.broadcast_to(degree, s.shape)[low]
        zero, one = np.zeros_like(s_low), np.ones_like(s_low)
        by_degree = [
            np.stack([one, zero, zero, zero]),
            np.stack([1.0 - s_low, s_low, zero, zero]),
            np.stack(
                [
                    0.5 * (s_low - 1.0) * (s_low - 2.0),
                    -s_low * (s_low - 2.0),
                    0.5 * s_low * (s_low - 1.0),
                    zero,
                ]
            ),
        ]
        weights[:, low] = np.select([d_low == 0, d_low == 1], by_degree[:2], by_degree[2])
    return start, weights


def _at(f: FloatArray, rows: np.ndarray, t: FloatArray, *more: FloatArray) -> FloatArray:
    """Rows ``rows`` of ``f (B, n)`` interpolated (as :func:`interpolate`) at positions ``t``;
    with ``more`` arrays, the tuple of them all at the same points (one set of weights)."""
    n = f.shape[-1]
    start, w = _lagrange(t, n)
    base = rows * n + start
    values = []
    for g in (f, *more):
        flat = g.ravel()
        values.append(
            w[0] * flat[base]
            + w[1] * flat[base + 1]
            + w[2] * flat[base + 2]
            + w[3] * flat[base + 3]
        )
    return values[0] if not more else tuple(values)


@dataclass(frozen=True)
class _Plan:
    """Everything of the march that does not depend on the kernels' values (module notes).

    The kernels live in one flat array ``S`` of blocks ``(block, x_i, xi_j, plant)``:
    ``K, L`` (blocks 0, 1) and, for the successive approximations, the previous ``K, L``
    (blocks 2, 3); its last entry is the constant 1. Row ``i -> i + 1`` of the march is then

    * ``L(x_{i+1}, x_{i+1}) = diag_a[i] L(x_i, x_i) + diag_c[i]`` (along the diagonal),
    * ``a_k = sum_m S[index_k] w_k`` over the eight interpolation nodes of the feet of the
      ``K`` characteristics (the values and coupling at the foot, with the trapezoid's
      explicit half), and ``a_l`` likewise for ``L``,
    * the corner ``K = a_k / corner`` (``xi = 0``) and the interior's 2x2 systems in closed
      form, ``K = p a_k + q a_l``, ``L = r a_l + t a_k`` (for the successive approximations
      ``a_l``, ``a_k`` are replaced by the previous ``L``, ``K`` at the new point).

    A plan covers the rows ``first <= i < last``; its cell arrays are ``(..., cells, B)``
    with the cells of its rows one after the other, from ``rows_k[i - first]`` (``K``) and
    ``rows_l[i - first]`` (``L``) on.
    """

    first: int
    last: int
    index_k: np.ndarray
    weight_k: FloatArray
    index_l: np.ndarray
    weight_l: FloatArray
    rows_k: np.ndarray
    rows_l: np.ndarray
    corner: FloatArray
    corner_other: FloatArray
    p: FloatArray
    q: FloatArray
    r: FloatArray
    t: FloatArray


@dataclass(frozen=True)
class _Context:
    """What the plans of all rows share: the coefficients as ``(B, n)`` (``f``) and
    ``(n, B)`` (``g``), the arc ``phi``, its steps ``ds (n - 1, B)``, the diagonal's
    recursion and the cells of the triangle (row-major)."""

    f: dict[str, FloatArray]
    g: dict[str, FloatArray]
    phi: FloatArray
    ds: FloatArray
    diag_a: FloatArray
    diag_c: FloatArray
    cells_k: tuple[np.ndarray, np.ndarray]
    cells_l: tuple[np.ndarray, np.ndarray]
    blocks: int


def _context(system: GoursatSystem, x: FloatArray, successive: bool) -> _Context:
    f = {
        name: np.ascontiguousarray(getattr(system, name))
        for name in system.__dataclass_fields__
    }
    g = {name: np.ascontiguousarray(v.T) for name, v in f.items() if v.ndim == 2}  # (n, B)
    n = x.size
    phi = np.ascontiguousarray(CubicSpline(x, 1.0 / f["s1"], axis=-1).antiderivative()(x))
    ds = np.diff(phi, axis=-1).T  # (n - 1, B)
    # the diagonal, L along dx = mu ds, dxi = mu ds
    half = 0.5 * ds
    g22 = g["a22"] + g["b22"]
    below = 1.0 - half * g22[1:]
    diag_a = (1.0 + half * g22[:-1]) / below
    diag_c = half * (g["b21"][:-1] * g["kd"][:-1] + g["b21"][1:] * g["kd"][1:]) / below
    return _Context(
        f=f,
        g=g,
        phi=phi,
        ds=ds,
        diag_a=diag_a,
        diag_c=diag_c,
        cells_k=np.tril_indices(n - 1),
        cells_l=tuple(index + 1 for index in np.tril_indices(n - 2)),
        blocks=4 if successive else 2,
    )


def _row_blocks(n: int, count: int) -> list[tuple[int, int]]:
    """Row ranges ``[first, last)`` of about :data:`PLAN_BLOCK` cells times plants (one row
    at least)."""
    ranges, first = [], 0
    while first < n - 1:
        last, cells = first + 1, first + 1
        while last < n - 1 and (cells + last + 1) * count <= PLAN_BLOCK:
            cells += last + 1
            last += 1
        ranges.append((first, last))
        first = last
    return ranges


def _plan(
    ctx: _Context, x: FloatArray, h: float, successive: bool, first: int, last: int
) -> _Plan:
    """The characteristics' feet, interpolation nodes and weights, arcs and coefficients of
    the rows ``first <= i < last``, vectorized over their cells and the batch."""
    f, g, phi, ds = ctx.f, ctx.g, ctx.phi, ctx.ds
    count, n = f["s1"].shape
    blocks = ctx.blocks
    block_k_other, block_l_other = (2, 3) if successive else (0, 1)
    plants = np.arange(count)
    one = blocks * n * n * count
    nodes = np.arange(4)
    rows = np.arange(first, last + 1)
    rows_k = rows * (rows + 1) // 2
    rows_l = np.maximum(rows - 1, 0) * rows // 2

    # the feet of K: cells (x_{i+1}, xi_j), j = 0..i, of the rows first..last - 1
    ic, jc = (index[rows_k[0] : rows_k[-1]] for index in ctx.cells_k)
    # [feet of K]
    xo, xi = x[ic, None], x[jc, None]
    k1 = g["s2"][jc] / g["s1"][ic + 1]
    predicted = np.minimum(xi + h * k1, 1.0)
    k2 = _at(f["s2"], plants, predicted / h) / g["s1"][ic]
    foot = xi + 0.5 * h * (k1 + k2)
    crossing = foot > xo  # these feet lie on the diagonal, found below
    inner = np.minimum(foot, xo)
    # [end feet of K]
    arc = ds[ic]
    outer = g["a11"][ic]
    start, w = _lagrange(inner / h, (ic + 1)[:, None])
    index = np.empty((8, *k1.shape), dtype=np.intp)
    base = (ic[:, None] * n + start) * count + plants
    for node in range(4):
        np.add(base, node * count, out=index[node])
    np.add(index[:4], block_l_other * n * n * count, out=index[4:])
    ct, cb = np.nonzero(crossing)
    if ct.size:
        xi_c, xn_c, xo_c, k1_c = x[jc[ct]], x[ic[ct] + 1], x[ic[ct]], k1[ct, cb]
        d = xn_c - xi_c
        dx = d / (1.0 + k1_c)
        for _ in range(3):
            x_mid = xn_c - 0.5 * dx
            xi_mid = xi_c + 0.5 * (d - dx)
            ratio = _at(f["s2"], cb, np.clip(xi_mid, 0, 1) / h) / _at(f["s1"], cb, x_mid / h)
            dx = d / (1.0 + ratio)
        x_c = np.clip(xn_c - dx, xo_c, xn_c)
        phi_c, outer_c, value_k = _at(phi, cb, x_c / h, f["a11"], f["kd"])
        arc[ct, cb] = phi[cb, ic[ct] + 1] - phi_c
        outer[ct, cb] = outer_c
        inner[ct, cb] = x_c
        start_d, w_d = _lagrange(x_c / h, ic[ct] + 2)
        diagonal = start_d + nodes[:, None]
        index[4:, ct, cb] = ((block_l_other * n + diagonal) * n + diagonal) * count + cb
    b11_f, b12_f = _at(f["b11"], plants, inner / h, f["b12"])
    alpha_k = 0.5 * arc
    to_k, to_l = 1.0 + alpha_k * (outer + b11_f), alpha_k * b12_f
    weight = np.empty(index.shape)
    np.multiply(to_k, w, out=weight[:4])
    np.multiply(to_l, w, out=weight[4:])
    if ct.size:
        weight[4:, ct, cb] = to_l[ct, cb] * w_d
        weight[:4, ct, cb] = 0.0
        weight[0, ct, cb] = to_k[ct, cb] * value_k
        index[0, ct, cb] = one
    index_k, weight_k = index, weight

    # the corner xi = 0, where L = r K
    alpha_0 = alpha_k[jc == 0]
    g11_0 = g["a11"][first + 1 : last + 1] + g["b11"][:1]
    b12_0 = g["b12"][:1]
    if successive:
        corner = 1.0 - alpha_0 * g11_0
        corner_other = alpha_0 * b12_0
    else:
        corner = 1.0 - alpha_0 * (g11_0 + b12_0 * f["r"])
        corner_other = np.zeros_like(corner)
    interior = jc >= 1

    # the feet of L: cells (x_{i+1}, xi_j), j = 1..i
    ic, jc = (index[rows_l[0] : rows_l[-1]] for index in ctx.cells_l)
    xo, xi = x[ic, None], x[jc, None]
    k1 = g["s3"][jc] / g["s1"][ic + 1]
    predicted = np.maximum(xi - h * k1, 0.0)
    k2 = _at(f["s3"], plants, predicted / h) / g["s1"][ic]
    foot = xi - 0.5 * h * (k1 + k2)
    crossing = foot < 0.0
    inner = np.clip(foot, 0.0, xo)
    arc = ds[ic]
    outer = g["a22"][ic]
    start, w = _lagrange(inner / h, (ic + 1)[:, None])
    index = np.empty((8, *k1.shape), dtype=np.intp)
    base = ((block_k_other * n + ic[:, None]) * n + start) * count + plants
    for node in range(4):
        np.add(base, node * count, out=index[node])
    np.add(index[:4], (1 - block_k_other) * n * n * count, out=index[4:])
    ct, cb = np.nonzero(crossing)
    if ct.size:
        xi_c, xn_c, xo_c, k1_c = x[jc[ct]], x[ic[ct] + 1], x[ic[ct]], k1[ct, cb]
        dx = xi_c * k1_c
        s3_mid = _at(f["s3"], cb, 0.5 * xi_c / h)
        for _ in range(3):
            x_mid = np.maximum(xn_c - 0.5 * dx, 0.0)
            dx = xi_c * _at(f["s1"], cb, x_mid / h) / s3_mid
        x_c = np.clip(xn_c - dx, xo_c, xn_c)
        phi_c, outer_c = _at(phi, cb, x_c / h, f["a22"])
        arc[ct, cb] = phi[cb, ic[ct] + 1] - phi_c
        outer[ct, cb] = outer_c
        inner[ct, cb] = 0.0
        start_c, w_c = _lagrange(x_c / h, ic[ct] + 2)
        column = start_c + nodes[:, None]
        index[:4, ct, cb] = ((block_k_other * n + column) * n) * count + cb
        index[4:, ct, cb] = one
    b22_f, b21_f = _at(f["b22"], plants, inner / h, f["b21"])
    alpha_l = 0.5 * arc
    to_k, to_l = alpha_l * b21_f, 1.0 + alpha_l * (outer + b22_f)
    weight = np.empty(index.shape)
    np.multiply(to_k, w, out=weight[:4])
    np.multiply(to_l, w, out=weight[4:])
    if ct.size:
        weight[:4, ct, cb] = (to_k + to_l * f["r"])[ct, cb] * w_c
        weight[4:, ct, cb] = 0.0
    index_l, weight_l = index, weight

    # the interior's 2x2 systems (K cells with j >= 1 are the L cells, in the same order)
    bk = alpha_k[interior]
    g11 = g["a11"][ic + 1] + g["b11"][jc]
    g22 = g["a22"][ic + 1] + g["b22"][jc]
    # [trapezoid step]
    m11, m12 = 1.0 - bk * g11, -bk * g["b12"][jc]
    m21, m22 = -alpha_l * g["b21"][jc], 1.0 - alpha_l * g22
    if not successive:  # K = p a_k + q a_l, L = r a_l + t a_k
        det = m11 * m22 - m12 * m21
        p, q, r, t = m22 / det, -m12 / det, m11 / det, -m21 / det
    # [end trapezoid step]
    else:  # the other kernel from the previous sweep
        p, r = 1.0 / m11, 1.0 / m22
        q, t = -m12 * p, -m21 * r
    return _Plan(
        first=first,
        last=last,
        index_k=index_k,
        weight_k=weight_k,
        index_l=index_l,
        weight_l=weight_l,
        rows_k=rows_k - rows_k[0],
        rows_l=rows_l - rows_l[0],
        corner=corner,
        corner_other=corner_other,
        p=p,
        q=q,
        r=r,
        t=t,
    )


def _run_plan(
    plan: _Plan, ctx: _Context, storage: FloatArray, previous: bool, n: int, count: int
) -> None:
    """March the rows of ``plan`` in ``storage`` (see :class:`_Plan`)."""
    blocks = storage[:-1].reshape(ctx.blocks, n, n, count)
    K, L = blocks[0], blocks[1]
    K_other, L_other = (blocks[2], blocks[3]) if previous else (K, L)
    r = ctx.f["r"]
    take, einsum = np.take, np.einsum
    for i in range(plan.first, plan.last):
        new, row = i + 1, i - plan.first
        L[new, new] = ctx.diag_a[i] * L[i, i] + ctx.diag_c[i]
        a, b = plan.rows_k[row], plan.rows_k[row + 1]
        a_k = einsum("mcb,mcb->cb", take(storage, plan.index_k[:, a:b]), plan.weight_k[:, a:b])
        if previous:
            K[new, 0] = (a_k[0] + plan.corner_other[row] * L_other[new, 0]) / plan.corner[row]
            L[new, 0] = r * K_other[new, 0]
        else:
            K[new, 0] = a_k[0] / plan.corner[row]
            L[new, 0] = r * K[new, 0]
        if i == 0:
            continue
        a, b = plan.rows_l[row], plan.rows_l[row + 1]
        a_l = einsum("mcb,mcb->cb", take(storage, plan.index_l[:, a:b]), plan.weight_l[:, a:b])
        p, q, r_, t = plan.p[a:b], plan.q[a:b], plan.r[a:b], plan.t[a:b]
        a_k = a_k[1:]
        if previous:
            K[new, 1:new] = p * a_k + q * L_other[new, 1:new]
            L[new, 1:new] = r_ * a_l + t * K_other[new, 1:new]
        else:
            K[new, 1:new] = p * a_k + q * a_l
            L[new, 1:new] = r_ * a_l + t * a_k


def _solve_part(
    system: GoursatSystem, x: FloatArray, h: float, method: str
) -> tuple[FloatArray, FloatArray]:
    count, n = system.s1.shape
    successive = method == "successive"
    ctx = _context(system, x, successive)
    storage = np.zeros(ctx.blocks * n * n * count + 1)
    storage[-1] = 1.0
    blocks = storage[:-1].reshape(ctx.blocks, n, n, count)
    K, L = blocks[0], blocks[1]
    K[np.arange(n), np.arange(n)] = ctx.g["kd"]
    L[0, 0] = 0.0 if successive else ctx.f["r"] * ctx.g["kd"][0]
    ranges = _row_blocks(n, count)
    if not successive:
        for first, last in ranges:
            _run_plan(_plan(ctx, x, h, False, first, last), ctx, storage, False, n, count)
        return K.transpose(2, 0, 1), L.transpose(2, 0, 1)
    plans = [_plan(ctx, x, h, True, first, last) for first, last in ranges]
    for sweep in range(MAX_ITERATIONS_2X2 + 1):  # the first sweep from K = L = 0
        if sweep:
            blocks[2:] = blocks[:2]
        L[0, 0] = ctx.f["r"] * blocks[2, 0, 0]
        for plan in plans:
            _run_plan(plan, ctx, storage, True, n, count)
        if not sweep:
            continue
        scale = max(float(np.max(np.abs(blocks[:2]))), 1e-300)
        change = float(np.max(np.abs(blocks[:2] - blocks[2:])))
        if change <= 1e-13 * scale:
            return K.transpose(2, 0, 1), L.transpose(2, 0, 1)
    raise ValueError(
        f"the successive approximations did not converge in {MAX_ITERATIONS_2X2} "
        "iterations (the couplings are too large for them); use method='characteristics'"
    )


def solve_goursat(
    system: GoursatSystem, x: FloatArray, h: float, method: str
) -> tuple[FloatArray, FloatArray]:
    """The kernels of ``system`` by the march of ``method``; the successive approximations
    keep the plans of all rows, so their batch is solved in chunks whose plans stay below
    ``PLAN_BYTES``. ``K, L`` are ``(B, n, n)``, possibly views of the march's storage."""
    count, n = system.s1.shape
    chunk = max(1, min(count, PLAN_BYTES // (PLAN_BYTES_PER_CELL * n * n)))
    if method == "characteristics" or chunk == count:
        return _solve_part(system, x, h, method)
    K, L = np.empty((count, n, n)), np.empty((count, n, n))
    for first in range(0, count, chunk):
        part = system.plants(slice(first, first + chunk))
        K[first : first + chunk], L[first : first + chunk] = _solve_part(part, x, h, method)
    return K, L
