# U-turn of the paper's Fig. 6 (ZEBRA = Twizy experiment): 28.5 m straight entry, 10 m radius left
# semicircle (s = 28.5 .. 59.9 m), 30 m exit; lane 3.5 m. The car enters at 20 km/h and the automated
# driver (path tracking + speed PI) targets a constant 50 km/h all the way: the passive car keeps
# accelerating into the curve and leaves the lane; dt_nmpc cuts torque / brakes pre-emptively.
name: u_turn
kind: braking
description: "Twizy U-turn, R = 10 m, entry 20 km/h, driver target 50 km/h (paper Fig. 6)"
vehicle: zebra_twizy
track: u_turn
duration_s: 9.0              # [s] the car reaches the end of the exit straight (s ~ 85 m) in time
tick_s: 0.01                 # base tick [s]
initial_speed_mps: 5.56      # 20 km/h at s = 0
start_s_m: 0.0               # [m]
friction:
  segments: [[0.0, 1.0]]     # dry tarmac (the runtime's map equals the road)
controller: dt_nmpc          # or passive
controller_overrides: {}     # keys of configs/controllers/dt_nmpc.yaml
driver:
  mode: speed_pi
  speed_profile: {breakpoints: [0.0], speeds_mps: [13.89], over: s}   # constant 50 km/h target
sensors:
  seed: 1
