# Pre-emptive traction NMPC (paper section 3): friction preview (9)-(10) + delay compensation (11).
# Defaults (units, meaning): hil_runtime/control/traction.py TractionNMPCConfig; this file states what
# differs from them and from nmpc. `hil config show pre_nmpc` prints the resolved values and their sources.
name: pre_nmpc
preview: true
delay_margin_s: 0.01         # [s] + one 10 ms tick of bus/lockstep transport latency (request -> ECU)
