"""The flight envelope of one leg: is the vehicle doing what the plan commands? No I/O, no clock.

Beside the telemetry guard (which asks whether a sample can be believed), the supervisor asks
whether the vehicle the believed samples describe is still flying the mission: at the
commanded height, climbing and sinking no faster than commanded, in the air, no faster than
commanded, getting closer to B and making progress, and not held off by a wind beyond what
the airframe can fly. Each check has a bound (``envelope:`` in the configuration) and a
persistence time, so one sample never ends a leg; each ends it with the action that works:

* ``land`` where holding cannot work: sinking beyond the commanded descent (PX4's vertical
  loop, which corrects a sink within a second when it has thrust to spare, is not keeping up:
  thrust is saturated), ground contact or ``in_air`` false, and a wind beyond the airframe's
  reach (at full tilt towards B and still not moving towards it: a Hold would drift downwind);
* ``hold`` (brake, then PX4 Hold) for the rest.

False positives are designed out: the transport starts after take-off, a goal or λ change
(a new track) restarts the distance and progress checks with an allowance for braking from
the speed flown then (a goal moved behind the vehicle), speed is judged against the highest
set-point of the last seconds (PX4 lags and brakes at its own rate), progress near B is asked
for in proportion to the distance left (the final approach slows down linearly), and the
wind check needs the tilt saturated: a wind the planner knows leaves margin.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from rtdpd.config import Config
from rtdpd.mission.types import Sample, Setpoint
from rtdpd.mission.wind import AirspeedFromTilt, specific_force_ne
from rtdpd.physics.atmosphere import G0

#: Mission phases (``Phase.value``) in which the leg flies towards B and must make progress.
_PROGRESSING = frozenset({"transport", "final", "arriving", "braking"})
#: Phases in which the envelope is watched at all (the hold at B included).
_WATCHED = _PROGRESSING | {"arrived"}


@dataclass(frozen=True)
class EnvelopeSettings:
    """Bounds of :class:`EnvelopeSupervisor`: ``envelope.*`` of the configuration plus what the
    airframe and PX4 allow (``accel_mps2``, ``tilt_max_rad``, ``reach_mps``)."""

    enabled: bool = True
    alt_err_max_m: float = 3.0  # height off the commanded one ...
    alt_err_time_s: float = 0.5  # ... for this long
    vz_err_max_mps: float = 1.5  # climb/sink beyond the commanded vertical speed ...
    vz_err_time_s: float = 1.0  # ... for this long
    ground_time_s: float = 0.3  # in_air false (or ground contact) this long
    overspeed_mps: float = 3.0  # ground speed above the highest set-point of the last speed_window_s ...
    overspeed_time_s: float = 1.0  # ... for this long
    speed_window_s: float = 5.0
    recede_m: float = 5.0  # distance to B above its least since the goal was set (plus braking) ...
    recede_time_s: float = 3.0  # ... for this long
    progress_m: float = 1.0  # progress towards B that counts (half the distance left, when less)
    progress_timeout_s: float = 15.0  # none for this long (plus braking after a new track)
    wind_tilt_fraction: float = 0.9  # the tilt towards B at this share of the limit is saturated ...
    wind_min_speed_mps: float = 0.5  # ... and the speed towards B below this ...
    wind_time_s: float = 2.0  # ... for this long: a wind beyond reach
    accel_mps2: float = 3.0  # braking the vehicle does (PX4's MPC_ACC_HOR, the airframe's limit)
    tilt_max_rad: float = math.radians(45.0)  # PX4's MPC_TILTMAX_AIR
    reach_mps: float = math.inf  # the airframe's air speed at full tilt (the strongest wind it can stand)
    arrival_tolerance_m: float = 0.3

    @classmethod
    def from_config(cls, cfg: Config, model: Any = None, rho_kgm3: float | None = None) -> EnvelopeSettings:
        """The configured bounds with the limits of ``cfg``'s airframe and PX4; ``model`` (the
        planner's) gives the airframe's reach at the tilt limit, in air of ``rho_kgm3``."""
        e = cfg.envelope
        tilt = math.radians(cfg.px4.MPC_TILTMAX_AIR)
        reach = math.inf
        if model is not None and rho_kgm3 is not None:
            reach = AirspeedFromTilt(model, rho_kgm3)(G0 * math.tan(tilt))
        return cls(
            enabled=e.enabled,
            alt_err_max_m=e.alt_err_max_m,
            alt_err_time_s=e.alt_err_time_s,
            vz_err_max_mps=e.vz_err_max_mps,
            vz_err_time_s=e.vz_err_time_s,
            ground_time_s=e.ground_time_s,
            overspeed_mps=e.overspeed_mps,
            overspeed_time_s=e.overspeed_time_s,
            speed_window_s=e.speed_window_s,
            recede_m=e.recede_m,
            recede_time_s=e.recede_time_s,
            progress_m=e.progress_m,
            progress_timeout_s=e.progress_timeout_s,
            wind_tilt_fraction=e.wind_tilt_fraction,
            wind_min_speed_mps=e.wind_min_speed_mps,
            wind_time_s=e.wind_time_s,
            accel_mps2=min(cfg.px4.MPC_ACC_HOR, cfg.airframe.max_accel_mps2),
            tilt_max_rad=tilt,
            reach_mps=reach,
            arrival_tolerance_m=cfg.mission.arrival_tolerance_m,
        )


@dataclass(frozen=True)
class EnvelopeFault:
    """Why the leg ends: which check (``kind``), the action that works (``hold`` or ``land``)
    and a message a pilot can act on, naming the figure."""

    t_s: float
    kind: str  # height, sink, climb, ground, overspeed, receding, progress, wind (telemetry: the guard's, in the sim)
    action: str  # "hold" (brake, then Hold) or "land"
    message: str
    figures: dict[str, float] = field(default_factory=dict)

    def __str__(self) -> str:
        return f"{self.message} ({'Land' if self.action == 'land' else 'brake and Hold'})"


@dataclass
class _Track:
    """The leg's track as last seen: a new one (goal or λ changed) restarts the distance checks."""

    key: tuple[Any, ...]
    t_s: float
    grace_s: float  # braking time from the speed flown when it began
    allowance_m: float  # braking distance
    least_m: float
    best_m: float  # the least distance that counted as progress ...
    best_t_s: float  # ... and when
    overshoot_m: float = 0.0  # braking distance from the speed at the least distance


class EnvelopeSupervisor:
    """Fed every trustworthy sample of a leg with what was commanded; :meth:`update` returns
    the first fault (and the same one after), or None."""

    def __init__(self, settings: EnvelopeSettings) -> None:
        self.settings = settings
        self.fault: EnvelopeFault | None = None
        self._since: dict[str, float] = {}  # check -> when its condition began to hold
        self._speeds: deque[tuple[float, float]] = deque()  # (t, commanded horizontal speed)
        self._track: _Track | None = None
        self._last_t: float | None = None
        self._full_tilt_lost = False  # at full tilt, and not moving the way it pushes

    def update(
        self,
        mission: Any,
        sample: Sample,
        setpoint: Setpoint | None,
        in_air: bool | None = None,
    ) -> EnvelopeFault | None:
        """One sample of ``mission`` (a :class:`~rtdpd.mission.transport.TransportMission`),
        the set-point being flown and PX4's ``in_air`` (None: not known)."""
        if self.fault is not None:
            return self.fault
        st = self.settings
        phase = getattr(getattr(mission, "phase", None), "value", None)
        if not st.enabled or phase not in _WATCHED or getattr(mission, "origin", None) is None:
            return None
        t = sample.t_s
        if self._last_t is not None and t <= self._last_t:
            return None  # the same sample again (the daemon's tick is faster than telemetry)
        self._last_t = t
        goal = mission.goal_ned
        dist = math.hypot(goal[0] - sample.position_ned_m[0], goal[1] - sample.position_ned_m[1])
        track = self._new_track(t, mission, sample, dist)
        fault = (
            self._ground(t, in_air, mission, sample, dist)
            or self._vertical(t, mission, sample, setpoint)
            or self._wind(t, sample, track)
            or self._speed(t, sample, setpoint)
            or self._distance(t, sample, phase, track, dist)
        )
        self.fault = fault
        return fault

    # ------------------------------------------------------------------ checks

    def _held(self, name: str, condition: bool, t: float, needed_s: float) -> bool:
        """Whether ``condition`` has held without a break for ``needed_s`` up to ``t``."""
        if not condition:
            self._since.pop(name, None)
            return False
        start = self._since.setdefault(name, t)
        return t - start >= needed_s

    def _ground(self, t: float, in_air: bool | None, mission: Any, sample: Sample, dist: float) -> EnvelopeFault | None:
        if not self._held("ground", in_air is False, t, self.settings.ground_time_s):
            return None
        above = mission.down_hold - sample.position_ned_m[2]
        return EnvelopeFault(
            t, "ground", "land",
            f"on the ground {dist:.1f} m from B (PX4 reports not in air; the reported height is "
            f"{above:+.1f} m from the commanded one)",
            {"distance_m": round(dist, 2), "reported_above_m": round(above, 2)},
        )  # fmt: skip

    def _vertical(self, t: float, mission: Any, sample: Sample, sp: Setpoint | None) -> EnvelopeFault | None:
        st = self.settings
        below = sample.position_ned_m[2] - mission.down_hold  # + below the commanded height
        v_down = sample.velocity_ned_mps[2]
        cmd_down = sp.velocity_ned_mps[2] if sp is not None else 0.0
        figures = {"below_m": round(below, 2), "sink_mps": round(v_down, 2), "commanded_down_mps": round(cmd_down, 2)}
        # Beyond the commanded vertical speed, sinking (or climbing) indeed: a climb commanded
        # while the vehicle sinks counts in full, PX4 would be climbing if it had the thrust.
        sink = v_down - cmd_down
        if self._held("sink", v_down > 0.2 and sink > st.vz_err_max_mps, t, st.vz_err_time_s):
            return EnvelopeFault(
                t, "sink", "land",
                f"sinking {v_down:.1f} m/s ({sink:.1f} m/s beyond the commanded vertical speed), "
                f"{below:.1f} m below the commanded height: thrust cannot hold height",
                figures,
            )  # fmt: skip
        climb = cmd_down - v_down
        if self._held("climb", v_down < -0.2 and climb > st.vz_err_max_mps, t, st.vz_err_time_s):
            return EnvelopeFault(
                t, "climb", "hold",
                f"climbing {-v_down:.1f} m/s ({climb:.1f} m/s beyond the commanded climb), "
                f"{-below:.1f} m above the commanded height",
                figures,
            )  # fmt: skip
        if self._held("height", abs(below) > st.alt_err_max_m, t, st.alt_err_time_s):
            where = "below" if below > 0 else "above"
            # Still sinking below it while a climb is commanded: holding cannot work.
            falling = below > 0 and v_down > 0.2 and cmd_down < 0.0
            return EnvelopeFault(
                t, "height", "land" if falling else "hold",
                f"{abs(below):.1f} m {where} the commanded height (vertical speed {-v_down:+.1f} m/s, "
                f"commanded {-cmd_down:+.1f} m/s)",
                figures,
            )  # fmt: skip
        return None

    def _wind(self, t: float, sample: Sample, track: _Track) -> EnvelopeFault | None:
        """At full tilt and not moving the way the thrust pushes: a wind beyond the airframe's
        reach, from ahead, behind or the side (not while braking for a new track, which is full
        tilt against the motion)."""
        st = self.settings
        att = sample.attitude_rad
        if att is None:
            self._since.pop("wind", None)
            self._full_tilt_lost = False
            return None
        fn, fe = specific_force_ne(att, G0)
        f = math.hypot(fn, fe)
        if not (math.isfinite(f) and f > 0.0):
            self._since.pop("wind", None)
            self._full_tilt_lost = False
            return None
        tilt = math.atan2(f, G0)
        un, ue = fn / f, fe / f
        vn, ve, _ = sample.velocity_ned_mps
        v_thrust = vn * un + ve * ue  # the speed made good the way the thrust pushes
        full = tilt >= st.wind_tilt_fraction * st.tilt_max_rad and v_thrust < st.wind_min_speed_mps
        self._full_tilt_lost = full  # the speed check leaves this to the wind check
        saturated = full and t >= track.t_s + track.grace_s / 3.0
        if not self._held("wind", saturated, t, st.wind_time_s):
            return None
        reach = st.reach_mps
        # Ground velocity = air velocity (the reach, the way the thrust pushes) + wind.
        wn, we = vn - reach * un, ve - reach * ue
        wind = math.hypot(wn, we)
        text = (
            f"{wind:.1f} m/s from {round(math.degrees(math.atan2(-we, -wn))) % 360} deg"
            if math.isfinite(wind)
            else "beyond the airframe's reach"
        )
        return EnvelopeFault(
            t, "wind", "land",
            f"wind about {text}: {v_thrust:+.1f} m/s the way full tilt ({math.degrees(tilt):.0f} deg) pushes; "
            f"the airframe reaches {reach:.1f} m/s air speed",
            {"speed_made_good_mps": round(v_thrust, 2), "tilt_deg": round(math.degrees(tilt), 1),
             "reach_mps": round(reach, 2), "wind_mps": round(wind, 2)},
        )  # fmt: skip

    def _speed(self, t: float, sample: Sample, sp: Setpoint | None) -> EnvelopeFault | None:
        st = self.settings
        commanded = math.hypot(*sp.velocity_ned_mps[:2]) if sp is not None else 0.0
        speeds = self._speeds
        speeds.append((t, commanded))
        while speeds and speeds[0][0] < t - st.speed_window_s:
            speeds.popleft()
        top = max(v for _, v in speeds)
        speed = math.hypot(*sample.velocity_ned_mps[:2])
        over = speed > top + st.overspeed_mps and not self._full_tilt_lost  # pushed at full tilt: the wind's
        if self._held("overspeed", over, t, st.overspeed_time_s):
            return EnvelopeFault(
                t, "overspeed", "hold",
                f"ground speed {speed:.1f} m/s, {speed - top:.1f} m/s above the commanded {top:.1f} m/s",
                {"speed_mps": round(speed, 2), "commanded_mps": round(top, 2)},
            )  # fmt: skip
        return None

    def _distance(self, t: float, sample: Sample, phase: str, track: _Track, dist: float) -> EnvelopeFault | None:
        """Distance to B growing, or no progress towards it, for longer than the bounds."""
        st = self.settings
        if dist < track.least_m:
            # Passing the least distance (B itself, at the end) at some speed, the vehicle may
            # overshoot it by its braking distance.
            speed = math.hypot(*sample.velocity_ned_mps[:2])
            track.least_m = dist
            track.overshoot_m = 1.5 * speed * speed / (2.0 * st.accel_mps2)
        grown = dist - track.least_m
        allowed = st.recede_m + max(track.allowance_m, track.overshoot_m)
        if self._held("receding", grown > allowed, t, st.recede_time_s):
            return EnvelopeFault(
                t, "receding", "hold",
                f"distance to B grew {grown:.1f} m (to {dist:.1f} m) over {st.recede_time_s:g} s",
                {"grown_m": round(grown, 2), "distance_m": round(dist, 2)},
            )  # fmt: skip
        if phase not in _PROGRESSING:
            track.best_m, track.best_t_s = dist, t  # holding B: nothing to progress to
            return None
        # Progress: closer to B by a step than the farthest point since the last progress (set
        # back by a gust, coming back counts); the step is half the distance left near B.
        step = min(st.progress_m, 0.5 * (track.best_m - st.arrival_tolerance_m))
        if dist <= track.best_m - max(step, 0.02) or track.best_m <= st.arrival_tolerance_m:
            track.best_m, track.best_t_s = dist, t
        elif dist > track.best_m:
            track.best_m = dist
        waited = t - track.best_t_s
        if waited > st.progress_timeout_s + (track.grace_s if track.best_t_s == track.t_s else 0.0):
            return EnvelopeFault(
                t, "progress", "hold",
                f"no progress towards B for {waited:.0f} s ({dist:.1f} m left)",
                {"waited_s": round(waited, 1), "distance_m": round(dist, 2)},
            )  # fmt: skip
        return None

    def _new_track(self, t: float, mission: Any, sample: Sample, dist: float) -> _Track:
        key = (mission.origin, mission.unit, mission.distance_m, mission.goal_ned)
        track = self._track
        if track is not None and track.key == key:
            return track
        st = self.settings
        speed = math.hypot(*sample.velocity_ned_mps[:2])
        brake_s = speed / st.accel_mps2
        # A vehicle flying away from a new goal recedes while it brakes (PX4 brakes softer than
        # its acceleration limit at first: half again), then needs as long to come back.
        self._track = track = _Track(key, t, 3.0 * brake_s, 1.5 * speed * speed / (2.0 * st.accel_mps2),
                                     dist, dist, t)  # fmt: skip
        self._since.pop("receding", None)
        return track
