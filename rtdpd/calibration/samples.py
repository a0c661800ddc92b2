"""Flight logs → the samples a calibration fits: measured power beside the flight condition
(air-relative speed, along-track acceleration, air density, payload carried) the planner's
model needs to predict it.

Only rows the model covers are kept: ``transport``, ``final horizon``, ``hover at B`` and,
after its release transient, ``releasing payload`` — level flight. Take-off and landing are
vertical flight, which the reduced model (it holds altitude) does not describe. Rows without
a battery current (unknown, -1, empty) or with a velocity that is not a number are skipped and
counted per reason, so a user can see what a log did not give.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rtdpd import files
from rtdpd.config import Config
from rtdpd.errors import CalibrationError, FileRefused, RtdpdError
from rtdpd.io.flightlog import read_flight_log
from rtdpd.planner import environment_from_config

#: Phases of level flight the planner's model describes.
MODEL_PHASES = frozenset({"transport", "final horizon", "hover at B"})
RELEASE_PHASE = "releasing payload"
#: Fewest usable samples a flight must give (5 s of the daemon's 10 Hz log).
MIN_SAMPLES = 50
#: Half-width (s) of the centred window the acceleration is fitted over: one telemetry step
#: is noise, and PX4 needs about a second to change speed.
ACCEL_HALF_WINDOW_S = 0.5
#: Seconds of ``releasing payload`` skipped after the release command (the EPM lets go, the
#: vehicle settles), on top of ``gripper.release_s``.
RELEASE_SETTLE_S = 1.0
#: Most samples one flight gives the fit (5 minutes at 10 Hz): a longer log is thinned evenly.
MAX_SAMPLES = 3000
#: Beyond these a logged row is not a flight condition the model can be fitted to (a corrupt
#: or hand-edited log): skipped and counted, never handed to the trim solver.
MAX_SPEED_MPS = 60.0
MAX_ACCEL_MPS2 = 30.0
MAX_POWER_W = 100_000.0
_IMPLAUSIBLE = (
    f"implausible (speed > {MAX_SPEED_MPS:g} m/s, |accel| > {MAX_ACCEL_MPS2:g} m/s², power > {MAX_POWER_W:g} W)"
)


@dataclass
class FlightSamples:
    """One flight's usable samples (arrays of equal length) and what was skipped, by reason."""

    path: str
    t_s: NDArray[np.float64]
    airspeed_mps: NDArray[np.float64]
    accel_mps2: NDArray[np.float64]
    power_w: NDArray[np.float64]
    payload: NDArray[np.bool_]  # carried at this sample
    rho_kgm3: float
    rows: int
    skipped: dict[str, int] = field(default_factory=dict)
    #: The whole logged trace (every row with a velocity): to read the flight condition at
    #: another instant than the power's (:meth:`condition_at`).
    trace_t_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    trace_airspeed_mps: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    trace_accel_mps2: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    #: Ground speed and course (degrees from north) at each sample: whether the legs were straight.
    ground_speed_mps: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    course_deg: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    @property
    def used(self) -> int:
        return int(self.power_w.size)

    def condition_at(self, lag_s: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(airspeed, acceleration) ``lag_s`` before each power sample: the power reading lags the
        velocity it is logged beside (its own message, its own rate), and in a transient a few
        hundredths of a second move the fitted drag split by percent."""
        if lag_s == 0.0 or self.trace_t_s.size < 2:
            return self.airspeed_mps, self.accel_mps2
        t = self.t_s - lag_s
        trace = self.trace_t_s
        return np.interp(t, trace, self.trace_airspeed_mps), np.interp(t, trace, self.trace_accel_mps2)

    def counts(self) -> dict[str, Any]:
        return {"file": self.path, "rows": self.rows, "used": self.used, "skipped": dict(self.skipped)}


def _column(log: dict[str, list[Any]], name: str) -> NDArray[np.float64]:
    """A numeric column with None/text as NaN."""
    return np.array([v if isinstance(v, float) else math.nan for v in log[name]], dtype=float)


def centred_slope(t: NDArray[np.float64], v: NDArray[np.float64], half_window_s: float) -> NDArray[np.float64]:
    """dv/dt at every t by a least-squares line through the points within ±half_window_s
    (a centred derivative: the model's acceleration belongs to the same instant as the power)."""
    n = t.size
    out = np.zeros(n)
    if n < 3:
        return out
    lo = np.searchsorted(t, t - half_window_s, side="left")
    hi = np.searchsorted(t, t + half_window_s, side="right")
    t0 = t - t[0]  # conditioning of the sums
    c = [np.concatenate(([0.0], np.cumsum(x))) for x in (np.ones(n), t0, v, t0 * t0, t0 * v)]
    s1, st, sv, stt, stv = (x[hi] - x[lo] for x in c)
    den = s1 * stt - st * st
    ok = (s1 >= 3) & (den > 1e-12 * np.maximum(s1 * stt, 1e-300))
    out[ok] = (s1[ok] * stv[ok] - st[ok] * sv[ok]) / den[ok]
    return out


#: The largest summary read beside a flight log (a summary is a few KB).
MAX_SUMMARY_BYTES = 1024 * 1024


def _summary_next_to(path: Path) -> dict[str, Any] | None:
    """The summary beside a log, or None when there is none or it cannot be used (not a
    regular file, too large, not UTF-8 JSON, nested too deep): the phases then tell."""
    try:
        data = json.loads(files.decode(files.read_bytes(path.with_suffix(".json"), MAX_SUMMARY_BYTES), path))
    except (RtdpdError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def _payload_rows(
    path: Path, phase: np.ndarray, t: np.ndarray, at_start: bool, release_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row: the payload carried, the row in a phase the model covers, the row in the release's
    transient. Carried from the start (or not), dropped when the release phase begins."""
    carried = np.full(phase.size, at_start)
    in_release = phase == RELEASE_PHASE
    transient = np.zeros(phase.size, dtype=bool)
    if in_release.any():
        first = int(np.argmax(in_release))
        summary = _summary_next_to(path)
        if summary is not None:
            released = bool(summary.get("released"))
        else:  # no summary: a mission that went on to its hand-back had released
            released = bool((phase[first:] == "handing back").any())
        if released:
            carried[first:] = False
            t_rel = t[first] if math.isfinite(t[first]) else -math.inf
            transient = in_release & ~(t > t_rel + release_s + RELEASE_SETTLE_S)
    modelled = np.isin(phase, list(MODEL_PHASES)) | (in_release & ~transient)
    return carried, modelled, transient


def _check_coverage(name: str, modelled: np.ndarray, has_current: np.ndarray) -> None:
    """Refuse a log with no row the model covers, or none of them with a current."""
    n_modelled = int(modelled.sum())
    if n_modelled == 0:
        raise CalibrationError(
            f"{name}: no rows in the phases the model covers ({', '.join(sorted(MODEL_PHASES))}): "
            "only take-off, landing or other phases were logged"
        )
    if not (modelled & has_current).any():
        raise CalibrationError(
            f"{name}: no current: none of its {n_modelled} transport/hover rows has a battery current "
            "(current_a empty or -1: the autopilot reported it as unknown, as PX4 SITL does); "
            "calibration needs a measured current (a power module, power.backend, or sim-vehicle --report-current)"
        )


def _course_deg(log: dict[str, list[Any]], use: np.ndarray) -> float:
    """The course flown (A → B, degrees from north) over the used rows: air density and head
    wind as the planner has them for it; 0 when the vehicle did not travel."""
    north, east = _column(log, "north_m"), _column(log, "east_m")
    pos = np.flatnonzero(use & np.isfinite(north) & np.isfinite(east))
    if pos.size >= 2:
        dn, de = north[pos[-1]] - north[pos[0]], east[pos[-1]] - east[pos[0]]
        if math.hypot(dn, de) > 1.0:
            return math.degrees(math.atan2(de, dn))
    return 0.0


def _acceleration(t: np.ndarray, speed: np.ndarray, finite_v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Acceleration from the whole logged speed trace (take-off rows included), time-ordered:
    the rows in time order (no two at one time) and each row's acceleration (NaN elsewhere)."""
    order = np.flatnonzero(finite_v)
    order = order[np.argsort(t[order], kind="stable")]
    keep_t = np.concatenate(([True], np.diff(t[order]) > 0))[: order.size]  # no row with a time: none kept
    order = order[keep_t]
    accel = np.full(t.size, math.nan)
    accel[order] = centred_slope(t[order], speed[order], ACCEL_HALF_WINDOW_S)
    return order, accel


def load_flight(path: str | Path, cfg: Config, *, payload_at_start: bool | None = None) -> FlightSamples:
    """The usable samples of one flight log; :class:`CalibrationError` naming the file when it
    has none the model covers, no current, or too few samples.

    ``payload_at_start`` (default: ``cfg.payload.carried``) is whether the flight began with
    the payload; a ``releasing payload`` phase (the summary beside the log saying it released,
    or, without one, the mission carrying on to its hand-back) drops it from then on.
    """
    p = Path(path)
    name = str(path)
    try:
        log = read_flight_log(p)
    except FileRefused:
        raise  # not a flight log at all: the CLI's usage error (exit 2), naming the file
    except RtdpdError as exc:
        raise CalibrationError(str(exc)) from exc
    phase = np.array([v if isinstance(v, str) else "" for v in log["phase"]], dtype=object)
    rows = int(phase.size)
    if rows == 0:
        raise CalibrationError(f"{name}: the flight log has no rows")
    t = _column(log, "t_s")
    vn, ve = _column(log, "v_north_mps"), _column(log, "v_east_mps")
    current = _column(log, "current_a")
    power = _column(log, "power_w")
    power = np.where(np.isfinite(power), power, _column(log, "voltage_v") * current)
    at_start = cfg.payload.carried if payload_at_start is None else payload_at_start
    carried, modelled, transient = _payload_rows(p, phase, t, at_start, cfg.gripper.release_s)

    finite_v = np.isfinite(t) & np.isfinite(vn) & np.isfinite(ve)
    wild = finite_v & ~(np.hypot(vn, ve) <= MAX_SPEED_MPS)
    finite_v &= ~wild
    has_current = np.isfinite(current) & (current >= 0) & np.isfinite(power)
    skipped: Counter[str] = Counter()
    skipped["phase outside the model (take-off, landing, ...)"] = int((~modelled & ~transient).sum())
    skipped["payload release transient"] = int(transient.sum())
    skipped["velocity or time NaN/empty"] = int((modelled & ~finite_v).sum())
    skipped["no current"] = int((modelled & finite_v & ~has_current).sum())
    _check_coverage(name, modelled, has_current)

    speed = np.hypot(vn, ve)
    order, accel = _acceleration(t, speed, finite_v)

    sane = (np.abs(accel) <= MAX_ACCEL_MPS2) & (power <= MAX_POWER_W)
    use = modelled & finite_v & has_current & np.isfinite(accel) & sane
    skipped["velocity or time NaN/empty"] += int((modelled & finite_v & has_current & ~np.isfinite(accel)).sum())
    skipped[_IMPLAUSIBLE] = int((modelled & wild).sum()) + int(
        (modelled & finite_v & has_current & np.isfinite(accel) & ~sane).sum()
    )
    n_used = int(use.sum())
    if n_used < MIN_SAMPLES:
        why = "; ".join(f"{k}: {v}" for k, v in skipped.items() if v) or "nothing skipped"
        raise CalibrationError(
            f"{name}: too short: {n_used} usable samples, at least {MIN_SAMPLES} needed "
            f"(about {MIN_SAMPLES / 10:g} s of transport or hover with current; skipped rows, {why})"
        )
    env = environment_from_config(cfg, _course_deg(log, use))
    idx = np.flatnonzero(use)
    idx = idx[np.argsort(t[idx], kind="stable")]
    if idx.size > MAX_SAMPLES:  # hours of log: evenly thinned, so the fit's time stays bounded
        kept = idx[np.linspace(0, idx.size - 1, MAX_SAMPLES).round().astype(int)]
        skipped[f"thinned to {MAX_SAMPLES} samples"] = int(idx.size - kept.size)
        idx = kept
    return FlightSamples(
        path=name,
        t_s=t[idx],
        airspeed_mps=speed[idx] + env.headwind_mps,
        accel_mps2=accel[idx],
        power_w=power[idx],
        payload=carried[idx],
        rho_kgm3=env.air_density_kgm3,
        rows=rows,
        skipped={k: v for k, v in skipped.items() if v},
        trace_t_s=t[order],
        trace_airspeed_mps=speed[order] + env.headwind_mps,
        trace_accel_mps2=accel[order],
        ground_speed_mps=speed[idx],
        course_deg=np.degrees(np.arctan2(ve[idx], vn[idx])),
    )
