# How much GPS position error the friction preview tolerates: a constant bias of the simulated
# GPS position (along the path: the runtime places the mu drop that far off) from -5 to +5 m,
# at three powertrain delays, for the preview NMPC, the NMPC without preview and no control.
# 3 controllers x 11 biases x 3 delays = 99 runs of 3 s; `--quick`: 3 x 3 x 1 = 9.
description: "mu_step: GPS position bias -5..+5 m x powertrain delay 50/100/150 ms, pre_nmpc vs nmpc vs passive"
scenario: mu_step
controller: [pre_nmpc, nmpc, passive]
base: {duration_s: 3.0}                # [s] per run (the metrics use the first 3 s)
axes:
  sensors.bias.gps_position_m: {range: [-5.0, 5.0], count: 11}   # [m], 1 m steps
  powertrain_delay_s: [0.05, 0.1, 0.15]                         # [s]
design: grid
repeats: 1
quick:
  axes:
    sensors.bias.gps_position_m: [-5.0, 0.0, 5.0]
    powertrain_delay_s: [0.1]
