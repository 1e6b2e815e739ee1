"""The book's figure style and the helpers that draw the paper's recurring panels."""

from __future__ import annotations

from importlib.resources import files

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from .simulate import Trajectory

STYLE = files("nobackstep_tutorial") / "nobackstep.mplstyle"


def use_book_style() -> None:
    """Apply the book's matplotlib style (colour-blind safe palette, light grid)."""
    plt.style.use(str(STYLE))


def surface(ax: Axes, trajectory: Trajectory, *, title: str = "", stride: int | None = None):
    """Draw ``u(x, t)`` of a trajectory as a 3-D surface, as in the paper's state figures.

    Parameters
    ----------
    ax : matplotlib 3-D axes
        Created with ``projection="3d"``.
    trajectory : Trajectory
        The simulation to draw.
    title : str
        Panel title.
    stride : int, optional
        Subsampling of the time axis; by default about 120 rows are drawn.

    Returns
    -------
    The surface artist.
    """
    step = stride or max(1, trajectory.t.size // 120)
    space = max(1, trajectory.x.size // 120)
    t_grid, x_grid = np.meshgrid(trajectory.t[::step], trajectory.x[::space], indexing="ij")
    artist = ax.plot_surface(
        x_grid,
        t_grid,
        trajectory.u[::step, ::space],
        cmap="viridis",
        linewidth=0,
        antialiased=False,
        rcount=120,
        ccount=120,
    )
    ax.set_xlabel("$x$")
    ax.set_ylabel("$t$")
    ax.set_zlabel("$u$")
    ax.view_init(elev=28, azim=-125)
    if title:
        ax.set_title(title)
    return artist


def reference_slope(ax: Axes, n: np.ndarray, anchor: float, order: float, label: str) -> None:
    """Draw a dashed line ``anchor * (n / n[0])^(-order)`` on a log-log axis."""
    ax.loglog(n, anchor * (n / n[0]) ** (-order), "k--", linewidth=0.8, alpha=0.6)
    ax.annotate(
        label,
        (n[-1], anchor * (n[-1] / n[0]) ** (-order)),
        fontsize=8,
        xytext=(4, 0),
        textcoords="offset points",
        va="center",
    )
