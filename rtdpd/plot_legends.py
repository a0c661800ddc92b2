"""Legends outside the data: under each panel of a grid of fixed margins (the flight plot), or
under the whole figure (the constrained-layout figures).

A legend inside the axes covers whatever flies under it (the first goal's marker, the return
leg's replans); matplotlib's ``loc="best"`` only minimises the overlap. Here every legend sits
in a band of its own below its panel's x label, and the figure grows by exactly the bands'
heights: each legend is measured once (a handful of texts, not the whole layout), its columns
reduced until it fits its panel's width.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

FONT_PT = 8
#: Inches under an axes for its tick labels and x label, before the legend starts.
XLABEL_IN = 0.5
#: Inches above an axes for its title (the second row's titles sit between the rows).
TITLE_IN = 0.32
PAD_IN = 0.08


@dataclass
class LegendSpec:
    """One panel's legend: its entries, an optional title (a note that must not be missed) and
    the title's colour."""

    ax: Any
    handles: list[Any]
    labels: list[str]
    title: str | None = None
    title_colour: str | None = None
    legend: Any = field(default=None, init=False)


@dataclass(frozen=True)
class GridLayout:
    """A figure of ``rows`` × ``cols`` panels: its width, each panel's height and the margins
    (inches) that do not depend on the legends."""

    width_in: float = 13.0
    axes_height_in: float = 3.56
    top_in: float = 0.63
    left: float = 0.055
    right: float = 0.945
    wspace: float = 0.34  # room for (c)'s twin energy axis and (d)'s label between them

    def slot_width_in(self, cols: int) -> float:
        return self.width_in * (self.right - self.left) / (cols + self.wspace * (cols - 1))


def _renderer(fig: Any) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)  # attaches itself as fig.canvas; no pyplot, no GUI
    return fig.canvas.get_renderer()


def _legend_below(spec: LegendSpec, renderer: Any, width_px: float, dpi: float) -> float:
    """Make the panel's legend, as many columns as fit ``width_px``; its height (inches)."""
    from matplotlib.transforms import ScaledTranslation

    ax = spec.ax
    fig = ax.figure
    below = ax.transAxes + ScaledTranslation(0.0, -XLABEL_IN, fig.dpi_scale_trans)
    n = len(spec.handles)
    for ncol in range(min(n, 4), 0, -1):
        if spec.legend is not None:
            spec.legend.remove()
        spec.legend = ax.legend(spec.handles, spec.labels, loc="upper center", bbox_to_anchor=(0.5, 0.0),
                                bbox_transform=below, fontsize=FONT_PT, ncol=ncol, title=spec.title,
                                title_fontsize=FONT_PT + 1, alignment="left", borderaxespad=0.0)  # fmt: skip
        box = spec.legend.get_window_extent(renderer)
        if box.width <= width_px or ncol == 1:
            break
    if spec.title is not None and spec.title_colour is not None:
        spec.legend.get_title().set_color(spec.title_colour)
    return float(box.height) / dpi


def legends_below_grid(fig: Any, grid: Sequence[Sequence[LegendSpec | None]], layout: GridLayout) -> None:
    """Each panel's legend in a band under its x label; the figure's height and margins set so
    that the bands hold the tallest legend of their row (a row without legends gets no band)."""
    rows, cols = len(grid), max(len(r) for r in grid)
    renderer = _renderer(fig)
    dpi = float(fig.dpi)
    width_px = layout.slot_width_in(cols) * dpi
    bands: list[float] = []
    for row in grid:
        heights = [_legend_below(s, renderer, width_px, dpi) for s in row if s is not None and s.handles]
        bands.append(max(heights) + PAD_IN if heights else 0.0)
    below = [XLABEL_IN + band for band in bands]
    gap = max(below[:-1], default=0.0) + TITLE_IN  # subplots_adjust has one gap for all the rows
    height = layout.top_in + rows * layout.axes_height_in + (rows - 1) * gap + below[-1]
    fig.set_size_inches(layout.width_in, height)
    hspace = gap / layout.axes_height_in
    fig.subplots_adjust(left=layout.left, right=layout.right, bottom=below[-1] / height,
                        top=1.0 - layout.top_in / height, wspace=layout.wspace, hspace=hspace)  # fmt: skip


def legend_below_figure(fig: Any, axes: Sequence[Any], ncol: int = 3, **kwargs: Any) -> Any:
    """One legend for panels that share their entries, under the whole figure (constrained
    layout makes room for it); entries are taken once each, in order of appearance. ``kwargs``
    go to ``Figure.legend`` (``markerscale``, say)."""
    seen: dict[str, Any] = {}
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(label, h)
    if not seen:
        return None
    return fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=min(ncol, len(seen)),
                      fontsize=FONT_PT + 1, **kwargs)  # fmt: skip


def clear_top(ax: Any, band_pt: float, axes_height_in: float) -> None:
    """Raise the top of ``ax`` so that a band of ``band_pt`` points under its top edge (where
    labels are written) is free of what it plots."""
    lo, hi = ax.get_ylim()
    free = 1.0 - band_pt / (72.0 * axes_height_in)
    if free > 0.2 and hi > lo:
        ax.set_ylim(lo, lo + (hi - lo) / free)
