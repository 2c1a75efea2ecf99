# How much GPS position error the friction preview tolerates: a constant bias of the simulated
# GPS position (along the path: the runtime places the mu drop that far off) from -5 to +5 m,
# at three powertrain delays, for the preview NMPC without and with its localisation margin (the
# lowest mu within +-2 m of each predicted position), the NMPC without preview and no control.
# Defaults otherwise: realistic sensors, the map over V2X. nmpc and passive do not use the margin.
# 3 controllers x 11 biases x 3 delays x 2 margins = 198 runs of 3 s; `--quick`: 3 x 3 x 1 = 9 (defaults).
description: "mu_step: GPS bias -5..+5 m x delay 50/100/150 ms x margin 0/2 m, pre_nmpc vs nmpc vs passive"
scenario: mu_step
controller: [pre_nmpc, nmpc, passive]
base: {duration_s: 3.0}                # [s] per run (the metrics use the first 3 s)
axes:
  sensors.bias.gps_position_m: {range: [-5.0, 5.0], count: 11}   # [m], 1 m steps
  powertrain_delay_s: [0.05, 0.1, 0.15]                         # [s]
  controller_overrides.localisation_margin_m: [0.0, 2.0]         # [m]
design: grid
repeats: 1
quick:
  axes:
    sensors.bias.gps_position_m: [-5.0, 0.0, 5.0]
    powertrain_delay_s: [0.1]
