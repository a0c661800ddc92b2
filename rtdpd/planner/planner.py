"""The planner as the rest of rtdpd uses it: settings from config, tables from a cache,
and the choice between the horizon sweep and the final, finite-stage sweep."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rtdpd.config import Config
from rtdpd.errors import ConfigError
from rtdpd.physics.atmosphere import air_density
from rtdpd.physics.trim import ReducedModel
from rtdpd.physics.wind import headwind_component, wind_speed_at
from rtdpd.planner.sweep import PlanResult, sweep
from rtdpd.planner.tables import Environment, Limits, SpeedGrid, TransitionTables, build_tables

#: Remaining distance below which the goal counts as reached (m).
ARRIVAL_TOL_M = 1e-6


def reduced_model(cfg: Config, *, payload_mass_kg: float | None = None, thrust_deficit: bool = True) -> ReducedModel:
    """The reduced translational model for an airframe, its payload and its rotors."""
    a, p = cfg.airframe, cfg.payload
    mass = a.mass_kg + (p.carried_mass_kg if payload_mass_kg is None else payload_mass_kg)
    return ReducedModel(
        mass_kg=mass,
        rotor_count=a.rotor_count,
        thrust_coefficient=a.thrust_coefficient,
        power_coefficient=a.power_coefficient,
        power_exponent=a.power_exponent,
        disc_area_m2=a.disc_area_m2,
        max_thrust_ratio=a.max_thrust_ratio,
        frame_drag_coefficient=a.frame_drag.coefficient,
        frame_frontal_area_m2=a.frame_drag.frontal_area_m2,
        frame_top_area_m2=a.frame_drag.top_area_m2,
        payload_cd_area_m2=p.cd_area_m2,
        thrust_deficit=thrust_deficit,
    )


def environment_from_config(cfg: Config, track_deg: float = 0.0, interval_m: float | None = None) -> Environment:
    """ρ at the transport altitude and the head wind there (Eq. 26), for a course flown."""
    env = cfg.environment
    height_agl = env.altitude_m - env.ground_elevation_m
    wind = wind_speed_at(height_agl, env.wind_speed_mps, env.wind_height_m, env.hellman_exponent)
    return Environment(
        interval_m=cfg.planner.interval_m if interval_m is None else interval_m,
        air_density_kgm3=round(float(air_density(env.altitude_m)), 6),
        headwind_mps=round(headwind_component(float(wind), env.wind_from_deg, track_deg), 6),
    )


def split_distance(distance_m: float, interval_m: float) -> tuple[int, float]:
    """Intervals to the goal: (count, length of the last one).

    All but the last are ``interval_m`` long. A remainder under half an interval is
    merged into the last interval (so it is 1–1.5 Δx), a longer one becomes its own.
    """
    if not (distance_m > ARRIVAL_TOL_M):
        return 0, 0.0
    full = math.floor(distance_m / interval_m + 1e-9)
    rem = distance_m - full * interval_m
    if rem <= 1e-9 * interval_m:
        return full, interval_m
    if full == 0:
        return 1, rem
    if rem < 0.5 * interval_m:
        return full, interval_m + rem
    return full + 1, rem


@functools.lru_cache(maxsize=64)
def stoppable_sets(full: TransitionTables, last: TransitionTables) -> tuple[NDArray[np.bool_], ...]:
    """``sets[r]``: grid states from which rest at the goal is reachable in exactly r intervals.

    Computed backwards on feasibility alone until it stops changing; ``sets[-1]`` then
    holds for every larger r. ``last`` is the table of the journey's final interval.
    """
    n = full.grid.size
    rest = np.zeros(n, dtype=bool)
    rest[0] = True
    sets = [rest, last.feasible[:, 0].copy()]
    while len(sets) < 3 or not np.array_equal(sets[-1], sets[-2]):
        sets.append((full.feasible & sets[-1][None, :]).any(axis=1))
        if len(sets) > 100_000:  # pragma: no cover - the sets are monotone after r = 2
            break
    for arr in sets:
        arr.flags.writeable = False
    return tuple(sets)


@dataclass(frozen=True)
class Planner:
    """RTDP planner for one airframe and settings; pure apart from its table cache."""

    model: ReducedModel
    grid: SpeedGrid
    limits: Limits
    horizon_stages: int
    terminal_factor: float
    norms: tuple[float, float] | None = None

    @classmethod
    def from_config(cls, cfg: Config, *, payload_mass_kg: float | None = None, thrust_deficit: bool = True) -> Planner:
        a, pl = cfg.airframe, cfg.planner
        norms = None
        if pl.energy_norm_j is not None or pl.time_norm_s is not None:
            if pl.energy_norm_j is None or pl.time_norm_s is None:
                raise ConfigError("planner.energy_norm_j", "set both energy_norm_j and time_norm_s, or neither")
            norms = (pl.energy_norm_j, pl.time_norm_s)
        return cls(
            model=reduced_model(cfg, payload_mass_kg=payload_mass_kg, thrust_deficit=thrust_deficit),
            grid=SpeedGrid(pl.dv_mps, pl.v_max_mps),
            limits=Limits(a.max_accel_mps2, math.radians(a.max_tilt_deg), a.velocity_rise_time_s),
            horizon_stages=pl.horizon_stages,
            terminal_factor=pl.terminal_cost_factor,
            norms=norms,
        )

    def tables(self, env: Environment) -> TransitionTables:
        """Tables for a full interval in this environment (built once, then cached)."""
        return build_tables(self.model, self.grid, self.limits, env, self.norms)

    def final_lengths(self, remaining_m: float, interval_m: float, v0_mps: float) -> list[float]:
        """Interval lengths from here to the goal (see :func:`split_distance`).

        A vehicle (nearly) at rest cannot stop in the interval it starts, so a goal within
        one interval of it is split into two halves: speed up, then stop.
        """
        count, last = split_distance(remaining_m, interval_m)
        if count == 1 and v0_mps < self.grid.dv_mps:
            return [0.5 * last, 0.5 * last]
        return [interval_m] * (count - 1) + [last] if count else []

    def stage_tables(self, env: Environment, lengths: list[float]) -> list[TransitionTables]:
        """Tables for each stage of a sweep, from the cache; normalisers of the full interval."""
        full = self.tables(env)
        norms = (full.energy_norm_j, full.time_norm_s)
        out = []
        for length in lengths:
            if abs(length - env.interval_m) <= 1e-9 * env.interval_m:
                out.append(full)
            else:
                other = Environment(length, env.air_density_kgm3, env.headwind_mps)
                out.append(build_tables(self.model, self.grid, self.limits, other, norms))
        return out

    def replan(self, v0_mps: float, remaining_m: float, lam: float, env: Environment) -> PlanResult:
        """The sweep for a vehicle at an interval boundary, ``remaining_m`` from the goal.

        Far from the goal: the horizon sweep with terminal cost, confined to speeds from
        which the vehicle can still stop at the goal. Once the goal lies within the
        horizon: the finite-stage sweep over the remaining intervals, ending at rest.
        """
        lengths = self.final_lengths(remaining_m, env.interval_m, v0_mps)
        if not lengths:
            raise ValueError(f"the goal is already reached (remaining {remaining_m:.3f} m)")
        if len(lengths) > self.horizon_stages:
            n = self.horizon_stages
            full = self.tables(env)
            sets = stoppable_sets(full, self.stage_tables(env, lengths[-1:])[0])
            count = len(lengths)
            allowed = None
            if count - n < len(sets) - 1:
                allowed = [sets[min(count - k, len(sets) - 1)] for k in range(1, n + 1)]
            return sweep(v0_mps, [full] * n, lam, final=False, terminal_factor=self.terminal_factor, allowed=allowed)
        return sweep(v0_mps, self.stage_tables(env, lengths), lam, final=True)

    def global_optimum(self, distance_m: float, lam: float, env: Environment, v0_mps: float = 0.0) -> PlanResult:
        """One finite-stage sweep over the whole journey: the best any planner can do on this model."""
        lengths = self.final_lengths(distance_m, env.interval_m, v0_mps)
        if not lengths:
            raise ValueError(f"distance must be > 0 m, got {distance_m}")
        return sweep(v0_mps, self.stage_tables(env, lengths), lam, final=True)
