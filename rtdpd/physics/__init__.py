"""Pure physics of the transport (Sections 2.2, 3.2-3.5): functions of floats and arrays, SI units."""

from rtdpd.physics.atmosphere import G0, air_density, isa_state
from rtdpd.physics.drag import drag_force, frame_cd_area
from rtdpd.physics.propulsion import (
    electrical_power,
    hover_induced_velocity,
    induced_velocity,
    rotor_power,
    rotor_speed,
    thrust_ratio,
)
from rtdpd.physics.trim import ReducedModel
from rtdpd.physics.wind import HELLMAN_EXPONENTS, headwind_component, hellman_exponent, wind_speed_at

__all__ = [
    "G0",
    "HELLMAN_EXPONENTS",
    "ReducedModel",
    "air_density",
    "drag_force",
    "electrical_power",
    "frame_cd_area",
    "headwind_component",
    "hellman_exponent",
    "hover_induced_velocity",
    "induced_velocity",
    "isa_state",
    "rotor_power",
    "rotor_speed",
    "thrust_ratio",
    "wind_speed_at",
]
