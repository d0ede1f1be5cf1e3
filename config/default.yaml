# motiond default configuration: the thesis simulator (docs/parameters.md; the thesis: P. Drexel, A Six
# Degrees-of-Freedom, Hydraulic, One Person Motion Simulator, University of British Columbia, 1992).
# Bare numbers are SI (m, rad, s, kg, N, Pa, m^3/s). Unit suffixes convert: _deg _deg_s _deg_s2
# _deg_s3 _in _mm _psi _bar _mpa _gpm _lpm _gal _l; temperatures are keys ending in _c (°C).
# Unknown keys are rejected. `motiond config show` prints the effective values in SI.

geometry:
  platform_radius: 0.5            # m, rp (Table 1.1)
  platform_joint_angle_deg: 8.0   # gp (Appendix C)
  base_radius: 1.0                # m, rb
  base_joint_angle_deg: 51.25     # gb (Appendix C; Table 1.1 rounds to 51)
  neutral_height: 2.5             # m: neutral pose z = -2.5 m in the base frame
  platform_joint_height: 0.0      # m above the platform CoM (eq. 2.2 has hp/2; Appendix C uses 0)
  # or any 6-6 geometry (explicit wins; joints need not be coplanar):
  # base_joints: [[x, y, z], ...six]        # base frame, m
  # platform_joints: [[x, y, z], ...six]    # platform frame, m
  # neutral_position: [x, y, z]             # base frame, m
  # neutral_orientation_deg: [roll, pitch, yaw]
  base_mount_tilt_deg: 45.0       # base joint mounts, from vertical toward the centre (§3.5.1)
  platform_mount_tilt_deg: 0.0    # platform joint mounts, from vertical
  joint_angle_max_deg: 45.0       # leg within 45° of its mount axis (§3.5.1)

platform:
  mass: 250.0                     # kg, platform + seat + operator (§3.2)
  height: 0.3                     # m, hp of the solid-cylinder inertia (eqs. 3.58-3.60), an assumption
  # com_offset: [0.0, 0.0, 0.0]   # m, centre of mass from the platform origin, platform frame (default 0)

actuators:
  length_min: 1.778               # m, joint centre to joint centre: 70 in (Fig. 4.44)
  length_max: 3.150               # m, 70 + 54 in stroke (stop tube, §3.3), docs/parameters.md rounding
  bore_in: 1.5                    # Table 4.7
  rod_in: 1.0
  mass: 40.0                      # kg, whole actuator (§3.2)
  moving_mass: 8.0                # kg, piston + rod (assumption)
  dead_volume: 5.0e-5             # m^3 at the blind end (assumption)
  viscous_damping: 5000.0         # N s/m, B (Table 4.7)
  force_limit: 4000.0             # N (Table 3.5)
  speed_limit: 1.5                # m/s
  acceleration_limit: 11.0        # m/s^2
  # the plant's stroke ends (assumptions, docs/plant.md)
  cushion_length_mm: 25.0         # cushion spear at each stroke end (§3.4.3)
  cushion_bleed_area: 1.5e-5      # m^2, cushion orifice at the very end of the stroke
  stop_stiffness: 2.0e7           # N/m, hard stops
  stop_damping: 3.0e4             # N s/m, hard stops
  home_orifice_area: 1.5e-6       # m^2: home valve extends at ~0.1 m/s at 2000 psi (§3.4.3)
  limit_switch_margin_mm: 5.0     # rod-end limit switches this far inside each stroke end

fluid:
  bulk_modulus_mpa: 900.0         # Table 4.7
  density: 858.2                  # kg/m^3
  temperature_coefficient: 0.0    # 1/K: bulk modulus falls by this fraction per K (mineral oil ~0.004)
  reference_temperature_c: 35.0   # °C at which bulk_modulus holds
  entrained_air: 0.0              # air volume fraction at atmospheric pressure (plant only)

valve:
  discharge_coefficient: 0.611    # Cd = pi / (pi + 2)
  port_width_mm: 5.7
  underlap: 55.4e-6               # m
  spool_stroke_mm: 3.6            # +/- (derived, docs/parameters.md)
  natural_frequency: 100.0        # Hz, 2nd-order spool dynamics (§3.3)
  damping: 0.7
  full_stroke_time: 0.010         # s, rate limit: 0 -> full stroke
  laminar_pressure: 5.0e4         # Pa: the orifice law turns linear below this drop (plant numerics)

power_unit:
  supply_pressure_psi: 2000.0     # Table 4.7 (2500 psi design maximum)
  tank_pressure: 0.0
  pump_flow_gpm: 30.0             # pressure-compensated pump
  accumulator_count: 2
  accumulator_volume_gal: 10.0
  accumulator_precharge_psi: 1000.0   # assumption
  polytropic_index: 1.4               # assumption
  relief_pressure_psi: 2300.0         # assumption
  relief_gain: 2.75e-9                # m^3/(s Pa) above the relief pressure
  compensator_band_psi: 50.0          # pump compensator: full flow to zero over this band
  line_volume_l: 5.0                  # supply lines and manifolds (fluid compliance)
  reservoir_fluid_gal: 80.0           # in the 90 gal reservoir
  level_switch_volume_gal: 60.0       # level switch closes below this
  initial_temperature_c: 35.0
  temperature_switch_c: 60.0          # fluid temperature switch
  cooler_on_c: 45.0                   # water-cooled heat exchanger opens
  cooling_water_c: 15.0
  cooler_conductance: 500.0           # W/K
  heat_capacity: 5.5e5                # J/K, fluid and tank
  idle_heat: 1500.0                   # W, pump losses at idle
  filter_clogged_drop_psi: 150.0      # pressure drop of a fully clogged filter
  filter_switch_drop_psi: 50.0        # filter switch closes at this drop
  pilot_filter_switch_clog: 0.5       # pilot filter switch at this clogging fraction

sensors:                          # as the DAQ sees them (the simulated plant)
  length_resolution: 5.0e-6       # m (<= 25 um, docs/can.md)
  length_noise: 2.0e-6            # m, standard deviation
  length_period: 0.001            # s, transducer update period
  pressure_noise: 1.0e4           # Pa, differential pressure, standard deviation
  pressure_resolution: 1.0e3      # Pa
  supply_noise: 2.0e4             # Pa
  spool_noise: 0.002              # fraction of full stroke
  temperature_noise: 0.05         # K
  limit_chain_reach: 1.1          # m from neutral on any axis pulls the platform limit chain

plant:                            # integration of the simulated plant
  seed: 0                         # sensor noise is seeded: a run is repeatable
  substep_safety: 1.0             # RK4 step x fastest rate
  max_substeps: 400               # per control period
  # what the controller does not model (docs/plant.md); unset = none
  # coulomb_friction: [0, 0, 0, 0, 0, 0]    # N per actuator, f_c tanh(l_dot / friction_velocity)
  friction_velocity: 0.005        # m/s, the smooth sign's speed scale
  # valve_gain: [1, 1, 1, 1, 1, 1]          # factor on each valve's flow gain
  # spool_offset: [0, 0, 0, 0, 0, 0]        # each spool's null, fraction of stroke

envelope:                         # Table 1.2, per axis, neutral-relative
  translation: 1.0                # m
  rotation_deg: 45.0
  velocity: 1.0                   # m/s
  angular_velocity_deg_s: 30.0
  acceleration: 9.8               # m/s^2
  angular_acceleration_deg_s2: 400.0
  jerk: 500.0                     # m/s^3 (trajectory generator): Table 1.2's acceleration in 20 ms
  angular_jerk_deg_s3: 20000.0    # deg/s^3 (the valve strokes fully in 10 ms; docs/trajectory.md)

limits:
  condition_clamp: 30.0           # cond(J): commands clamped here (neutral is ~7.3)
  condition_trip: 60.0            # cond(J): trip
  stroke_margin_mm: 30.0          # commands stay this far from each stroke end (cushions 25 mm, limit switches 5 mm)
  transducer_margin_mm: 10.0      # plausible lengths: limits +/- this
  transducer_rate_max: 2.0        # m/s
  transducer_stale_cycles: 3
  spool_tolerance: 0.10           # fraction of stroke ...
  spool_tolerance_time: 0.020     # ... for this long
  supply_pressure_low_psi: 1600.0   # park below
  supply_pressure_high_psi: 2600.0  # isolation off above
  command_stale_time: 0.100       # s without a command while engaged -> holding (at most 10 s)
  holding_time: 2.0               # s holding -> parking
  filter_reaction: warning        # warning | park: what a pressure or pilot filter switch does
  # plausible ranges of the analog channels: beyond them a reading is a broken channel (isolate)
  pressure_diff_plausible_psi: 3000.0         # |blind - rod end|: both lie in 0..relief (2300 psi)
  supply_pressure_plausible_min_psi: -50.0    # transducer noise around tank pressure
  supply_pressure_plausible_max_psi: 5000.0   # the supply transducer's range
  fluid_temperature_plausible_min_c: -30.0
  fluid_temperature_plausible_max_c: 130.0
  tracking_tolerance_mm: 40.0     # a leg this far from its setpoint (a 0.94 m/s sine beyond the legs' reach: 29 mm) ...
  tracking_time: 0.050            # ... for this long (valves on) isolates and asks for shutdown
  stop_acceleration: 3.0          # m/s^2: a stop (holding) brakes at most this, rotations alike (< 0.5 g)

timing:                           # the timing profile (docs/watchdog.md); deadlines on wall time
  # embedded default (in-process plant, a desktop or VM without real-time scheduling, which
  # stalls for 1-50 ms at times); the simulator PC and the HIL bench run 0.010 / 0.020 / 0.005
  heartbeat_timeout: 0.100        # s: loop heartbeat -> the watchdog drops the isolation enable
  deadman_timeout: 0.200          # s: enable not refreshed -> the DAQ drops the isolation valves
  output_timeout: 0.050           # s: no fresh valve output -> isolate (output_stale)

watchdog:                         # the isolated watchdog process (docs/watchdog.md)
  start: true                     # the daemon starts it; false: systemd/motiond-watchdog.service
  rate_hz: 1000.0                 # its own fixed rate

park:                             # boarding pose: level, below neutral
  heave: -0.5                     # m from neutral
  speed: 0.1                      # m/s
  acceleration: 0.5               # m/s^2

control:                          # the valve law (docs/control.md step 7)
  law: full                       # full | thesis (x = Kp (l_d - l), eq. 4.105, raw setpoints)
  proportional_gain: 0.025        # thesis Kp, m of spool per m of length error
  gain_margin: 0.2                # position gain = this x the Routh-Hurwitz bound (eq. 4.109)
  position_gain_max: 60.0         # 1/s, cap of the scheduled position gain
  target_damping: 0.7             # hydraulic damping reached with pressure feedback
  velocity_feedforward: true
  flow_feedforward: true          # Q = A l_dot_d + (V / beta) P_dot_d
  force_feedforward: true         # inverse dynamics (eq. 4.78) for the pressure setpoint
  load_pressure_compensation: true    # orifice inverse at the measured load pressure
  pressure_feedback: true         # adds damping
  trajectory: true                # false: raw setpoints straight to the actuator loops
  # load identification and robustness (docs/control.md, "Identification and robustness")
  identification: true            # estimate mass, centre of mass and friction online; reported in state
  identified_load: true           # the accepted estimate feeds the force feed-forward and gain schedule
  friction_feedforward: false     # the identified Coulomb friction in the force feed-forward
  position_integral: 0.0          # PI zero at this fraction of the position gain (K_i = this x K_v^2); 0 = off
  valve_adaptation: false         # fit each valve's flow gain and offset online, command (Q - q0) / g
  adaptation_time: 5.0            # s, forgetting time of that fit
  adaptation_filter_hz: 2.0       # Hz, low-pass on both sides of that fit
  design_bulk_modulus_mpa: 0.0    # schedule the gains on this (lowest expected) bulk modulus; 0 = fluid's
  flow_observer: false            # flow disturbance observer on the continuity equation, command Q - d
  observer_filter_hz: 10.0        # Hz, low-pass on both sides of that observer

loop:
  rate_hz: 1000.0                 # 250-2000
  fifo_priority: 0                # SCHED_FIFO priority (1-99); 0 = SCHED_OTHER (the systemd unit sets it)
  cpu: -1                         # pin the loop to one CPU; -1 = any
  lock_memory: false              # mlockall (the systemd unit allows it)
  cpu_dma_latency: true           # hold /dev/cpu_dma_latency at 0 while running (keeps the CPU out of deep idle)

zenoh:
  prefix: motiond
  listen: tcp/127.0.0.1:7447      # peer mode, multicast scouting off
  state_rate_hz: 100.0
  bridge_process: true            # Zenoh in its own process: its callbacks never take the loop's GIL
  session: {}                     # passed through to zenoh.Config for a lab network
  client_session: {}              # merged into `motiond client`'s Zenoh config (lab: certs, user)
  park_by_any_peer: false         # true only where Zenoh's ACL admits only operators to srv/park

driver:
  name: sim                       # the simulated plant; `can` for the DAQ
  options: {}

recorder:                         # flight recorder (docs/recorder.md)
  seconds: 10.0                   # full-rate state kept before a trigger
  after_trip: 1.0                 # s still recorded after a trip (the reaction; later trips join it)
  directory: recordings           # relative paths: to the daemon's working directory
  on_trip: true                   # write an MCAP file on every trip (and always on `record`)
  keep: 200                       # recordings kept in directory (~4 MB each), oldest deleted; 0: all

cueing:                           # motion cueing (docs/cueing.md); per-axis arrays are x, y, z or roll, pitch, yaw
  algorithm: classical            # classical | optimal (model-predictive, osqp)
  vehicle_reference_point: [0.0, 0.0, 0.0]    # m, the cue point from the trace's point, vehicle frame
  platform_reference_point: [0.0, 0.0, 0.0]   # m, the head from the platform origin, platform frame
  scale: [0.5, 0.5, 0.5, 0.5, 0.5, 0.5]       # classical: specific force x y z, angular velocity x y z
  specific_force_limit: [3.0, 3.0, 3.0]       # m/s^2, classical, after scaling
  angular_velocity_limit_deg_s: [20.0, 20.0, 20.0]   # classical, after scaling
  translation_frequency: [1.0, 1.0, 0.8]      # rad/s, 2nd-order high-pass (TU Delft set)
  translation_damping: [1.0, 1.0, 1.0]
  translation_third_order_frequency: [0.5, 0.5, 0.5]   # rad/s, the 1st-order high-pass of the third order
  rotation_frequency: [1.0, 1.0, 1.0]         # rad/s, 2nd-order high-pass of the angular rates
  rotation_damping: [1.0, 1.0, 1.0]
  tilt_frequency: 2.0             # rad/s, 2nd-order low-pass into tilt coordination
  tilt_damping: 1.0
  tilt_rate_limit_deg_s: 3.0      # tilt below the rotation threshold
  tilt_limit_deg: 10.0
  translation_limit: [0.3, 0.3, 0.2]          # m, the cueing box (every corner inside the workspace)
  rotation_limit_deg: [10.0, 10.0, 15.0]
  velocity_limit: [0.5, 0.5, 0.5]             # m/s, optimal option
  acceleration_limit: [4.0, 4.0, 4.0]         # m/s^2, optimal option
  optimal_horizon: 20             # intervals of optimal_step
  optimal_step: 0.1               # s
  optimal_split_time: 1.0         # s, the vehicle's low-passed signals are held over the horizon
  optimal_decay_time: 0.3         # s, the rest (signal minus low-pass) decays over the horizon
  # perceived f, perceived omega, displacement, velocity, rotation angle, acceleration, rate,
  # direct f, direct omega
  optimal_weights: [1.0, 30.0, 2.0, 1.0, 2.0, 0.01, 0.01, 1.0, 0.0]
hosts:                            # live inputs through the cueing (docs/hosts.md)
  vehicle_input: true             # accept motiond/cmd/vehicle/<NAME> (cueing in the bridge's process)
  vehicle_rate_hz: 100.0          # the cmd/vehicle stream's rate: the cueing's sample period
  moog_enabled: true              # `motiond host moog` may run
  moog_listen: 127.0.0.1:9991     # ADDR:PORT the Moog-compatible host interface binds
  moog_allowed_hosts: [127.0.0.1] # packets from any other address are dropped and counted
  moog_name: moog                 # the client name it engages with
  moog_rate_hz: 60.0              # the host's packet rate (the MDA mode's cueing period)
  telemetry_enabled: true         # `motiond host telemetry` may run
  telemetry_listen: 127.0.0.1:4123
  telemetry_allowed_hosts: [127.0.0.1]
  telemetry_name: telemetry
  telemetry_rate_hz: 100.0        # the sender's rate (the cueing's sample period)
