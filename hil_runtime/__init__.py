"""hil_runtime: HIL rapid-prototyping runtime over CAN."""
__version__ = "0.1.0"
