# Delay sweep of the traction controllers (paper Fig. 3 and Fig. 4): `hil compare` runs every
# (controller, delay, horizon) of `full`, or of `quick` with --quick (CI).
name: mu_step_delay_sweep
scenario: mu_step
duration_s: 3.0                 # [s] per run (metrics use the first 3 s)
fig3_delay_ms: 100              # delay of the Fig. 3 time plots
conditions: paper               # the paper's setting: perfect sensors, map a priori, no localisation margin
#                                 (realistic: the scenario's sensors and the map over V2X)
full:
  controllers: [passive, nmpc, pre_nmpc]
  delays_ms: [0, 50, 100, 150, 200]
  horizons: [{N: 10, step_s: 0.025}, {N: 50, step_s: 0.005}]
quick:
  controllers: [passive, nmpc, pre_nmpc]
  delays_ms: [0, 100, 200]
  horizons: [{N: 10, step_s: 0.025}]
