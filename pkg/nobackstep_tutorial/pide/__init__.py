"""The PIDE ``u_t = u_x + g(x) u(0, t) + int_0^x f(x, y) u(y, t) dy`` (Chapter 6).

* ``kernels``: the Goursat problem on the triangle, its second-order march and Richardson
  extrapolation; ``coarse``: the coarse Romberg solve that the learned operator corrects;
* ``check``: the residual of any kernel, the run-time check of learned ones;
* ``ball``: the ball of plants ``(g, f)`` and the held-out families;
  ``triangle_functions``: random functions on the triangle;
* ``simulate``: the closed-loop simulator.
"""
