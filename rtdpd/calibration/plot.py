"""Measured against model power before and after the fit, one panel per flight (``--plot``):
the eye sees at once whether a residual is noise or a phase the model misses."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from rtdpd.calibration.fit import FitResult
from rtdpd.calibration.samples import FlightSamples
from rtdpd.plot_legends import legend_below_figure
from rtdpd.plots import new_figure, save_figure


def plot_fit(flights: Sequence[FlightSamples], fit: FitResult, path: str | Path) -> None:
    fig = new_figure(figsize=(10, 3.2 * len(flights)))
    axes = fig.subplots(len(flights), 1, squeeze=False)
    for ax, f, before, after in zip(axes[:, 0], flights, fit.predicted_before_w, fit.predicted_after_w, strict=True):
        ax.plot(f.t_s, f.power_w, ".", ms=2, color="k", label="measured (V·I)")
        ax.plot(f.t_s, before, ".", ms=2, color="tab:red", label=f"model before (RMS {fit.rms_before_w:.0f} W, all)")
        ax.plot(f.t_s, after, ".", ms=2, color="tab:blue", label=f"model after (RMS {fit.rms_after_w:.0f} W, all)")
        ax.set_title(Path(f.path).name, fontsize=9)
        ax.set_ylabel("power (W)")
    legend_below_figure(fig, [axes[0, 0]], markerscale=4)  # the panels share it; under them it covers no point
    axes[-1, 0].set_xlabel("time since the mission's acceptance (s)")
    fig.suptitle("rtdpd calibrate: measured and model power", fontsize=10)
    save_figure(fig, path)
