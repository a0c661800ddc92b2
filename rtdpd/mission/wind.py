"""The along-track head wind learned in flight, from what the vehicle does. No I/O, no clock.

At steady speed the tilt holds the drag (Algorithm 1 at a = 0: ``g tan θ = D(V_air, θ)/m``),
so the tilt flown says the air-relative speed the model needs for it, and the head wind is
that air speed minus the ground speed along the track. Near-steady samples also carry the
measured acceleration: ``g tan θ − a = D/m``. A sample may instead carry the autopilot's
own wind estimate (PX4's WIND_COV). That one is checked before it is used: EKF2's drag fusion
with coefficients that do not fit the airframe reads several m/s in still air. It is taken only
while the daemon's own tilt estimate (the same samples, steady, for at least ``tau``) agrees
within ``AGREE_MPS`` and the air speed it implies is one the airframe can fly at its tilt
limit; otherwise the tilt estimate is used, and each change of that verdict is a
:class:`WindRejected` note for the journal, status and the ground station. Every estimate is
capped at the head wind the airframe can hover against (its tilt limit) and ``max_mps``.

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
#: Largest difference (m/s) between the autopilot's head wind and the tilt's for the autopilot's to be used.
AGREE_MPS = 1.5


@dataclass(frozen=True)
class WindRejected:
    """The autopilot's wind estimate stopped (or resumed) being used: ``reason`` says why, with figures."""

    t_s: float
    autopilot_mps: float  # its head wind along the track
    tilt_mps: float | None  # the daemon's own, None before it has enough steady flight
    reason: str
    used: bool = False  # True: it agrees again and is used from here


@dataclass(frozen=True)
class WindSettings:
    """How the head wind is learned: low-pass time constant (s), announcement step (m/s),
    plausible magnitude (m/s) beyond which it is capped."""

    tau_s: float = 3.0
    step_mps: float = 0.5
    max_mps: float = 15.0
    max_tilt_deg: float = 45.0  # the tilt limit (PX4 MPC_TILTMAX_AIR): the most head wind it can fly against

    def __post_init__(self) -> None:
        if not (self.tau_s > 0 and self.step_mps > 0 and self.max_mps > 0 and 0 < self.max_tilt_deg < 80):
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
        # The most head wind the airframe can hover against: the air speed its tilt limit holds.
        self.flyable_mps = airspeed(airspeed.gravity_mps2 * math.tan(math.radians(settings.max_tilt_deg)))
        self.tilt_mps: float | None = None  # the daemon's own estimate, low-passed (checks the autopilot's)
        self.tilt_s = 0.0  # steady flight in it (s)
        self.autopilot_mps: float | None = None  # the autopilot's latest head wind
        self.autopilot_rejected: str | None = None  # why the autopilot's is not used now (None: used or absent)
        self.notes: list[WindRejected] = []  # verdict changes not yet taken by the mission
        self._verdict: str | None = None  # kind of the last verdict on the autopilot's wind (None: used)
        # (status always has the newest reason; the journal hears refused <-> used only)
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
        tilt = self._tilt(sample, unit_ne, v_along, accel)
        if tilt is not None and math.isfinite(tilt) and abs(tilt) <= self.settings.max_mps + GATE_MPS:
            k = max(dt / (self.settings.tau_s + dt), dt / (self.tilt_s + dt))
            self.tilt_mps = tilt if self.tilt_mps is None else self.tilt_mps + k * (tilt - self.tilt_mps)
            self.tilt_s += dt
        if sample.wind_ne_mps is not None:  # the autopilot's estimate: air moving towards (N, E)
            w = sample.wind_ne_mps
            ap = -(w[0] * unit_ne[0] + w[1] * unit_ne[1])
            self.autopilot_mps = ap
            if self._check_autopilot(t, ap, v_along):
                self.source = "autopilot"
                return ap
        if tilt is None:
            return None
        self.source = "tilt"
        return tilt

    def _tilt(self, sample: Sample, unit_ne: tuple[float, float], v_along: float, accel: float) -> float | None:
        """The head wind this sample's tilt holds at steady speed, or None."""
        if sample.attitude_rad is None or abs(accel) > STEADY_ACCEL_MPS2:
            return None
        fn, fe = specific_force_ne(sample.attitude_rad, self.airspeed.gravity_mps2)
        f_along = fn * unit_ne[0] + fe * unit_ne[1]
        if not math.isfinite(f_along):
            return None
        return self.airspeed(f_along - accel) - v_along

    def _check_autopilot(self, t_s: float, ap: float, v_along: float) -> bool:
        """Whether the autopilot's head wind may be used now; a change of verdict becomes a note."""
        tilt = self.tilt_mps if self.tilt_s >= self.settings.tau_s else None
        air = v_along + ap
        kind: str | None = None
        why = f"PX4's wind {ap:+.1f} m/s agrees with the tilt's"
        if not math.isfinite(ap):
            kind, why = "invalid", "PX4's wind is not a number"
        elif abs(air) > self.flyable_mps:
            kind = "unflyable"
            why = (f"PX4's wind {ap:+.1f} m/s means {air:.1f} m/s air speed, beyond the {self.flyable_mps:.1f} m/s "
                   f"the airframe flies at its {self.settings.max_tilt_deg:g} deg tilt limit")  # fmt: skip
        elif tilt is None:
            kind, why = "unchecked", f"PX4's wind {ap:+.1f} m/s not used yet: too little steady flight to check it"
        elif abs(ap - tilt) > AGREE_MPS:
            kind = "disagrees"
            why = f"PX4's wind {ap:+.1f} m/s disagrees with the tilt's {tilt:+.1f} m/s (by > {AGREE_MPS:g} m/s)"
        if kind != "unchecked":  # the first seconds of every flight are no news
            if (kind is None) != (self._verdict is None):  # refused <-> used: one note each way
                self.notes.append(WindRejected(t_s, ap, tilt, why, used=kind is None))
            self._verdict = kind
        self.autopilot_rejected = None if kind is None else why
        return kind is None

    def report(self) -> dict[str, object]:
        """For status: what is flown, what each source says, and why PX4's is not used."""

        def r(x: float | None) -> float | None:
            return None if x is None else round(x, 2)

        return {
            "headwind_mps": self.announced_mps,
            "source": self.source,
            "estimate_mps": r(self.estimate_mps),
            "tilt_mps": r(self.tilt_mps),
            "autopilot_mps": r(self.autopilot_mps),
            "autopilot_rejected": self.autopilot_rejected,
            "cap_mps": round(min(self.settings.max_mps, self.flyable_mps), 2),
        }

    def update(self, sample: Sample, unit_ne: tuple[float, float]) -> float | None:
        s = self.settings
        t_prev = self._prev[0] if self._prev is not None else None
        w = self.raw(sample, unit_ne)
        if w is None or t_prev is None:
            return None
        if not (math.isfinite(w) and abs(w) <= min(s.max_mps, self.flyable_mps) + GATE_MPS):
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
        cap = min(s.max_mps, self.flyable_mps)
        self.estimate_mps = max(-cap, min(cap, self.estimate_mps))
        if self.steady_s < s.tau_s:
            return None
        if abs(self.estimate_mps - self.announced_mps) < HYSTERESIS * s.step_mps:
            return None
        stepped = round(round(self.estimate_mps / s.step_mps) * s.step_mps, 6)
        if stepped == self.announced_mps:
            return None
        self.announced_mps = stepped
        return stepped
