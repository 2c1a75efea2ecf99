# ISO 3888-2 obstacle avoidance from 85 km/h (paper section 4.2, Fig. 5), TELL EV stand-in.
# The path starts at X = -80 m (s = 0) with the car at 85 km/h; the driver holds 85 km/h until the
# car's X >= 0 (course start), then demands zero wheel torque (no brake) for good. dt_nmpc brakes
# pre-emptively whenever needed; alpha_R,max = 3, 6, 9 deg via controller_overrides
# (e.g. {alpha_R_max_deg: 3.0}); passive for reference.
name: iso3888_2
kind: braking
description: "TELL EV, ISO 3888-2 from 85 km/h at X = -80 m, driver releases at X = 0"
vehicle: tell_ev
track: iso3888_2
duration_s: 9.0              # [s] 80 m approach + 61 m course at the braked speed (~14-16 m/s) + exit
tick_s: 0.01                 # base tick [s]
initial_speed_mps: 23.6      # 85 km/h at X = -80 m (s = 0)
start_s_m: 0.0               # [m]
friction:
  segments: [[0.0, 1.0]]     # dry tarmac
  known_to_runtime: true
controller: dt_nmpc          # or passive
controller_overrides: {alpha_R_max_deg: 6.0}
driver:
  mode: hold_then_zero
  release_x_m: 0.0           # X of the course start (ISO section 1)
  kp_lateral_rad_per_m: 0.8  # stiffer path tracking than the defaults (0.15 / 0.9): lateral error
  kp_heading: 2.4            # < 0.1 m in the lane changes at ~50 km/h (0.25-0.3 m before; 0.11 m of room)
  speed_profile: {breakpoints: [0.0], speeds_mps: [23.6], over: s}   # hold 85 km/h until X = 0
sensors:
  seed: 1
