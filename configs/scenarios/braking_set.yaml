# Pre-emptive braking comparison (paper section 4): `hil compare configs/scenarios/braking_set.yaml`
# runs every entry, prints a table per scenario and saves fig5_iso3888_2.png (path against cones,
# V(X), beta(X)) and fig6_<scenario>.png (XY against lane limits, V(s) with V_max (16), motor torque
# and brake pressure over s).
name: braking_set
kind: braking
controller_overrides: {codegen: false}   # for every dt_nmpc run; codegen false: pure casadi (same maths, no ~2 min C compile)
# conditions: realistic (default: the scenario's realistic sensors, friction map over V2X) or paper
# (perfect sensors, map programmed a priori: the runs before the realistic defaults)
runs:
  - {scenario: u_turn, controller: passive}
  - {scenario: u_turn, controller: dt_nmpc}
  - {scenario: u_turn, controller: dt_nmpc, conditions: paper}
  - {scenario: iso3888_2, controller: passive}
  - {scenario: iso3888_2, controller: dt_nmpc, alpha_R_max_deg: 3.0}
  - {scenario: iso3888_2, controller: dt_nmpc, alpha_R_max_deg: 3.0, conditions: paper}
  - {scenario: iso3888_2, controller: dt_nmpc, alpha_R_max_deg: 6.0}
  - {scenario: iso3888_2, controller: dt_nmpc, alpha_R_max_deg: 6.0, conditions: paper}
  - {scenario: iso3888_2, controller: dt_nmpc, alpha_R_max_deg: 9.0}
  - {scenario: iso3888_2, controller: dt_nmpc, alpha_R_max_deg: 9.0, conditions: paper}
