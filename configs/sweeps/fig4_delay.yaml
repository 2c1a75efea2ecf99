# Delay sensitivity of the traction controllers (paper Fig. 4) as a sweep: the powertrain pure
# delay from 0 to 200 ms in 25 ms steps, horizon N = 10 and N = 50 at the same 0.25 s preview
# (N = 50 with 5 ms shooting intervals and the integration steps kept, as `hil compare` does it:
# hil_runtime.control.traction.horizon_overrides), pre_nmpc and nmpc.
# 2 controllers x 2 horizons x 9 delays = 36 runs of 3 s; `--quick`: N = 10, 3 delays: 6 runs.
description: "mu_step: powertrain delay 0..200 ms x horizon N 10/50, pre_nmpc vs nmpc (cf. paper Fig. 4)"
scenario: mu_step
controller: [pre_nmpc, nmpc]
base:                                  # the paper's setting (as `hil compare mu_step_delay_sweep`):
  duration_s: 3.0                      # [s] per run
  perfect_sensors: true                # no sensor errors beyond mu_step's own noise
  friction.known_to_runtime: true      # the map programmed a priori
  friction.current_mu_truth: true      # nmpc: the road's true current mu at the driven wheels
  controller_overrides.localisation_margin_m: 0.0   # the paper's preview: mu at S_fut itself
axes:
  powertrain_delay_s: {range: [0.0, 0.2], step: 0.025}     # [s]
  controller_overrides.horizon_steps:  # N; the keys under with: change with it, value by value
    values: [10, 50]
    with:
      controller_overrides.step_s: [0.025, 0.005]          # [s] shooting interval: H_P = N step_s = 0.25 s
      controller_overrides.substeps: [25, 5]               # RK4 steps per interval: 1 ms either way
      controller_overrides.substep_variants: [[16, 11, 8, 6], [3, 2, 1]]
      controller_overrides.implicit_substeps: [4, 1]       # the ros2 variant: 6.25 ms, 5 ms
design: grid
repeats: 1
quick:
  axes:
    powertrain_delay_s: [0.0, 0.1, 0.2]
    controller_overrides.horizon_steps: [10]
