"""The airframes rtdpd ships, as airframe-file data (see ``load_config(airframe=...)``).

An airframe file is a partial config: an ``airframe:`` section, and optionally ``controller:``,
``payload:``, ``battery:`` (its pack: capacity_wh, cells, reserve_pct; a main file's battery
keys win over it, see :mod:`rtdpd.config.airframe_battery`) and the motor keys of ``sim:``, laid over
the main configuration. The bundled ones
live here so that an installed package has them; ``config/airframes/*.yaml`` spell the same
values out with comments, and a test keeps each file equal to its entry. ``f550`` is the
embedded default itself (built from the config dataclasses in :mod:`rtdpd.config.schema`), so it
is not repeated here.

Every bundled airframe lists every ``airframe`` key: whatever it left out would otherwise
come from the main configuration, i.e. usually from the F550.
"""

from __future__ import annotations

#: PX4's SIH quadrotor (airframe 10040 ``sihsim_quadx``) with the defaults of PX4 v1.15's
#: simulator_sih/sih_params.c, which are unchanged from 2019 to 2025:
#: SIH_MASS 1 kg, SIH_IXX/IYY/IZZ 0.025/0.025/0.030 kg m², SIH_T_MAX 5 N and SIH_Q_MAX
#: 0.1 N m per rotor, SIH_L_ROLL = SIH_L_PITCH = 0.2 m, SIH_KDV 1 N/(m/s), SIH_T_TAU 0.05 s.
#: SIH_KDW (an angular damper of 0.025 N m/(rad/s)) has no counterpart in Eqs. 11-13.
SIH_QUADX: dict[str, object] = {
    "airframe": {
        "name": "PX4 SIH quadrotor X (10040 sihsim_quadx)",
        "mass_kg": 1.0,
        # The rotors sit at (±L_PITCH, ±L_ROLL) = (±0.2, ±0.2) m: a 0.2·√2 m arm circle, PX4's X order.
        "arm_length_m": 0.282842712474619,
        "rotor_count": 4,
        "geometry": "x",
        # k_b ω_max² = SIH_T_MAX = 5 N at sim.max_rotor_speed_rad_s = 1000; k_t / k_b = Q_MAX / T_MAX.
        "thrust_coefficient": 5.0e-6,
        "torque_coefficient": 1.0e-7,
        # SIH has no power model. Eq. 20 with the momentum-theory exponent 3 (P ∝ T^1.5 ∝ ω³)
        # and P = (k_b ω²)^1.5 / (FM · η · √(2ρA)): figure of merit 0.6 (small propellers,
        # 0.5-0.65), motor and ESC 75 %, an 8-inch disc at sea level: 8.8e-8 W/(rad/s)³,
        # 121 W to hover the 1 kg (8 g/W, usual for a quad of this size).
        "power_coefficient": 8.8e-8,
        "power_exponent": 3.0,
        # An 8-inch propeller (C_T about 0.1) gives SIH_T_MAX's 5 N near 1000 rad/s (9500 rpm).
        "propeller_diameter_in": 8.0,
        "max_velocity_mps": 12.0,  # PX4 MPC_XY_VEL_MAX
        "max_tilt_deg": 35.0,  # the planner's tilt margin, as for the F550 (MPC_TILTMAX_AIR is 45)
        "max_accel_mps2": 3.0,  # PX4 MPC_ACC_HOR
        "velocity_rise_time_s": 0.5,
        "max_thrust_ratio": 2.0,
        "inertia_kgm2": [0.025, 0.025, 0.030],
        "motor_time_constant_s": 0.05,
        # SIH's only airframe drag is linear: F = -SIH_KDV · v on the air-relative velocity.
        "frame_drag": {"coefficient": 0.0, "frontal_area_m2": 0.0, "top_area_m2": 0.0, "linear_n_per_mps": 1.0},
    },
    # SIH flies no payload: its recorded flights replay only on the bare airframe.
    "payload": {"attached": False},
    # PX4's SITL pack is 4S (BAT1_N_CELLS 4 in init.d-posix/rcS; 16.2 V full = 4 x BAT1_V_CHARGED
    # 4.05 V) with no capacity (BAT1_CAPACITY -1: v1.15's battery_simulator drains by time,
    # SIM_BAT_DRAIN 60 s down to SIM_BAT_MIN_PCT 50 %). The capacity is therefore ours: a 4S
    # 1500 mAh LiPo, 22.2 Wh (about 180 g), the usual pack of a 1 kg quad (SIH_MASS includes it).
    "battery": {"capacity_wh": 22.2, "cells": 4, "reserve_pct": 20.0},
    "sim": {
        "max_rotor_speed_rad_s": 1000.0,
        "rotor_inertia_kgm2": 0.0,  # SIH has no rotor gyroscopic term
    },
}

#: Bundled airframe files by name, besides ``f550`` (the embedded default).
BUNDLED: dict[str, dict[str, object]] = {"sih_quadx": SIH_QUADX}
