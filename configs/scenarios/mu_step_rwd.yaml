# The mu_step road (mu_step.yaml: full throttle from ~5 km/h on dry tarmac onto a wet, soapy surface, paper
# section 3.2, Fig. 3) with the rear-driven Tesla Model 3 RWD (configs/vehicles/tesla_model3_rwd.yaml).
# Friction applies per wheel at its own position: the front wheels reach the low-mu section when the CoG is at
# s = 1.98 m, the driven rear wheels at s = 4.85 m.
name: mu_step_rwd
kind: traction
description: "Tesla Model 3 RWD, full throttle from 5 km/h, mu 1.0 -> 0.3 at s = 3.5 m (rear wheels there after ~4.9 m)"
vehicle: tesla_model3_rwd
track: straight
duration_s: 4.0              # [s]
tick_s: 0.01                 # base tick [s]
initial_speed_mps: 1.39      # 5 km/h
start_s_m: 0.0               # CoG on the path at t = 0 [m]
friction:
  segments: [[0.0, 1.0], [3.5, 0.3]]    # [start_m, mu]: dry tarmac, then soapy boards
  # the runtime learns the map only from the V2X gateway's patches (v2x: defaults, sim_ecu/v2x_gateway.py)
powertrain_delay_s: 0.1      # pure delay of the powertrain [s] (real EVs exceed 100 ms)
controller: pre_nmpc
driver:
  mode: full_throttle        # driver demands the motor's maximum torque from throttle_start_s
  throttle_start_s: 0.0
sensors:
  seed: 1
  noise: {wheel_speed_rad_s: 0.01, accel_mps2: 0.02, rate_deg_s: 0.02, optical_velocity_mps: 0.005,
          sideslip_deg: 0.02, gps_position_m: 0.02, gps_speed_mps: 0.02, gps_heading_deg: 0.1}
