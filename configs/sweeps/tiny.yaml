# A tiny sweep for the tests and a first try: the passive controller on a 0.3 s mu step,
# 2 powertrain delays x 2 GPS biases = 4 runs of about 0.5 s each.
description: "passive, 0.3 s of mu_step: powertrain delay x GPS position bias (4 runs)"
scenario: mu_step
controller: passive
base: {duration_s: 0.3}            # [s] per run
axes:
  powertrain_delay_s: [0.05, 0.15]                                # [s]
  sensors.bias.gps_position_m: {range: [-1.0, 1.0], count: 2}     # [m]
design: grid
repeats: 1
