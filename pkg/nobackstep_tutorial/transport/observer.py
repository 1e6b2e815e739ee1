"""Output feedback (Remark 1 of the paper): an observer driven by the outlet value only.

The observer copies the plant with the measured outlet in place of the unknown one,

    u_obs_t = u_obs_x + beta(x) y(t),    u_obs(1, t) = U(t),    y(t) = u(0, t),

so the error ``e = u - u_obs`` obeys ``e_t = e_x``, ``e(1, t) = 0`` and vanishes for
``t >= 1``. Along characteristics the observer has an explicit solution,

    u_obs(x, t) = U(t + x - 1) + integral_{t+x-1}^t beta(t + x - tau) y(tau) dtau,  t + x >= 1,

and ``u_obs(x, t) = u_obs_0(x + t) + integral_0^t beta(t + x - tau) y(tau) dtau`` before. Both
are one formula if the control history is extended to negative times by
``U(tau) = u_obs_0(1 + tau)`` and the outlet history by ``y(tau) = 0``.

:class:`OutletObserver` keeps the two histories and evaluates that formula with the
trapezoid rule in ``tau``. The observer-based control ``U = (k_hat * u_obs)(1)`` is then a
fixed linear combination of the last ``1 / dt`` controls and outlet values, whose weights are
computed once: each step costs ``O(n)``, and nothing but ``u(0, t)`` and past controls is
used.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ..grids import FloatArray, check_grid, check_values, trapezoid_weights
from ..validation import check_allocation, real_number


class OutletObserver:
    """Observer-based backstepping controller from the outlet measurement ``u(0, t)``.

    Use it as the ``controller`` of :func:`~nobackstep_tutorial.transport.simulate.simulate`: it
    reads only
    ``u[0]`` of the state it is given.

    Parameters
    ----------
    beta : array_like, shape (n,)
        Recirculation coefficient (known to the observer).
    x : array_like, shape (n,)
        Uniform grid of ``beta`` and ``kernel_hat``.
    kernel_hat : array_like, shape (n,)
        Feedback kernel applied to the estimate.
    dt : float, optional
        Time step of the simulation that calls it (default: the grid spacing). ``1 / dt``
        must be an integer: the delay line spans exactly one time unit.
    initial_guess : array_like, shape (n,), optional
        The observer's initial state ``u_obs_0`` (default zero).
    initial_outlet : float, optional
        ``y(0)``, which a simulation does not pass to its controller; by default the first
        measurement is used in its place (it matters only for ``t < 1``).

    Raises
    ------
    ValueError
        For a bad grid, mismatched arrays, ``1 / dt`` not an integer, or calls that are not
        at consecutive steps ``dt, 2 dt, ...``.
    """

    def __init__(
        self,
        beta: ArrayLike,
        x: ArrayLike,
        kernel_hat: ArrayLike,
        *,
        dt: float | None = None,
        initial_guess: ArrayLike | None = None,
        initial_outlet: float | None = None,
    ) -> None:
        grid, h = check_grid(x)
        b = check_values(beta, grid, "beta")
        k_hat = check_values(kernel_hat, grid, "kernel_hat")
        if b.ndim != 1 or k_hat.ndim != 1:
            raise ValueError("OutletObserver takes one beta and one kernel of shape (n,)")
        step = h if dt is None else real_number(dt, "dt", positive=True)
        lags = round(1.0 / step) if math.isfinite(1.0 / step) else 0
        if lags < 2 or abs(lags * step - 1.0) > 1e-9:
            raise ValueError(f"1 / dt must be an integer of at least 2, got dt = {dt}")
        check_allocation(
            (lags + 1, lags + 1), f"the observer's delay line (dt = {step:.3g})", "use a larger dt"
        )
        guess = (
            np.zeros_like(grid)
            if initial_guess is None
            else check_values(initial_guess, grid, "initial_guess")
        )
        if guess.ndim != 1:
            raise ValueError(f"initial_guess must have shape {grid.shape}, got {guess.shape}")
        if initial_outlet is not None:
            initial_outlet = real_number(initial_outlet, "initial_outlet")
        self.dt = 1.0 / lags
        self.lags = lags
        # The delay line: positions xi_i = i dt, i = 0..N (N = lags).
        self.xi = np.linspace(0.0, 1.0, lags + 1)
        self._beta = np.interp(self.xi, grid, b)
        self._guess = np.interp(self.xi, grid, guess)
        self._initial_outlet = initial_outlet
        k_lag = np.interp(self.xi, grid, k_hat)
        weights = trapezoid_weights(lags + 1, self.dt)
        # U term: lag l multiplies U(t - l) with weight w_{N-l} k_hat(l dt).
        self._control_weights = weights[::-1] * k_lag
        self._outlet_weights, self._first_outlet_weights = self._outlet_gains(k_lag, weights)
        self.reset()

    def _outlet_gains(
        self, k_lag: FloatArray, weights: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Weights of the outlet history in the control, for ``t >= 1`` and for ``y(0)``.

        ``g_j = dt sum_{i <= N - j} w_i k_hat(1 - xi_i) c_ij beta(xi_i + j dt)``, with the
        trapezoid end weights ``c_ij = 1/2`` at ``j = 0`` and ``j = N - i``. Before ``t = 1``
        the measurement ``y(0)`` is the end of every integration interval that reaches it,
        so its weight at lag ``j`` is the same sum with ``c_ij = 1/2`` throughout.
        """
        n = self.lags
        i = np.arange(n + 1)[:, None]
        j = np.arange(n + 1)[None, :]
        inside = (i + j <= n) & (i < n)  # at x = 1 the integral has zero length
        ends = np.where((j == 0) | (i + j == n), 0.5, 1.0)
        beta_shift = self._beta[np.minimum(i + j, n)]
        rows = weights * k_lag[::-1]
        gains = self.dt * (rows @ np.where(inside, ends * beta_shift, 0.0))
        first = self.dt * (rows @ np.where(inside, 0.5 * beta_shift, 0.0))
        return gains, first

    def reset(self) -> None:
        """Forget the histories (back to time 0)."""
        n = self.lags
        self._step = 0
        self._controls = np.zeros(2 * n + 2)
        self._controls[: n + 1] = self._guess  # U(tau) = u_obs_0(1 + tau), tau in [-1, 0]
        self._outlets = np.zeros(2 * n + 2)
        self._outlets[n] = np.nan if self._initial_outlet is None else self._initial_outlet

    def _grow(self) -> None:
        if self.lags + self._step + 1 >= self._controls.size:
            self._controls = np.concatenate([self._controls, np.zeros(self._controls.size)])
            self._outlets = np.concatenate([self._outlets, np.zeros(self._outlets.size)])

    def __call__(self, t: float, u: FloatArray) -> float:
        """Record ``y = u[0]`` at time ``t`` and return ``U(t) = (k_hat * u_obs)(1)``."""
        step = self._step + 1
        if abs(t - step * self.dt) > 1e-9 * max(1.0, t):
            raise ValueError(
                f"the observer expects the next step t = {step * self.dt:.6g}, got t = {t:.6g}"
                " (call reset() to start over)"
            )
        self._grow()
        now = self.lags + step  # array index of time t
        self._outlets[now] = float(u[0])
        if np.isnan(self._outlets[self.lags]):
            self._outlets[self.lags] = float(u[0])
        past_controls = self._controls[now - self.lags : now][::-1]  # lags 1..N
        control = float(self._control_weights[1:] @ past_controls)
        control += self._control_weights[0] * self._controls[now - 1]  # u_obs(1) ~ U(t - dt)
        control += float(self._outlet_weights @ self._outlets[now - self.lags : now + 1][::-1])
        if step < self.lags:  # y(0) ends the integration interval: trapezoid weight 1/2
            correction = self._first_outlet_weights[step] - self._outlet_weights[step]
            control += correction * self._outlets[self.lags]
        self._controls[now] = control
        self._step = step
        return control

    @property
    def time(self) -> float:
        """Time of the last measurement."""
        return self._step * self.dt

    def estimate(self, t: float | None = None) -> FloatArray:
        """The observer state ``u_obs(xi, t)`` on ``xi`` at a past step (default: last).

        Evaluates the explicit solution with the trapezoid rule along each characteristic,
        ``O(n^2)``; ``u_obs(1, t) = U(t)``.
        """
        step = self._step if t is None else round(t / self.dt)
        if not 0 <= step <= self._step:
            raise ValueError(f"no observer state at t = {t}: measured up to t = {self.time}")
        n = self.lags
        now = n + step
        outlets = self._outlets[now - n : now + 1][::-1]  # lags 0..N
        state = np.empty(n + 1)
        for i in range(n + 1):
            span = min(n - i, step)  # the interval [max(0, t + xi - 1), t], in steps
            values = self._beta[i : i + span + 1] * outlets[: span + 1]
            integral = self.dt * (values.sum() - 0.5 * (values[0] + values[-1])) if span else 0.0
            state[i] = self._controls[now - (n - i)] + integral
        return state
