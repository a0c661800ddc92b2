"""The along-track head wind learned in flight, from what the vehicle does. No I/O, no clock.

At steady speed the tilt holds the drag (Algorithm 1 at a = 0: ``g tan θ = D(V_air, θ)/m``),
so the tilt flown says the air-relative speed the model needs for it, and the head wind is
that air speed minus the ground speed along the track. Near-steady samples also carry the
measured acceleration: ``g tan θ − a = D/m``. A sample may instead carry the autopilot's
own wind estimate (PX4's WIND_COV), which is used as it is.

Only trustworthy samples feed the estimate: near-steady (``|a|`` small, since attitude
lags the acceleration demand in a transient), with attitude, and with a plausible result.
The estimate is a time-constant low pass whose innovation is clipped (a gust moves it by
at most ``GATE_MPS`` per ``tau``), and it is announced rounded to ``step_mps`` and only
when it has moved by most of a step from the last announcement: each announcement costs a
table build, so a value wobbling around a rounding edge must not flip back and forth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rtdpd.errors import InvalidArgument
from rtdpd.mission.types import Sample
from rtdpd.physics.trim import ReducedModel

#: Largest |along-track acceleration| of a sample used (m/s²): in a harder transient the
#: attitude trails the demand and reads as wind.
STEADY_ACCEL_MPS2 = 0.5
#: Largest innovation taken at full weight (m/s); beyond it the innovation is clipped.
GATE_MPS = 2.0
#: Time constant of the acceleration's low pass (s): telemetry velocity is noisy.
ACCEL_TAU_S = 0.3
#: Longest sample gap (s) differentiated; a longer one restarts the acceleration filter.
MAX_GAP_S = 0.5
#: Share of a step the estimate must move from the last announcement before a new one.
HYSTERESIS = 0.75


@dataclass(frozen=True)
class WindSettings:
    """How the head wind is learned: low-pass time constant (s), announcement step (m/s),
    plausible magnitude (m/s) beyond which it is capped."""

    tau_s: float = 3.0
    step_mps: float = 0.5
    max_mps: float = 15.0

    def __post_init__(self) -> None:
        if not (self.tau_s > 0 and self.step_mps > 0 and self.max_mps > 0):
            raise InvalidArgument(f"wind settings must be positive, got {self}")


class AirspeedFromTilt:
    """Air-relative speed (m/s) from the drag deceleration the tilt holds: the model's
    steady ``g tan θ(V)`` tabulated once and inverted (it increases with V)."""

    def __init__(self, model: ReducedModel, rho_kgm3: float, v_max_mps: float = 40.0) -> None:
        v = np.linspace(-v_max_mps, v_max_mps, 801)
        self._v = v
        self._d = model.gravity_mps2 * np.tan(model.pitch(0.0, v, rho_kgm3))
        self.gravity_mps2 = model.gravity_mps2

    def __call__(self, drag_accel_mps2: float) -> float:
        return float(np.interp(drag_accel_mps2, self._d, self._v))


def specific_force_ne(attitude_rad: tuple[float, float, float], g: float) -> tuple[float, float]:
    """Horizontal thrust per unit mass (m/s², north, east) of a vehicle holding altitude at
    this NED attitude (roll, pitch, yaw; aerospace convention, nose up positive)."""
    phi, theta, psi = attitude_rad
    cp, sp, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    cy, sy = math.cos(psi), math.sin(psi)
    # Thrust acts along −z of the body; its vertical part holds the weight.
    up = ct * cp
    if up < 0.2:
        return (math.nan, math.nan)
    fn = -(cy * st * cp + sy * sp)
    fe = -(sy * st * cp - cy * sp)
    return (g * fn / up, g * fe / up)


class WindEstimator:
    """Fed every sample with the track's unit vector; :meth:`update` returns a new head wind
    (m/s, rounded to the step) when the estimate has moved by a step, else ``None``."""

    def __init__(self, settings: WindSettings, airspeed: AirspeedFromTilt, announced_mps: float = 0.0) -> None:
        self.settings = settings
        self.airspeed = airspeed
        self.announced_mps = announced_mps  # what the planner flies with now
        self.estimate_mps: float | None = None  # the smoothed raw estimate
        self.steady_s = 0.0  # time of accepted samples so far
        self.rejected = 0
        self.source: str | None = None  # what the last raw value came from: "autopilot" or "tilt"
        self._prev: tuple[float, float] | None = None  # (t, along speed) of the previous sample
        self._accel: float | None = None  # low-passed along-track acceleration (m/s²)

    def raw(self, sample: Sample, unit_ne: tuple[float, float]) -> float | None:
        """This sample's head wind (m/s), or ``None`` when it says nothing trustworthy."""
        v_along = sample.velocity_ned_mps[0] * unit_ne[0] + sample.velocity_ned_mps[1] * unit_ne[1]
        t = sample.t_s
        prev, self._prev = self._prev, (t, v_along)
        if prev is None or not (0.0 < t - prev[0] <= MAX_GAP_S):
            self._accel = None
            return None
        dt = t - prev[0]
        a = (v_along - prev[1]) / dt
        accel = a if self._accel is None else self._accel + dt / (ACCEL_TAU_S + dt) * (a - self._accel)
        self._accel = accel
        if sample.wind_ne_mps is not None:  # the autopilot's estimate: air moving towards (N, E)
            w = sample.wind_ne_mps
            self.source = "autopilot"
            return -(w[0] * unit_ne[0] + w[1] * unit_ne[1])
        if sample.attitude_rad is None or abs(accel) > STEADY_ACCEL_MPS2:
            return None
        fn, fe = specific_force_ne(sample.attitude_rad, self.airspeed.gravity_mps2)
        f_along = fn * unit_ne[0] + fe * unit_ne[1]
        if not math.isfinite(f_along):
            return None
        self.source = "tilt"
        return self.airspeed(f_along - accel) - v_along

    def update(self, sample: Sample, unit_ne: tuple[float, float]) -> float | None:
        s = self.settings
        t_prev = self._prev[0] if self._prev is not None else None
        w = self.raw(sample, unit_ne)
        if w is None or t_prev is None:
            return None
        if not (math.isfinite(w) and abs(w) <= s.max_mps + GATE_MPS):
            self.rejected += 1
            return None
        dt = sample.t_s - t_prev
        self.steady_s += dt
        if self.estimate_mps is None:
            self.estimate_mps = w
        else:
            # Until tau of data is in, the running mean (the filter's own warm-up); then the
            # low pass with the innovation clipped against gusts.
            k = max(dt / (s.tau_s + dt), dt / self.steady_s)
            innovation = w - self.estimate_mps
            if self.steady_s > s.tau_s:
                innovation = max(-GATE_MPS, min(GATE_MPS, innovation))
            self.estimate_mps += k * innovation
        self.estimate_mps = max(-s.max_mps, min(s.max_mps, self.estimate_mps))
        if self.steady_s < s.tau_s:
            return None
        if abs(self.estimate_mps - self.announced_mps) < HYSTERESIS * s.step_mps:
            return None
        stepped = round(round(self.estimate_mps / s.step_mps) * s.step_mps, 6)
        if stepped == self.announced_mps:
            return None
        self.announced_mps = stepped
        return stepped
