"""Update laws for the estimate ``beta_hat`` of the adaptive loop, one time step at a time.

The plant ``u_t = u_x + beta(x) u(0, t)`` has an unknown ``beta``; the controller uses the
kernel of an estimate ``beta_hat(x, t)``. Two laws are offered, both with a projection that
keeps the estimate in the ball ``||beta_hat||_inf <= B``:

``PassiveIdentifier`` (the modular design)
    An observer-like copy of the plant driven by the estimate,

        u_hat_t = u_hat_x + beta_hat u(0) + gamma0 (u - u_hat) u(0)^2,   u_hat(1) = U,

    and the update ``beta_hat_t = gamma Proj[(u - u_hat) u(0)]``. Observer and update are
    integrated together by the trapezoid rule along the characteristics (exact transport for
    ``dt = dx``); the two trapezoid equations are linear in the new values at each point and
    are solved in closed form, so the step is second order at no extra cost.
``LyapunovLaw`` (the Lyapunov design)
    ``beta_hat_t = gamma Proj[tau w(0) / (1 + ||w||_c^2)]`` with ``w = u - k_hat * u`` and
    ``tau(y) = e^{cy} w(y) - integral_y^1 e^{cx} k_hat(x - y) w(x) dx``, the function that
    cancels the estimation-error term of the Lyapunov functional
    ``V = ln(1 + ||w||_c^2) / 2 + ||beta - beta_hat||^2 / (2 gamma)``. Integrated by the
    explicit second-order Adams-Bashforth rule, which needs the kernel at the current step
    only (one kernel per step).

Both laws share the interface the simulator drives: ``advance(u_new)`` returns the estimate at
the new time from the new interior state, and ``commit(u_new, kernel)`` records the new state
(its boundary value set) and the kernel used with it.
"""

from __future__ import annotations

import numpy as np

from ..grids import FloatArray, convolve, integrate
from ..transport.simulate import upwind_interpolation


def project_to_ball(beta_hat: FloatArray, bound: float) -> FloatArray:
    """Project ``beta_hat`` (in place) onto the sup-norm ball ``|beta_hat(x)| <= bound``.

    The sup-norm ball is the box ``[-bound, bound]`` at every grid point, and the nearest
    point of a box is the pointwise clip. Applied after each step, it is the discrete form of
    the projection operator, which stops the update at a point where the estimate is on the
    boundary and the update points outward.

    Returns
    -------
    ndarray
        ``beta_hat`` itself, clipped.
    """
    return np.clip(beta_hat, -bound, bound, out=beta_hat)


class FootInterpolation:
    """Values at the feet ``x_i + dt`` of the characteristics, ``i < n - 1``.

    The quadratic upwind interpolation of :mod:`nobackstep_tutorial.transport.simulate`. When
    ``dt = dx`` (up to rounding) the feet are the grid points ``x_{i+1}`` and the interpolation
    is a plain shift, which is what is computed then.
    """

    def __init__(self, n: int, courant: float) -> None:
        self.shift = abs(courant - 1.0) < 1e-12
        starts, self.weights = upwind_interpolation(n, courant)
        self.stencil = starts[:, None] + np.arange(3)

    def __call__(self, values: FloatArray) -> FloatArray:
        """``values`` (shape (n,)) at the n - 1 feet."""
        if self.shift:
            return values[1:]
        return np.einsum("ij,ij->i", self.weights, values[self.stencil])


class PassiveIdentifier:
    """The passive identifier and its update law, stepped by the trapezoid rule.

    Parameters
    ----------
    u0 : ndarray, shape (n,)
        Initial plant state (the observer starts from it: ``u_hat(x, 0) = u0``).
    beta_hat0 : ndarray, shape (n,)
        Initial estimate, inside the ball.
    dt, h : float
        Time step and grid spacing.
    gain : float
        Adaptation gain ``gamma >= 0``.
    damping : float
        Observer damping ``gamma0 >= 0`` (the ``u(0)^2`` term).
    bound : float
        Radius ``B`` of the projection ball.
    """

    name = "passive"

    def __init__(
        self,
        u0: FloatArray,
        beta_hat0: FloatArray,
        dt: float,
        h: float,
        *,
        gain: float,
        damping: float,
        bound: float,
    ) -> None:
        self.feet = FootInterpolation(u0.size, dt / h)
        self.dt, self.gain, self.damping, self.bound = dt, gain, damping, bound
        self.u = u0.copy()
        self.u_hat = u0.copy()
        self.beta_hat = beta_hat0.copy()

    def advance(self, u_new: FloatArray) -> FloatArray:
        """The estimate at the new time, from the new plant state (interior and outlet).

        Along the characteristic ending at ``x_i``, the trapezoid rule gives, with
        ``a = u_new(0)``, ``e = u - u_hat`` and primes for new values,

            u_hat'_i = T_i + dt/2 [S(x_i + dt) + beta_hat'_i a + gamma0 e'_i a^2],
            beta_hat'_i = R_i + dt/2 gamma e'_i a,

        where ``T`` is the transported old observer state, ``S`` the old source and ``R`` the
        old half of the update. Substituting ``u_hat' = u' - e'`` leaves one linear equation
        for ``e'_i``. The last point is the inlet, where ``e = 0`` and nothing changes.
        """
        half = self.dt / 2
        outlet_old, outlet = self.u[0], u_new[0]
        error_old = self.u - self.u_hat
        source_old = self.beta_hat * outlet_old + self.damping * error_old * outlet_old**2
        transported = self.feet(self.u_hat) + half * self.feet(source_old)
        rate_old = self.beta_hat + half * self.gain * error_old * outlet_old
        error = (u_new[:-1] - transported - half * outlet * rate_old[:-1]) / (
            1.0 + half * outlet**2 * (self.damping + self.gain * half)
        )
        beta_hat = rate_old.copy()
        beta_hat[:-1] += half * self.gain * error * outlet
        self._error = error
        self.beta_hat = project_to_ball(beta_hat, self.bound)
        return self.beta_hat

    def commit(self, u_new: FloatArray, kernel: FloatArray) -> None:
        """Record the new plant state (boundary value set) and the observer with it."""
        u_hat = np.empty_like(u_new)
        u_hat[:-1] = u_new[:-1] - self._error
        u_hat[-1] = u_new[-1]  # the observer is driven by the same boundary input U
        self.u, self.u_hat = u_new, u_hat


class LyapunovLaw:
    """The Lyapunov-design update law, stepped by the Adams-Bashforth rule of order two.

    Parameters
    ----------
    u0 : ndarray, shape (n,)
        Initial plant state.
    beta_hat0 : ndarray, shape (n,)
        Initial estimate, inside the ball.
    kernel0 : ndarray, shape (n,)
        Kernel used at ``t = 0``.
    dt, h : float
        Time step and grid spacing.
    gain : float
        Adaptation gain ``gamma >= 0``.
    weight : float
        Exponential weight ``c > 0`` of the norm ``||w||_c^2 = integral e^{cx} w^2``.
    bound : float
        Radius ``B`` of the projection ball.
    """

    name = "lyapunov"

    def __init__(
        self,
        u0: FloatArray,
        beta_hat0: FloatArray,
        kernel0: FloatArray,
        dt: float,
        h: float,
        *,
        gain: float,
        weight: float,
        bound: float,
        x: FloatArray,
    ) -> None:
        self.dt, self.h, self.gain, self.bound = dt, h, gain, bound
        self.exp_weight = np.exp(weight * x)
        self.u, self.kernel = u0.copy(), kernel0
        self.beta_hat = beta_hat0.copy()
        self.previous_rate: FloatArray | None = None

    def rate(self, u: FloatArray, kernel: FloatArray) -> FloatArray:
        """The unprojected update ``gamma tau w(0) / (1 + ||w||_c^2)`` at one state.

        ``tau`` needs a correlation, ``integral_y^1 k(x - y) g(x) dx``; reversed in ``x`` it
        is the convolution ``(k * g(1 - .))(1 - y)``, computed with the trapezoid rule.
        """
        w = u - convolve(kernel, u, self.h)
        weighted = self.exp_weight * w
        tau = weighted - convolve(kernel, weighted[::-1], self.h)[::-1]
        norm = float(integrate(weighted * w, self.h))
        return self.gain * w[0] / (1.0 + norm) * tau

    def advance(self, u_new: FloatArray) -> FloatArray:
        """The estimate at the new time: ``beta_hat + dt (3/2 F_n - 1/2 F_{n-1})``, projected.

        The first step is an Euler step. ``u_new`` is not needed: the rule is explicit.
        """
        rate = self.rate(self.u, self.kernel)
        step = rate if self.previous_rate is None else 1.5 * rate - 0.5 * self.previous_rate
        self.previous_rate = rate
        self.beta_hat = project_to_ball(self.beta_hat + self.dt * step, self.bound)
        return self.beta_hat

    def commit(self, u_new: FloatArray, kernel: FloatArray) -> None:
        """Record the new plant state (boundary value set) and the kernel used with it."""
        self.u, self.kernel = u_new, kernel
