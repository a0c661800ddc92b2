"""A matplotlib Figure of our own and its atomic save: the two things every figure module needs.

matplotlib is an optional extra (``pip install 'rtdpd[plot]'``) and is imported only when a
figure is made, never pyplot: a headless companion computer draws files with no GUI backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rtdpd import files
from rtdpd.errors import PlotError


def new_figure(**kwargs: Any) -> Any:
    """A matplotlib Figure of its own: no pyplot, so no global figure registry to leak into and
    no GUI backend to pick. Laid out by the constrained engine unless ``layout`` says otherwise
    (the flight plot's margins are fixed: measuring every label costs more than drawing)."""
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise PlotError("plotting needs matplotlib: pip install 'rtdpd[plot]'") from exc
    kwargs.setdefault("layout", "constrained")
    return Figure(**kwargs)


def save_figure(fig: Any, path: str | Path) -> None:
    """The figure written whole to ``path`` (a temporary file beside it, renamed), or a
    :class:`PlotError`; the path is checked first (:func:`rtdpd.files.check_output`)."""
    try:
        real = files.check_output(path, files.PLOT_FORMATS, "plot")
        fmt = real.suffix[1:].lower()
        files.write_atomically(real, lambda fh: fig.savefig(fh, format=fmt, dpi=120))
    except OSError as exc:
        raise PlotError(f"cannot write {path}: {exc.strerror or exc}") from exc
