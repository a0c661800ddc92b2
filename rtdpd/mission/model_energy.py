"""The planner's power model integrated over the ticks a mission really flies: the energy the
model predicts for the speeds and accelerations flown, beside the measured one (per leg, the
summary's ``energy_predicted_j``). Pure: times come with the samples."""

from __future__ import annotations

import math

from rtdpd.mission.types import Sample
from rtdpd.physics.trim import ReducedModel


class ModelEnergy:
    """The planner's power model (Algorithm 1's pitch, Eq. 20 with the thrust ratio) at the speed
    and acceleration the vehicle really flies, integrated (trapezoid) over the same ticks and
    phases as the measured energy, so that predicted and measured compare like for like.

    The plan's own energy (``TransportMission.predicted_energy_j``) counts only the intervals
    as planned: not the hover at B, not the approach that creeps onto it, not the speeds PX4
    really flew. Acceleration is the along-track speed's slope over ``accel_window_s`` (one
    telemetry step would be noise); vertical motion is outside the model (it holds altitude).
    """

    def __init__(
        self, model: ReducedModel, rho_kgm3: float, headwind_mps: float = 0.0, *,
        max_gap_s: float = 2.0, accel_window_s: float = 0.5,
    ) -> None:  # fmt: skip
        self.model = model
        self.rho_kgm3 = rho_kgm3
        self.headwind_mps = headwind_mps
        self.max_gap_s = max_gap_s
        self.accel_window_s = accel_window_s
        self.energy_j = 0.0
        self.covered_s = 0.0
        self.power_w: float | None = None  # at the last tick
        self._last_t: float | None = None
        self._speeds: list[tuple[float, float]] = []  # (sample time, ground speed) over the window

    def power_of(self, sample: Sample) -> float:
        """Model power (W) for one telemetry sample (and the ones before it, for the acceleration)."""
        speed = math.hypot(sample.velocity_ned_mps[0], sample.velocity_ned_mps[1])
        speeds = self._speeds
        if not speeds or sample.t_s > speeds[-1][0]:
            speeds.append((sample.t_s, speed))
        while len(speeds) > 2 and speeds[-1][0] - speeds[1][0] >= self.accel_window_s:
            speeds.pop(0)
        (t0, v0), (t1, v1) = speeds[0], speeds[-1]
        accel = (v1 - v0) / (t1 - t0) if t1 - t0 >= 0.5 * self.accel_window_s else 0.0
        power, _ = self.model.power(accel, speed + self.headwind_mps, self.rho_kgm3)
        return float(power)

    def add(self, t_s: float, sample: Sample) -> None:
        """Integrate up to ``t_s`` (a tick) at the power of ``sample`` (the newest good one)."""
        p = self.power_of(sample)
        if not math.isfinite(p):
            self._last_t = None
            return
        last_t, last_p = self._last_t, self.power_w
        if last_t is not None and last_p is not None and 0 < t_s - last_t <= self.max_gap_s:
            self.energy_j += 0.5 * (p + last_p) * (t_s - last_t)
            self.covered_s += t_s - last_t
        self._last_t, self.power_w = t_s, p

    def use(self, model: ReducedModel, rho_kgm3: float, headwind_mps: float) -> None:
        """Go on integrating with another model: the return leg flies without the released payload."""
        self.model, self.rho_kgm3, self.headwind_mps = model, rho_kgm3, headwind_mps
