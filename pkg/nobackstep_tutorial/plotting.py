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


def block_diagram(
    ax: Axes,
    blocks: dict[str, tuple],
    edges: list[tuple[str, str]],
    *,
    size: tuple[float, float] = (0.16, 0.16),
    colors: dict[str, str] | None = None,
) -> None:
    """Draw a network diagram: rounded boxes joined by arrows, in the book's palette.

    Parameters
    ----------
    ax : matplotlib axes
        Target; its axis is switched off and its limits set to the unit square.
    blocks : dict
        ``name -> (x, y, text)`` or ``(x, y, text, width, height)``: box centres (and sizes)
        in axes coordinates (0 to 1) and labels (mathtext allowed, ``\\n`` breaks lines).
    edges : list of (str, str)
        Arrows from one block's name to another's, drawn between the facing box sides.
    size : (float, float)
        Default box width and height.
    colors : dict, optional
        ``name -> colour`` of a box; the default is the palette's first colour (drawn as
        a light tint with a solid edge).
    """
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    palette = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    colors = colors or {}
    geometry = {}
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.axis("off")
    for name, spec in blocks.items():
        cx, cy, text = spec[:3]
        width, height = spec[3:5] if len(spec) == 5 else size
        geometry[name] = (cx, cy, width, height)
        face = colors.get(name, palette[0])
        for fill, alpha in ((True, 0.18), (False, 1.0)):
            ax.add_patch(
                FancyBboxPatch(
                    (cx - width / 2, cy - height / 2),
                    width,
                    height,
                    boxstyle="round,pad=0.005,rounding_size=0.015",
                    facecolor=face if fill else "none",
                    edgecolor="none" if fill else face,
                    alpha=alpha,
                    linewidth=1.2,
                    transform=ax.transAxes,
                )
            )
        ax.text(cx, cy, text, ha="center", va="center", fontsize=8, transform=ax.transAxes)
    for start, end in edges:
        x0, y0, w0, h0 = geometry[start]
        x1, y1, w1, h1 = geometry[end]
        if abs(x1 - x0) > (w0 + w1) / 2:  # side by side: join right and left sides
            direction = np.sign(x1 - x0)
            tail, head = (x0 + direction * w0 / 2, y0), (x1 - direction * w1 / 2, y1)
        else:  # stacked: join top and bottom
            direction = np.sign(y1 - y0)
            tail, head = (x0, y0 + direction * h0 / 2), (x1, y1 - direction * h1 / 2)
        ax.add_patch(
            FancyArrowPatch(
                tail,
                head,
                arrowstyle="-|>",
                mutation_scale=10,
                linewidth=1.0,
                color="0.25",
                shrinkA=1,
                shrinkB=1,
                transform=ax.transAxes,
            )
        )
