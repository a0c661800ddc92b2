"""The test vehicle's airframe in the world: one physics step of the 6-DOF multirotor with PX4's
attitude loop, resting on the ground, and the payload hung on or dropped (its mass and drag)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

from rtdpd.physics.atmosphere import G0
from rtdpd.sim.multirotor import MultirotorParams
from rtdpd.sim.vehicle.px4 import Mode

if TYPE_CHECKING:
    from rtdpd.sim.vehicle.vehicle import TestVehicle

Vec3 = tuple[float, float, float]


class Body:
    """Physics and payload of one vehicle (the multirotor is :attr:`TestVehicle._hex`)."""

    def __init__(self, vehicle: TestVehicle) -> None:
        self.v = vehicle

    def physics_step(self, dt: float, steps: int) -> None:
        """One step of ``dt``: disarmed rotors stop; the attitude loop runs every second step."""
        v = self.v
        h = v._hex
        h.cap_thrust(v.faults.max_thrust_fraction)
        if not v.armed:
            h.omega2 = [0.0] * h.rotor_count
            h._constants = None
        elif steps % 2 == 0:
            v._ctrl.attitude(h, 2 * dt)
        if v.landed and (not v.armed or self._thrust_below_weight()):
            self._rest_on_ground()
            return
        h.step()
        if h.s[2] <= 0.0 and h.s[5] <= 0.0:
            self._rest_on_ground()
        else:
            v.landed = False
            v._landed_since = None

    def _thrust_below_weight(self) -> bool:
        return self.v._ctrl.collective_n < 1.02 * self.v._hex.p.mass_kg * G0

    def _rest_on_ground(self) -> None:
        v = self.v
        s = v._hex.s
        s[2] = 0.0
        for i in (3, 4, 5, 6, 7, 9, 10, 11):
            s[i] = 0.0
        if not v.landed:
            v.landed = True
            v._landed_since = v.sim_s

    def hover(self, position_ned_m: Vec3, mode: Mode) -> None:
        """Armed and hovering at a point in ``mode``, the rotors at hover speed (PX4 after take-off)."""
        v = self.v
        h = v._hex
        n, e, d = position_ned_m
        h.s = [n, -e, -d] + [0.0] * 9
        h.omega2 = [h.p.mass_kg * G0 / (len(h.omega2) * h.p.k_b)] * len(h.omega2)
        h._constants = None
        v._ctrl.reset()
        v.armed, v.landed, v.home_set = True, False, True
        v._target_ned = (n, e, d)
        v.mode = mode

    def payload_attached(self) -> bool:
        hp = self.v._hex.p
        return hp.payload_cd_area > 0.0 or hp.mass_kg > self.v.cfg.airframe.mass_kg

    def drop_payload(self) -> None:
        """The payload's mass and drag leave the dynamics; PX4's hover-thrust estimate follows at once."""
        v = self.v
        hp = dataclasses.replace(v._hex.p, mass_kg=v.cfg.airframe.mass_kg, payload_cd_area=0.0)
        v._hex.set_params(hp)
        v._ctrl.mass_kg = hp.mass_kg

    def attach_payload(self) -> None:
        """On the ground, the configuration's payload (mass and drag) is back in the dynamics."""
        v = self.v
        if v.landed:
            full = MultirotorParams.from_config(v.cfg)
            hp = dataclasses.replace(v._hex.p, mass_kg=full.mass_kg, payload_cd_area=full.payload_cd_area)
            v._hex.set_params(hp)
            v._ctrl.mass_kg = hp.mass_kg
