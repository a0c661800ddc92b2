# Airframe file: PX4's SIH quadrotor X (airframe 10040 sihsim_quadx), so that the planner and
# the 6-DOF simulator model the vehicle a PX4 SIH SITL flies. Values from PX4 v1.15's
# src/modules/simulation/simulator_sih/sih_params.c defaults (the same from 2019 to 2025)
# and its quadrotor model in sih.cpp. `rtdpd ... --airframe sih_quadx` uses the bundled copy
# (rtdpd/airframes.py); a test keeps this file equal to it. Every airframe key is listed, so
# nothing is left to the main configuration's (usually the F550's) values.

airframe:
  name: PX4 SIH quadrotor X (10040 sihsim_quadx)
  mass_kg: 1.0                    # SIH_MASS
  arm_length_m: 0.282842712474619 # rotors at (±SIH_L_PITCH, ±SIH_L_ROLL) = (±0.2, ±0.2) m: radius 0.2·√2
  rotor_count: 4
  geometry: x                     # PX4's quadrotor X (CA_ROTOR0..3 of 10040; SIH's torque formulas)
  thrust_coefficient: 5.0e-6      # k_b ω_max² = SIH_T_MAX = 5 N per rotor at ω_max = 1000 rad/s (sim: below)
  torque_coefficient: 1.0e-7      # k_t / k_b = SIH_Q_MAX / SIH_T_MAX = 0.1 / 5
  # SIH has no power model. Eq. 20 with momentum theory's exponent (P ∝ T^1.5 ∝ ω³) and
  # P = (k_b ω²)^1.5 / (FM · η · √(2ρA)): figure of merit 0.6 (small propellers reach 0.5-0.65),
  # motor and ESC 75 %, an 8-inch disc at sea level. 121 W to hover 1 kg (8 g/W, usual for its size).
  power_coefficient: 8.8e-8
  power_exponent: 3.0
  propeller_diameter_in: 8.0      # an 8-inch propeller (C_T about 0.1) makes 5 N near 1000 rad/s
  max_velocity_mps: 12.0          # PX4 MPC_XY_VEL_MAX
  max_tilt_deg: 35.0              # the planner's tilt margin, as for the F550 (PX4 MPC_TILTMAX_AIR is 45)
  max_accel_mps2: 3.0             # PX4 MPC_ACC_HOR
  velocity_rise_time_s: 0.5
  max_thrust_ratio: 2.0
  inertia_kgm2: [0.025, 0.025, 0.030]   # SIH_IXX, SIH_IYY, SIH_IZZ (SIH_KDW's angular damping is not modelled)
  motor_time_constant_s: 0.05     # SIH_T_TAU
  frame_drag:                     # SIH's only airframe drag is linear, on the air-relative velocity
    coefficient: 0.0
    frontal_area_m2: 0.0
    top_area_m2: 0.0
    linear_n_per_mps: 1.0         # SIH_KDV

payload:                          # SIH flies no payload: its recorded flights replay only on the bare airframe
  attached: false

battery:                          # PX4 SITL's pack is 4S (BAT1_N_CELLS 4 in init.d-posix/rcS; 16.2 V full =
  capacity_wh: 22.2               # 4 x BAT1_V_CHARGED 4.05 V) with no capacity (BAT1_CAPACITY -1; v1.15 drains
  cells: 4                        # by time: SIM_BAT_DRAIN 60 s to SIM_BAT_MIN_PCT 50 %). The capacity is ours:
  reserve_pct: 20.0               # a 4S 1500 mAh LiPo (22.2 Wh, ~180 g), usual on a 1 kg quad. A main config's
                                  # battery keys win over these; the test vehicle's pack follows them

sim:
  max_rotor_speed_rad_s: 1000.0   # ω_max, with thrust_coefficient: SIH_T_MAX
  rotor_inertia_kgm2: 0.0         # SIH has no rotor gyroscopic term
