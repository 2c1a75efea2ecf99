"""Fault injection for users: ``faults:`` lists and the fault-injecting bus (``inject``, which the
simulated ECU uses), the faulty-controller wrapper (``controller``), ``hil faults`` (``matrix``).
Import from the submodules: importing the bus side must not pull in controller code."""
