# Pre-emptive traction NMPC (paper section 3): friction preview (9)-(10) + delay compensation (11).
name: pre_nmpc
preview: true
horizon_steps: 10            # N; H_P = N * step_s = 250 ms (paper, real time)
step_s: 0.025                # T_s [s]
delay_compensation_s: 0.1    # dt_delay [s] of eq. (11): set to the powertrain's pure delay
delay_margin_s: 0.01         # + one 10 ms tick of bus/lockstep transport latency (request -> ECU)
delay_predictor: true        # x_in propagated over dt_delay with the internal model and the sent requests
weight_slack: 1.0e+5         # W_eps per (slip ratio)^2
weight_torque: 1.0           # W_tau per (torque / motor max torque)^2
weight_torque_rate: 3.0      # addition to (5): per ((tau_mod - tau_m) / max torque)^2 = (T_pt dtau_m/dt / max torque)^2,
                             # a motor-torque rate (anti-jerk) term; 0 = the paper. See README (N = 50 chattered without it)
slip_reference_table: configs/tables/slip_reference_tell_ev.yaml   # sigma_ref(mu, F_z), eq. (8)
slip_smoothing_m2ps2: 0.1    # e0 [m^2/s^2] of the smoothed slip ratio in (7)
tyre_speed_floor_mps: 2.5    # v0 [m/s] of the prediction tyre slip s / sqrt(V^2 + v0^2): caps the slip stiffness
                             # (eigenvalue ~ -5700/sqrt(V^2 + v0^2) 1/s) so RK4 at 1 ms is stable at any speed; 3.5 cut the dry launch
preview_kinematics: constant_acceleration   # S_fut (10) and dx_delay (11) with 1/2 a_x t^2; constant_speed = the paper's
map_offset_m: 0.0            # [m] friction looked up at S + offset
use_measured_ax: true        # front load transfer from measured a_x (else from driver torque)
integrator: rk4              # rk4 | ros2 | irk_euler
substeps: 25                 # per shooting interval: RK4 step 1 ms (stable with v0 = 2.5 m/s; v0 = 0.5 needed 50)
substep_variants: [16, 11, 8, 6]   # coarser RK4 steps (1.6-4.2 ms) picked per tick where h |lambda_max(V, F_z)| <= rk4_h_lambda_max
rk4_h_lambda_max: 2.5        # RK4 is stable for |h lambda| < 2.78 on the real axis
qp_solver: hpipm
qp_mu0: 0.01                 # hpipm initial barrier parameter (its default 10 takes 9 instead of 5 iterations here)
qp_tol_comp: 1.0e-7          # hpipm complementarity tolerance on the scaled QP (its default 1e-8)
qp_fallback: null            # e.g. qrqp: second QP solver tried in the same tick
hessian_reg: 1.0e-6          # scaled Gauss-Newton Hessian regularisation
codegen: true                # C code + gcc (cached), else pure casadi
call_period_s: 0.0           # [s] 0: the runtime's control period (10 ms base tick)
