"""The runtime-side faults of a ``faults:`` list (solver_failure, solver_exception, nan_plan, overrun) as a
controller wrapper."""
from __future__ import annotations

import dataclasses
import math
import time

from ..control.base import SOLVER_FALLBACK, ControlInput, ControlOutput
from .inject import State, runtime_side


class FaultyController:
    """A controller with the runtime-side faults: the inner step runs every tick (it keeps tracking),
    then, while a fault is active at ``inp.t_s`` (precedence: overrun waits first, then
    solver_exception > nan_plan > solver_failure):

    - solver_failure: the inner output, ``solver_status=SOLVER_FALLBACK``, motor torque = the driver's
      request (and brake pressure = the driver's pedal pressure if ``max_brake_pressure_bar`` is given);
    - solver_exception: ``RuntimeError("injected solver exception")``;
    - nan_plan: motor torque and brake pressure NaN, the inner status;
    - overrun: busy-waits ``extra_s`` of wall time, then the inner output."""

    def __init__(self, inner, faults, *, max_brake_pressure_bar: float | None = None):
        self.inner = inner
        self.name = inner.name
        self.max_brake_pressure_bar = max_brake_pressure_bar
        self.faults = runtime_side(faults)
        self._states = [State(f) for f in self.faults]
        self.stats = {f.index: {"type": f.type, "affected": 0} for f in self.faults}

    def __getattr__(self, name):
        inner = self.__dict__.get("inner")
        if inner is None:
            raise AttributeError(name)
        return getattr(inner, name)

    def reset(self) -> None:
        self.inner.reset()

    def step(self, inp: ControlInput) -> ControlOutput:
        out = self.inner.step(inp)
        active = set()
        for st in self._states:
            if st.active(inp.t_s):
                st.affected += 1
                self.stats[st.spec.index]["affected"] += 1
                active.add(st.spec.type)
                if st.spec.type == "overrun":
                    t_end = time.perf_counter() + st.spec.extra_s
                    while time.perf_counter() < t_end:
                        pass
        if not active:
            return out
        info = dict(out.info, fault_injected=1.0)
        if "solver_exception" in active:
            raise RuntimeError("injected solver exception")
        if "nan_plan" in active:
            return dataclasses.replace(out, motor_torque_Nm=math.nan, brake_pressure_bar=math.nan,
                                       motor_torque_rear_Nm=math.nan, info=info)
        if "solver_failure" in active:
            brake = out.brake_pressure_bar
            if self.max_brake_pressure_bar is not None:
                brake = max(float(inp.driver.brake_pedal_pct), 0.0) * self.max_brake_pressure_bar / 100.0
            return dataclasses.replace(out, motor_torque_Nm=float(inp.driver.motor_torque_Nm), brake_pressure_bar=brake,
                                       motor_torque_rear_Nm=float(inp.driver.motor_torque_rear_Nm),
                                       solver_status=SOLVER_FALLBACK, info=info)
        return dataclasses.replace(out, info=info)


__all__ = ["FaultyController"]
