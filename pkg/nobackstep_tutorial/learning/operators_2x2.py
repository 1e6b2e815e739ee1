"""The checked operators of Chapter 9's learned maps: ``coeffs_to_k2x2`` and ``coeffs_to_gain2x2``.

:func:`~nobackstep_tutorial.learning.registry.load_pretrained` returns a
:class:`Kernel2x2Operator` for a record of kind ``"kernel2x2"`` and a :class:`Gain2x2Operator`
for ``"gain2x2"`` (both trained by :mod:`~nobackstep_tutorial.learning.coeffs_to_k2x2`).
Called as ``op(lam, mu, c1, c2, q)`` on any grid, they validate the coefficients as the
solver does, divide them by their mean speed, warn outside the training ball, and check
every answer: the kernels by their residual in the kernel equations, the gains against a
coarse extrapolated solve; ``policy="fallback"`` returns the solver's answer in place of a
failed one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import torch
from numpy.typing import ArrayLike

from ..grids import FloatArray
from ..hyperbolic2x2.ball import BALL_2X2, normalize_2x2
from ..hyperbolic2x2.check import kernel_residual_2x2
from ..hyperbolic2x2.coarse import CoarseGuess, coarse_guess
from ..hyperbolic2x2.kernels import check_coefficients, solve_2x2_kernels
from ..transport.check import POLICIES, apply_policy
from ..validation import warn
from .checked import CHECK_STACKLEVEL, LearnedOperator, OutOfDistributionWarning
from .coeffs_to_k2x2 import RESIDUAL_FLOOR, RESIDUAL_GROWTH, locations, pair_errors

#: Relative L2 distance of learned gains from the check's reference above which they are
#: reported, on top of the reference's own estimated error (twice the operators' target).
GAIN_TOLERANCE_2X2 = 2e-2
#: The smallest grid the operators answer on (that of the solver).
MIN_POINTS_2X2 = 5
#: Grid sizes whose trunk outputs an operator keeps.
BASES_KEPT = 4


def _grid_of(lam: ArrayLike) -> FloatArray:
    """``linspace(0, 1, n)`` for coefficients whose last axis has ``n`` points."""
    shape = np.shape(lam)
    if len(shape) == 0 or shape[-1] < MIN_POINTS_2X2:
        raise ValueError(
            f"lam must be sampled on a grid of at least {MIN_POINTS_2X2} points (its last "
            f"axis), got shape {shape}"
        )
    return np.linspace(0.0, 1.0, shape[-1])


def reference_gains(
    lam: FloatArray, mu: FloatArray, c1: FloatArray, c2: FloatArray, q: FloatArray,
    x: FloatArray, guess: CoarseGuess | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The gains' check reference and its estimated error, on ``x``, ``(batch, 2, n)``.

    The two coarse solves of :func:`~nobackstep_tutorial.hyperbolic2x2.coarse.coarse_guess`
    (21 and 11 points, or finer pairs where the step bound asks; reused when ``guess`` is
    given), extrapolated by Richardson and interpolated to ``x`` by cubic splines; its
    error is estimated by its relative L2 distance from the finer solve alone (of the finer
    solve's error, an overestimate of the extrapolation's).
    """
    if guess is None:
        guess = coarse_guess(lam, mu, c1, c2, q)
    return guess.extrapolated_gains(x.size)


@dataclass
class Coeffs2x2Operator(LearnedOperator):
    """A learned map of Chapter 9, ``op(lam, mu, c1, c2, q)`` on any grid (base of the two).

    Parameters of a call
    --------------------
    lam, mu : array_like, shape (n,) or (batch, n)
        The speeds on ``linspace(0, 1, n)``, ``n >= 5``, any ``n`` (the trunks read the
        location); positive.
    c1, c2 : array_like, same shape
        The couplings.
    q : float or array_like, shape (batch,)
        The boundary coupling.
    check : bool
        Check every answer (default; see the subclass).
    policy : {"warn", "fallback", "raise"}
        What to do with the answers that fail: warn
        (:class:`~nobackstep_tutorial.transport.check.UntrustedKernelWarning`), return the
        solver's (:func:`~nobackstep_tutorial.hyperbolic2x2.kernels.solve_2x2_kernels`) in
        their place and warn, or raise ``ValueError``.

    The coefficients are validated as the solver does (a ``ValueError`` naming the
    argument), divided by their mean speed (the kernels do not change,
    :func:`~nobackstep_tutorial.hyperbolic2x2.ball.normalize_2x2`), and compared with the
    training ball (:data:`~nobackstep_tutorial.hyperbolic2x2.ball.BALL_2X2`): outside it an
    :class:`~nobackstep_tutorial.learning.checked.OutOfDistributionWarning` names the
    quantity.

    The trunks' outputs on a grid do not depend on the plant: they are computed on the first
    call on ``n`` points and kept for the next (the last :data:`BASES_KEPT` grid sizes).
    """

    inputs: ClassVar[tuple[tuple[str, int], ...]] = (
        ("lam", 1), ("mu", 1), ("c1", 1), ("c2", 1), ("q", 0)
    )

    _bases: dict[int, tuple[torch.Tensor, torch.Tensor]] = field(
        default_factory=dict, repr=False, compare=False
    )

    def __call__(  # type: ignore[override]
        self,
        lam: ArrayLike,
        mu: ArrayLike,
        c1: ArrayLike,
        c2: ArrayLike,
        q: ArrayLike,
        *,
        check: bool = True,
        policy: str = "warn",
    ) -> tuple[FloatArray, FloatArray]:
        if not isinstance(check, bool | np.bool_):
            raise ValueError(f"check must be True or False, got {check!r}")
        if policy not in POLICIES:
            raise ValueError(f"policy must be one of {', '.join(POLICIES)}, got {policy!r}")
        x = _grid_of(lam)
        c = check_coefficients(lam, mu, c1, c2, q, x)
        if len(c.batch) > 1:
            raise ValueError(f"the coefficients must be (n,) or (batch, n), got batch {c.batch}")
        raw = (c.lam, c.mu, c.c1, c.c2, c.q)
        normalized = (*normalize_2x2(c.lam, c.mu, c.c1, c.c2, x), c.q)
        limit = float(torch.finfo(self.dtype).max)
        for name, value in zip(("lam", "mu", "c1", "c2", "q"), normalized, strict=True):
            if not np.all(np.abs(value) < limit):
                raise ValueError(
                    f"{name} divided by the mean speed is beyond the range of the network's "
                    f"{self.dtype}"
                )
        self._warn_outside_ball(normalized, x)
        answer, context = self.evaluate_with_context(normalized)
        output = self.review(
            (*raw, x), answer, check=bool(check), policy=policy, normalized=normalized,
            **context,
        )
        if c.batch == ():
            return output[0, 0], output[0, 1]
        return output[:, 0], output[:, 1]

    def _warn_outside_ball(self, normalized: tuple[FloatArray, ...], x: FloatArray) -> None:
        lam, mu, c1, c2, q = normalized
        slope = max(
            float(np.max(np.abs(np.gradient(np.log(s), x, axis=-1)))) for s in (lam, mu)
        )
        ball = BALL_2X2
        outside = []
        low, high = float(min(lam.min(), mu.min())), float(max(lam.max(), mu.max()))
        if low < ball["speed_min"] or high > ball["speed_max"]:
            outside.append(
                f"speeds over their mean from {low:.3g} to {high:.3g} (ball: "
                f"{ball['speed_min']} to {ball['speed_max']})"
            )
        if slope > ball["log_speed_slope"]:
            outside.append(
                f"|(log speed)'| up to {slope:.3g} (ball: {ball['log_speed_slope']:.3g})"
            )
        coupling = float(max(np.abs(c1).max(), np.abs(c2).max()))
        if coupling > ball["coupling"] * (1 + 1e-9):
            outside.append(
                f"|c1|, |c2| over the mean speed up to {coupling:.3g} (ball: {ball['coupling']})"
            )
        if float(np.abs(q).max()) > ball["q"]:
            outside.append(f"|q| up to {float(np.abs(q).max()):.3g} (ball: {ball['q']})")
        if outside:
            warn(
                f"{self.name}: the plant lies outside the training ball: {'; '.join(outside)}; "
                "the approximation and stability guarantees hold only inside it",
                OutOfDistributionWarning,
                stacklevel=CHECK_STACKLEVEL,
            )

    def evaluate(self, inputs: tuple[np.ndarray, ...]) -> np.ndarray:  # type: ignore[override]
        """The network's pair on the grid of the normalized coefficients, ``(batch, 2, ...)``:
        the gains ``(batch, 2, n)`` or the kernels ``(batch, 2, n, n)``, zero above."""
        return self.evaluate_with_context(inputs)[0]

    def evaluate_with_context(  # type: ignore[override]
        self, inputs: tuple[np.ndarray, ...]
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """:meth:`evaluate`, and the coarse solve a correction network started from
        (``guess``, for the check; ``None`` for a network that answers alone)."""
        lam = inputs[0]
        n = lam.shape[-1]
        dimension = self.network.dimension
        where, index = locations(dimension, n)
        guess = coarse_guess(*inputs) if self.network.guess_points else None
        with torch.inference_mode():
            sensors = self.network.branch_input(*inputs, guess)
            values = self.network(sensors, basis=self._basis(n, where))
        values = values.to(torch.float64).numpy()
        if dimension == 2:
            square = np.zeros((len(lam), 2, n, n))
            square[..., index[0], index[1]] = values
            values = square
        if guess is None:
            return values, {}
        first = guess.prolonged_gains(n) if dimension == 1 else guess.prolonged_kernels(n)
        return self.network.compose(guess, values, n, first), {"guess": guess, "first": first}

    def _basis(self, n: int, where: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """The trunks' outputs on ``n`` points, computed once per grid size (they do not
        depend on the plant); the last few sizes are kept."""
        if n not in self._bases:
            with torch.no_grad():
                self._bases[n] = self.network.basis(torch.as_tensor(where, dtype=self.dtype))
            while len(self._bases) > BASES_KEPT:
                self._bases.pop(next(iter(self._bases)))
        return self._bases[n]

    def _solver(self, raw: tuple[np.ndarray, ...], x: FloatArray, rows: np.ndarray) -> np.ndarray:
        lam, mu, c1, c2, q = (a[rows] for a in raw)
        gains_only = self.network.dimension == 1
        return np.stack(solve_2x2_kernels(lam, mu, c1, c2, q, x, gains_only=gains_only), axis=1)



@dataclass
class Kernel2x2Operator(Coeffs2x2Operator):
    """``coeffs_to_k2x2``: the kernels ``(K_vu, K_vv)``, each ``(n, n)`` or ``(batch, n, n)``
    on the caller's grid (zero above the diagonal), checked by their residual.

    The check (:meth:`check_answers`) is the residual of the kernel equations
    (:func:`~nobackstep_tutorial.hyperbolic2x2.check.kernel_residual_2x2`) in normalized
    units, the largest of its four parts over the kernels' size. It needs no solve, and it
    is what the full-kernel theorem of Wang, Diagne and Krstic is about: with the learned
    kernels in the transformation the target system carries exactly these residuals as
    in-domain and boundary perturbations, and the closed loop stays exponentially stable
    while they are small. The answer is the network's correction of a coarse solve
    (:mod:`~nobackstep_tutorial.hyperbolic2x2.coarse`), and the tolerance comes from that
    solve: the same residual of the prolonged coarse kernels, on the same grid by the same
    differences, times
    :data:`~nobackstep_tutorial.learning.coeffs_to_k2x2.RESIDUAL_GROWTH` (at least
    :data:`~nobackstep_tutorial.learning.coeffs_to_k2x2.RESIDUAL_FLOOR`). What the two
    residuals share (the differences' own error, the polynomial fit's) cancels in
    the comparison; what is left is what the correction does to the equations. A correction
    that is right leaves the residual about where it was; one that is wrong by more than the
    coarse solve's own error adds a residual of its own, and the answer is reported (and,
    with ``policy="fallback"``, replaced by the solver's kernels on the caller's grid).
    """

    operator_kind: ClassVar[str] = "kernel2x2"

    def check_answers(
        self,
        inputs: tuple[np.ndarray, ...],
        output: np.ndarray,
        policy: str,
        normalized: tuple[np.ndarray, ...] = (),
        guess: CoarseGuess | None = None,
        first: np.ndarray | None = None,
        **context: Any,
    ) -> np.ndarray:
        """Report (and, as ``policy`` says, replace) the kernels whose residual is large.

        Raises
        ------
        ValueError
            With ``policy="raise"``, for an answer that fails the check.
        """
        x = inputs[-1]
        if first is None:
            guess = coarse_guess(*normalized) if guess is None else guess
            first = guess.prolonged_kernels(x.size)
        # [kernel check]
        # the residuals of the kernel equations (the mean speed's unit, relative to the
        # kernels' size) of the answer and of the coarse solve it corrects; no solve
        lam, mu, c1, c2, q = normalized
        residual, start = (
            kernel_residual_2x2(k[:, 0], k[:, 1], lam, mu, c1, c2, q, x).relative
            for k in (output, first)
        )
        allowed = np.maximum(RESIDUAL_GROWTH * start, RESIDUAL_FLOOR)
        flagged = np.flatnonzero(~(residual <= allowed))
        # [end kernel check]
        if flagged.size == 0:
            return output
        worst = int(flagged[np.argmax(residual[flagged] / allowed[flagged])])
        message = (
            f"{self.name}: {flagged.size} of {len(output)} kernel pair(s) fail the residual "
            f"check (worst: plant {worst}, relative residual {residual[worst]:.3g} of the kernel "
            f"equations, allowed {allowed[worst]:.3g}: {RESIDUAL_GROWTH:g} times that of the "
            "coarse solve it corrects)"
        )
        return apply_policy(
            message, policy, output, flagged, lambda: self._solver(inputs[:-1], x, flagged),
            replacement="the solver's kernels (solve_2x2_kernels)", noun="kernels",
            stacklevel=CHECK_STACKLEVEL,
        )


@dataclass
class Gain2x2Operator(Coeffs2x2Operator):
    """``coeffs_to_gain2x2``: the gains ``(K_vu(1, .), K_vv(1, .))``, each ``(n,)`` or
    ``(batch, n)`` on the caller's grid, checked against a coarse extrapolated solve.

    Why this check. Gains alone satisfy no equation of their own: the kernel equations
    involve ``K_x`` on the last row, which the gains do not carry, and the two boundary
    relations that the last row meets (``K_vu(1, 1) = -c2(1) / (lam(1) + mu(1))`` and
    ``K_vv(1, 0) = q lam(0) / mu(0) K_vu(1, 0)``) are two numbers, blind to an error
    in between. What the gain-only theorem of Vazquez and Krstic needs is the size of the
    gains' error itself (it enters the closed loop as a perturbation of the boundary
    condition ``beta(1) = 0``, and
    :func:`~nobackstep_tutorial.hyperbolic2x2.robustness.gain_margin_2x2` bounds it). So
    the check measures it: against the Richardson
    extrapolation of the two coarse solves the answer corrects (21 and 11 points; fourth
    order where the kernels are smooth), interpolated to the caller's grid
    (:func:`reference_gains`). The reference's own error is estimated by that of the finer
    solve; an answer is reported when its relative L2 distance from the reference exceeds
    :data:`GAIN_TOLERANCE_2X2` plus that estimate, so that a correct answer is not reported
    for the reference's fault, and an answer off by more than twice the operator's target
    plus the reference's error is. The check reuses the answer's coarse solves: it costs
    no solve of its own.
    """

    operator_kind: ClassVar[str] = "gain2x2"

    def check_answers(
        self,
        inputs: tuple[np.ndarray, ...],
        output: np.ndarray,
        policy: str,
        normalized: tuple[np.ndarray, ...] = (),
        guess: CoarseGuess | None = None,
        **context: Any,
    ) -> np.ndarray:
        """Report (and, as ``policy`` says, replace) the gains far from their reference.

        Raises
        ------
        ValueError
            With ``policy="raise"``, for an answer that fails the check.
        """
        x = inputs[-1]
        # [gain check]
        # the coarse guess's solve and one on half its points, extrapolated, and the
        # extrapolation's estimated error
        reference, reference_error = reference_gains(*normalized, x, guess)
        distance = pair_errors(output, reference)
        allowed = GAIN_TOLERANCE_2X2 + reference_error
        flagged = np.flatnonzero(~(distance <= allowed))
        # [end gain check]
        if flagged.size == 0:
            return output
        worst = int(flagged[np.argmax(distance[flagged] - allowed[flagged])])
        message = (
            f"{self.name}: {flagged.size} of {len(output)} gain pair(s) fail the check (worst: "
            f"plant {worst}, relative L2 distance {distance[worst]:.3g} from the extrapolated "
            f"coarse solve, allowed {GAIN_TOLERANCE_2X2:.3g} plus its estimated error "
            f"{reference_error[worst]:.3g})"
        )
        return apply_policy(
            message, policy, output, flagged, lambda: self._solver(inputs[:-1], x, flagged),
            replacement="the solver's gains (solve_2x2_kernels, gains_only=True)",
            noun="gains", stacklevel=CHECK_STACKLEVEL,
        )
