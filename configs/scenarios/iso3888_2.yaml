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
controller: dt_nmpc          # or passive
controller_overrides:        # keys of configs/controllers/dt_nmpc.yaml
  alpha_R_max_deg: 6.0       # [deg] the paper's study: 3, 6, 9
  safety_factor: 1.0         # F_s of (16): the study is about the rear slip limit, so the speed limit
                             # (K 0.045 1/m after section 1: V_max 14.7 m/s) must not bind first
                             # (F_s 0.8 -> 13.2 m/s binds for every alpha_R,max: the three runs were equal)
  load_transfer: forces      # the cornering drag's front load: alpha_R as the plant (3.85 vs 3.57 deg)
  steering: tracking         # prediction steer = this scenario's driver (FF + P on lateral / heading error):
  steering_preview_s: 0.1    # [s] = driver preview_time_s
  driver_kp_lateral_rad_per_m: 2.4   # = driver kp_lateral_rad_per_m
  driver_kp_heading: 3.6             # = driver kp_heading
  driver_schedule_speed_mps: 8.0     # [m/s] = driver schedule_speed_mps (default)
  driver_sideslip_feedforward: true  # = driver sideslip_feedforward
  tau_max_grip_share: 0.1    # planned tau_wh,n (n >= 1) <= 0.1 mu F_z,front R: the driver's wound-up demand does not
                             # spin the unloaded inner front wheel in the far horizon (8-17 -> 0 failed QPs per run)
driver:
  mode: hold_then_zero
  release_x_m: 0.0           # X of the course start (ISO section 1)
  kp_lateral_rad_per_m: 2.4  # stiffer path tracking than the defaults (0.15 / 0.9; scheduled ~ (8/V)^2, 8/V):
  kp_heading: 3.6            # lateral error < 0.1 m through the lane changes at 14.3 m/s (0.14 m with 0.8 / 2.4)
  sideslip_feedforward: true # heading error e_psi + beta_ss: no push out of the turn by the sideslip
  speed_profile: {breakpoints: [0.0], speeds_mps: [23.6], over: s}   # hold 85 km/h until X = 0
sensors:
  seed: 1
