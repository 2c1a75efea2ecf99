# Pre-emptive braking DT-NMPC (paper section 4.1): double-track internal model, curvature preview
# (17) on S_fut (10), speed limit (16), soft V and alpha_R constraints (15), cost (14).
# Every default (with its unit and meaning) is in hil_runtime/control/braking.py BrakingNMPCConfig;
# this file states only what differs from it (nothing today). `hil config show dt_nmpc --scenario S`
# prints the resolved values and where each comes from; docs/braking-study.md has the tried variants.
{}   # nothing differs from BrakingNMPCConfig's defaults
