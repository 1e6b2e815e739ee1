"""The paper's plant: the transport PDE ``u_t = u_x + beta(x) u(0, t)``, ``u(1, t) = U(t)``.

Chapters 1 to 5 and 7 build on these modules (torch-free except the two that say so):

* ``kernels``: the kernel solvers (trapezoid, Richardson, series, rectangle);
  ``laplace``: Laplace transforms on the grid, for closed-form kernels;
  ``published``: the published code's loops, transcribed;
* ``simulate``: the closed-loop simulator; ``loop_resolution``: whether a grid resolves a
  loop; ``observer``: the outlet observer; ``feedback``: the feedback law and its Lipschitz
  constant;
* ``bounds``, ``lipschitz`` (torch), ``torch_kernels`` (torch): the paper's bounds and the
  kernel operator's Lipschitz constant; ``spectrum``, ``stability``, ``margin``: the
  closed-loop spectrum, certificates under an approximate kernel, the stability margin;
* ``ball``: the ball of plants the learned operators are trained on; ``check``: the run-time
  check of a kernel and the warn / fallback / raise policy of every learned operator.
"""
