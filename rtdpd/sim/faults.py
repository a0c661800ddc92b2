"""What ``simulate_transport`` adds to a clean flight: faults, the ground, and PX4's answer to
an envelope fault (brake and Hold, or Land), flown by the same PX4 control.

The simulator's frame is x north / y west / z up with the start (A, at the transport height)
at z = 0; the ground lies ``environment.altitude_m - environment.ground_elevation_m`` below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rtdpd.config import Config
from rtdpd.mission.envelope import EnvelopeFault
from rtdpd.mission.types import Sample
from rtdpd.physics.atmosphere import G0
from rtdpd.sim.multirotor import Multirotor

#: PX4's MPC_LAND_ALT1 / MPC_LAND_ALT2 defaults (m above the ground): Land descends at
#: MPC_Z_VEL_MAX_DN above the first, at MPC_LAND_SPEED below the second.
LAND_ALT1_M, LAND_ALT2_M = 10.0, 5.0
#: After an envelope fault the simulation flies PX4's action at most this long (s).
ACTION_MAX_S = 60.0


@dataclass(frozen=True)
class SimFaults:
    """Faults of a simulated flight, each from ``t_s`` (simulated seconds) on."""

    t_s: float = 0.0
    thrust_fraction: float = 1.0  # each rotor gives at most this share of its full thrust
    reported_up_drift_mps: float = 0.0  # the reported height drifts up (the true one does not)

    def reported(self, sample: Sample) -> Sample:
        """The sample as the estimator reports it."""
        if self.reported_up_drift_mps == 0.0 or sample.t_s < self.t_s:
            return sample
        n, e, d = sample.position_ned_m
        drift = self.reported_up_drift_mps * (sample.t_s - self.t_s)
        return Sample(sample.t_s, (n, e, d - drift), sample.velocity_ned_mps, sample.attitude_rad,
                      sample.wind_ne_mps)  # fmt: skip


class Ground:
    """The ground under the simulated vehicle: it rests there (level, still) while its thrust
    is below its weight, as the test vehicle does; the first contact's speed is kept."""

    def __init__(self, cfg: Config) -> None:
        env = cfg.environment
        self.z_m = -(env.altitude_m - env.ground_elevation_m)
        self.landed = False
        self.contact_t_s: float | None = None
        self.contact_mps: float | None = None  # vertical speed at the first contact

    def after_step(self, veh: Multirotor, t_s: float) -> None:
        s = veh.s
        if s[2] > self.z_m:
            self.landed = False
            return
        weight = veh.p.mass_kg * G0
        lifting = veh.rotor_wrench()[0] > 1.02 * weight
        if self.landed and lifting:
            return
        if not self.landed and self.contact_t_s is None:
            self.contact_t_s, self.contact_mps = t_s, -s[5]
        self.landed = True
        s[2] = self.z_m
        for i in (3, 4, 5, 6, 7, 9, 10, 11):
            s[i] = 0.0


@dataclass
class Ending:
    """PX4 flying the action an envelope fault asked for: ``hold`` brakes with zero velocity
    set-points to rest, then holds that point (PX4 Hold); ``land`` holds the point of the fault
    horizontally and descends at PX4's landing speeds until on the ground."""

    fault: EnvelopeFault
    t0_s: float
    start_ne: tuple[float, float]
    hold_ned: tuple[float, float, float] | None = None
    done_t_s: float | None = None

    def command(
        self, cfg: Config, t_s: float, ned: tuple[float, float, float], v_ned: tuple[float, float, float],
        ground: Ground,
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(position, velocity) set-point for PX4 now, NaN where not controlled."""
        nan = math.nan
        if self.fault.action == "land":
            height = ned[2] * -1.0 - ground.z_m
            px4 = cfg.px4
            fast, slow = px4.MPC_Z_VEL_MAX_DN, px4.MPC_LAND_SPEED
            frac = min(1.0, max(0.0, (height - LAND_ALT2_M) / (LAND_ALT1_M - LAND_ALT2_M)))
            if ground.landed and self.done_t_s is None:
                self.done_t_s = t_s
            return (self.start_ne[0], self.start_ne[1], nan), (nan, nan, slow + (fast - slow) * frac)
        if self.hold_ned is None:
            if math.hypot(v_ned[0], v_ned[1]) > 0.3:
                return (nan, nan, nan), (0.0, 0.0, 0.0)
            self.hold_ned = ned
        if self.done_t_s is None and math.hypot(v_ned[0], v_ned[1]) < 0.2:
            self.done_t_s = t_s
        return self.hold_ned, (nan, nan, nan)

    def finished(self, t_s: float) -> bool:
        return (self.done_t_s is not None and t_s >= self.done_t_s + 1.0) or t_s - self.t0_s > ACTION_MAX_S
