"""Leading PX4's velocity loop so that the vehicle flies the plan, not a second behind it.

PX4's horizontal velocity control (MPC_XY_VEL_P/I/D_ACC) has no drag feed-forward: its
integrator slowly takes up the drag, so a velocity set-point is reached late and short
(2 → 1.76, 8 → 7.50 m/s on SIH), and after a stop the wound-up integrator keeps pushing
(0.6 m/s 8 s later). Both are predictable from what the mission already knows:

- the integrator is a deterministic function of what was commanded and what was flown,
  ``I += K_i (v_sp − v) dt``: :class:`Px4VelocityLead` keeps a copy of it, fed with the
  set-points it sent and the velocities it measured;
- the acceleration the vehicle needs is the planned one plus the drag of the airframe's
  model (the planner's), so the set-point that makes PX4 demand it is

      v_sp = v_ref + ((1 + K_d) a_ref + D(v_air)/m − I) / K_p

  which with the vehicle on the profile gives PX4's PID output ``a_ref + D/m`` exactly,
  and off the profile PX4's own K_p pulls it back. At rest at B it commands
  ``−I/K_p``: the set-point that cancels the integrator while it bleeds away.

Neither the copy's starting value (PX4 hovered before the mission, its integrator holding
whatever wind there was) nor the drag model is exact, so the law also carries a bias, the
slowly filtered difference between what the vehicle did and what the copy and the model
predicted: with PX4's PID known, the measured acceleration gives ``I − D/m`` directly as
``(1 + K_d) a − K_p (v_sp − v)``. The bias makes the lead robust to a wrong wind, a wrong
drag coefficient and a wrong start; the copy keeps it fast.

A wrong drag coefficient is also learned as what it is, a scale on the model's drag: an
additive bias learned in cruise would still be there when the vehicle brakes for B, where
the drag it stood for has gone with the speed (the default F550 model flying PX4 SIH's quad:
0.8 m past B in the simulator, 1.07 m on PX4). While the model's drag is large enough to
say something, ``I − (what the vehicle did)`` against the model's drag gives the scale; the
bias then keeps only what the scale does not explain. The scale may reach 8: the bare F550
model has about a seventh of the SIH quadrotor's drag per kilogram.

No I/O and no clock: the mission calls :meth:`observe` with every sample and
:meth:`sent` with the set-point it sends.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable
from dataclasses import dataclass

#: Longest sample gap integrated as one step (s): a longer gap is a telemetry outage,
#: across which the copy is held rather than extrapolated.
MAX_STEP_S = 0.2
#: Time constant of the bias filter (s): long against the attitude lag that makes the
#: measured acceleration trail the demand in a transient, short against a transport.
BIAS_TAU_S = 2.0
#: Time constant of the measured acceleration's low pass (s): telemetry velocity is noisy.
ACCEL_TAU_S = 0.3
#: Time constant (s) and range of the drag scale learned in flight; the model's drag (m/s²)
#: below which a sample says too little about it, and the acceleration (m/s²) above which the
#: filtered acceleration trails the real one too far (a speed change) to learn from.
DRAG_SCALE_TAU_S = 3.0
DRAG_SCALE_RANGE = (0.25, 8.0)
DRAG_SCALE_MIN_MPS2 = 0.4
DRAG_SCALE_STEADY_MPS2 = 0.5


@dataclass(frozen=True)
class Px4VelocityGains:
    """PX4's horizontal velocity PID (MPC_XY_VEL_P_ACC, _I_ACC, _D_ACC), its position gain
    (MPC_XY_P) and the extra lag of its attitude and motors (s), which the mission leads by
    looking ahead on the plan."""

    p: float = 1.8
    i: float = 0.4
    d: float = 0.2
    lag_s: float = 0.2
    xy_p: float = 0.95


class DragTable:
    """Drag deceleration (m/s², opposing the airspeed) of the airframe's model, tabulated once."""

    def __init__(self, accel_at: Callable[[float], float], v_max_mps: float, step_mps: float = 0.25) -> None:
        n = max(2, math.ceil(v_max_mps / step_mps) + 1)
        self._v = [i * step_mps for i in range(n)]
        self._a = [accel_at(v) for v in self._v]

    def __call__(self, airspeed_mps: float) -> float:
        v = abs(airspeed_mps)
        xs, ys = self._v, self._a
        if v >= xs[-1]:
            a = ys[-1] + (ys[-1] - ys[-2]) / (xs[-1] - xs[-2]) * (v - xs[-1])
        else:
            i = bisect_right(xs, v) - 1
            a = ys[i] + (ys[i + 1] - ys[i]) * (v - xs[i]) / (xs[i + 1] - xs[i])
        return math.copysign(a, airspeed_mps)


class Px4VelocityLead:
    """A copy of PX4's horizontal velocity integrator and the set-point law that leads it."""

    def __init__(self, gains: Px4VelocityGains, drag: DragTable, initial_ne: tuple[float, float] = (0.0, 0.0)) -> None:
        self.gains = gains
        self._table = drag
        self.drag_scale = 1.0  # the airframe's drag against the model's, learned in cruise
        self.integral_ne = list(initial_ne)  # m/s², NED north and east
        self.bias_ne = [0.0, 0.0]  # (I − D/m) measured minus predicted, m/s²
        self.headwind_ne = (0.0, 0.0)  # the wind the drag model is evaluated in (air coming from)
        self._accel_ne = [0.0, 0.0]
        self._t: float | None = None
        self._v: tuple[float, float] | None = None
        self._sent: tuple[float, float] | None = None

    def observe(self, t_s: float, velocity_ne: tuple[float, float]) -> None:
        """A sample: integrate what PX4 integrated since the previous one, with the set-point then in
        force, and update the bias from the acceleration the vehicle showed meanwhile."""
        if self._t is not None and self._sent is not None and self._v is not None:
            dt = t_s - self._t
            if 0.0 < dt <= MAX_STEP_S:
                g = self.gains
                ka = dt / (ACCEL_TAU_S + dt)
                kb = dt / (BIAS_TAU_S + dt)
                pushed = [0.0, 0.0]  # I − (what the vehicle did): the airframe's real drag
                drags = [self._drag_axis(velocity_ne, 0), self._drag_axis(velocity_ne, 1)]
                for i in (0, 1):
                    e = self._sent[i] - 0.5 * (velocity_ne[i] + self._v[i])
                    self.integral_ne[i] += g.i * e * dt
                    self._accel_ne[i] += ka * ((velocity_ne[i] - self._v[i]) / dt - self._accel_ne[i])
                    measured = (1.0 + g.d) * self._accel_ne[i] - g.p * (self._sent[i] - velocity_ne[i])
                    pushed[i] = self.integral_ne[i] - measured
                    self.bias_ne[i] += kb * (measured - (self.integral_ne[i] - drags[i]) - self.bias_ne[i])
                self._learn_scale(pushed, drags, dt)
        self._t = t_s
        self._v = velocity_ne

    def drag(self, airspeed_mps: float) -> float:
        """Drag deceleration (m/s², signed as the airspeed) at this airspeed: the model's, scaled."""
        return self.drag_scale * self._table(airspeed_mps)

    def _learn_scale(self, pushed: list[float], drags: list[float], dt: float) -> None:
        """Move the drag scale towards what this sample shows, while the drag is large and the speed steady."""
        unscaled2 = (drags[0] ** 2 + drags[1] ** 2) / (self.drag_scale**2)
        if unscaled2 < DRAG_SCALE_MIN_MPS2**2 or math.hypot(*self._accel_ne) > DRAG_SCALE_STEADY_MPS2:
            return
        seen = (pushed[0] * drags[0] + pushed[1] * drags[1]) / (self.drag_scale * unscaled2)
        lo, hi = DRAG_SCALE_RANGE
        ks = dt / (DRAG_SCALE_TAU_S + dt)
        self.drag_scale = max(lo, min(hi, self.drag_scale + ks * (max(lo, min(hi, seen)) - self.drag_scale)))

    def _drag_axis(self, velocity_ne: tuple[float, float], i: int) -> float:
        """Component ``i`` of the (scaled) drag deceleration vector at this ground velocity."""
        ax, ay = velocity_ne[0] + self.headwind_ne[0], velocity_ne[1] + self.headwind_ne[1]
        speed = math.hypot(ax, ay)
        if speed < 1e-9:
            return 0.0
        return self.drag(speed) * (ax, ay)[i] / speed

    def sent(self, velocity_ne: tuple[float, float]) -> None:
        """The horizontal set-point that went out after the last sample."""
        self._sent = velocity_ne

    def along(self, unit_ne: tuple[float, float]) -> float:
        """The integrator with its bias, along a track (m/s²)."""
        i0, i1 = self.integral_ne[0] + self.bias_ne[0], self.integral_ne[1] + self.bias_ne[1]
        return i0 * unit_ne[0] + i1 * unit_ne[1]

    def across(self, unit_ne: tuple[float, float]) -> float:
        """The same, to the right of a track (m/s²)."""
        i0, i1 = self.integral_ne[0] + self.bias_ne[0], self.integral_ne[1] + self.bias_ne[1]
        return -i0 * unit_ne[1] + i1 * unit_ne[0]

    def handback_drift_m(self) -> float:
        """How far PX4's own position hold would drift if handed the vehicle now (m): the wound-up
        integrator balanced by MPC_XY_P × MPC_XY_VEL_P_ACC of position error."""
        i = math.hypot(self.integral_ne[0] + self.bias_ne[0], self.integral_ne[1] + self.bias_ne[1])
        return i / (self.gains.xy_p * self.gains.p)

    def command(self, v_ref: float, a_ref: float, integral: float, headwind_mps: float = 0.0) -> float:
        """The set-point along one axis that makes PX4 demand ``a_ref`` plus the drag at ``v_ref``."""
        g = self.gains
        return v_ref + ((1.0 + g.d) * a_ref + self.drag(v_ref + headwind_mps) - integral) / g.p
