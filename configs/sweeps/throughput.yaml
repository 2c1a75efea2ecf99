# Throughput of the sweep runner (issue 14's >= 200-run check): 200 short passive runs of mu_step,
# 10 powertrain delays x 20 low-mu values; run with `--compare-workers 1` for the 2-vs-1 ratio.
description: "passive, 1 s of mu_step: 10 delays x 20 low-mu values (200 runs, runner throughput)"
scenario: mu_step
controller: passive
base: {duration_s: 1.0}            # [s] per run
axes:
  powertrain_delay_s: {range: [0.0, 0.18], count: 10}    # [s]
  friction.segments[1][1]: {range: [0.1, 0.48], count: 20}   # low-mu value [-]
design: grid
repeats: 1
