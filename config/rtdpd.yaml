# rtdpd configuration: the DJI F550 hex-rotor of Mohiuddin et al. (Energies 2019), Table 1.
# Install as /etc/rtdpd/rtdpd.yaml on the companion computer. Every key is optional (the
# values below are the embedded defaults); an unknown key or an out-of-range value is an
# error that names the key. Units are SI unless the key says otherwise.

airframe:
  name: DJI F550                  # shown in logs and summaries
  mass_kg: 3.4                    # Table 1: UAV mass (battery included)
  arm_length_m: 0.27              # Table 1
  rotor_count: 6                  # 4, 6 or 8 (the layouts the simulator has)
  geometry: paper_hex             # rotor layout: paper_hex (Section 2.2's six rotors), or PX4's x / plus
  thrust_coefficient: 9.85e-6     # k_b in T = k_b ω²  (N s²/rad²), Section 2.2.2
  torque_coefficient: 1.6e-7      # k_t (N m s²/rad²); not given in the paper, typical of 9-10" props
  power_coefficient: 2.0e-8       # Eq. 20: P = 2e-8 ω^3.3659 per rotor (W)
  power_exponent: 3.3659          # Eq. 20's exponent on the rotor speed
  propeller_diameter_in: 9.4      # DJI 9450 propellers (disc area for Eqs. 28-30)
  max_velocity_mps: 12.0          # Table 1
  max_tilt_deg: 35.0              # tilt limit used for feasibility (PX4 MPC_TILTMAX_AIR is 45 by default)
  max_accel_mps2: 3.0             # horizontal acceleration limit (PX4 MPC_ACC_HOR default 3 m/s²)
  velocity_rise_time_s: 0.5       # rise time of the velocity loop, Section 2.3.1
  max_thrust_ratio: 2.0           # cap on T/T_h of Eq. 29 where momentum theory breaks down
  inertia_kgm2: [0.037, 0.037, 0.05]   # Table 1: I_x, I_y, I_z (kg m²)
  motor_time_constant_s: 0.0      # first-order lag of each rotor's thrust (0: the paper's instant rotors)
  frame_drag:                     # frame, gear, battery and rotors' edgewise drag lumped; not in the paper
                                  # (see docs/results.md for the parameter study behind the areas)
    coefficient: 1.1              # drag coefficient C_D of the frame areas below
    frontal_area_m2: 0.075        # seen from ahead when level
    top_area_m2: 0.15             # seen from above; pitching forward turns it into the wind
    linear_n_per_mps: 0.0         # extra drag F = -k V (N per m/s of air speed), as PX4's SIH models it

controller:                       # Section 3.1 with Table 1 gains (simulator; position hold of the mission)
  position_kp: 0.4                # K_pp (1/s): cross-track and along-track position hold
  altitude_kp: 1.0                # (1/s) altitude hold, not in Table 1
  vertical_velocity_kp: 3.0       # (1/s) climb-rate loop, not in Table 1
  velocity_kp: 0.15               # K_pv: rad of tilt per m/s of velocity error
  velocity_ki: 0.001              # K_iv (rad per m)
  velocity_kd: 0.04               # K_dv (rad per m/s²)
  attitude_kp: 20.0               # K_pθ, K_pφ: N of differential thrust per rad
  attitude_ki: 0.0                # K_iθ, K_iφ
  attitude_kd: 8.0                # K_dθ, K_dφ (N s/rad)
  yaw_kp: 2.0                     # (N m/rad) yaw hold, not in Table 1
  yaw_kd: 0.8                     # (N m s/rad)
  max_tilt_deg: 45.0              # PX4 MPC_TILTMAX_AIR
  max_speed_mps: 12.0             # PX4 MPC_XY_VEL_MAX
  max_climb_mps: 3.0              # PX4 MPC_Z_VEL_MAX_UP
  drag_feedforward: true          # add the tilt that balances drag at the set-point speed (see docs/model.md)

sim:                              # the 6-DOF simulator (rtdpd simulate, the test vehicle)
  dt_s: 0.002                     # fixed RK4 step (at most 2 ms)
  attitude_rate_hz: 250.0         # attitude PD and mixer (PX4's attitude loop rate)
  control_rate_hz: 100.0          # position/velocity loops
  mission_rate_hz: 50.0           # telemetry samples fed to the mission logic
  log_rate_hz: 20.0               # rows of --csv and points of --plot
  max_rotor_speed_rad_s: 1200.0   # motor limit (2312 on 4S)
  rotor_inertia_kgm2: 3.0e-5      # j of Eqs. 11-12 (a 9.4-inch propeller)
  timeout_s: 900.0                # a simulation that has not arrived by then fails
  controller: px4                 # px4: PX4 v1.15's position/velocity/attitude control with the px4 section below
                                  # (what a PX4 flies); paper: Section 3.1's cascade with the controller section

px4:                              # PX4 v1.15 parameters (PX4's names, defaults and ranges): the test vehicle serves
                                  # and flies them, `rtdpd simulate` flies them, the mission leads the velocity loop
                                  # with the three MPC_XY_VEL_*_ACC (the daemon reads them from the autopilot)
  MPC_XY_P: 0.95                  # horizontal position P gain (1/s)
  MPC_XY_VEL_P_ACC: 1.8           # horizontal velocity P gain (m/s² per m/s)
  MPC_XY_VEL_I_ACC: 0.4           # horizontal velocity I gain: slowly takes up drag (PX4 has no drag feed-forward)
  MPC_XY_VEL_D_ACC: 0.2           # horizontal velocity D gain, on the measured acceleration
  MPC_Z_P: 1.0                    # vertical position P gain (1/s)
  MPC_Z_VEL_P_ACC: 4.0            # vertical velocity P gain
  MPC_Z_VEL_I_ACC: 2.0            # vertical velocity I gain
  MPC_Z_VEL_D_ACC: 0.0            # vertical velocity D gain
  MPC_XY_VEL_MAX: 12.0            # horizontal speed limit; clamps OFFBOARD set-points (the daemon plans within it)
  MPC_Z_VEL_MAX_UP: 3.0           # climb speed limit (m/s)
  MPC_Z_VEL_MAX_DN: 1.5           # descent speed limit (m/s); Land descends at it above 10 m
  MPC_TILTMAX_AIR: 45.0           # tilt limit in the air (deg)
  MPC_THR_HOVER: 0.5              # hover thrust (0-1)
  MPC_USE_HTE: 1                  # 1: the hover thrust estimator's converged value replaces MPC_THR_HOVER
  MPC_THR_MIN: 0.12               # least collective thrust in the air (0-1)
  MPC_THR_MAX: 1.0                # most collective thrust (0-1)
  MPC_THR_XY_MARG: 0.3            # thrust kept for horizontal control when vertical needs it all (0-1)
  MPC_VEL_LP: 0.0                 # velocity low-pass (Hz; 0: off)
  MPC_VELD_LP: 5.0                # low-pass of the velocity derivative the D term uses (Hz)
  MPC_ACC_HOR: 3.0                # horizontal acceleration of PX4's own Auto set-points; the planner keeps to it too
  MPC_XY_CRUISE: 5.0              # horizontal speed of the Auto modes (Mission, Return) (m/s)
  MPC_TKO_SPEED: 1.5              # take-off climb speed (m/s)
  MPC_LAND_SPEED: 0.7             # landing descent speed below 5 m (m/s)
  MC_ROLL_P: 6.5                  # roll angle P gain (1/s)
  MC_PITCH_P: 6.5                 # pitch angle P gain (1/s)
  MC_YAW_P: 2.8                   # yaw angle P gain (1/s)
  MC_ROLLRATE_MAX: 220.0          # roll rate limit (deg/s)
  MC_PITCHRATE_MAX: 220.0         # pitch rate limit (deg/s)
  MC_YAWRATE_MAX: 200.0           # yaw rate limit (deg/s)

mission:                          # the transport logic (simulator and daemon alike)
  setpoint_lead_s: 1.0            # paper controller: command the planned speed this far ahead (its loop's lag)
  px4_lag_s: 0.2                  # PX4: read the plan this far ahead (attitude and motor lag; see docs/model.md)
  approach_kp: 1.0                # PX4: speed per metre left where that is below the planned stop (1/s)
  handback_drift_m: 0.1           # PX4: hold B until PX4's own hold would drift less than this (its integrator bleeds) ...
  handback_settle_max_s: 15.0     # ... but at most this long, then hand back anyway
  learn_wind: false               # learn the along-track head wind in flight from the tilt (or PX4's WIND_COV) and
                                  # plan with it; off: the environment section's wind only. The tilt reads any drag the
                                  # model lacks as wind, so turn it on once the airframe's drag is right
  wind_tau_s: 3.0                 # ... smoothing time constant of the learned wind
  wind_step_mps: 0.5              # ... the planner's tables are rebuilt when it moves by this much
  wind_max_mps: 15.0              # ... plausible magnitude; the estimate is capped there
  arrival_tolerance_m: 0.3        # at B when this close ...
  arrival_speed_mps: 0.2          # ... and this slow
  stale_after_s: 1.0              # no trustworthy position this long: the daemon commands PX4 Hold (30 samples at 30 Hz:
                                  # at 50 % packet loss, 0.5 s gaps come in a few % of flights)
  position_tolerance_m: 2.0       # a position this far from the velocity-integrated one is a jump ...
  position_tolerance_growth_mps: 0.5   # ... plus this much per second since the last good sample
  frozen_after_m: 0.5             # position unchanged while the velocity says it moved this far: frozen
  max_goal_distance_m: 5000.0     # goals farther from the vehicle are refused
  min_battery_percent: 20.0       # a mission is refused below this battery charge (PX4's failsafes act in flight)

payload:                          # Section 3.4: a cube carried below the frame
  attached: auto                  # auto: carried when mass_kg > 0 (no payload, no drag); true/false to say so
  mass_kg: 0.0                    # Table 1 says 0.586 kg; Section 3.7 flies it "of negligible weight" (attached: true)
  frontal_area_m2: 0.12
  drag_coefficient: 1.05          # a cube face-on

planner:                          # Section 2
  interval_m: 1.0                 # Δx, distance per stage
  horizon_stages: 10              # stages per horizon
  dv_mps: 0.1                     # Δv, velocity interval of the state grid
  v_max_mps: 12.0                 # largest planned speed (<= airframe.max_velocity_mps)
  default_lambda: 0.5             # λ of Eq. 7: 1 = least energy, 0 = least time
  terminal_cost: transition       # g(x_N) of Section 2.1.3: transition (the last transition's cost) or hold (holding the final speed)
  terminal_cost_factor: 10.0      # g(x_N) = factor × last transition cost (Section 2.1.3)
  energy_norm_j: auto             # Eₙ; auto: see docs/model.md "Normalisers"
  time_norm_s: auto               # Tₙ

environment:
  altitude_m: 10.0                # transport altitude above mean sea level (ISA density)
  ground_elevation_m: 0.0         # ground below, above mean sea level (wind law uses the height above it)
  wind_speed_mps: 0.0             # measured wind near the ground
  wind_height_m: 10.0             # height of that measurement above ground
  wind_from_deg: 0.0              # direction it blows from (0 = north: a head wind flying north)
  hellman: neutral-coast          # Table 2 name or an exponent in [0, 1]

vehicle:                          # the PX4-like test vehicle (rtdpd sim-vehicle)
  warmup_s: 5.0                   # estimator warm-up before position, home and arming are available
  report_current: false           # PX4 SITL reports current as unknown (-1); true reports the model's
  home_lat_deg: 47.397742         # PX4 SITL's default home
  home_lon_deg: 8.545594          # (deg)
  # battery_cells: 4              # the simulated pack; unset: battery.cells (an airframe's battery), else 4
  # battery_capacity_mah: 5000.0  # unset: from battery.capacity_wh at 3.7 V a cell, else 5000

gripper:                          # the payload gripper (rtdpd.io.gripper)
  backend: none                   # serial (EPM on an Arduino), mavlink (MAV_CMD_DO_GRIPPER), virtual (tests) or none
  port: ""                        # serial device, e.g. /dev/ttyACM0
  baudrate: 115200                # the EPM Arduino's serial baud
  grab_command: "GRAB\n"           # sent as is ("\n": newline)
  release_command: "RELEASE\n"    # sent to release
  status_command: "STATUS\n"      # sent to ask grabbed or released
  ok_prefix: OK                   # a reply starting with this succeeded ...
  error_prefix: ERR               # ... with this failed; anything else is an error too
  reply_timeout_s: 1.0            # no reply this long: the command failed
  reopen_interval_s: 1.0          # after an unplug, try the port again this often
  magnetise_s: 0.75               # EPM settle times: wait this long before trusting the payload held ...
  release_s: 1.2                  # ... or gone
  mavlink_instance: 1             # gripper instance for the mavlink backend

link:                             # the daemon's connection to PX4 (MAVSDK)
  url: udpin://0.0.0.0:14540      # SITL; on the drone e.g. serial:///dev/ttyACM0:921600 (udpin, udpout, tcpin, tcpout, serial, serial_flowcontrol)
  connect_timeout_s: 30.0         # no autopilot answers on url this long: serve gives up (exit 1)
  health_timeout_s: 90.0          # waiting for local/global/home position and armable
  max_offboard_loss_s: 2.0        # refuse to fly if PX4's COM_OF_LOSS_T is longer (or missing)
  safe_offboard_loss_actions: [3, 4]   # COM_OBL_RC_ACT values accepted; only ones that end the flight: 3 Return, 4 Land, 6 Terminate, 7 Disarm
  telemetry_rate_hz: 30.0         # position/velocity rate asked of PX4
  lost_after_s: 1.5               # no telemetry this long: the link is lost (judged by age, not MAVSDK's flag)
  call_timeout_s: 3.0             # every call that waits on the vehicle gives up after this long
  command_retry_s: 6.0            # arm, take-off, offboard start and Hold are retried within this bound
  mavsdk_log_level: warning       # MAVSDK's own log, routed into ours from this level up (debug, info, warning, error)
  forward_url: ""                 # share the autopilot link (MAVSDK forwarding both ways), e.g. udpout://127.0.0.1:14550 for QGroundControl or a log recorder; loopback or serial:// only; "" = none
  system_id: auto                 # fly only the autopilot with this MAVLink system id (1-255); auto: the first that answers

service:                          # rtdpd serve
  setpoint_rate_hz: 20.0          # offboard set-point rate (10-50 Hz), on a deadline clock
  watchdog_s: 0.5                 # loop, planner or telemetry stalled this long: the daemon commands Hold
  socket_path: /run/rtdpd/rtdpd.sock   # the control socket (mission, status, gripper talk to it)
  log_dir: /var/lib/rtdpd/flights      # flight logs (flight-*.csv) and their summaries (flight-*.json)
  takeoff_altitude_m: 10.0        # transport altitude when a mission asks for a take-off
  log_rate_hz: 10.0               # flight-log rows per second
  max_connections: 64             # control-socket connections at once, at most 900 (the oldest idle one makes room)
  idle_timeout_s: 5.0             # a control connection that sends no request this long is closed
  setpoint_sched_policy: rr       # the set-point sender thread alone: rr or fifo (real-time, needs the unit's LimitRTPRIO), none
  setpoint_sched_priority: 20     # its real-time priority, 1-99 (at most the unit's LimitRTPRIO)
  setpoint_nice: -10              # its nice value where no real-time policy is allowed (-20 to 19)

power:                            # battery / power sensor (rtdpd.io.power)
  backend: mavlink                # mavlink (BATTERY_STATUS via MAVSDK), serial, virtual (tests) or none
  port: ""                        # serial sensor device, e.g. /dev/ttyUSB0
  baudrate: 115200                # the serial sensor's baud
  line_format: "{voltage},{current}"   # one reading per line, volts and amperes
  battery_rate_hz: 10.0           # BATTERY_STATUS rate asked of PX4 (it may ignore it)
  # Plausibility of every reading (docs/safety.md "Power readings you can trust"): rejected readings are
  # named in the journal and status, marked in the flight log, and never counted.
  stale_after_s: 5.0              # no reading this long: the sensor is lost (a warning)
  max_power_factor: 1.5           # above this x the airframe's full-thrust power: implausible
  min_power_factor: 0.3           # in the air, below this x its hover power: implausible
  px4_current_tolerance_a: 5.0    # a serial sensor's current against PX4's (where PX4 reports one):
  px4_current_tolerance_pct: 30.0 #   apart by more than both of these ...
  disagree_after_s: 2.0           #   ... for this long: implausible
  energy_mismatch_pct: 25.0       # a leg's measured energy this far off the predicted (% of it): a warning naming both

battery:                          # will the battery suffice? (docs/safety.md "Will the battery suffice?")
  enabled: true                   # false: no check at mission start nor in flight; needed when PX4 reports
                                  #   no remaining charge (-1), since a daemon that cannot tell refuses
  # capacity_wh: 74.0             # the pack's energy when full: mAh x cells x 3.7 V / 1000 (5000 mAh 4S: 74);
                                  #   unset, the airframe's (--airframe: its battery section), else 74. Set, it wins
  # cells: 4                      # cells in series; unset as capacity_wh
  reserve_pct: 20.0               # % of capacity_wh never planned into (the common 20 % field rule)
  check_margin: 1.1               # the prediction is multiplied by this before it is compared (model error)
  action: land                    # when the reserve would break in flight: hold, land or return (PX4 RTL)

telemetry:                        # window checks: reported position against the velocity integrated on PX4's clock
  window_s: 30.0                  # longest window checked
  tolerance_m: 2.0                # sideways: allowed disagreement over a window ...
  growth_mps: 0.4                 # ... plus this per second of its length up to knee_s (PX4 SIH's EKF2 shows
  knee_s: 12.0                    #   up to 3.0 m in 5 s and 4.9 m in 10 s: GPS corrections move the position only)
  drift_mps: 0.1                  # ... and this per second beyond knee_s
  height_tolerance_m: 1.0         # vertical (and against PX4's relative altitude) ...
  height_growth_mps: 0.15         # ... plus this per second of window length
  confirm_s: 0.3                  # a disagreement must last this long (an estimator reset is announced just after it)
envelope:                         # the flight envelope of a leg (docs/safety.md "The flight envelope"); PX4's units
  enabled: true                   # false: no envelope checks (the telemetry guard and PX4's failsafes remain)
  alt_err_max_m: 3.0              # height off the commanded one (m) ...
  alt_err_time_s: 0.5             # ... for this long (s): brake and Hold
  vz_err_max_mps: 1.5             # sink beyond the commanded descent (m/s): Land; climb beyond the climb: Hold
  vz_err_time_s: 1.0              # ... for this long (s); PX4's vertical loop corrects a sink well within it
  ground_time_s: 0.3              # PX4 reports not in air this long during a leg (s): Land
  overspeed_mps: 3.0              # ground speed above the highest set-point of speed_window_s (m/s) ...
  overspeed_time_s: 1.0           # ... for this long (s): brake and Hold
  speed_window_s: 5.0             # (s) PX4 lags its set-points and brakes at its own rate
  recede_m: 5.0                   # distance to B above its least since the goal was set, plus braking (m) ...
  recede_time_s: 3.0              # ... for this long (s): brake and Hold
  progress_m: 1.0                 # progress towards B that counts (m; half the distance left when less) ...
  progress_timeout_s: 15.0        # ... none for this long (s; plus braking after a goal change): brake and Hold
  wind_tilt_fraction: 0.9         # tilted towards B at this share of MPC_TILTMAX_AIR ...
  wind_min_speed_mps: 0.5         # ... slower towards B than this (m/s) ...
  wind_time_s: 2.0                # ... for this long (s): a wind beyond the airframe's reach: Land
gcs:                              # mission commands from QGroundControl (MAV_CMD_USER_1..4; docs: ground station)
  enabled: true                   # false: serve does not answer ground-station commands
  component_id: 191               # the daemon's MAVLink component (MAV_COMP_ID_ONBOARD_COMPUTER); 1 is PX4
  ground_stations: [255]          # system ids allowed to command (QGroundControl, Mission Planner: 255)
