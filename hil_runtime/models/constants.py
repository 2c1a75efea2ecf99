"""Physical constants used across models, controllers and the plant (SI units)."""

G_MPS2 = 9.81          # gravitational acceleration [m/s^2]
