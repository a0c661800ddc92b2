"""Whether a calibration may be trusted: each check with its figure, and the reasons to refuse.

A least-squares fit always returns numbers; these say whether the flights could tell them and
whether the result explains the flights better than the configured airframe. Two kinds:

- **excitation** (the flights): enough modelled flight time; steady flight at as many distinct
  speeds as parameters are fitted (hover and one cruise speed cannot split drag from the power
  coefficient *and* two drag areas); straight legs (the model has no centripetal acceleration:
  a turn costs power it does not see, and the fit pays for it with the drag);
- **result** (the fit): the RMS power residual lower than the configured airframe's by a
  margin; every value within its physical range (a factor of the configured airframe's, an
  exponent between momentum theory's and a plausible maximum); every value determined (its σ a
  modest fraction of it); the flights agreeing with each other within their σ (each flight fitted
  alone, every pair compared: a σ the flights themselves contradict is not an uncertainty); a
  power lag found inside the range searched.

A large move *measured in σ* is not a reason to refuse: moving a wrong default by many σ is
what a calibration is for (the benchmark's drag areas move +40 %, about 30 σ). What misleads is a
σ the flights contradict, which the consistency check measures.

Pure: no I/O, no clock. The CLI prints the checks and refuses to write the overlay on any
failure unless ``--force``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rtdpd.calibration.fit import COEFFICIENT, EXPONENT, LAG_GRID_S, UNITS, FitResult, fit_airframe
from rtdpd.calibration.samples import FlightSamples
from rtdpd.config import Config
from rtdpd.errors import CalibrationError

#: The fit's plain RMS power residual must be at least this fraction lower than the configured airframe's.
MIN_RESIDUAL_GAIN = 0.02
#: A fitted drag area, linear drag or power at the hover rotor speed within these factors of the configured value.
FACTOR_RANGE = (0.5, 2.0)
#: Eq. 20's exponent: momentum theory's 3 is P ∝ T^1.5; below 2.5 or above 4 no propeller behaves so.
EXPONENT_RANGE = (2.5, 4.0)
#: Largest 1-σ uncertainty, as a fraction of the fitted value, of a value the flights determine.
MAX_RELATIVE_SIGMA = 0.25
#: Largest distance, in their combined σ, between two flights each fitted alone.
MAX_DISAGREEMENT_SIGMA = 4.0
#: Least modelled flight (transport, final horizon, hover at B) over all flights, in seconds.
MIN_MODELLED_S = 15.0
#: Steady flight: |acceleration| below this (m/s²), in airspeed bins this wide (m/s), each holding
#: at least ``MIN_BIN_S`` seconds of it.
STEADY_ACCEL_MPS2 = 0.5
SPEED_BIN_MPS = 2.0
MIN_BIN_S = 1.0
#: The course is read while the ground speed is at least this (m/s); a leg is straight when it
#: changes by at most ``MAX_TURN_DEG`` within one stretch of moving flight.
TURN_MIN_SPEED_MPS = 2.0
MAX_TURN_DEG = 15.0
COURSE_WINDOW_S = 1.0
#: Samples further apart than this (s) start a new stretch (a gap in the log, or another phase);
#: in a thinned log (hours of flight), five of its sample steps.
_GAP_S = 1.0


@dataclass(frozen=True)
class Check:
    """One check: what (``name``, ``subject``), its figure against its limit, and one line for a person."""

    name: str
    subject: str  # the parameter key, the flight's file or "fit"
    ok: bool
    value: float | None
    limit: float | None
    unit: str
    text: str  # the figure; on a failure also what to do

    def to_json(self) -> dict[str, Any]:
        def r(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else float(f"{x:.6g}")

        return {"check": self.name, "subject": self.subject, "ok": bool(self.ok), "value": r(self.value),
                "limit": r(self.limit), "unit": self.unit, "text": self.text}  # fmt: skip


@dataclass(frozen=True)
class Verdict:
    checks: list[Check]

    @property
    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]

    @property
    def reasons(self) -> list[str]:
        return [f"{c.name}: {c.text}" for c in self.failed]

    def to_json(self) -> list[dict[str, Any]]:
        return [c.to_json() for c in self.checks]


def assess(
    flights: Sequence[FlightSamples], fit: FitResult, cfg: Config, *, lag_estimated: bool = True
) -> Verdict:
    """Every check of the module docstring on ``fit`` (fitted to ``flights`` over ``cfg``)."""
    checks = [modelled_time(flights), speeds(flights, fit)]
    checks += [straight(f) for f in flights]
    checks.append(residual(fit))
    checks += physical_range(fit, cfg)
    checks += determined(fit)
    checks += consistency(flights, fit, cfg)
    if lag_estimated:
        checks.append(lag_inside_grid(fit.power_lag_s))
    return Verdict(checks)


def _gap_s(t: np.ndarray) -> float:
    """Samples further apart than this are a gap: :data:`_GAP_S`, or five sample steps of a thinned log."""
    return max(_GAP_S, 5.0 * float(np.median(np.diff(t)))) if t.size >= 2 else _GAP_S


def _durations(t: np.ndarray) -> np.ndarray:
    """Seconds each sample stands for: the time to the next one, a gap counting as none."""
    if t.size < 2:
        return np.zeros(t.size)
    dt = np.diff(t)
    dt = np.where(dt <= _gap_s(t), dt, 0.0)
    return np.append(dt, float(np.median(dt)))


def modelled_time(flights: Sequence[FlightSamples]) -> Check:
    total = float(sum(_durations(f.t_s).sum() for f in flights))
    samples = sum(f.used for f in flights)
    ok = total >= MIN_MODELLED_S
    text = f"{total:.1f} s of modelled flight ({samples} samples) in all, at least {MIN_MODELLED_S:g} s needed"
    if not ok:
        text += ": fly whole transports (an aborted flight is mostly acceleration, which does not tell drag)"
    return Check("duration", "fit", ok, total, MIN_MODELLED_S, "s", text)


def _fitted_names(fit: FitResult) -> list[str]:
    return [p.key.rsplit(".", 1)[-1] for p in fit.parameters]


def speeds(flights: Sequence[FlightSamples], fit: FitResult) -> Check:
    """Distinct speeds of steady flight: one per fitted parameter at least."""
    seconds: dict[int, float] = {}
    for f in flights:
        steady = np.abs(f.accel_mps2) < STEADY_ACCEL_MPS2
        bins = np.floor(np.maximum(f.airspeed_mps, 0.0) / SPEED_BIN_MPS).astype(int)
        for b, d in zip(bins[steady], _durations(f.t_s)[steady], strict=True):
            seconds[int(b)] = seconds.get(int(b), 0.0) + float(d)
    held = sorted(b for b, s in seconds.items() if s >= MIN_BIN_S)
    names = _fitted_names(fit)
    if fit.drag_mode == "scale":  # one factor on both areas: one value
        names = ["drag scale", *names[2:]]
    need = len(names)
    ranges = ", ".join(f"{b * SPEED_BIN_MPS:g}-{(b + 1) * SPEED_BIN_MPS:g}" for b in held) or "none"
    ok = len(held) >= need
    text = (
        f"steady flight (|a| < {STEADY_ACCEL_MPS2:g} m/s², {MIN_BIN_S:g} s or more) at {len(held)} speeds "
        f"({ranges} m/s), at least {need} needed for the {need} values fitted ({', '.join(names)})"
    )
    if not ok:
        text += ": add a transport at another λ" + (" or use --drag scale" if fit.drag_mode == "separate" else "")
    return Check("speeds", "fit", ok, float(len(held)), float(need), "", text)


def _smoothed(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A centred moving average over about :data:`COURSE_WINDOW_S` (a measured velocity's noise
    at a few m/s is degrees of course)."""
    dt = float(np.median(np.diff(t))) if t.size >= 2 else 0.0
    n = min(x.size, max(1, round(COURSE_WINDOW_S / dt))) if dt > 0 else 1
    if n <= 1:
        return x
    kernel = np.ones(n) / n
    return np.convolve(np.pad(x, (n // 2, n - 1 - n // 2), mode="edge"), kernel, mode="valid")


def turn_deg(f: FlightSamples) -> float:
    """The largest change of course (degrees) within one stretch of moving flight, the velocity
    averaged over a second first."""
    if f.course_deg.size != f.t_s.size or f.t_s.size < 2:
        return 0.0
    moving = f.ground_speed_mps >= TURN_MIN_SPEED_MPS
    gap = np.diff(f.t_s) > _gap_s(f.t_s)
    c = np.radians(f.course_deg)
    vn, ve = f.ground_speed_mps * np.cos(c), f.ground_speed_mps * np.sin(c)
    worst = 0.0
    start = 0
    breaks = [int(i) + 1 for i in np.flatnonzero(gap | ~moving[1:] | ~moving[:-1])] + [f.t_s.size]
    for stop in breaks:
        seg = np.arange(start, stop)
        seg = seg[moving[seg]]
        if seg.size >= 2:
            t = f.t_s[seg]
            course = np.degrees(np.unwrap(np.arctan2(_smoothed(ve[seg], t), _smoothed(vn[seg], t))))
            worst = max(worst, float(course.max() - course.min()))
        start = stop
    return worst


def straight(f: FlightSamples) -> Check:
    deg = turn_deg(f)
    name = Path(f.path).name
    ok = deg <= MAX_TURN_DEG
    text = (
        f"{name}: the course changed {deg:.0f}° within a stretch flown faster than {TURN_MIN_SPEED_MPS:g} m/s, "
        f"at most {MAX_TURN_DEG:g}°"
    )
    if not ok:
        text += (
            ": the model assumes a straight leg (a turn's centripetal acceleration costs power it does not see, "
            "and the fit would blame the drag); calibrate on straight transports"
        )
    return Check("turns", f.path, ok, deg, MAX_TURN_DEG, "deg", text)


def residual(fit: FitResult) -> Check:
    before, after = fit.rms_before_w, fit.rms_after_w
    gain = 1.0 - after / before if before > 0 else 0.0
    ok = gain >= MIN_RESIDUAL_GAIN
    text = (
        f"RMS power residual {before:.1f} W with the configured airframe, {after:.1f} W fitted "
        f"({-100 * gain:+.1f} %), at least {100 * MIN_RESIDUAL_GAIN:g} % lower needed"
    )
    if not ok:
        text += (
            ": the fit does not explain these flights better than the configured airframe; keep it (or, if the "
            "flights are good, there is nothing to calibrate)"
        )
    return Check("residual", "fit", ok, -100 * gain, -100 * MIN_RESIDUAL_GAIN, "%", text)


def _hover_power_ratio(fit: FitResult, cfg: Config) -> float:
    """Power at the hover rotor speed after/before: the coefficient the flights pin down, whatever the exponent."""
    a, p = cfg.airframe, cfg.payload
    mass = a.mass_kg + (p.mass_kg if p.attached else 0.0)
    omega = math.sqrt(mass * 9.80665 / a.rotor_count / a.thrust_coefficient)
    c0, c1 = next(q for q in fit.parameters if q.key == COEFFICIENT).before, fit.value(COEFFICIENT)
    e0 = a.power_exponent
    e1 = fit.value(EXPONENT) if any(q.key == EXPONENT for q in fit.parameters) else e0
    return (c1 * omega**e1) / (c0 * omega**e0) if c0 > 0 else math.inf


def physical_range(fit: FitResult, cfg: Config) -> list[Check]:
    lo, hi = FACTOR_RANGE
    out: list[Check] = []
    for q in fit.parameters:
        unit = UNITS.get(q.key, "")
        if q.key == EXPONENT:
            elo, ehi = EXPONENT_RANGE
            ok = elo <= q.after <= ehi
            text = f"{q.key} {q.before:.4g} -> {q.after:.4g}, allowed {elo:g}..{ehi:g}"
            value, limit = q.after, (elo if q.after < elo else ehi)
        else:
            if q.key == COEFFICIENT:
                ratio, what = _hover_power_ratio(fit, cfg), " (power at the hover rotor speed)"
            else:
                ratio, what = (q.after / q.before if q.before > 0 else math.nan), ""
            if not math.isfinite(ratio):  # configured 0: no scale to judge it by; the config's bounds hold
                out.append(Check("range", q.key, True, None, None, "", f"{q.key}: configured 0, not judged"))
                continue
            ok = lo <= ratio <= hi
            text = f"{q.key} {q.before:.4g} -> {q.after:.4g} {unit}: ×{ratio:.2f}{what}, allowed ×{lo:g}..×{hi:g}"
            value, limit = ratio, (lo if ratio < lo else hi)
        if not ok:
            text += (
                ": outside its physical range; check the configured airframe (measure the frame, the battery and "
                "payload) and the flights (turns, unmodelled wind, a payload not as configured)"
            )
        out.append(Check("range", q.key, ok, value, limit, "×" if q.key != EXPONENT else "", text))
    return out


def determined(fit: FitResult) -> list[Check]:
    out: list[Check] = []
    with_exponent = any(q.key == EXPONENT for q in fit.parameters)
    for q in fit.parameters:
        rel = q.sigma / abs(q.after) if q.after != 0 else math.inf
        if q.key == COEFFICIENT and with_exponent:
            text = f"{q.key}: ±{100 * rel:.0f} %, not judged with the exponent fitted (only their product is)"
            out.append(Check("determined", q.key, True, rel, None, "", text))
            continue
        ok = rel <= MAX_RELATIVE_SIGMA
        text = f"{q.key} {q.after:.4g} ± {q.sigma:.2g} (±{100 * rel:.0f} %), at most ±{100 * MAX_RELATIVE_SIGMA:g} %"
        if not ok:
            text += ": these flights do not determine it; add transports at other speeds" + (
                ", or use --drag scale" if fit.drag_mode == "separate" else ""
            )
        out.append(Check("determined", q.key, ok, rel, MAX_RELATIVE_SIGMA, "", text))
    return out


def _alone(f: FlightSamples, fit: FitResult, cfg: Config) -> FitResult | None:
    """``f`` fitted alone as ``fit`` was (its drag mode, its lag), or None when it cannot be."""
    mode = fit.drag_mode if fit.drag_mode in ("separate", "scale") else "auto"
    exponent = any(q.key == EXPONENT for q in fit.parameters)
    try:
        one = fit_airframe([f], cfg, drag_mode=mode, fit_exponent=exponent, power_lag_s=fit.power_lag_s)
    except CalibrationError:  # too little speed spread alone: it tells nothing on its own
        return None
    return one if [q.key for q in one.parameters] == [q.key for q in fit.parameters] else None


def consistency(flights: Sequence[FlightSamples], fit: FitResult, cfg: Config) -> list[Check]:
    """Each flight fitted alone, per value: the largest distance between two flights in their combined σ."""
    if len(flights) < 2:
        return [Check("consistency", "fit", True, None, MAX_DISAGREEMENT_SIGMA, "σ", "one flight: not checked")]
    alone = [(f, _alone(f, fit, cfg)) for f in flights]
    usable = [(f, one) for f, one in alone if one is not None]
    if len(usable) < 2:
        text = "fewer than two flights can be fitted alone (too little speed spread each): not checked"
        return [Check("consistency", "fit", True, None, MAX_DISAGREEMENT_SIGMA, "σ", text)]
    out: list[Check] = []
    for i, q in enumerate(fit.parameters):
        worst: tuple[float, str, str] | None = None
        for k, (fa, a) in enumerate(usable):
            for fb, b in usable[k + 1 :]:
                pa, pb = a.parameters[i], b.parameters[i]
                s = math.hypot(pa.sigma, pb.sigma)
                z = abs(pa.after - pb.after) / s if s > 0 else 0.0
                if worst is None or z > worst[0]:
                    worst = (z, f"{Path(fa.path).name} alone {pa.after:.4g} ± {pa.sigma:.2g}",
                             f"{Path(fb.path).name} alone {pb.after:.4g} ± {pb.sigma:.2g}")  # fmt: skip
        assert worst is not None
        z, one, other = worst
        ok = z <= MAX_DISAGREEMENT_SIGMA
        text = f"{q.key}: {one}, {other}: {z:.1f} σ apart, at most {MAX_DISAGREEMENT_SIGMA:g}"
        if not ok:
            text += (
                ": the flights disagree far beyond their σ, so no one airframe describes them all and the fit's "
                "σ means little (a turn, unmodelled wind, a payload not as configured: --no-payload)"
            )
        out.append(Check("consistency", q.key, ok, z, MAX_DISAGREEMENT_SIGMA, "σ", text))
    return out


def lag_inside_grid(lag_s: float) -> Check:
    lo, hi = float(LAG_GRID_S[0]), float(LAG_GRID_S[-1])
    edge = min(lag_s - lo, hi - lag_s)
    ok = edge > 0.005
    text = f"power lag {lag_s:+.2f} s, searched {lo:+.2f}..{hi:+.2f} s"
    if not ok:
        text += (
            ": at the edge of the search, so the logged power and velocity do not line up as a lag explains "
            "(turns, a power sensor's own timing); give --power-lag if you know it"
        )
    return Check("lag", "fit", ok, lag_s, hi if lag_s > 0 else lo, "s", text)
