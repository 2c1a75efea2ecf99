"""The harnesses that run the runtime: the whole closed loop in one process (lockstep) and a bus log
replayed through the runtime."""
