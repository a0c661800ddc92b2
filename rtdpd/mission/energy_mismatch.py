"""A leg's measured energy against the model's prediction: beyond a bound, a warning with both
figures and what most likely makes them differ (payload state, airframe model, calibration).

Pure: a leg's figures in (``rtdpd.service.summary.leg_figures``), a message or None out. The
measured energy is only judged when it can be trusted: ``energy_measured_j`` is set only when
plausible power readings (current known, within the sensor checks of rtdpd.mission.power_check)
covered nearly all of the leg, and the leg lasted :data:`MIN_LEG_S` (take-off transients and a
few seconds' noise would otherwise dominate the ratio).
"""

from __future__ import annotations

import math
from typing import Any

#: Shorter legs are not judged (s).
MIN_LEG_S = 10.0
#: The config key of the bound, for the message.
KEY = "power.energy_mismatch_pct"


def _kj(j: float) -> str:
    return f"{j / 1000.0:.1f} kJ"


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return float(value)


def mismatch(fig: dict[str, Any], bound_pct: float) -> str | None:
    """The warning for a leg whose measured energy is off the predicted by more than ``bound_pct``
    (in % of the prediction), or None (within it, or not judged: nothing trustworthy to compare)."""
    measured, predicted = _number(fig.get("energy_measured_j")), _number(fig.get("energy_predicted_j"))
    time_s = _number(fig.get("time_s")) or 0.0
    if measured is None or predicted is None or predicted <= 0.0 or measured < 0.0 or time_s < MIN_LEG_S:
        return None
    off_pct = 100.0 * (measured - predicted) / predicted
    if abs(off_pct) <= bound_pct:
        return None
    leg = fig.get("leg") or "the"
    carried = bool(fig.get("payload"))
    mass = _number(fig.get("mass_kg"))
    model = f"a {mass:.3f} kg model" if mass is not None else "the model"
    model += " with the payload" if carried else " without a payload"
    if off_pct < 0:
        cause = (
            "the vehicle needs less than modelled: "
            + ("is the payload really on (payload.attached, payload.mass_kg; a release not recorded)? " if carried
               else "")
            + "else the airframe model (--airframe) or its drag and power are too high: fit them (rtdpd calibrate)"
        )  # fmt: skip
    else:
        cause = (
            "the vehicle needs more than modelled: "
            + ("" if carried else "is a payload on that the model lacks (payload.mass_kg)? ")
            + "else the airframe model (--airframe), drag the model lacks (rtdpd calibrate), "
            "or the power sensor's scale (power.*)"
        )
    return (
        f"{leg} leg: measured {_kj(measured)}, predicted {_kj(predicted)} ({off_pct:+.0f} %, beyond "
        f"{KEY} {bound_pct:g} %) on {model}; {cause}"
    )
