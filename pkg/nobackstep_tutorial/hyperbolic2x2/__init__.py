"""Coupled 2x2 hyperbolic systems, ``u_t + lam u_x = c1 v``, ``v_t - mu v_x = c2 u`` (Chapter 9).

* ``kernels``: the controller kernels' Goursat system, marched along characteristics, and
  the successive approximations of the existence proof;
* ``check``: the residual of any kernel pair on the grid;
* ``simulate``: the plant, open or closed loop, on characteristics;
* ``observer``: the observer from the measurement ``u(1, t)``, its kernels and gains, and
  the output-feedback loop;
* ``robustness``: the window gain of the exact closed loop, and the margin it gives learned
  gains;
* ``examples``: the chapter's coefficients and the linearized Aw-Rascle-Zhang traffic model;
* ``ball``: the ball of normalized plants the learned operators are trained on, its held-out
  families and labels;
* ``coarse``: the coarse solves the learned operators correct.
"""
