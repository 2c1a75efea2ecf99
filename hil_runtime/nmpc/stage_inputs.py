"""The per-tick arithmetic that fills an OCP's stage parameters and bounds, run in the compiled tick.

A controller describes it once: a casadi function of a few fixed numpy buffers (the measured numbers it
writes each tick: speed, distance, a friction table, ...) into fixed output buffers, and a list of strided
copies (``Copy``) from those buffers (or any other) into the solver's rows (P, bounds, the predictor's
inputs). Where the tick is one C call (``RTISolver.bind_stage_inputs``) it runs there, before the state
predictor and the model; elsewhere (and where the controller needs the results before the tick) ``run()``
does the same from Python: the function's buffer call, then the copies with numpy (same IEEE results).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..codegen import VECTOR_CODE_CFLAGS, bind_function_buffer, compiled_with_library

COPY_OPS = ("copy", "min")       # dst = src | dst = min(dst, src) (NaN in either: NaN, as numpy.minimum)


@dataclass(frozen=True)
class Copy:
    """dst = src (``op`` "copy") or dst = min(dst, src) ("min") element by element; ``src`` of one element is
    broadcast. Both 1-D float64 views of buffers that outlive the solver (the C tick keeps their addresses)."""
    src: np.ndarray
    dst: np.ndarray
    op: str = "copy"

    def __post_init__(self):
        for name, a in (("src", self.src), ("dst", self.dst)):
            if not isinstance(a, np.ndarray) or a.dtype != np.float64 or a.ndim != 1:
                raise ValueError(f"stage_inputs.Copy: {name} must be a 1-D float64 numpy view")
        if self.src.size not in (1, self.dst.size):
            raise ValueError(f"stage_inputs.Copy: src has {self.src.size} elements, dst {self.dst.size}")
        if self.op not in COPY_OPS:
            raise ValueError(f"stage_inputs.Copy: op {self.op!r}, expected one of {COPY_OPS}")

    def apply(self) -> None:
        """The copy from Python."""
        if self.op == "copy":
            np.copyto(self.dst, self.src)
        else:
            np.minimum(self.dst, self.src, out=self.dst)

    def c_args(self) -> tuple[int, int, int, int, int, int]:
        """(src address, src stride, dst address, dst stride, count, op) for ``hil_qp_bind_inputs``; strides
        in doubles, 0 broadcasts the one source element."""
        sstride = 0 if self.src.size == 1 else self.src.strides[0] // 8
        return (self.src.ctypes.data, sstride, self.dst.ctypes.data, self.dst.strides[0] // 8, self.dst.size,
                COPY_OPS.index(self.op))


class StageInputs:
    """``fun`` (a casadi Function, or None for copies only) reading ``inputs`` and writing ``outputs`` (fixed
    numpy buffers, column-major), then ``copies``; compiled where ``codegen`` and a compiler are there (at -O2:
    ``codegen.VECTOR_CODE_CFLAGS``)."""

    def __init__(self, fun: ca.Function | None, inputs: list, outputs: list, copies: list, codegen: bool = True,
                 compiler: str = "gcc"):
        self.inputs, self.outputs, self.copies = list(inputs), list(outputs), list(copies)
        self.library = None
        self._eval = None
        if fun is not None:
            if (fun.n_in(), fun.n_out()) != (len(self.inputs), len(self.outputs)):
                raise ValueError(f"stage_inputs: {fun.name()} has {fun.n_in()} inputs and {fun.n_out()} outputs, "
                                 f"given {len(self.inputs)} and {len(self.outputs)} buffers")
            for i, a in enumerate(self.inputs):
                _check_size(a, fun.nnz_in(i), f"{fun.name()} input {fun.name_in(i)}")
            for i, a in enumerate(self.outputs):
                _check_size(a, fun.nnz_out(i), f"{fun.name()} output {fun.name_out(i)}")
            compiled, self.library = compiled_with_library(fun, compiler, VECTOR_CODE_CFLAGS) if codegen \
                else (fun, None)
            self.function = compiled
            self._buf, self._eval = bind_function_buffer(compiled, self.inputs, self.outputs)
        else:
            self.function = None

    def evaluate(self) -> None:
        """The function alone from Python (its outputs wanted before the tick; the copies left to it)."""
        if self._eval is not None:
            self._eval()

    def run(self) -> None:
        """The function and the copies from Python (where the tick does not run them, or before it)."""
        self.evaluate()
        for c in self.copies:
            c.apply()


def _check_size(a: np.ndarray, nnz: int, what: str) -> None:
    if not isinstance(a, np.ndarray) or a.dtype != np.float64 or a.size != nnz or \
            not (a.flags.f_contiguous or a.flags.c_contiguous and a.ndim <= 1):
        raise ValueError(f"stage_inputs: {what} needs a contiguous float64 buffer of {nnz} elements")


__all__ = ["COPY_OPS", "Copy", "StageInputs"]
