"""Least-squares fit of the airframe parameters the planner's energy depends on, from measured
power: the frame's drag areas, Eq. 20's power coefficient and (optionally) its exponent.

The model is the planner's own (Algorithm 1's pitch, Eq. 20 with the thrust deficit, frame
and payload drag: :class:`rtdpd.physics.trim.ReducedModel`) evaluated at every sample's
airspeed, acceleration, density and payload state, so a fitted airframe is the one the planner
would have needed to predict those flights. Levenberg–Marquardt on a numerical Jacobian.

Two things about logged power decide whether the fit is right, not just small:
- the power reading lags the velocity beside it (its own message and rate); the lag is
  estimated (or given) and the flight condition read that much earlier;
- in an acceleration or a braking, a few hundredths of a second of timing are worth tens of
  watts, so each sample weighs 1/(noise² + (δt·dP/dt)²). Cruise, acceleration and braking all
  count; the transients just do not get to decide the drag split by their timing (on the test
  vehicle, unweighted, they moved the two areas by up to 8 % in opposite directions).

The 1-σ uncertainties are from the weighted Jacobian at the optimum, scaled by the residual
variance and inflated for the residuals' correlation from sample to sample.

What the data can tell apart (see :func:`fit_airframe`): the power coefficient is fixed by
hover and slow flight; drag by cruise at several speeds. The frame's frontal and top areas act
through ``C_D (A_f cos θ + A_t sin θ)`` at a pitch that itself grows with speed, so they are
separable only with a wide speed range (their estimates correlate about −0.9 even then); when
they are not, one scale on both is fitted instead and the result says so. The exponent is
nearly collinear with the coefficient (rotor speeds span a narrow band), so it is fitted only
on request, and then as the pair (power at the hover rotor speed, exponent).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rtdpd.calibration.samples import FlightSamples, centred_slope
from rtdpd.config import Config
from rtdpd.errors import CalibrationError
from rtdpd.physics.trim import ReducedModel
from rtdpd.planner import reduced_model

FRONTAL = "airframe.frame_drag.frontal_area_m2"
TOP = "airframe.frame_drag.top_area_m2"
LINEAR = "airframe.frame_drag.linear_n_per_mps"
COEFFICIENT = "airframe.power_coefficient"
EXPONENT = "airframe.power_exponent"
UNITS = {FRONTAL: "m^2", TOP: "m^2", LINEAR: "N/(m/s)", COEFFICIENT: "W/(rad/s)^e", EXPONENT: ""}
DRAG_MODES = ("auto", "separate", "scale")
#: A speed range narrower than this (m/s) cannot tell drag from the power coefficient.
MIN_SPEED_SPREAD_MPS = 3.0
#: |correlation| of the two areas above which auto mode fits one scale on both.
MAX_AREA_CORRELATION = 0.95
#: Power-reading lags (s) tried when it is estimated: BATTERY_STATUS and the position arrive
#: by different messages at different rates; the daemon logs the latest of each.
LAG_GRID_S = np.round(np.arange(-0.3, 0.5001, 0.01), 3)
#: How far (s) a sample's logged power and logged velocity may be apart in time after the lag
#: is taken out (half a row of the daemon's 10 Hz log): where the power changes fast, that
#: much timing is worth many watts, so those samples weigh less (they still count).
TIMING_UNCERTAINTY_S = 0.05
#: Reference area (m^2) for a drag area whose configured value is 0 (a step size, not a prior).
_AREA_REF_M2 = 0.05


@dataclass(frozen=True)
class Parameter:
    """One fitted key: its configured value, the fitted one and the fit's 1-σ uncertainty."""

    key: str
    before: float
    after: float
    sigma: float

    def to_json(self) -> dict[str, Any]:
        return {"key": self.key, "before": self.before, "after": self.after, "sigma": self.sigma,
                "unit": UNITS.get(self.key, "")}  # fmt: skip


@dataclass
class FitResult:
    """Fitted parameters, residuals before and after, and what the fit could and could not tell."""

    parameters: list[Parameter]
    rms_before_w: float
    rms_after_w: float
    #: The same weighted as fitted (:func:`sample_weights`): what the fit minimises, so it never
    #: grows, where the plain RMS may when the transients' timing dominates it.
    rms_weighted_before_w: float
    rms_weighted_after_w: float
    mean_power_w: float
    samples: int
    flights: list[dict[str, Any]]
    drag_mode: str  # what was fitted: "separate", "scale", "linear" or "none"
    power_lag_s: float  # the logged power's delay behind the logged velocity (estimated or given)
    area_correlation: float | None  # of the two areas when fitted separately
    correlation: list[list[float]]  # of the fitted parameters, in their order
    notes: list[str] = field(default_factory=list)
    predicted_before_w: list[NDArray[np.float64]] = field(default_factory=list, repr=False)  # per flight
    predicted_after_w: list[NDArray[np.float64]] = field(default_factory=list, repr=False)

    def value(self, key: str) -> float:
        return next(p.after for p in self.parameters if p.key == key)

    def to_json(self) -> dict[str, Any]:
        return {
            "parameters": {p.key: p.to_json() for p in self.parameters},
            "rms_w": {"before": round(self.rms_before_w, 2), "after": round(self.rms_after_w, 2)},
            "rms_weighted_w": {
                "before": round(self.rms_weighted_before_w, 2),
                "after": round(self.rms_weighted_after_w, 2),
            },
            "mean_power_w": round(self.mean_power_w, 1),
            "samples": self.samples,
            "flights": self.flights,
            "drag_mode": self.drag_mode,
            "power_lag_s": self.power_lag_s,
            "area_correlation": None if self.area_correlation is None else round(self.area_correlation, 4),
            "correlation": [[round(c, 4) for c in row] for row in self.correlation],
            "notes": self.notes,
        }


@dataclass(frozen=True)
class _Data:
    airspeed: NDArray[np.float64]
    accel: NDArray[np.float64]
    rho: NDArray[np.float64]
    payload: NDArray[np.bool_]
    power: NDArray[np.float64]
    flight: NDArray[np.int64]  # index of the flight of each sample
    weight: NDArray[np.float64]  # 1 / variance of each sample's residual, mean 1


def sample_weights(f: FlightSamples) -> NDArray[np.float64]:
    """1/(σ₀² + (δt·dP/dt)²): the measurement noise σ₀ (robustly, from successive differences)
    plus what a timing error δt = :data:`TIMING_UNCERTAINTY_S` costs where the power changes.
    Unweighted, the few seconds of each acceleration and braking decide the split between the
    frame's two areas by their timing, not by their drag."""
    p = f.power_w
    if p.size < 3:
        return np.ones_like(p)
    sigma0 = max(float(np.median(np.abs(np.diff(p)))) / (0.6745 * math.sqrt(2.0)), 1e-3 * float(np.mean(np.abs(p))))
    slope = centred_slope(f.t_s, p, 0.3)
    return 1.0 / (sigma0**2 + (TIMING_UNCERTAINTY_S * slope) ** 2)


def _stack(flights: Sequence[FlightSamples], lag_s: float = 0.0) -> _Data:
    conditions = [f.condition_at(lag_s) for f in flights]
    return _Data(
        airspeed=np.concatenate([c[0] for c in conditions]),
        accel=np.concatenate([c[1] for c in conditions]),
        rho=np.concatenate([np.full(f.used, f.rho_kgm3) for f in flights]),
        payload=np.concatenate([f.payload for f in flights]),
        power=np.concatenate([f.power_w for f in flights]),
        flight=np.concatenate([np.full(f.used, i) for i, f in enumerate(flights)]),
        weight=_normalised(np.concatenate([sample_weights(f) for f in flights])),
    )


def _normalised(w: NDArray[np.float64]) -> NDArray[np.float64]:
    return w / float(np.mean(w))


def _base_models(cfg: Config) -> tuple[ReducedModel, ReducedModel]:
    """The planner's model with the payload carried and without it."""
    a, p = cfg.airframe, cfg.payload
    base = reduced_model(cfg)
    carried_cd_area = p.drag_coefficient * p.frontal_area_m2
    carried = dataclasses.replace(base, mass_kg=a.mass_kg + p.mass_kg, payload_cd_area_m2=carried_cd_area)
    empty = dataclasses.replace(base, mass_kg=a.mass_kg, payload_cd_area_m2=0.0)
    return carried, empty


#: ReducedModel's field for each key the fit can change.
_MODEL_FIELDS = {
    FRONTAL: "frame_frontal_area_m2",
    TOP: "frame_top_area_m2",
    LINEAR: "frame_linear_drag_n_per_mps",
    COEFFICIENT: "power_coefficient",
    EXPONENT: "power_exponent",
}


class _Problem:
    """x (dimensionless, O(1)) ↔ airframe values, and the model's power for an x.

    Drag modes: ``separate`` (x: frontal, top), ``scale`` (one factor on both), ``linear`` (the
    factor on ``frame_drag.linear_n_per_mps``, for an airframe whose drag is linear, as SIH's)
    and ``none`` (no drag configured at all: power only)."""

    def __init__(self, cfg: Config, data: _Data, drag_mode: str, fit_exponent: bool) -> None:
        self.data = data
        self.carried, self.empty = _base_models(cfg)
        fd = cfg.airframe.frame_drag
        self.f0, self.t0, self.k0 = fd.frontal_area_m2, fd.top_area_m2, fd.linear_n_per_mps
        self.c0, self.e0 = cfg.airframe.power_coefficient, cfg.airframe.power_exponent
        # Hover rotor speed with the payload as most samples carry it: the exponent's pivot.
        mass = self.carried.mass_kg if data.payload.mean() >= 0.5 else self.empty.mass_kg
        a = cfg.airframe
        self.omega_ref = math.sqrt(mass * self.carried.gravity_mps2 / a.rotor_count / a.thrust_coefficient)
        self.drag_mode, self.fit_exponent = drag_mode, fit_exponent
        self.f_ref = self.f0 if self.f0 > 0 else _AREA_REF_M2
        self.t_ref = self.t0 if self.t0 > 0 else _AREA_REF_M2
        self.x0 = {"separate": [self.f0 / self.f_ref, self.t0 / self.t_ref], "none": []}.get(drag_mode, [1.0])
        self.n_drag = len(self.x0)
        self.x0 = [*self.x0, 1.0] + ([0.0] if fit_exponent else [])

    def values(self, x: NDArray[np.float64]) -> dict[str, float]:
        """The fitted airframe keys for x."""
        out: dict[str, float] = {}
        if self.drag_mode == "scale":
            out = {FRONTAL: self.f0 * x[0], TOP: self.t0 * x[0]}
        elif self.drag_mode == "separate":
            out = {FRONTAL: self.f_ref * x[0], TOP: self.t_ref * x[1]}
        elif self.drag_mode == "linear":
            out = {LINEAR: self.k0 * x[0]}
        rest = x[self.n_drag :]
        exponent = self.e0 + (rest[1] if self.fit_exponent else 0.0)
        # x_c scales the power of a rotor at the hover speed, c ω_ref^e, whatever e is.
        out[COEFFICIENT] = self.c0 * rest[0] * self.omega_ref ** (self.e0 - exponent)
        if self.fit_exponent:
            out[EXPONENT] = exponent
        return out

    def power(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        # all float fields of ReducedModel; Any because replace() is checked against every field
        changes: dict[str, Any] = {_MODEL_FIELDS[k]: v for k, v in self.values(x).items()}
        d = self.data
        out = np.empty_like(d.power)
        for mask, model in ((d.payload, self.carried), (~d.payload, self.empty)):
            if mask.any():
                m = dataclasses.replace(model, **changes)
                out[mask] = m.power(d.accel[mask], d.airspeed[mask], d.rho[mask])[0]
        return out

    def lower(self) -> NDArray[np.float64]:
        """Bounds: drag ≥ 0 (an area may be 0), a positive coefficient, an exponent ≥ 1."""
        lo = [0.0] * self.n_drag + [1e-3] + ([1.0 - self.e0] if self.fit_exponent else [])
        return np.array(lo)


def _jacobian(f: Callable[[NDArray[np.float64]], NDArray[np.float64]], x: NDArray[np.float64],
              y: NDArray[np.float64]) -> NDArray[np.float64]:  # fmt: skip
    """∂f/∂x by central differences (the pitch and inflow solvers are smooth at 1e-5 steps)."""
    jac = np.empty((y.size, x.size))
    for k in range(x.size):
        h = 1e-5 * max(1.0, abs(x[k]))
        up, down = x.copy(), x.copy()
        up[k] += h
        down[k] -= h
        jac[:, k] = (f(up) - f(down)) / (2 * h)
    return jac


def _levenberg_marquardt(problem: _Problem, max_iter: int = 100) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """x minimising Σ w (measured − model)², and the weighted Jacobian there."""
    sw = np.sqrt(problem.data.weight)
    y = sw * problem.data.power

    def f(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return sw * problem.power(x)

    lo = problem.lower()
    x = np.array(problem.x0, dtype=float)
    r = y - f(x)
    cost = float(r @ r)
    mu = 1e-3
    for _ in range(max_iter):
        jac = _jacobian(f, x, r)
        a = jac.T @ jac
        g = jac.T @ r
        improved = False
        for _ in range(30):
            step = np.linalg.solve(a + mu * np.diag(np.diag(a) + 1e-12 * np.trace(a)), g)
            x_new = np.maximum(x + step, lo)
            r_new = y - f(x_new)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                improved = True
                break
            mu *= 4.0
        if not improved:
            break
        done = cost - cost_new <= 1e-12 * cost or float(np.max(np.abs(x_new - x))) < 1e-9
        x, r, cost = x_new, r_new, cost_new
        mu = max(mu / 3.0, 1e-12)
        if done:
            break
    return x, _jacobian(f, x, r)


def _inflation(r: NDArray[np.float64], flight: NDArray[np.int64]) -> float:
    """(1 + ρ₁)/(1 − ρ₁) for the residuals' lag-1 correlation within each flight: consecutive
    samples share the same transient, so n samples carry less than n samples' information."""
    same = flight[1:] == flight[:-1]
    num = float((r[1:] * r[:-1])[same].sum())
    den = float((r * r).sum())
    rho1 = min(max(num / den if den > 0 else 0.0, 0.0), 0.99)
    return (1.0 + rho1) / (1.0 - rho1)


def _covariance(jac: NDArray[np.float64], r: NDArray[np.float64], flight: NDArray[np.int64]) -> NDArray[np.float64]:
    """s² (JᵀJ)⁻¹ with s² = RSS/(n − p), inflated for correlated residuals (:func:`_inflation`)."""
    n, p = jac.shape
    s2 = float(r @ r) / max(1, n - p)
    return s2 * _inflation(r, flight) * np.linalg.pinv(jac.T @ jac)


def _value_jacobian(problem: _Problem, x: NDArray[np.float64], keys: list[str]) -> NDArray[np.float64]:
    """∂(airframe values)/∂x, to carry x's covariance over to the keys."""
    out = np.empty((len(keys), x.size))
    for k in range(x.size):
        h = 1e-6 * max(1.0, abs(x[k]))
        up, down = x.copy(), x.copy()
        up[k] += h
        down[k] -= h
        vu, vd = problem.values(up), problem.values(down)
        out[:, k] = [(vu[key] - vd[key]) / (2 * h) for key in keys]
    return out


def _rms(r: NDArray[np.float64]) -> float:
    return float(np.sqrt(np.mean(r * r)))


def _solve(
    cfg: Config, data: _Data, drag_mode: str, fit_exponent: bool
) -> tuple[_Problem, NDArray[np.float64], NDArray[np.float64]]:
    problem = _Problem(cfg, data, drag_mode, fit_exponent)
    x, jac = _levenberg_marquardt(problem)
    sw = np.sqrt(data.weight)
    return problem, x, _covariance(jac, sw * (data.power - problem.power(x)), data.flight)


def estimate_power_lag(
    flights: Sequence[FlightSamples], cfg: Config, drag_mode: str = "separate", fit_exponent: bool = False
) -> float:
    """The delay (s) of the logged power behind the logged velocity that fits best: fit at the
    current guess, then scan :data:`LAG_GRID_S` with those parameters, twice. The condition is
    interpolated, not the measured power, so no lag smooths the measurement's noise away."""
    lag = 0.0
    for _ in range(2):
        _, x, _ = _solve(cfg, _stack(flights, lag), drag_mode, fit_exponent)
        rss = []
        for tau in LAG_GRID_S:
            shifted = _Problem(cfg, _stack(flights, float(tau)), drag_mode, fit_exponent)
            r = shifted.data.power - shifted.power(x)
            rss.append(float(shifted.data.weight @ (r * r)))
        lag = float(LAG_GRID_S[int(np.argmin(rss))])
    return lag


_EXPONENT_NOTE = (
    "power coefficient and exponent correlate {:+.3f}: rotor speeds span a "
    "narrow band, so only their product at hover speed is well determined"
)


def _drag_mode(cfg: Config, drag_mode: str, notes: list[str]) -> str:
    """The drag mode the configured frame drag allows (``auto`` narrowed where it must be); a note
    says why when the coefficient is 0; a mode that cannot be fitted is refused."""
    fd = cfg.airframe.frame_drag
    mode = drag_mode
    if fd.coefficient <= 0:  # areas that multiply a zero C_D: nothing the flights can see
        if mode != "auto":
            raise CalibrationError(
                f"--drag {mode}: frame_drag.coefficient is 0, so the frame's areas have no effect; "
                "set a drag coefficient in the configuration, or use --drag auto"
            )
        mode = "linear" if fd.linear_n_per_mps > 0 else "none"
        notes.append(
            "frame_drag.coefficient is 0: "
            + ("the airframe's drag is linear, so linear_n_per_mps was fitted" if mode == "linear"
               else "the airframe has no drag to fit, so only the power was fitted")
        )  # fmt: skip
    elif mode == "scale" and fd.frontal_area_m2 <= 0 and fd.top_area_m2 <= 0:
        raise CalibrationError("one drag scale needs a configured frame drag area (both are 0); use --drag separate")
    elif mode == "auto" and fd.frontal_area_m2 <= 0 and fd.top_area_m2 <= 0:
        mode = "separate"
    return mode


def fit_airframe(
    flights: Sequence[FlightSamples],
    cfg: Config,
    *,
    drag_mode: str = "auto",
    fit_exponent: bool = False,
    power_lag_s: float | None = None,
) -> FitResult:
    """Fit ``cfg``'s airframe to the flights' measured power (see the module docstring).

    ``drag_mode``: ``separate`` fits the frontal and top areas, ``scale`` one factor on both,
    ``auto`` fits them separately unless they come out correlated beyond
    :data:`MAX_AREA_CORRELATION` (then one scale, with a note saying so). ``power_lag_s``: how
    far the logged power lags the logged velocity; None estimates it (:func:`estimate_power_lag`).
    """
    if drag_mode not in DRAG_MODES:
        raise CalibrationError(f"drag mode must be one of {', '.join(DRAG_MODES)}, got {drag_mode!r}")
    if not flights:
        raise CalibrationError("no flight logs to calibrate from")
    data = _stack(flights)
    spread = float(np.percentile(data.airspeed, 95) - np.percentile(data.airspeed, 5))
    if spread < MIN_SPEED_SPREAD_MPS:
        files = ", ".join(f.path for f in flights)
        raise CalibrationError(
            f"{files}: too little speed spread: airspeeds span only {spread:.1f} m/s (5-95 %), at least "
            f"{MIN_SPEED_SPREAD_MPS:g} m/s needed to tell drag from the power coefficient; add a transport at another λ"
        )
    notes: list[str] = []
    mode = _drag_mode(cfg, drag_mode, notes)
    lag = power_lag_s
    if lag is None:
        lag = estimate_power_lag(flights, cfg, "separate" if mode == "auto" else mode, fit_exponent)
    data = _stack(flights, lag)
    area_corr = None
    if mode in ("auto", "separate"):
        problem, x, cov = _solve(cfg, data, "separate", fit_exponent)
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        area_corr = float(cov[0, 1] / (sd[0] * sd[1])) if sd[0] > 0 and sd[1] > 0 else 1.0
        if mode == "auto" and abs(area_corr) > MAX_AREA_CORRELATION:
            notes.append(
                f"frontal and top areas are not separately identifiable from these flights (correlation "
                f"{area_corr:+.3f}): one scale on both was fitted, keeping their configured ratio"
            )
            mode = "scale"
        else:
            mode = "separate"
    if mode in ("scale", "linear", "none"):
        problem, x, cov = _solve(cfg, data, mode, fit_exponent)
    before_v = problem.values(np.array(problem.x0))
    after_v = problem.values(x)
    keys = list(after_v)
    vj = _value_jacobian(problem, x, keys)
    vcov = vj @ cov @ vj.T
    sig = np.sqrt(np.maximum(np.diag(vcov), 0.0))
    xs = np.sqrt(np.maximum(np.diag(cov), 0.0))
    corr = cov / np.outer(np.where(xs > 0, xs, 1.0), np.where(xs > 0, xs, 1.0))
    if fit_exponent:
        c_e = float(vcov[keys.index(COEFFICIENT), keys.index(EXPONENT)])
        denom = sig[keys.index(COEFFICIENT)] * sig[keys.index(EXPONENT)]
        notes.append(_EXPONENT_NOTE.format(c_e / denom if denom > 0 else 1.0))
    pb, pa = problem.power(np.array(problem.x0)), problem.power(x)
    bounds = np.cumsum([0] + [f.used for f in flights])
    return FitResult(
        parameters=[Parameter(k, before_v[k], after_v[k], float(s)) for k, s in zip(keys, sig, strict=True)],
        rms_before_w=_rms(data.power - pb),
        rms_after_w=_rms(data.power - pa),
        rms_weighted_before_w=_rms(np.sqrt(data.weight) * (data.power - pb)),
        rms_weighted_after_w=_rms(np.sqrt(data.weight) * (data.power - pa)),
        mean_power_w=float(data.power.mean()),
        samples=int(data.power.size),
        flights=[f.counts() for f in flights],
        drag_mode=mode,
        power_lag_s=lag,
        area_correlation=area_corr,
        correlation=corr.tolist(),
        notes=notes,
        predicted_before_w=[pb[bounds[i] : bounds[i + 1]] for i in range(len(flights))],
        predicted_after_w=[pa[bounds[i] : bounds[i + 1]] for i in range(len(flights))],
    )
