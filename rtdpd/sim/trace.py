"""Replaying a recorded PX4 flight on the test vehicle, and how closely the two answer.

A trace is the CSV of ``shared/data/px4_sitl`` (README there): one row per ~20 ms with the
set-point being sent (``vel``: velocity only; ``posvel``: position with velocity
feed-forward) and PX4's position and velocity. The replay puts an offline test vehicle
where the recording starts and feeds it the same set-points at the same (simulated)
times, so the figures compare PX4's controllers and SIH's airframe with ours, nothing else.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

from rtdpd.config import Config
from rtdpd.errors import InvalidArgument
from rtdpd.sim.vehicle.px4 import Mode
from rtdpd.sim.vehicle.vehicle import TestVehicle

#: Smallest velocity step (m/s) whose 63 % rise time is measured: smaller ones drown in the
#: integrator's drift (the recorded 0.62 → 0.5 step never crosses its 63 % line).
MIN_STEP_MPS = 1.0
#: How long after the stop from the fastest step the leftover speed is read (s).
LEFTOVER_AFTER_S = 8.0


@dataclass(frozen=True)
class TraceRow:
    t_s: float
    mode: str
    kind: str  # "vel" or "posvel"
    sp_vn: float
    sp_pn: float  # NaN for "vel"
    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]


def read_trace(path: str | Path) -> list[TraceRow]:
    """The rows of a recorded trace; :class:`InvalidArgument` naming the line that cannot be read."""
    rows: list[TraceRow] = []
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            for line, r in enumerate(reader, start=2):
                try:
                    kind = r["sp_kind"]
                    if kind not in ("vel", "posvel"):
                        raise ValueError(f"sp_kind {kind!r} is neither 'vel' nor 'posvel'")
                    rows.append(
                        TraceRow(
                            float(r["t_s"]),
                            r["mode"],
                            kind,
                            float(r["sp_vn"]),
                            float(r["sp_pn"]) if r["sp_pn"] else math.nan,
                            (float(r["north_m"]), float(r["east_m"]), float(r["down_m"])),
                            (float(r["vn"]), float(r["ve"]), float(r["vd"])),
                        )
                    )
                except (KeyError, TypeError, ValueError) as exc:
                    raise InvalidArgument(f"{path}: line {line}: {exc}") from exc
    except OSError as exc:
        raise InvalidArgument(f"cannot read the trace {path}: {exc.strerror or exc}") from exc
    if len(rows) < 2:
        raise InvalidArgument(f"{path}: a trace needs at least two rows, found {len(rows)}")
    return rows


@dataclass
class Replayed:
    """The test vehicle's answer at every row's time (NED)."""

    positions: list[tuple[float, float, float]]
    velocities: list[tuple[float, float, float]]
    #: The position set-points were moved north by this much (m): the replay reaches the
    #: trajectory's start elsewhere than PX4 did, and the trajectory starts where the vehicle is.
    trajectory_shift_m: float = 0.0


def replay(cfg: Config, rows: list[TraceRow]) -> Replayed:
    """Feed the trace's set-points to an offline test vehicle at the trace's times."""
    veh = TestVehicle(cfg, None, warmup_s=0.0)
    first = rows[0]
    veh.hover(first.position_ned_m, Mode.OFFBOARD if first.mode == "OFFBOARD" else Mode.HOLD)
    h = veh._hex  # start with the recorded velocity (PX4 was still settling after take-off)
    vn, ve, vd = first.velocity_ned_mps
    h.s[3], h.s[4], h.s[5] = vn, -ve, -vd
    hold: tuple[float, float, float] | None = None  # north shift, east and down of the trajectory
    out = Replayed([], [])
    t0 = first.t_s
    for i, r in enumerate(rows):
        if i:
            veh.advance(r.t_s - t0 - veh.sim_s)
        out.positions.append(veh.position_ned)
        out.velocities.append(veh.velocity_ned)
        if r.mode == "OFFBOARD" and veh.mode is not Mode.OFFBOARD:
            veh.mode = Mode.OFFBOARD
        if r.kind == "vel":
            veh.offboard((r.sp_vn, 0.0, 0.0))
            continue
        if hold is None:  # the trajectory starts where the vehicle is, and keeps its east and height
            n, e, d = veh.position_ned
            hold = (n - r.sp_pn, e, d)
            out.trajectory_shift_m = hold[0]
        veh.offboard((r.sp_vn, 0.0, 0.0), (r.sp_pn + hold[0], hold[1], hold[2]))
    return out


@dataclass
class Fidelity:
    """How the replay answered against the recording; ``*_rec`` are the recording's figures."""

    rms_mps: float  # north velocity, the commanded axis, over the whole trace
    rms_east_mps: float
    steps: list[dict[str, float]] = field(default_factory=list)  # t_s, from, to, rise_s, rise_rec_s
    leftover_mps: float = math.nan
    leftover_rec_mps: float = math.nan
    overshoot_m: float = math.nan
    overshoot_rec_m: float = math.nan

    def to_json(self) -> dict[str, object]:
        def r(x: float) -> float | None:
            return round(x, 3) if math.isfinite(x) else None

        return {
            "velocity_rms_mps": r(self.rms_mps),
            "velocity_rms_east_mps": r(self.rms_east_mps),
            "steps": [{k: r(v) for k, v in s.items()} for s in self.steps],
            "leftover_speed_mps": r(self.leftover_mps),
            "leftover_speed_recorded_mps": r(self.leftover_rec_mps),
            "overshoot_m": r(self.overshoot_m),
            "overshoot_recorded_m": r(self.overshoot_rec_m),
        }


def _rise(ts: list[float], vs: list[float], i: int, end: int, target: float) -> float:
    v0 = vs[i]
    line = v0 + 0.63 * (target - v0)
    for j in range(i, end):
        if (vs[j] - line) * (target - v0) >= 0.0:
            return ts[j] - ts[i]
    return math.nan


def compare(rows: list[TraceRow], replayed: Replayed) -> Fidelity:
    """Velocity RMS, 63 % rise per step, the speed left after the stop, the overshoot of the trajectory."""
    ts = [r.t_s for r in rows]
    rec = [r.velocity_ned_mps[0] for r in rows]
    sim = [v[0] for v in replayed.velocities]
    n = len(rows)
    rms = math.sqrt(sum((a - b) ** 2 for a, b in zip(sim, rec, strict=True)) / n)
    rms_e = math.sqrt(
        sum((v[1] - r.velocity_ned_mps[1]) ** 2 for v, r in zip(replayed.velocities, rows, strict=True)) / n
    )
    fid = Fidelity(rms, rms_e)
    # Velocity steps: where a velocity-only set-point changes; each lasts until the next change.
    starts = [
        i
        for i in range(1, n)
        if rows[i].kind == "vel" and (rows[i - 1].kind != "vel" or rows[i].sp_vn != rows[i - 1].sp_vn)
    ]
    fastest: tuple[int, int] | None = None  # the step to 0 from the highest speed
    for k, i in enumerate(starts):
        end = starts[k + 1] if k + 1 < len(starts) else n
        while end > i and rows[end - 1].kind != "vel":
            end -= 1
        target = rows[i].sp_vn
        if (
            target == 0.0
            and rows[i - 1].kind == "vel"
            and (fastest is None or rows[i - 1].sp_vn > rows[fastest[0] - 1].sp_vn)
        ):
            fastest = (i, end)
        if abs(target - rec[i]) < MIN_STEP_MPS:
            continue
        fid.steps.append(
            {
                "t_s": ts[i],
                "from_mps": rows[i - 1].sp_vn,
                "to_mps": target,
                "rise_s": _rise(ts, sim, i, end, target),
                "rise_recorded_s": _rise(ts, rec, i, end, target),
            }
        )
    if fastest is not None:
        i, end = fastest
        j = next((k for k in range(i, end) if ts[k] - ts[i] >= LEFTOVER_AFTER_S), end - 1)
        fid.leftover_mps, fid.leftover_rec_mps = abs(sim[j]), abs(rec[j])
    pv = [i for i in range(n) if rows[i].kind == "posvel"]
    if pv:
        end_point = rows[pv[-1]].sp_pn
        direction = math.copysign(1.0, end_point - rows[pv[0]].sp_pn)
        shift = replayed.trajectory_shift_m
        past_sim = max(direction * (replayed.positions[i][0] - end_point - shift) for i in pv)
        past_rec = max(direction * (rows[i].position_ned_m[0] - end_point) for i in pv)
        fid.overshoot_m, fid.overshoot_rec_m = max(0.0, past_sim), max(0.0, past_rec)
    return fid
