"""Reaction-diffusion, ``u_t = u_xx + lambda(x) u``, ``u(0) = 0``, ``u(1) = U`` (Chapter 8).

* ``kernels``: the kernel's Goursat problem, its box scheme and closed forms;
* ``data``: reaction coefficients and labelled kernel data for the learned operator;
* ``observer``: the anti-collocated and collocated observers;
* ``simulate``: the closed-loop simulator (Crank-Nicolson);
* ``stability``: the certificate of an approximate kernel, on the grid and for the PDE.
"""
