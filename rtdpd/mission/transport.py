"""The brain of one transport, with no I/O: fed telemetry samples, returns set-points.

The simulator and the daemon drive the same object. Along the track A→B it replans once
for every distance-interval boundary crossed (Section 2.3.2) and commands the decided
speed; across the track and vertically it holds position with K_pp (Section 3.1.1). In the
last interval it follows the planned constant deceleration down to B, then holds B.

Crossing detection counts the boundaries the along-track coordinate has passed; the count
only grows, so noise around a boundary or a vehicle pushed backwards never triggers a
second replan for the same boundary, and a sample that jumps several boundaries replans
once, from the newest (events report every boundary passed).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable

import numpy as np

from rtdpd.errors import PlanInfeasible
from rtdpd.mission.arrival import TRANSPORT_KI, SettledAtB, StopIntegral, VelocityBias
from rtdpd.mission.braking import Brake, model_drag_table
from rtdpd.mission.events import (
    BoundariesPassed,
    Event,
    Phase,
    PhaseChanged,
    PlanFailed,
    Replanned,
    StepResult,
    TelemetryRejected,
    WindLearned,
)
from rtdpd.mission.reference import ReferenceSmoother, mean_acceleration
from rtdpd.mission.response import Px4VelocityLead
from rtdpd.mission.settings import MissionSettings, check_goal, check_lambda
from rtdpd.mission.telemetry import TelemetryGuard
from rtdpd.mission.types import Sample, Setpoint
from rtdpd.mission.wind import AirspeedFromTilt, WindEstimator, WindRejected
from rtdpd.planner import Environment, Planner, PlanResult, SweepMode

__all__ = [  # the names this module has always offered (their homes: events.py, settings.py)
    "BoundariesPassed", "Event", "MissionSettings", "Phase", "PhaseChanged", "PlanFailed", "PlanFn", "Replanned",
    "Sample", "Setpoint", "StepResult", "TelemetryRejected", "TransportMission", "WindLearned", "WindRejected",
]  # fmt: skip

PlanFn = Callable[[float, float, float, Environment], PlanResult]


class TransportMission:
    """One A→B transport. Call :meth:`step` with every telemetry sample."""

    def __init__(
        self,
        planner: Planner,
        env: Environment,
        settings: MissionSettings,
        lam: float,
        goal_ne_m: tuple[float, float],
        *,
        yaw_deg: float = 0.0,
        plan_fn: PlanFn | None = None,
    ) -> None:
        check_lambda(lam)
        check_goal(goal_ne_m)
        self.planner = planner
        self.env = env
        self.settings = settings
        self.lam = lam
        self.goal_rel = goal_ne_m
        self.yaw_deg = yaw_deg
        self._plan = plan_fn or planner.replan
        self.phase = Phase.IDLE
        self.start_ned: tuple[float, float, float] | None = None
        self._rebase_pending = True
        self._last: Sample | None = None
        self.guard = TelemetryGuard(settings.guard)
        self._last_setpoint = Setpoint((0.0, 0.0, 0.0), yaw_deg, "hold")
        self.plan: PlanResult | None = None
        self.replans = 0
        self.predicted_energy_j = 0.0  # the model's energy for every interval flown so far
        self._brake: Brake | None = None
        self._now = 0.0
        self._hold_ne: tuple[float, float] | None = None  # where a failed mission holds
        self.lead: Px4VelocityLead | None = None
        self._smooth = ReferenceSmoother()  # set-points that change smoothly: reference.py
        self._smoothed_replans = 0
        if settings.px4 is not None:
            self.lead = Px4VelocityLead(settings.px4, model_drag_table(planner, env, settings.max_speed_mps))
        self.wind: WindEstimator | None = None
        if settings.wind is not None:
            airspeed = AirspeedFromTilt(planner.model, env.air_density_kgm3)
            self.wind = WindEstimator(settings.wind, airspeed, env.headwind_mps)
        self._pending_env: Environment | None = None
        self.settled = SettledAtB(settings.arrival_tolerance_m, settings.arrival_speed_mps)
        self.stop_integral = StopIntegral()  # cross-track integral of the transport (PX4 lead only)
        self.velocity_bias = VelocityBias()  # reported velocity less the position's (PX4 lead only)

    # ------------------------------------------------------------------ commands

    def set_goal(self, goal_ne_m: tuple[float, float]) -> None:
        """New goal, metres north/east of the mission start; takes effect on the next sample."""
        check_goal(goal_ne_m)
        self.goal_rel = goal_ne_m
        self._rebase_pending = True

    def set_lambda(self, lam: float) -> None:
        """New λ; replans from the next sample."""
        check_lambda(lam)
        self.lam = lam
        self._rebase_pending = True

    def set_environment(self, env: Environment) -> None:
        """Fly in ``env`` (a learned wind) from the next replan on; its tables should exist
        already (:meth:`Planner.tables`), or that replan builds them."""
        self._pending_env = env

    @property
    def goal_ned(self) -> tuple[float, float, float] | None:
        if self.start_ned is None:
            return None
        n0, e0, d0 = self.start_ned
        return (n0 + self.goal_rel[0], e0 + self.goal_rel[1], d0)

    @property
    def remaining_m(self) -> float:
        """Straight-line distance from the last sample to B (m)."""
        if self._last is None or self.goal_ned is None:
            return float("nan")
        g = self.goal_ned
        p = self._last.position_ned_m
        return math.hypot(g[0] - p[0], g[1] - p[1])

    @property
    def plan_origin_m(self) -> float | None:
        """Where along the track the current plan begins (m); None without a plan (the ETA's base)."""
        return self._plan_origin_s if self.plan is not None else None

    @property
    def handback_ready(self) -> bool:
        """Whether PX4 may have the vehicle back at B: its velocity integrator, wound up against
        the drag of the journey, has bled down far enough that PX4's own hold (Hold, Land) will
        not drift more than ``handback_drift_m``. Holding B keeps bleeding it (τ = K_p / K_i)."""
        if self.lead is None:
            return True
        drift = self.lead.handback_drift_m()
        if self.settled.held_s >= self.settings.handback_dwell_s:
            # Settled at B for the dwell: the integrator bleeds with K_p/K_i (4.5 s; SIH's linear drag
            # leaves ~6 m/s² of it at cruise), so waiting for the last centimetres would run into the
            # cap; a drift within the arrival tolerance is then good enough.
            return drift <= max(self.settings.handback_drift_m, self.settings.arrival_tolerance_m)
        return drift <= self.settings.handback_drift_m

    @property
    def predicted_power_w(self) -> float:
        """Model power of the interval being flown (W), from the current plan."""
        if self.plan is None or self.plan.stage_time_s[0] <= 0:
            return float("nan")
        return float(self.plan.stage_energy_j[0] / self.plan.stage_time_s[0])

    # ------------------------------------------------------------------ the tick

    def step(self, sample: Sample) -> StepResult:
        """Consume one telemetry sample; return the set-point to send now and what happened."""
        events: list[Event] = []
        rejection = self.guard.check(sample)
        if rejection is not None:
            events.append(TelemetryRejected(sample.t_s, rejection.field, rejection.reason))
            return StepResult(self._fallback(sample.t_s), events)
        self._last = sample
        self._now = sample.t_s
        lead = self.lead
        if lead is not None:
            lead.observe(sample.t_s, sample.velocity_ned_mps[:2])
        if self.start_ned is None:
            self.start_ned = sample.position_ned_m
        if self._rebase_pending:
            self._rebase(sample, events)
        if self.wind is not None and self.phase is not Phase.IDLE:
            learned = self.wind.update(sample, self.unit)
            events.extend(self.wind.notes)  # PX4's wind estimate taken or refused, and why
            self.wind.notes.clear()
            if learned is not None:
                env = Environment(self.env.interval_m, self.env.air_density_kgm3, learned)
                step = self.wind.settings.step_mps
                events.append(WindLearned(sample.t_s, learned, step, env, self.wind.source or "tilt"))
        if self.phase in (Phase.TRANSPORT, Phase.FINAL, Phase.BRAKING):
            self._check_crossings(sample, events)
        sp = self._setpoint(sample, events)
        if lead is not None:
            lead.sent(sp.velocity_ned_mps[:2])
        self._last_setpoint = sp
        return StepResult(sp, events)

    # ------------------------------------------------------------------ internals

    def _fallback(self, t_s: float) -> Setpoint:
        """While telemetry is bad: the last set-point for ``stale_after_s``, then a hold (the
        daemon commands PX4 Hold by then; the simulator has no one else to ask)."""
        if self._last is not None and t_s - self._last.t_s <= self.settings.guard.stale_after_s:
            return self._last_setpoint
        return Setpoint((0.0, 0.0, 0.0), self.yaw_deg, "hold: no valid telemetry")

    def _set_phase(self, new: Phase, t_s: float, reason: str, events: list[Event]) -> None:
        if new is not self.phase:
            events.append(PhaseChanged(t_s, self.phase, new, reason))
            self.phase = new

    def _rebase(self, sample: Sample, events: list[Event]) -> None:
        """Start a track at the current position towards the goal and plan from here."""
        self._rebase_pending = False
        self.stop_integral = StopIntegral()  # a new track: the old one's cross-track integral means nothing here
        goal = self.goal_ned
        assert goal is not None
        n, e, _ = sample.position_ned_m
        dn, de = goal[0] - n, goal[1] - e
        dist = math.hypot(dn, de)
        self.origin = (n, e)
        self.down_hold = goal[2]
        if dist <= self.settings.arrival_tolerance_m:
            self.unit = (1.0, 0.0)
            self.distance_m = dist
            self.boundaries: list[float] = []
            self.passed = 0
            self.plan = None
            self._set_phase(Phase.ARRIVING, sample.t_s, "goal within arrival tolerance", events)
            return
        self.unit = (dn / dist, de / dist)
        self.distance_m = dist
        if self.lead is not None:
            # The planner's head wind along this track is the air the drag model flies in;
            # hovering before the first plan, PX4's integrator holds its drag.
            hw = self.env.headwind_mps
            self.lead.headwind_ne = (hw * self.unit[0], hw * self.unit[1])
            if self.replans == 0:
                d = self.lead.drag(hw)
                self.lead.integral_ne = [d * self.unit[0], d * self.unit[1]]
        v0 = max(0.0, self._along_speed(sample))
        lengths = self.planner.final_lengths(dist, self.settings.interval_m, v0)
        self.boundaries = list(np.cumsum(lengths))
        self.passed = 0
        self._replan(sample, 0, 0.0, v0, events)

    def _along(self, sample: Sample) -> tuple[float, float]:
        """(along-track s, signed cross-track offset) of a sample on the current track (m)."""
        n, e, _ = sample.position_ned_m
        rn, re = n - self.origin[0], e - self.origin[1]
        u = self.unit
        return rn * u[0] + re * u[1], -rn * u[1] + re * u[0]

    def _along_speed(self, sample: Sample) -> float:
        vn, ve, _ = sample.velocity_ned_mps
        return vn * self.unit[0] + ve * self.unit[1]

    def _check_crossings(self, sample: Sample, events: list[Event]) -> None:
        s, _ = self._along(sample)
        count = bisect.bisect_right(self.boundaries, s + 1e-9)
        if count <= self.passed:
            return
        first = self.passed + 1
        self.passed = count
        events.append(BoundariesPassed(sample.t_s, first, count))
        if count >= len(self.boundaries):
            self._set_phase(Phase.ARRIVING, sample.t_s, "passed the last boundary", events)
            return
        v0 = max(0.0, self._along_speed(sample))
        self._replan(sample, count, self.boundaries[count - 1], v0, events)

    def _switch_environment(self, sample: Sample) -> None:
        """Take the pending environment. The lead's bias had absorbed the old wind's drag
        error; it is shifted by the model's drag change so the set-point does not jump."""
        env, self._pending_env = self._pending_env, None
        assert env is not None
        lead = self.lead
        if lead is not None:
            v = self._along_speed(sample)
            delta = lead.drag(v + env.headwind_mps) - lead.drag(v + self.env.headwind_mps)
            lead.bias_ne[0] += delta * self.unit[0]
            lead.bias_ne[1] += delta * self.unit[1]
            lead.headwind_ne = (env.headwind_mps * self.unit[0], env.headwind_mps * self.unit[1])
        self.env = env

    def _replan(self, sample: Sample, boundary: int, s_m: float, v0: float, events: list[Event]) -> None:
        if self._pending_env is not None:
            self._switch_environment(sample)
        remaining = self.distance_m - s_m
        try:
            result = self._plan(v0, remaining, self.lam, self.env)
        except PlanInfeasible as exc:
            events.append(PlanFailed(sample.t_s, str(exc)))
            self._start_braking(sample, str(exc), events)
            return
        self._brake = None
        self.plan = result
        self.predicted_energy_j += float(result.stage_energy_j[0])
        self._plan_origin_s = s_m
        self._plan_edges = [0.0, *np.cumsum(result.stage_length_m).tolist()]
        self.replans += 1
        events.append(Replanned(sample.t_s, boundary, s_m, v0, result))
        if result.mode is SweepMode.FINAL:
            # The final sweep fixes the interval structure down to B.
            self.boundaries = self.boundaries[:boundary] + list(s_m + np.cumsum(result.stage_length_m))
            self._set_phase(Phase.FINAL, sample.t_s, "goal within the horizon", events)
        else:
            self._set_phase(Phase.TRANSPORT, sample.t_s, "horizon sweep", events)

    def _start_braking(self, sample: Sample, why: str, events: list[Event]) -> None:
        """A sweep failed: never fall back to a fast profile; brake from the speed flown now
        at the airframe's acceleration limit (a stop already begun goes on)."""
        self.plan = None
        if self._brake is None:
            self._brake = Brake(sample.t_s, max(0.0, self._along_speed(sample)), why)
        a = self.settings.max_accel_mps2
        self._set_phase(Phase.BRAKING, sample.t_s, f"plan failed: braking to a stop at {a:g} m/s^2", events)

    def _braking_speed(self, s: float) -> float:
        assert self._brake is not None
        return self._brake.speed(self._now, self.settings.max_accel_mps2, self.distance_m - s)

    def _plan_point(self, plan: PlanResult, s: float, v_along: float, lead_s: float) -> tuple[float, int]:
        """(distance into the plan, interval index) of the point the vehicle reaches ``lead_s``
        from now; never in the second half of a horizon, whose tail is shaped by the terminal
        cost, not by where the vehicle is going."""
        q = s + max(0.0, v_along) * lead_s - self._plan_origin_s
        edges = self._plan_edges
        if plan.mode is SweepMode.HORIZON:
            q = min(q, edges[max(1, plan.stages // 2)])
        return q, bisect.bisect_right(edges, q) - 1

    def _along_setpoint(self, s: float, v_along: float) -> tuple[float, str]:
        """Along-track speed to command (m/s) and why.

        The command is the planned speed at the point the vehicle will reach after
        ``setpoint_lead_s`` (v² linear in distance within each interval, the planner's
        constant-acceleration model). A lead of about the velocity loop's lag lets a real
        vehicle fly the plan instead of a second behind it: without it, every replan
        starts from a lagging speed and the vehicle accelerates and brakes late (with
        ``setpoint_lead_s = 0`` the first interval's decision is commanded, as in the
        paper). In horizon sweeps the look-ahead stops at mid-horizon, whose tail is
        shaped by the terminal cost. Past the end of a final plan: position hold on B.
        """
        st = self.settings
        rem = self.distance_m - s
        plan = self.plan
        if plan is None:
            return self._braking_speed(s), "braking: no plan"
        q, i = self._plan_point(plan, s, v_along, st.setpoint_lead_s)
        edges = self._plan_edges
        pol = plan.policy_mps
        if i >= plan.stages:
            return max(0.0, st.position_kp * rem), "approaching B"
        if i < 0:
            return float(pol[1]), "planned speed"
        frac = (q - edges[i]) / (edges[i + 1] - edges[i])
        v0, v1 = float(pol[i]), float(pol[i + 1])
        v = math.sqrt(max(0.0, v0 * v0 + (v1 * v1 - v0 * v0) * frac))
        return max(v, min(st.position_kp * rem, v1 if v1 > 0 else st.position_kp * rem)), "final profile"

    def _setpoint(self, sample: Sample, events: list[Event]) -> Setpoint:
        st = self.settings
        if self.phase is Phase.IDLE:
            return Setpoint((0.0, 0.0, 0.0), self.yaw_deg, "idle")
        vd = st.altitude_kp * (self.down_hold - sample.position_ned_m[2])
        if self.phase is Phase.FAILED:
            assert self._hold_ne is not None
            n, e, _ = sample.position_ned_m
            vn, ve = st.position_kp * (self._hold_ne[0] - n), st.position_kp * (self._hold_ne[1] - e)
            vd = max(-st.max_climb_mps, min(st.max_descent_mps or st.max_climb_mps, vd))
            return Setpoint((vn, ve, vd), self.yaw_deg, "hold: no feasible plan")
        if self.lead is not None:
            along, vn, ve, reason = self._led_setpoint(sample)
        elif self.phase in (Phase.ARRIVING, Phase.ARRIVED):
            goal = self.goal_ned
            assert goal is not None
            n, e, _ = sample.position_ned_m
            vn, ve = st.position_kp * (goal[0] - n), st.position_kp * (goal[1] - e)
            scale = min(1.0, st.max_speed_mps / max(math.hypot(vn, ve), 1e-12))
            vn, ve = vn * scale, ve * scale
            reason = "hold at B"
            along = math.nan
        else:
            s, cross = self._along(sample)
            along, reason = self._along_setpoint(s, self._along_speed(sample))
            u = self.unit
            v_cross = -st.position_kp * cross
            vn = along * u[0] - v_cross * u[1]
            ve = along * u[1] + v_cross * u[0]
        if self.phase is Phase.BRAKING and along <= 0.0 and abs(self._along_speed(sample)) <= st.arrival_speed_mps:
            self._stopped_after_failure(sample, events)
        if self.phase in (Phase.ARRIVING, Phase.ARRIVED):
            bn, be = self.velocity_bias.bias_ne  # at rest by the position, not by a biased estimate
            v_n, v_e = sample.velocity_ned_mps[0] - bn, sample.velocity_ned_mps[1] - be
            self.settled.update(sample.t_s, self.remaining_m, math.hypot(v_n, v_e))
        if self.phase in (Phase.FINAL, Phase.ARRIVING):
            err = self.remaining_m
            speed = math.hypot(*sample.velocity_ned_mps[:2])
            if err <= st.arrival_tolerance_m and speed <= st.arrival_speed_mps:
                self._set_phase(Phase.ARRIVED, sample.t_s, f"at B within {err:.2f} m", events)
        vd = max(-st.max_climb_mps, min(st.max_descent_mps or st.max_climb_mps, vd))
        return Setpoint((vn, ve, vd), self.yaw_deg, reason)

    def _along_reference(self, s: float, v_along: float) -> tuple[float, float, str]:
        """(speed, acceleration, why) the vehicle should fly along the track now, for the PX4 lead.

        The plan is read ``lag_s`` ahead (PX4's attitude and motors lag its acceleration
        demand); its acceleration is constant within an interval (v² linear in distance). Where
        ``approach_kp`` times the distance left is below it — the last metres before B and
        anything past B — the approach is linear in the distance, so the vehicle settles
        on B instead of stopping at a point the plan reached at full deceleration.
        """
        st = self.settings
        assert st.px4 is not None
        rem = self.distance_m - s
        v_lin, a_lin = st.approach_kp * rem, -st.approach_kp * v_along
        plan = self.plan
        if plan is None:
            v = self._braking_speed(s)
            if v_lin < v:
                return v_lin, a_lin, "braking: no plan"
            return v, (-st.max_accel_mps2 if v > 0.0 else 0.0), "braking: no plan"
        q, i = self._plan_point(plan, s, v_along, st.px4.lag_s)
        edges = self._plan_edges
        if i >= plan.stages:
            return v_lin, a_lin, "approaching B"
        i = max(i, 0)
        length = edges[i + 1] - edges[i]
        frac = min(1.0, max(0.0, (q - edges[i]) / length))
        v0, v1 = float(plan.policy_mps[i]), float(plan.policy_mps[i + 1])
        dv2 = v1 * v1 - v0 * v0
        v = math.sqrt(max(0.0, v0 * v0 + dv2 * frac))
        if v_lin < v:
            return v_lin, a_lin, "approaching B"
        x_max = edges[max(1, plan.stages // 2)] if plan.mode is SweepMode.HORIZON else None
        a = mean_acceleration(edges, plan.policy_mps, q, v_along, x_max)  # grid steps as ramps: reference.py
        return v, a, ("final profile" if plan.mode is SweepMode.FINAL else "planned speed")

    def _led_setpoint(self, sample: Sample) -> tuple[float, float, float, str]:
        """(reference speed along the track, north, east, why): the set-point that makes PX4 fly the
        reference (see :mod:`rtdpd.mission.response`); holding B is the linear approach at zero."""
        st = self.settings
        lead = self.lead
        assert lead is not None
        s, cross = self._along(sample)
        v_along = self._along_speed(sample)
        u = self.unit
        if self.phase in (Phase.ARRIVING, Phase.ARRIVED):
            rem = self.distance_m - s
            along, a_ref, reason = st.approach_kp * rem, -st.approach_kp * v_along, "hold at B"
            self._smooth.reset(sample.t_s, along, a_ref)
            offset = 0.0
        else:
            along, a_ref, reason = self._along_reference(s, v_along)
            replanned, self._smoothed_replans = self.replans != self._smoothed_replans, self.replans
            offset, a_ref = self._smooth.update(sample.t_s, along, a_ref, replanned)
        vn_, ve_, _ = sample.velocity_ned_mps
        v_cross = -vn_ * u[1] + ve_ * u[0]
        bn, be = self.velocity_bias.update(sample.t_s, sample.position_ned_m[:2], (vn_, ve_))
        # At the stop (the final horizon and the hold at B) cross-track is held as tightly as along-track.
        stop = self.phase in (Phase.FINAL, Phase.ARRIVING, Phase.ARRIVED)
        kc = st.approach_kp if stop else st.position_kp
        c_ref = -kc * cross
        if self.phase is Phase.TRANSPORT:
            c_ref += self.stop_integral.update(sample.t_s, 0.0, -cross, along=False, cross_ki=TRANSPORT_KI)[1]
        elif stop:
            # Fly the position's velocity: PX4 holds its estimate at the set-point, so the set-point
            # carries the estimate's bias and the damping uses the velocity the position shows.
            b_along, b_cross = bn * u[0] + be * u[1], -bn * u[1] + be * u[0]
            v_cross -= b_cross
            c_ref += b_cross
            if self.phase is not Phase.FINAL:
                along += b_along
                a_ref = -st.approach_kp * (v_along - b_along)
        a_cmd = lead.command(along, a_ref, lead.along(u), self.env.headwind_mps) + offset
        c_cmd = lead.command(c_ref, -kc * v_cross, lead.across(u))
        vmax = st.max_speed_mps
        c_cmd = max(-vmax, min(vmax, c_cmd))  # as PX4's constrainXY: the correction first, the norm within vmax
        room = math.sqrt(max(0.0, vmax * vmax - c_cmd * c_cmd))
        a_cmd = max(-room, min(room, a_cmd))
        return along, a_cmd * u[0] - c_cmd * u[1], a_cmd * u[1] + c_cmd * u[0], reason

    def _stopped_after_failure(self, sample: Sample, events: list[Event]) -> None:
        """At rest after a failed sweep: plan once more from here and from rest; if that
        fails too, hold here (the daemon ends the mission with PX4 Hold)."""
        brake = self._brake
        assert brake is not None
        if self.remaining_m <= self.settings.arrival_tolerance_m:
            self._brake = None
            self._set_phase(Phase.ARRIVING, sample.t_s, "stopped at B after a failed plan", events)
        elif not brake.retried:
            brake.retried = True
            self._rebase_pending = True  # the next sample plans a new track from rest
        else:
            n, e, _ = sample.position_ned_m
            self._hold_ne = (n, e)
            self._set_phase(Phase.FAILED, sample.t_s, f"stopped; no feasible plan: {brake.reason}", events)
