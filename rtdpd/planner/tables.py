"""Transition tables: energy, time and feasibility of every speed change over one interval.

A transition goes from speed ``v0`` at the start of a distance interval ``Δx`` to the
decided speed ``v1`` (the velocity set-point held from then on). Its kinematics follow
Section 2.3.1, with the constant-acceleration form of Eq. 18 that has no 1/v singularity:

* ``t_ca = 2Δx / (v0 + v1)`` is the time if the change is spread over the whole interval,
  at ``a_ca = (v1² − v0²) / (2Δx)``;
* the velocity loop needs ``t_ctl = max(t_rise, |v1 − v0| / a_max)`` for the change (its
  rise time, or longer when the acceleration limit saturates);
* if ``t_ctl < t_ca`` the vehicle accelerates for ``t_ctl`` and coasts at ``v1`` for the
  rest of the interval (the "accelerate-then-coast split"); otherwise the change takes the
  whole interval and is feasible only while ``|a_ca| <= a_max``. Stopping (``v1 = 0``)
  always uses the whole interval: coasting at 0 m/s never reaches its end.

Feasible also requires the pitch from Algorithm 1 to stay within the tilt limit during
the change and while holding ``v1``. Energy is Eq. 21 integrated with Simpson's rule over
the acceleration phase (speed is linear in time there) plus cruise power times coast time.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rtdpd.errors import InvalidArgument, PlanInfeasible
from rtdpd.physics.trim import ReducedModel

_EPS = 1e-12
#: Start speeds are resolved to Δv / START_SUBDIVISION (their rows are built with the table).
START_SUBDIVISION = 4


@dataclass(frozen=True)
class SpeedGrid:
    """Velocity states 0, Δv, 2Δv, … up to v_max (m/s)."""

    dv_mps: float
    v_max_mps: float

    def __post_init__(self) -> None:
        if not (self.dv_mps > 0 and self.v_max_mps >= self.dv_mps):
            raise InvalidArgument(f"speed grid needs 0 < dv <= v_max, got dv={self.dv_mps}, v_max={self.v_max_mps}")

    @property
    def size(self) -> int:
        return math.floor(self.v_max_mps / self.dv_mps + 1e-9) + 1

    @functools.cached_property
    def speeds(self) -> NDArray[np.float64]:
        s = np.arange(self.size, dtype=float) * self.dv_mps
        s.flags.writeable = False
        return s


@dataclass(frozen=True)
class Limits:
    """What the airframe and its velocity loop allow (Section 2.3.1)."""

    max_accel_mps2: float
    max_tilt_rad: float
    rise_time_s: float


@dataclass(frozen=True)
class Environment:
    """The disturbance z_k of Eq. 6 for one interval length: air density and head wind.

    Together with the model (which carries the mass) it keys the table cache, so callers
    quantise measured values (e.g. ρ to 1e-4, wind to 0.1 m/s) before building one.
    """

    interval_m: float
    air_density_kgm3: float
    headwind_mps: float = 0.0


@dataclass(frozen=True, eq=False)
class TransitionTables:
    """Every transition between grid speeds over one interval. Arrays are ``(n, n)``,
    indexed ``[from, to]``; infeasible entries hold ``inf`` (energy, time) and ``False``.

    The sweep works on a banded copy: for each destination ``j`` the feasible sources lie
    in ``band_index[j, :]`` (padded with ``inf`` cost), so one min-plus stage touches
    ``n × band`` entries instead of ``n²``.
    """

    model: ReducedModel
    grid: SpeedGrid
    limits: Limits
    env: Environment
    energy_j: NDArray[np.float64]
    time_s: NDArray[np.float64]
    feasible: NDArray[np.bool_]
    cruise_power_w: NDArray[np.float64]
    start_energy_j: NDArray[np.float64]
    start_time_s: NDArray[np.float64]
    energy_norm_j: float
    time_norm_s: float
    band_index: NDArray[np.intp]
    band_index_flat: NDArray[np.intp]
    band_row_base: NDArray[np.intp]
    band_energy: NDArray[np.float64]
    band_time: NDArray[np.float64]
    _cost_cache: dict[tuple[float, float], NDArray[np.float64]] = field(default_factory=dict, repr=False)

    @property
    def speeds(self) -> NDArray[np.float64]:
        return self.grid.speeds

    def cost(self, energy_j: ArrayLike, time_s: ArrayLike, lam: float) -> NDArray[np.float64]:
        """Eq. 7 with the table's normalisers: λ·E/Eₙ + (1−λ)·T/Tₙ.

        An infeasible transition (inf energy and time) costs inf for every λ: at λ = 0 or 1
        one weight is zero and 0 × inf would be NaN, which would poison every sweep.
        """
        with np.errstate(invalid="ignore"):
            e_term = np.asarray(energy_j) * (lam / self.energy_norm_j)
            c = e_term + np.asarray(time_s) * ((1.0 - lam) / self.time_norm_s)
        return np.where(np.isnan(c), np.inf, c)

    def band_cost(self, lam: float, scale: float = 1.0) -> NDArray[np.float64]:
        """Banded stage cost ``(n, band)`` for λ, times ``scale`` (the terminal stage), cached."""
        key = (lam, scale)
        hit = self._cost_cache.get(key)
        if hit is None:
            hit = scale * self.cost(self.band_energy, self.band_time, lam)
            hit.flags.writeable = False
            if len(self._cost_cache) >= 32:
                self._cost_cache.clear()
            self._cost_cache[key] = hit
        return hit

    def hold_cost(self, lam: float) -> NDArray[np.float64]:
        """Stage cost of holding each grid speed for one interval (``inf`` at rest)."""
        return self.cost(np.diagonal(self.energy_j), np.diagonal(self.time_s), lam)

    def cost_matrix(self, lam: float) -> NDArray[np.float64]:
        """Dense ``(n, n)`` stage cost for λ (for plots and tests; the sweep uses the band)."""
        return self.cost(self.energy_j, self.time_s, lam)


class Kinematics(NamedTuple):
    """Timing of ``v0 → v1`` over one interval (arrays of the broadcast shape)."""

    t_acc_s: NDArray[np.float64]  # duration of the speed change
    accel_mps2: NDArray[np.float64]  # its constant acceleration
    t_coast_s: NDArray[np.float64]  # time holding v1 afterwards (0 unless split)
    ok: NDArray[np.bool_]  # the change fits the interval within the acceleration limit


def interval_kinematics(v0_mps: ArrayLike, v1_mps: ArrayLike, interval_m: float, limits: Limits) -> Kinematics:
    """Section 2.3.1 for one interval: constant acceleration, or accelerate then coast."""
    v0 = np.asarray(v0_mps, dtype=float)
    v1 = np.asarray(v1_mps, dtype=float)
    vsum = v0 + v1
    dv = v1 - v0
    moving = vsum > 0.0
    t_ca = 2.0 * interval_m / np.where(moving, vsum, 1.0)
    t_ctl = np.maximum(limits.rise_time_s, np.abs(dv) / limits.max_accel_mps2)
    split = (t_ctl < t_ca) & (v1 > 0.0)
    t_acc = np.where(split, t_ctl, t_ca)
    accel = dv / np.maximum(t_acc, 1e-300)
    ok = moving & (np.abs(accel) <= limits.max_accel_mps2 * (1.0 + _EPS)) & (v0 >= 0.0) & (v1 >= 0.0)
    coast_m = np.maximum(interval_m - 0.5 * vsum * t_acc, 0.0)
    t_coast = np.where(split, coast_m / np.where(v1 > 0.0, v1, 1.0), 0.0)
    return Kinematics(t_acc, accel, t_coast, ok)


class Transitions(NamedTuple):
    """Energy (J), time (s) and feasibility of speed changes (``inf`` where infeasible)."""

    energy_j: NDArray[np.float64]
    time_s: NDArray[np.float64]
    feasible: NDArray[np.bool_]


def transitions(
    v0_mps: ArrayLike,
    v1_mps: ArrayLike,
    model: ReducedModel,
    limits: Limits,
    env: Environment,
    cruise_power_w: ArrayLike | None = None,
) -> Transitions:
    """Exact energy (J), time (s) and feasibility of ``v0 → v1`` over ``env.interval_m``.

    ``v0`` and ``v1`` broadcast together (any shape). Physics (Algorithm 1, Eqs. 20, 28-30)
    runs only where the kinematics allow the change at all. ``cruise_power_w`` (power
    holding ``v1``, ``inf`` where the tilt limit forbids it) may be passed when known.
    """
    v0, v1 = np.broadcast_arrays(np.asarray(v0_mps, dtype=float), np.asarray(v1_mps, dtype=float))
    shape = v0.shape
    out = Transitions(np.full(shape, np.inf), np.full(shape, np.inf), np.zeros(shape, dtype=bool))
    kin = interval_kinematics(v0, v1, env.interval_m, limits)
    idx = np.flatnonzero(kin.ok)
    if idx.size == 0:
        return out

    c0, c1 = v0.flat[idx], v1.flat[idx]
    ca, cta, ctc = kin.accel_mps2.flat[idx], kin.t_acc_s.flat[idx], kin.t_coast_s.flat[idx]
    rho, wind = env.air_density_kgm3, env.headwind_mps
    # Simpson nodes of the acceleration phase (speed is linear in time), stacked so the
    # physics runs once.
    nodes = np.concatenate([c0, 0.5 * (c0 + c1), c1]) + wind
    p_nodes, th_nodes = model.power(np.tile(ca, 3), nodes, rho)
    p_nodes = p_nodes.reshape(3, -1)
    p_acc = (p_nodes[0] + 4.0 * p_nodes[1] + p_nodes[2]) / 6.0
    peak = np.abs(th_nodes).reshape(3, -1).max(axis=0)
    if cruise_power_w is None:
        p_cruise = cruise_power(c1, model, limits, env)
    else:
        p_cruise = np.broadcast_to(np.asarray(cruise_power_w, dtype=float), shape).flat[idx]
    good = (peak <= limits.max_tilt_rad + _EPS) & np.isfinite(p_cruise)
    sel = idx[good]
    cta, ctc = cta[good], ctc[good]
    out.energy_j.flat[sel] = p_acc[good] * cta + p_cruise[good] * ctc
    out.time_s.flat[sel] = cta + ctc
    out.feasible.flat[sel] = True
    return out


def start_row(tables: TransitionTables, v0_mps: float) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """The start speed the sweep uses, and its energy and time rows to every grid speed.

    A measured speed is resolved to the table's start lattice (Δv / START_SUBDIVISION,
    0.025 m/s on the default grid — well under GNSS velocity noise), whose rows were
    built exactly with the table, so a replan from any measured speed is a lookup.
    Speeds above the grid (a vehicle over its planned maximum) are computed exactly.
    """
    step = tables.grid.dv_mps / START_SUBDIVISION
    k = round(v0_mps / step)
    if 0 <= k < tables.start_energy_j.shape[0]:
        return k * step, tables.start_energy_j[k], tables.start_time_s[k]
    tr = transitions(v0_mps, tables.speeds, tables.model, tables.limits, tables.env, tables.cruise_power_w)
    return v0_mps, tr.energy_j, tr.time_s


def cruise_power(speeds_mps: ArrayLike, model: ReducedModel, limits: Limits, env: Environment) -> NDArray[np.float64]:
    """Power (W) to hold each ground speed; ``inf`` where that needs more than the tilt limit."""
    p, theta = model.power(0.0, np.asarray(speeds_mps, dtype=float) + env.headwind_mps, env.air_density_kgm3)
    return np.where(np.abs(theta) <= limits.max_tilt_rad + _EPS, p, np.inf)


def _band(feasible: NDArray[np.bool_]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """For each destination column, the first feasible source and a common band width."""
    n = feasible.shape[0]
    any_col = feasible.any(axis=0)
    first = np.where(any_col, feasible.argmax(axis=0), 0)
    last = np.where(any_col, n - 1 - feasible[::-1].argmax(axis=0), 0)
    width = int(max(1, (last - first + 1)[any_col].max(initial=1)))
    start = np.clip(first, 0, max(0, n - width))
    index = start[:, None] + np.arange(width)[None, :]
    return index, start


def _auto_normalisers(
    model: ReducedModel, grid: SpeedGrid, env: Environment, energy: NDArray[np.float64], time: NDArray[np.float64]
) -> tuple[float, float]:
    """Eₙ and Tₙ of Eq. 7 when the config leaves them to us.

    Their *ratio* sets λ's exchange rate, and we make it the hover power: λ = 0.5 values a
    second of flight like the energy of a second of hovering, whatever the interval or
    grid. The common scale is irrelevant to the optimum; it is chosen as the longest
    transition on the grid (rest ↔ first speed state, 2Δx/Δv), enlarged if needed so that
    every feasible transition's two terms stay below 1.
    """
    p_ref = model.hover_power(env.air_density_kgm3)
    t_n = 2.0 * env.interval_m / grid.dv_mps
    finite = np.isfinite(time)
    worst = max(
        1.0, float(np.max(time[finite], initial=0.0)) / t_n, float(np.max(energy[finite], initial=0.0)) / (p_ref * t_n)
    )
    t_n *= worst * (1.0 + 1e-6)
    return p_ref * t_n, t_n


@functools.lru_cache(maxsize=64)
def build_tables(
    model: ReducedModel,
    grid: SpeedGrid,
    limits: Limits,
    env: Environment,
    norms: tuple[float, float] | None = None,
) -> TransitionTables:
    """All ``n × n`` transitions for one environment, cached on its (hashable) arguments.

    ``norms`` = (Eₙ in J, Tₙ in s) fixes the normalisers (from config, or from the table of
    the full interval when this one is the journey's shorter last interval).
    """
    s = grid.speeds
    p_cruise = cruise_power(s, model, limits, env)
    starts = np.arange((s.size - 1) * START_SUBDIVISION + 1) * (grid.dv_mps / START_SUBDIVISION)
    tr = transitions(starts[:, None], s[None, :], model, limits, env, cruise_power_w=p_cruise[None, :])
    grid_rows = slice(None, None, START_SUBDIVISION)
    energy, time, ok = tr.energy_j[grid_rows], tr.time_s[grid_rows], tr.feasible[grid_rows]
    if not ok.any():
        raise PlanInfeasible(
            f"no speed change is feasible over a {env.interval_m:g} m interval; "
            "raise airframe.max_accel_mps2 or the tilt limit, or lengthen planner.interval_m"
        )
    e_n, t_n = norms if norms is not None else _auto_normalisers(model, grid, env, energy, time)
    index, _ = _band(ok)
    n = s.size
    cols = np.arange(n)[:, None]
    band_e = energy[index, cols]
    band_t = time[index, cols]
    for arr in (*tr, energy, time, ok, p_cruise, index, band_e, band_t):
        arr.flags.writeable = False
    return TransitionTables(
        model=model,
        grid=grid,
        limits=limits,
        env=env,
        energy_j=energy,
        time_s=time,
        feasible=ok,
        cruise_power_w=p_cruise,
        start_energy_j=tr.energy_j,
        start_time_s=tr.time_s,
        energy_norm_j=float(e_n),
        time_norm_s=float(t_n),
        band_index=index,
        band_index_flat=index.ravel(),
        band_row_base=np.arange(n, dtype=np.intp) * index.shape[1],
        band_energy=band_e,
        band_time=band_t,
    )
