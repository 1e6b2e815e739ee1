"""Adaptive control of the transport PDE with an unknown ``beta`` (Chapter 7).

* ``laws``: the update laws (passive identifier, Lyapunov design) and the projection;
* ``kernel_maps``: the kernel of the current estimate, from the solver or a learned
  operator, checked at run time;
* ``loop``: the adaptive loop, plant, estimator and controller stepped together.
"""
