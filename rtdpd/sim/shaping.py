"""PX4's shaping of offboard velocity set-points, as observed on SITL: a velocity step is
followed with the horizontal acceleration limited to MPC_ACC_HOR and its rate of change to
MPC_JERK_MAX. Shared by the test vehicle and ``rtdpd simulate``, so both fly alike."""

from __future__ import annotations

import math


class SetpointShaper:
    """A second-order tracking filter on the horizontal velocity command (NE, m/s)."""

    def __init__(self, accel_max_mps2: float, jerk_max_mps3: float) -> None:
        self.accel_max = accel_max_mps2
        self.jerk_max = jerk_max_mps3
        self.v = [0.0, 0.0]
        self.a = [0.0, 0.0]

    def reset(self, vn: float, ve: float) -> None:
        self.v = [vn, ve]
        self.a = [0.0, 0.0]

    def step(self, vn: float, ve: float, dt: float) -> tuple[float, float]:
        """Advance ``dt`` towards the target velocity; returns the shaped command."""
        ramp = self.accel_max / self.jerk_max
        an, ae = (vn - self.v[0]) / ramp, (ve - self.v[1]) / ramp
        mag = math.hypot(an, ae)
        if mag > self.accel_max:
            an, ae = an * self.accel_max / mag, ae * self.accel_max / mag
        step = self.jerk_max * dt
        for i, want in enumerate((an, ae)):
            self.a[i] += max(-step, min(step, want - self.a[i]))
            self.v[i] += self.a[i] * dt
        return self.v[0], self.v[1]
