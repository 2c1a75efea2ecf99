# Pre-emptive braking DT-NMPC (paper section 4.1): double-track internal model, curvature preview
# (17) on S_fut (10), speed limit (16), soft V and alpha_R constraints (15), cost (14).
name: dt_nmpc
horizon_steps: 17            # N; H_P = N * step_s = 3.4 s (paper, real time on the ZEBRA car)
step_s: 0.2                  # T_s [s]
weight_slack_V: 1.0e+3       # W_eps,V per (m/s)^2 of speed-limit violation
weight_slack_alpha: 1.0e+5   # W_eps,alphaR per rad^2 of rear slip angle beyond alpha_R,max
weight_torque: 1.0           # W_tau per (wheel-torque deviation from the driver / torque_scale_Nm)^2
torque_scale_Nm: 1000.0      # [Nm] normalisation of the torque term
safety_factor: 0.8           # F_s of (16), <= 1
alpha_R_max_deg: 6.0         # alpha_R,max [deg]; runtime parameter (BrakingNMPC.set_alpha_R_max)
mu_source: map               # map: FrictionMap at S_fut along the horizon | constant
mu_constant: null            # for mu_source constant: this mu; null = the map at the current S
steering: path               # path: atan(L K) + K_us V^2 K along the horizon | measured: road-wheel angle held
                             # | tracking: path + the driver's P feedback on predicted lateral / heading errors
                             # (2 more states; ISO 3888-2: alpha_R peak 4.5 vs plant 4.4 deg, path alone 3.4 deg;
                             # ~2x the solve time)
driver_kp_lateral_rad_per_m: 0.15   # tracking: driver-model gains = sim_ecu DriverConfig kp_lateral_rad_per_m [rad/m],
driver_kp_heading: 0.9              #   kp_heading [rad/rad],
driver_schedule_speed_mps: 8.0      #   schedule_speed_mps [m/s] (gains ~ (V_s/V)^2, V_s/V above it; 0 = off)
driver_sideslip_feedforward: false  #   sideslip_feedforward (heading error e_psi + beta_ss)
curvature_sampling: interval # node: K at the nodes S_fut,n (3-4 m apart at 15-20 m/s: misses a 3 m curvature peak)
                             # | interval: V_max,n (16) from the largest |K| on [S_fut,n-1, S_fut,n+1], steer from the
                             # stage's mean K (ISO 3888-2: peak 0.045 1/m seen, not <= 0.035)
tau_min_Nm: null             # [Nm] wheel-torque lower bound; null = -(friction brakes at max pressure + regen)
tau_min_grip_share: 0.8      # tau_min >= -share mu m g R: no planned torque beyond what the tyres transmit
                             # (locked predicted wheels have a flat force: the RTI then loses the plan); null = off
V_veh_max_mps: null          # [m/s] V_veh,max of (16); null = vehicle max_speed_mps
curvature_floor_1pm: 1.0e-4  # [1/m] |K| below this counts as straight in (16)
use_regen: true              # braking torque: regenerative motor torque first, then friction brakes
passthrough_margin_Nm: 1.0   # [Nm] tau_wh within this of the driver demand: driver's request unchanged
reroll_threshold_Nm: 50.0    # [Nm] warm start clipped by more than this (driver demand dropped): states re-simulated
tyre_model: combined         # combined (MF 5.2 weighting) | pure slip, no relaxation, quasi-static loads
tyre_speed_floor_mps: 1.0    # [m/s] v0 of the slip regularisation sqrt(v_x^2 + v0^2)
saturate_slip: true          # MF flat beyond the peak slip (no unstable wheel mode in the RTI linearisation)
load_transfer: kinematic     # kinematic: a_x ~ tau/(m R) | forces: a_x incl. drag, rolling, cornering drag -F_yF sin(delta):
                             # closer to the plant open-loop (alpha_R 3.85 vs 3.57 deg, plant 3.99) but 40 % slower per
                             # solve (N = 17: 3.0 vs 2.1 ms); ISO 3888-2 sets forces (scenario overrides)
integrator: ros2             # L-stable Rosenbrock: the wheel-speed states are stiff at T_s = 0.2 s
substeps: 2                  # per shooting interval (h = 0.1 s)
qp_solver: hpipm
qp_fallback: null            # e.g. qrqp: second QP solver tried in the same tick
hessian_reg: 1.0e-6          # scaled Gauss-Newton Hessian regularisation
codegen: true                # C code + gcc (cached), else pure casadi
call_period_s: 0.0           # [s] 0 = the runtime's control period (10 ms base tick)
failure_hold_ticks: 20       # failed solves in a row that keep the last valid plan (re-simulated) before FALLBACK
steering_preview_s: 0.0      # [s] steering path / tracking: curvature at S_n + V_n * this (driver preview_time_s; 0 = at S_n)
tau_max_grip_share: null     # planned tau_wh,n (n >= 1, not the applied stage 0) <= share mu F_z,driven,static R; null = off
                             # (a wound-up driver demand in the far horizon spins the predicted driven wheels through the
                             # open differential: flat force, diverging wheel speeds, failed QPs; ISO 3888-2: 0.1)
