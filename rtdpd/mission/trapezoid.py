"""One energy step of a power series: the trapezoid both the measured energy (rtdpd.io.power)
and the model's prediction over the same ticks (rtdpd.service.summary) integrate with, so the
two figures they compare are summed by the same rule."""

from __future__ import annotations


def trapezoid_j(p0_w: float, p1_w: float, dt_s: float, max_gap_s: float) -> float | None:
    """Energy (J) between two power readings ``dt_s`` apart, or None for a step that is not
    bridged (not forward in time, or a gap longer than ``max_gap_s``)."""
    if not 0.0 < dt_s <= max_gap_s:
        return None
    return 0.5 * (p0_w + p1_w) * dt_s
