# Reactive traction NMPC (paper benchmark): current mu on the whole horizon, dx_delay = 0.
# Defaults (units, meaning): hil_runtime/control/traction.py TractionNMPCConfig; this file states what
# differs from them and from pre_nmpc. `hil config show nmpc` prints the resolved values and their sources.
name: nmpc
preview: false
