"""Studies made of many runs: scenario-set comparisons, fault-injection matrices, parameter sweeps."""
