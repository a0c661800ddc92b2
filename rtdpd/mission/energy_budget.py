"""Will the battery suffice? The mission's energy, the battery's, and the verdict.

Pure: numbers in, numbers out; no clock, no I/O. The daemon asks it at ``mission start`` and
on every set-point tick of the transport, ``rtdpd plan --battery-wh`` asks it offline, so the
two answer the same question the same way.

The prediction is the planner's own journey (the receding horizon flown on its reduced model,
what ``rtdpd plan`` prints) plus the vertical parts it does not plan, kept simple and on the
safe side: the take-off climbs at MPC_TKO_SPEED with hover power plus the potential energy
through a propulsive efficiency; the landing descends on PX4's Land profile with hover power;
the hover at B waits for ``mission.handback_settle_max_s`` at most; the payload-free return
leg is planned like the outbound one; between take-off and transport the vehicle hovers for
``STARTUP_S`` (the journey's tables, the first set-points, PX4's switch to OFFBOARD).

One test, three uses: :func:`needed_j` (energy spent so far + margin x the predicted remainder)
against the energy above the reserve. At the start nothing is spent and the remainder is the
whole mission; in flight (:class:`ReserveWatch`) the spent part is what was counted (and the
predicted take-off and start-up, which are not counted); a goal change asks it with the
remainder to the new goal. A mission the start accepted therefore passes the in-flight test at
the moment its transport begins: it can fail only on energy really spent beyond the plan.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rtdpd.config import Config, replace_in
from rtdpd.errors import InvalidArgument
from rtdpd.planner import Environment, Planner, environment_from_config, fly_receding_horizon
from rtdpd.planner.journey import JourneyResult

G_MPS2 = 9.80665
J_PER_WH = 3600.0
#: Electrical power to potential energy in a climb (motor x ESC x propeller). 0.5 is a
#: conservative figure for small multirotors; the climb's hover share dominates anyway.
CLIMB_EFFICIENCY = 0.5
#: PX4's MPC_TKO_RAMP_T default: the take-off's climb speed ramps up over this time, which
#: costs about half of it in extra hover (the test vehicle measured 0.96 Wh for 10 m at 3 m/s;
#: predicted 0.72 Wh without the ramp, 0.96 Wh with it).
TAKEOFF_RAMP_S = 3.0
#: PX4's MPC_LAND_ALT1 / MPC_LAND_ALT2 defaults: Land descends fast above ALT1, at
#: MPC_LAND_SPEED below ALT2, and in between on a linear ramp of speed over height.
LAND_ALT1_M = 10.0
LAND_ALT2_M = 5.0
#: The remaining-charge check in flight must hold this long before it acts: PX4's
#: remaining % follows the voltage, which sags under load and jumps back at once.
CONFIRM_S = 2.0
#: Hover between the take-off (or the start in the air) and the transport: the journey's tables,
#: half a second of set-points before PX4 accepts OFFBOARD, its acknowledgement (about 1 s on
#: the test vehicle; 3 s is the daemon's bound on the set-points before the switch).
STARTUP_S = 3.0


@dataclass(frozen=True)
class VerticalSpeeds:
    """PX4's climb and descent speeds (m/s): MPC_TKO_SPEED, MPC_Z_VEL_MAX_DN, MPC_LAND_SPEED."""

    takeoff_mps: float = 1.5
    descent_fast_mps: float = 1.5
    land_mps: float = 0.7

    @classmethod
    def from_config(cls, cfg: Config, px4: dict[str, float] | None = None) -> VerticalSpeeds:
        """From the px4 section, overridden by values read from the autopilot (``px4``)."""
        got = px4 or {}
        p = cfg.px4
        return cls(
            got.get("MPC_TKO_SPEED", p.MPC_TKO_SPEED),
            got.get("MPC_Z_VEL_MAX_DN", p.MPC_Z_VEL_MAX_DN),
            got.get("MPC_LAND_SPEED", p.MPC_LAND_SPEED),
        )


def takeoff_energy_j(hover_w: float, mass_kg: float, height_m: float, climb_mps: float) -> float:
    """Hover power for the climb's duration (and half PX4's speed ramp) plus the potential
    energy through CLIMB_EFFICIENCY."""
    if height_m <= 0.0:
        return 0.0
    climb_s = height_m / climb_mps + 0.5 * TAKEOFF_RAMP_S
    return hover_w * climb_s + mass_kg * G_MPS2 * height_m / CLIMB_EFFICIENCY


def descent_time_s(height_m: float, speeds: VerticalSpeeds) -> float:
    """Time PX4's Land takes from ``height_m`` (its speed profile over height, integrated)."""
    h = max(0.0, height_m)
    fast, slow = speeds.descent_fast_mps, speeds.land_mps
    t = min(h, LAND_ALT2_M) / slow + max(0.0, h - LAND_ALT1_M) / fast
    lo, hi = LAND_ALT2_M, min(h, LAND_ALT1_M)
    if hi > lo:  # v(z) = slow + (fast - slow)(z - lo)/(ALT1 - lo): ∫dz/v
        k = (fast - slow) / (LAND_ALT1_M - LAND_ALT2_M)
        t += (hi - lo) / slow if abs(k) < 1e-9 else math.log((slow + k * (hi - lo)) / slow) / k
    return t


def landing_energy_j(hover_w: float, height_m: float, speeds: VerticalSpeeds) -> float:
    """Hover power over the descent (the potential energy is not given back by the rotors)."""
    return hover_w * descent_time_s(height_m, speeds)


@dataclass(frozen=True)
class EnergyPrediction:
    """A mission's energy, by part (J); ``distance_m`` is the transport's."""

    distance_m: float
    transport_j: float
    transport_s: float
    takeoff_j: float = 0.0
    hover_at_goal_j: float = 0.0
    return_j: float = 0.0
    landing_j: float = 0.0
    startup_j: float = 0.0
    return_m: float | None = None  # the return leg's length (None: ``distance_m``)
    #: The transport's energy (J) flown by each boundary of its plan (m): (metres, joules) pairs,
    #: from (0, 0) to (distance_m, transport_j). Empty: spread evenly over the distance.
    profile: tuple[tuple[float, float], ...] = ()

    @property
    def total_j(self) -> float:
        return (self.takeoff_j + self.startup_j + self.transport_j + self.hover_at_goal_j + self.return_j
                + self.landing_j)  # fmt: skip

    def remainder_j(self, remaining_m: float, *, returning: bool = False) -> float:
        """What is still to come, ``remaining_m`` before the leg's end: the leg's energy per metre
        of its plan (the cruise dominates it) over the distance really left, also beyond the
        plan's length (blown back, a goal moved), then the hover at B and the return (outbound),
        and the landing. An unknown distance counts as the whole leg."""
        back_m = self.return_m if self.return_m is not None else self.distance_m
        if returning:
            left_m = max(0.0, remaining_m) if math.isfinite(remaining_m) else back_m
            return (self.return_j * left_m / back_m if back_m > 0.0 else self.return_j) + self.landing_j
        return self.transport_left_j(remaining_m) + self.hover_at_goal_j + self.return_j + self.landing_j

    def transport_left_j(self, remaining_m: float) -> float:
        """The transport's energy still to come ``remaining_m`` before B: what its plan spends on
        the metres left (the acceleration is spent early, the cruise and the braking late), and
        beyond the plan's length the plan's mean per metre."""
        d, e = self.distance_m, self.transport_j
        if not math.isfinite(remaining_m):
            return e
        left = max(0.0, remaining_m)
        if left >= d:
            return e + (left - d) * e / d
        if len(self.profile) < 2:
            return e * left / d
        s_m, e_j = zip(*self.profile, strict=True)
        return e - float(np.interp(d - left, s_m, e_j))

    def retargeted(self, goal_from_a_m: float) -> EnergyPrediction:
        """The same mission to a moved goal ``goal_from_a_m`` from A: the transport is costed per
        metre of what is left (``remainder_j``), the return leg (if any) over its new length."""
        if self.return_j == 0.0:
            return self
        back_m = self.return_m if self.return_m is not None else self.distance_m
        new_m = max(0.0, goal_from_a_m)
        return replace(self, return_j=self.return_j * new_m / back_m if back_m > 0 else self.return_j, return_m=new_m)

    def to_json(self) -> dict[str, float]:
        return {
            "takeoff_wh": wh(self.takeoff_j),
            "startup_wh": wh(self.startup_j),
            "transport_wh": wh(self.transport_j),
            "hover_at_goal_wh": wh(self.hover_at_goal_j),
            "return_wh": wh(self.return_j),
            "landing_wh": wh(self.landing_j),
            "total_wh": wh(self.total_j),
        }


def wh(j: float) -> float:
    return round(j / J_PER_WH, 2)


def predict_mission(
    cfg: Config,
    lam: float,
    distance_m: float,
    *,
    altitude_m: float,
    takeoff: bool = True,
    return_home: bool = False,
    lambda_return: float | None = None,
    track_deg: float = 0.0,
    speeds: VerticalSpeeds | None = None,
    planner: Planner | None = None,
    env: Environment | None = None,
) -> EnergyPrediction:
    """The whole mission's energy at λ: take-off (if asked), the journey to B, the hover at B,
    the payload-free return at ``lambda_return`` (or λ) if asked, and the landing from
    ``altitude_m``. ``planner``/``env``: the transport's, when the caller has them cached."""
    if not (distance_m > 0.0 and math.isfinite(distance_m)):
        raise InvalidArgument(f"distance must be > 0 m, got {distance_m}")
    speeds = speeds or VerticalSpeeds.from_config(cfg)
    planner = planner or Planner.from_config(cfg)
    env = env or environment_from_config(cfg, track_deg)
    out = fly_receding_horizon(planner, distance_m, lam, env)
    hover_w = planner.model.hover_power(env.air_density_kgm3)
    profile = energy_profile(planner, out, env)
    pred = EnergyPrediction(
        distance_m=distance_m,
        transport_j=out.energy_j,
        transport_s=out.time_s,
        takeoff_j=takeoff_energy_j(hover_w, planner.model.mass_kg, altitude_m, speeds.takeoff_mps) if takeoff else 0.0,
        hover_at_goal_j=hover_w * cfg.mission.handback_settle_max_s,
        startup_j=hover_w * STARTUP_S,
        landing_j=landing_energy_j(hover_w, altitude_m, speeds),
        profile=profile,
    )
    if not return_home:
        return pred
    back_cfg = replace_in(cfg, "payload", attached=False)
    back = Planner.from_config(back_cfg)
    back_env = environment_from_config(back_cfg, (track_deg + 180.0) % 360.0)
    ret = fly_receding_horizon(back, distance_m, lam if lambda_return is None else lambda_return, back_env)
    back_hover_w = back.model.hover_power(back_env.air_density_kgm3)
    return replace(pred, return_j=ret.energy_j, landing_j=landing_energy_j(back_hover_w, altitude_m, speeds))


def energy_profile(planner: Planner, out: JourneyResult, env: Environment) -> tuple[tuple[float, float], ...]:
    """The journey's energy by distance: each stage's model power (its acceleration at its mean
    airspeed) x its time, summed and scaled to the journey's own total."""
    s, v, t = out.s_m, out.v_mps, out.t_s
    if len(s) < 2:
        return ()
    dt = np.diff(t)
    ok = dt > 0.0
    accel = np.where(ok, np.diff(v) / np.where(ok, dt, 1.0), 0.0)
    airspeed = 0.5 * (v[1:] + v[:-1]) + env.headwind_mps
    power, _ = planner.model.power(accel, airspeed, env.air_density_kgm3)
    cum = np.concatenate(([0.0], np.cumsum(np.where(ok, power * dt, 0.0))))
    if not (cum[-1] > 0.0 and np.all(np.isfinite(cum))):
        return ()
    cum *= out.energy_j / cum[-1]
    return tuple((float(a), float(b)) for a, b in zip(s, cum, strict=True))


@dataclass(frozen=True)
class BatteryBudget:
    """The battery's side: energy now and above the reserve (J); ``remaining_pct`` None = unknown."""

    capacity_wh: float
    reserve_pct: float
    remaining_pct: float | None

    @property
    def known(self) -> bool:
        return self.remaining_pct is not None and math.isfinite(self.remaining_pct) and self.remaining_pct >= 0.0

    @property
    def available_j(self) -> float:
        """Energy above the reserve (negative below it); NaN when the remaining charge is unknown."""
        if not self.known:
            return math.nan
        assert self.remaining_pct is not None
        return (min(100.0, self.remaining_pct) - self.reserve_pct) / 100.0 * self.capacity_wh * J_PER_WH

    def at(self, remaining_pct: float | None) -> BatteryBudget:
        return replace(self, remaining_pct=remaining_pct)


#: The config keys a verdict names; ``rtdpd plan`` names its flags instead.
_KEYS = ("battery.capacity_wh", "battery.reserve_pct")


@dataclass(frozen=True)
class Verdict:
    ok: bool
    needed_j: float
    available_j: float
    message: str

    def to_json(self) -> dict[str, Any]:
        return {"suffices": self.ok, "needed_wh": wh(self.needed_j), "available_wh": wh(self.available_j),
                "message": self.message}  # fmt: skip


def energy_used(figures: Mapping[str, Any]) -> tuple[float, bool]:
    """The energy counted since the transport began (J) and whether a power sensor measured it,
    from the daemon's energy figures: measured where the sensor covered the transport, else the
    model's over the same ticks, else nothing. Never the plan's sum: what has not been flown
    has not been spent (it is in the remainder)."""
    measured = figures.get("energy_measured_j")
    if measured is not None:
        return float(measured), True
    predicted = figures.get("energy_predicted_j")
    return (float(predicted) if predicted is not None else 0.0), False


def needed_j(spent_j: float, remainder_j: float, margin: float) -> float:
    """The one test of the battery check, at the start, in flight and for a goal change: what
    was spent, plus the predicted remainder x ``margin``, must fit above the reserve."""
    return spent_j + margin * remainder_j


def judge(pred: EnergyPrediction, margin: float, budget: BatteryBudget, keys: tuple[str, str] = _KEYS) -> Verdict:
    """Does the mission (its prediction x ``margin``) fit above the reserve? Both numbers in the
    message, and the settings (``keys``: of the capacity and the reserve) that set them."""
    needed = needed_j(0.0, pred.total_j, margin)
    have = budget.available_j
    of = f"{budget.remaining_pct:.0f} % of {budget.capacity_wh:g} Wh ({keys[0]})"
    rsv = f"the {budget.reserve_pct:g} % reserve ({keys[1]})"
    need = f"needs {wh(needed):.1f} Wh ({wh(pred.total_j):.1f} Wh predicted x {margin:g} battery.check_margin)"
    if have >= needed:
        return Verdict(True, needed, have, f"the mission {need}; the battery has {wh(have):.1f} Wh above {rsv}: {of}")
    return Verdict(
        False, needed, have,
        f"the battery does not suffice: the mission {need}, the battery has {wh(max(have, 0.0)):.1f} Wh above "
        f"{rsv}: {of}. Charge or swap the battery, shorten the journey, or raise lambda towards energy",
    )  # fmt: skip


@dataclass(frozen=True)
class Breach:
    """The reserve would break: what was used, what is to come, what there was (J)."""

    used_j: float
    needed_j: float
    available_j: float
    basis: str  # "energy used" (against the start's budget) or "remaining charge" (against now's)

    @property
    def message(self) -> str:
        return (
            f"battery reserve: {wh(self.used_j):.1f} Wh used, {wh(self.needed_j):.1f} Wh still needed "
            f"(with margin), only {wh(self.available_j):.1f} Wh left above the reserve ({self.basis})"
        )

    def to_json(self) -> dict[str, Any]:
        return {"used_wh": wh(self.used_j), "needed_wh": wh(self.needed_j), "available_wh": wh(self.available_j),
                "basis": self.basis}  # fmt: skip


class ReserveWatch:
    """The in-flight check of one mission, fed once per tick.

    Two tests (both :func:`needed_j`, as the start's), either ends the transport:

    * **energy used** — the energy spent so far (counted: measured, or the model's; plus the
      predicted take-off and start-up, which are not counted) plus the predicted remainder x
      margin against what there was above the reserve at the start: the robust one, since
      integrated energy does not jump; it catches a mission costlier than predicted (wind, a
      heavier payload). Counted by a power sensor (``measured``), it does not act alone while
      PX4's remaining charge says the remainder still fits: the two disagree, and a sensor that
      reads high must not land a vehicle with a good pack (``disagreement`` says so);
    * **remaining charge** — the remainder x margin against the charge PX4 reports now above
      the reserve: it catches a pack that loses charge the energy count does not see (a weak
      cell, the cold, a wrong capacity_wh). PX4's remaining % sags under load, so this one must
      hold for ``CONFIRM_S`` before it counts.
    """

    def __init__(self, pred: EnergyPrediction, start: BatteryBudget, margin: float, *, took_off: bool) -> None:
        self.pred = pred
        self.start = start
        self.margin = margin
        self.start_available_j = start.available_j
        # Spent before the transport and not in the energy count: predicted, as the start judged it.
        self.spent_before_j = (pred.takeoff_j if took_off else 0.0) + pred.startup_j
        self.breach: Breach | None = None
        self.disagreement: str | None = None  # the first time a measured count and PX4's charge disagreed
        self.goal_checks = 0
        self._low_since: float | None = None

    def update(
        self, t_s: float, used_j: float, remaining_m: float, remaining_pct: float | None, *,
        returning: bool = False, measured: bool = False,
    ) -> Breach | None:  # fmt: skip
        """A :class:`Breach` the first time the reserve would break, else None. ``returning``:
        ``remaining_m`` is to A on the return leg; ``measured``: ``used_j`` is a power sensor's."""
        if self.breach is not None:
            return None
        used = self.spent_before_j + max(0.0, used_j)
        rest = self.pred.remainder_j(remaining_m, returning=returning)
        need_now = needed_j(0.0, rest, self.margin)
        now = self.start.at(remaining_pct).available_j
        if needed_j(used, rest, self.margin) > self.start_available_j:
            if not (measured and now >= need_now):  # NaN (PX4's charge unknown): the count decides
                self.breach = Breach(used, need_now, self.start_available_j - used, "energy used")
                return self.breach
            if self.disagreement is None:
                self.disagreement = (
                    f"the power sensor counts {wh(used):.1f} Wh used, too much for the {wh(need_now):.1f} Wh still "
                    f"needed, but PX4's remaining charge ({remaining_pct:.0f} %) has {wh(now):.1f} Wh above the "
                    "reserve: not acted on; check the power sensor"
                )
        if not (now < need_now):  # also NaN: the charge unknown for now
            self._low_since = None
            return None
        self._low_since = t_s if self._low_since is None else self._low_since
        if t_s - self._low_since >= CONFIRM_S:
            self.breach = Breach(used, need_now, now, "remaining charge")
        return self.breach

    def goal_change(
        self, used_j: float, to_goal_m: float, goal_from_a_m: float, remaining_pct: float | None, *,
        returning: bool = False,
    ) -> Verdict:  # fmt: skip
        """The battery check again for a goal moved in flight, ``to_goal_m`` from here and
        ``goal_from_a_m`` from A: the energy spent plus the remainder to the new goal (x margin)
        against the start's energy above the reserve, and the remainder against PX4's charge now.
        Accepted, the watch judges the new goal from now on."""
        pred = self.pred.retargeted(goal_from_a_m)
        used = self.spent_before_j + max(0.0, used_j)
        rest = pred.remainder_j(to_goal_m, returning=returning)
        need, have = needed_j(used, rest, self.margin), self.start_available_j
        now = self.start.at(remaining_pct).available_j
        self.goal_checks += 1
        to = f"the new goal ({to_goal_m:.0f} m from here) needs {wh(need):.1f} Wh"
        how = (
            f"{wh(used):.1f} Wh used + {wh(rest):.1f} Wh to come x {self.margin:g} battery.check_margin; "
            f"the battery had {wh(have):.1f} Wh above the {self.start.reserve_pct:g} % reserve "
            f"(battery.reserve_pct) of {self.start.capacity_wh:g} Wh (battery.capacity_wh) at the start"
        )
        if need > have:
            return Verdict(False, need, have, f"the battery does not suffice: {to} ({how}). Keep the goal or "
                           "choose a nearer one")  # fmt: skip
        need_now = needed_j(0.0, rest, self.margin)
        if now < need_now:
            return Verdict(
                False, need_now, now,
                f"the battery does not suffice: the new goal ({to_goal_m:.0f} m from here) needs {wh(need_now):.1f} Wh "
                f"more ({wh(rest):.1f} Wh to come x {self.margin:g} battery.check_margin), PX4's remaining charge "
                f"({remaining_pct:.0f} %) has {wh(now):.1f} Wh above the reserve. Keep the goal or choose a nearer one",
            )  # fmt: skip
        self.pred = pred
        return Verdict(True, need, have, f"{to} ({how})")

    def to_json(self) -> dict[str, Any]:
        return {
            "predicted": self.pred.to_json(),
            "start_available_wh": wh(self.start_available_j),
            "margin": self.margin,
            "breach": self.breach.to_json() if self.breach is not None else None,
            "sensor_disagrees": self.disagreement,
        }
