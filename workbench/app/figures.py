"""The viewer's figures (matplotlib, no pyplot): the match map and the signature.

:func:`match_map_figure` draws the candidates' match values over (theta, phi)
in degrees like the paper's Fig. 7, cropped to the candidates (the part of the
LoS sphere inside the room), with the estimate, the numbered alternatives and
the truth marked. :func:`signature_figure` draws the measured and the predicted
signature. Both return a :class:`matplotlib.figure.Figure`; :func:`to_rgb` and
:func:`to_png` render one. Figures are built on the Agg canvas directly, so
they can be made on any thread.
"""

from __future__ import annotations

import functools
import io
import typing
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from . import state

__all__ = ["Mark", "match_map_figure", "signature_figure", "to_rgb", "to_png"]


@functools.cache
def _cmap() -> ListedColormap:
    """The viewer's viridis, sampled (the 3D sphere uses the same stops); NaN grey."""
    rgb = state.colormap(np.linspace(0.0, 1.0, 256), vmin=0.0, vmax=1.0) / 255.0
    return typing.cast(ListedColormap,
                       ListedColormap(rgb).with_extremes(bad=tuple(state.GREY / 255.0)))


@dataclass(frozen=True)
class Mark:
    """A point drawn on the match map: angles in rad, a label and a marker style."""

    theta: float
    phi: float
    label: str
    kind: str  # "estimate", "alternative" or "truth"


_STYLE = {"estimate": dict(marker="+", color="white", markersize=14, mew=2.5),
          "alternative": dict(marker="D", color="#ff8c00", markersize=7, mew=1.5,
                              markerfacecolor="none"),
          "truth": dict(marker="x", color="#dc00c8", markersize=11, mew=2.5)}


def match_map_figure(theta: ArrayLike, phi: ArrayLike, values: ArrayLike, *, step_rad: float,
                     vmin: float, vmax: float, scale_label: str, marks: Sequence[Mark] = (),
                     size_px: tuple[int, int] = (400, 330), dpi: int = 100) -> Figure:
    """The match map: values (N,) of the candidates at angles theta, phi (N,) rad.

    One pixel of ``step_rad`` per grid cell; the axes span the candidates only
    (the sphere inside the room); cells of the rectangle without a candidate
    (outside the room) are grey, and the caption says so.
    """
    grid, (p0, p1, t0, t1) = state.heatmap_grid(theta, phi, values, step_rad=step_rad)
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.15, 0.27, 0.68, 0.63))
    half = 0.5 * step_rad
    # grid rows are theta, columns phi: theta on x, phi on y as in the paper's Fig. 7
    extent = tuple(np.degrees([t0 - half, t1 + half, p0 - half, p1 + half]))
    im = ax.imshow(np.ma.masked_invalid(grid.T), origin="lower", extent=extent, aspect="auto",
                   cmap=_cmap(), vmin=vmin, vmax=vmax, interpolation="nearest")
    ax.set_xlabel("azimuth θ (deg)")
    ax.set_ylabel("elevation φ (deg)")
    ax.tick_params(labelsize=8)
    for m in marks:
        style = _STYLE.get(m.kind, _STYLE["alternative"])
        x, y = np.degrees(m.theta), np.degrees(m.phi)
        ax.plot([x], [y], linestyle="none", **style)  # type: ignore[arg-type]
        below = m.kind == "truth"  # the truth is often next to the estimate
        ax.annotate(m.label, (x, y), xytext=(6, -13 if below else 5), textcoords="offset points",
                    fontsize=8,
                    color=style["color"], fontweight="bold",
                    bbox=dict(boxstyle="round,pad=0.1", fc=(0, 0, 0, 0.45), ec="none"))
    cax = fig.add_axes((0.85, 0.27, 0.03, 0.63))
    cb = fig.colorbar(im, cax=cax)
    cb.ax.tick_params(labelsize=7)
    fig.text(0.02, 0.02, scale_label + "\ngrey: no candidate (outside the room)\n"
             "+ estimate, ◇ alternatives (numbered), × truth", fontsize=7, va="bottom")
    return fig


def signature_figure(distance_m: ArrayLike, predicted: ArrayLike,
                     measured: ArrayLike | None = None, *, title: str = "",
                     size_px: tuple[int, int] = (800, 400), dpi: int = 100) -> Figure:
    """The predicted (and the measured) signature over path length d (m)."""
    d = np.asarray(distance_m, dtype=float).reshape(-1)
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if measured is not None:
        ax.plot(d, np.asarray(measured, float).reshape(-1), color="#444444", lw=1.2,
                label="measured")
    ax.plot(d, np.asarray(predicted, float).reshape(-1), color="#d62728", lw=1.2,
            label="predicted")
    ax.set_xlabel("path length d (m)")
    ax.set_ylabel("compensated envelope (unit RMS)")
    if title:
        ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def to_rgb(fig: Figure) -> np.ndarray:
    """The figure rendered: (H, W, 3) uint8."""
    canvas = fig.canvas
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()  # type: ignore[attr-defined]


def to_png(fig: Figure) -> bytes:
    """The figure as PNG bytes."""
    with io.BytesIO() as buf:
        fig.savefig(buf, format="png")
        return buf.getvalue()
