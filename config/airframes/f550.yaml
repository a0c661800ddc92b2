# Airframe file: the DJI F550 hex-rotor of the paper (Table 1), i.e. the embedded default.
# `rtdpd ... --airframe f550` (the bundled copy) or `--airframe config/airframes/f550.yaml`
# lays it over the main configuration: these keys win, everything else stays as configured.
# An airframe file holds `airframe:`, optionally `controller:`, `payload:` and `battery:` (a main
# file's battery keys win over its), and of `sim:` only the motor keys. A test keeps this file
# equal to the bundled one.

airframe:
  name: DJI F550
  mass_kg: 3.4                    # Table 1: UAV mass (battery included)
  arm_length_m: 0.27              # Table 1
  rotor_count: 6                  # 4, 6 or 8 (the layouts the simulator has)
  geometry: paper_hex             # rotor layout: paper_hex (Section 2.2's six rotors), or PX4's x / plus
  thrust_coefficient: 9.85e-6     # k_b in T = k_b ω²  (N s²/rad²), Section 2.2.2
  torque_coefficient: 1.6e-7      # k_t (N m s²/rad²); not given in the paper, typical of 9-10" props
  power_coefficient: 2.0e-8       # Eq. 20: P = 2e-8 ω^3.3659 per rotor (W)
  power_exponent: 3.3659
  propeller_diameter_in: 9.4      # DJI 9450 propellers (disc area for Eqs. 28-30)
  max_velocity_mps: 12.0          # Table 1
  max_tilt_deg: 35.0              # tilt limit used for feasibility (PX4 MPC_TILTMAX_AIR is 45 by default)
  max_accel_mps2: 3.0             # horizontal acceleration limit (PX4 MPC_ACC_HOR default 3 m/s²)
  velocity_rise_time_s: 0.5       # rise time of the velocity loop, Section 2.3.1
  max_thrust_ratio: 2.0           # cap on T/T_h of Eq. 29 where momentum theory breaks down
  inertia_kgm2: [0.037, 0.037, 0.05]   # Table 1: I_x, I_y, I_z (kg m²)
  motor_time_constant_s: 0.0      # first-order lag of each rotor's thrust (0: the paper's instant rotors)
  frame_drag:                     # frame, gear, battery and rotors' edgewise drag lumped; not in the paper
    coefficient: 1.1              # (see docs/results.md for the parameter study behind the areas)
    frontal_area_m2: 0.075        # seen from ahead when level
    top_area_m2: 0.15             # seen from above; pitching forward turns it into the wind
    linear_n_per_mps: 0.0         # extra drag F = -k V (N per m/s of air speed), as PX4's SIH models it

battery:                          # the pack (a main config's battery keys win over these)
  capacity_wh: 74.0               # 5000 mAh 4S: 5000 x 4 x 3.7 V / 1000
  cells: 4
  reserve_pct: 20.0

sim:
  max_rotor_speed_rad_s: 1200.0   # motor limit (2312 on 4S)
  rotor_inertia_kgm2: 3.0e-5      # j of Eqs. 11-12 (a 9.4-inch propeller)
