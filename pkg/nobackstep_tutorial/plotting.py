"""The book's figure style, the helpers that draw the paper's recurring panels, and the
interactive kernel explorer."""

from __future__ import annotations

import base64
import io
from collections.abc import Callable, Sequence
from importlib.resources import files
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from .grids import FloatArray, check_grid
from .plants import PAPER_AMPLITUDE, chebyshev_beta
from .transport.kernels import solve_kernel
from .transport.simulate import Trajectory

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


def show_triangle(ax: Axes, x: ArrayLike, values: ArrayLike, title: str, cmap: str = "viridis"):
    """Draw a function on the triangle ``0 <= y <= x <= 1`` as a 3-D surface (blank above it).

    Parameters
    ----------
    ax : matplotlib 3-D axes
        Created with ``projection="3d"``.
    x : array_like, shape (n,)
        The grid of both coordinates.
    values : array_like, shape (n, n)
        ``values[i, j]`` at ``(x_i, x_j)``, such as a PIDE kernel ``k(x, y)`` or its ``f``;
        the entries above the diagonal are not drawn.
    title : str
        Panel title.
    cmap : str
        Colour map.

    Returns
    -------
    The surface artist.
    """
    grid, _ = check_grid(x)
    X, Y = np.meshgrid(grid, grid, indexing="ij")  # noqa: N806 (the coordinates x and y)
    masked = np.where(Y <= X, np.asarray(values, dtype=np.float64), np.nan)
    artist = ax.plot_surface(X, Y, masked, cmap=cmap, linewidth=0, antialiased=False)
    ax.set_xlabel("$x$")
    ax.set_ylabel("$y$")
    ax.view_init(elev=28, azim=-125)
    ax.set_title(title)
    return artist


def heatmap(
    ax: Axes,
    trajectory: Trajectory,
    *,
    title: str = "",
    colorbar: bool = True,
    limit: float | None = None,
):
    """Draw ``u(x, t)`` of a trajectory as a heat map over ``(x, t)``, every grid value shown.

    A surface of a state with a jump (an initial state that does not match the first
    control value leaves one along the characteristic ``x + t = 1``) shows picket-fence
    artefacts when subsampled; a heat map shows the jump as a sharp line.

    Parameters
    ----------
    ax : matplotlib axes
        Ordinary (2-D) axes.
    trajectory : Trajectory
        The simulation to draw.
    title : str
        Panel title.
    colorbar : bool, default True
        Add a colour bar for ``u`` beside the panel.
    limit : float, optional
        The colour scale is symmetric, ``[-limit, limit]``; by default the largest ``|u|``.

    Returns
    -------
    The image artist.
    """
    bound = float(np.max(np.abs(trajectory.u))) if limit is None else float(limit)
    image = ax.imshow(
        trajectory.u,
        origin="lower",
        aspect="auto",
        interpolation="nearest",
        extent=(trajectory.x[0], trajectory.x[-1], trajectory.t[0], trajectory.t[-1]),
        cmap="RdBu_r",
        vmin=-bound,
        vmax=bound,
    )
    ax.set_xlabel("$x$")
    ax.set_ylabel("$t$")
    ax.grid(False)
    if colorbar:
        ax.figure.colorbar(image, ax=ax, label="$u(x, t)$", shrink=0.9)
    if title:
        ax.set_title(title)
    return image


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


class KernelExplorer:
    """A slider over ``gamma`` showing ``beta``, its kernel ``k`` and, optionally, ``k_hat``.

    Made by :func:`kernel_explorer`. Displayed in a live Jupyter kernel it is an ipywidget:
    a slider and a picture redrawn for every ``gamma``. Everywhere else (the HTML book, a
    notebook opened without its kernel) the same output shows its static figure: the curves
    for every value in ``gammas`` at once. Figures are drawn off ``pyplot``, so that nothing
    else is displayed by the inline backend.

    Attributes
    ----------
    x : ndarray, shape (n,)
        The grid of the exact kernel.
    gammas : ndarray, shape (m,)
        The values drawn in the static figure; the slider spans their range.
    operator : callable or None
        A learned operator ``operator(beta) -> k_hat`` on the grid ``operator.x`` (or on
        ``x`` when it has no ``x`` attribute), such as ``load_pretrained("beta_to_k")``.
    amplitude : float
        Amplitude of the Chebyshev family, ``beta = amplitude * cos(gamma * arccos(x))``.
    """

    def __init__(
        self,
        x: FloatArray,
        gammas: FloatArray,
        operator: Callable[[FloatArray], FloatArray] | None,
        amplitude: float,
    ) -> None:
        self.x = x
        self.gammas = gammas
        self.operator = operator
        self.amplitude = amplitude

    def curves(self, gamma: float) -> dict[str, FloatArray]:
        """``beta`` and ``k`` on ``x`` for one ``gamma``; with an operator, also ``k_hat``.

        Returns
        -------
        dict
            ``"beta"``, ``"k"`` (on ``x``); with an operator also ``"x_hat"`` (its grid),
            ``"k_hat"`` and ``"k_on_x_hat"`` (the exact kernel on that grid).
        """
        beta = chebyshev_beta(self.x, gamma, self.amplitude)
        result = {"beta": beta, "k": solve_kernel(beta, self.x, "richardson")}
        if self.operator is not None:
            grid, _ = check_grid(getattr(self.operator, "x", self.x))
            beta_on_grid = chebyshev_beta(grid, gamma, self.amplitude)
            result["x_hat"] = grid
            result["k_hat"] = np.asarray(self.operator(beta_on_grid), dtype=np.float64)
            result["k_on_x_hat"] = solve_kernel(beta_on_grid, grid, "richardson")
        return result

    def figure(self, gammas: Sequence[float] | None = None) -> Figure:
        """Two panels, ``beta`` (left) and the kernels (right), for each of ``gammas``.

        The exact kernel is a solid line, the learned one (if any) a dashed line of the same
        colour; for a single ``gamma`` with an operator the title gives their sup-norm
        distance. By default all of :attr:`gammas` are drawn.
        """
        values = self.gammas if gammas is None else np.atleast_1d(np.asarray(gammas, float))
        fig = Figure(figsize=(7.0, 3.2), layout="constrained")
        left, right = fig.subplots(1, 2)
        for index, gamma in enumerate(values):
            color = f"C{index}"
            curves = self.curves(float(gamma))
            left.plot(self.x, curves["beta"], color=color, label=rf"$\gamma = {gamma:g}$")
            right.plot(self.x, curves["k"], color=color)
            if "k_hat" in curves:
                right.plot(curves["x_hat"], curves["k_hat"], "--", color=color)
                if values.size == 1:
                    error = np.max(np.abs(curves["k_hat"] - curves["k_on_x_hat"]))
                    right.set_title(rf"$\|k - \hat k\|_\infty$ = {error:.2e}")
        left.set(xlabel="$x$", ylabel=r"$\beta(x)$")
        right.set(xlabel="$x$", ylabel="$k(x)$")
        if self.operator is not None:
            right.plot([], [], "k-", label="$k$ (solver)")
            right.plot([], [], "k--", label=r"$\hat k$ (learned)")
        handles = [h for ax in (left, right) for h in ax.get_legend_handles_labels()[0]]
        fig.legend(handles=handles, loc="outside upper center", ncols=len(handles))
        return fig

    def png(self, gammas: Sequence[float] | None = None) -> bytes:
        """:meth:`figure` rendered to PNG bytes."""
        buffer = io.BytesIO()
        self.figure(gammas).savefig(buffer, format="png")
        return buffer.getvalue()

    def widget(self) -> Any:
        """The ipywidget: a ``gamma`` slider above the picture for the chosen ``gamma``."""
        import ipywidgets

        slider = ipywidgets.FloatSlider(
            value=float(self.gammas[0]),
            min=float(self.gammas.min()),
            max=float(self.gammas.max()),
            step=0.05,
            description="gamma",
            continuous_update=False,
        )
        picture = ipywidgets.Image(value=self.png([slider.value]), format="png")

        def redraw(change: dict) -> None:
            picture.value = self.png([change["new"]])

        slider.observe(redraw, names="value")
        return ipywidgets.VBox([slider, picture])

    def _repr_mimebundle_(self, include: Any = None, exclude: Any = None) -> dict[str, Any]:
        data: dict[str, Any] = {"image/png": base64.b64encode(self.png()).decode("ascii")}
        try:
            data.update(self.widget()._repr_mimebundle_())
        except ImportError:  # ipywidgets is a book dependency, not a package one
            pass
        data["text/plain"] = f"KernelExplorer(gammas={self.gammas.tolist()})"
        return data


def kernel_explorer(
    x: ArrayLike,
    gammas: ArrayLike,
    operator: Callable[[FloatArray], FloatArray] | None = None,
    *,
    amplitude: float = PAPER_AMPLITUDE,
) -> KernelExplorer:
    """An interactive view of the Chebyshev family: ``beta``, ``k`` and the learned ``k_hat``.

    Display the result as the last expression of a notebook cell. In a live Jupyter kernel
    it is a slider over ``gamma``; in the HTML book it is a static figure of all ``gammas``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Uniform grid on [0, 1] for ``beta`` and the exact kernel.
    gammas : array_like, shape (m,)
        At least two distinct values; the slider spans their range, the static figure
        draws each of them.
    operator : callable, optional
        ``operator(beta) -> k_hat`` for ``beta`` sampled on ``operator.x``, for example
        ``load_pretrained("beta_to_k")``. Without it only ``beta`` and ``k`` are drawn.
    amplitude : float
        Amplitude of ``beta``.

    Returns
    -------
    KernelExplorer

    Raises
    ------
    ValueError
        For a bad grid, fewer than two distinct or non-finite ``gammas``, a non-finite
        amplitude, or an operator that is not callable.
    """
    grid, _ = check_grid(x)
    values = np.asarray(gammas, dtype=np.float64)
    if values.ndim != 1 or np.unique(values).size < 2:
        raise ValueError(f"gammas must be at least two distinct values, got {gammas!r}")
    if not np.all(np.isfinite(values)):
        raise ValueError("gammas contains non-finite values")
    if not np.isfinite(amplitude):
        raise ValueError("amplitude must be finite")
    if operator is not None and not callable(operator):
        raise ValueError("operator must be callable as operator(beta) -> k_hat")
    return KernelExplorer(grid, values, operator, float(amplitude))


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
