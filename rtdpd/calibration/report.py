"""What ``rtdpd calibrate`` prints: the fit, each check with its figure, and the verdict (text or one
JSON document). Pure formatting; the CLI decides what is written and the exit status."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rtdpd.calibration.checks import Verdict
from rtdpd.calibration.fit import FitResult
from rtdpd.calibration.samples import FlightSamples


def json_report(
    fit: FitResult, verdict: Verdict, *, overlay: str | None, plot: str | None, forced: bool
) -> dict[str, Any]:
    """``--json``: the fit, ``checks`` (each with ``ok``, ``value``, ``limit``, ``text``), ``refused``
    (a check failed and the overlay was not written), ``forced`` and ``overlay`` (None when refused)."""
    failed = bool(verdict.failed)
    return {**fit.to_json(), "checks": verdict.to_json(), "refused": failed and not forced,
            "forced": failed and forced, "overlay": overlay, "plot": plot}  # fmt: skip


def text_report(flights: Sequence[FlightSamples], fit: FitResult, verdict: Verdict) -> list[str]:
    """The fit's table, its residuals and notes, then every check: ``ok`` or ``FAILED`` and its figure."""
    skipped = sum(sum(f.skipped.values()) for f in flights)
    lines = [f"calibrated from {len(flights)} flights: {fit.samples} samples used, {skipped} skipped"]
    for f in flights:
        why = ", ".join(f"{k} {v}" for k, v in f.skipped.items()) or "none"
        lines.append(f"  {f.path}: {f.used} of {f.rows} rows used; skipped: {why}")
    width = max(len(p.key) for p in fit.parameters)
    lines.append(f"{'parameter':<{width}}  {'before':>11}  {'after':>11}  {'±1σ':>9}")
    lines += [f"{p.key:<{width}}  {p.before:11.5g}  {p.after:11.5g}  {p.sigma:9.2g}" for p in fit.parameters]
    lines.append(
        f"RMS power residual: {fit.rms_before_w:.1f} W before, {fit.rms_after_w:.1f} W after; weighted as fitted "
        f"{fit.rms_weighted_before_w:.1f} W -> {fit.rms_weighted_after_w:.1f} W (mean power {fit.mean_power_w:.0f} W)"
    )
    lines.append(f"power lags the velocity by {fit.power_lag_s:.2f} s")
    lines += [f"note: {note}" for note in fit.notes]
    lines.append(f"checks ({len(verdict.checks) - len(verdict.failed)} of {len(verdict.checks)} passed):")
    lines += [f"  {'ok' if c.ok else 'FAILED':<6} {c.name}: {c.text}" for c in verdict.checks]
    return lines


def refusal(verdict: Verdict, flights: Sequence[str], overlay: str, *, json: bool = False) -> str:
    """The one line a refused fit ends with (exit 1): which checks failed, on which flights, and what is not written."""
    names = ", ".join(dict.fromkeys(c.name for c in verdict.failed))
    where = "the JSON's checks" if json else "FAILED above"
    return (
        f"calibration refused: {len(verdict.failed)} of {len(verdict.checks)} checks failed ({names}; {where}) "
        f"on {', '.join(flights)}: {overlay} not written (--force writes it, with each reason as a warning)"
    )
