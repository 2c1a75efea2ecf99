"""What the RTI's QP paths (``conic_path``, ``direct_path``) share: the protocol ``rti.RTISolver``
calls them through, the result of one tick, and the updates they make to the trajectories.
"""
from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from .rti_build import HorizonBuffers, RTIBuild


class TickResult(NamedTuple):
    """One RTI tick's outcome: step taken, scaled max constraint violation, QP solver used ("none":
    the model failed first) and IPM iterations (None where the solver reports none)."""
    ok: bool
    violation: float
    solver: str
    iterations: float | None


class QpPath(Protocol):
    """One way of solving the RTI's QP, picked once per solver (``qp_interface``)."""
    fused: bool                 # model, checks, QP and step in one C call
    hpipm: object               # direct_path.HpipmStages, or None (no stage blocks)
    injected_failures: int      # test hook: that many next solves see NaN in the QP gradient

    def run(self) -> TickResult:
        """Evaluate the model at (X, U), solve the QP and apply its step where it is good."""

    def shift(self, key: float) -> None:
        """Move the warm start X, U forward by ``key`` shooting intervals."""

    def describe(self) -> dict:
        """What this path adds to ``RTISolver.describe``."""


class ScaledStep:
    """Adds a QP step dw (scaled, w = [dx_0 du_0 ... dx_{N-1} du_{N-1} dx_N]) to X and U, through views."""

    def __init__(self, build: RTIBuild, buffers: HorizonBuffers):
        self.N, self.nx, self.nu = build.N, build.nx, build.nu
        self.X, self.U = buffers.X, buffers.U
        self.x_scale = build.x_scale
        self._sx, self._su = build.x_scale[:, None], build.u_scale[:, None]

    def apply(self, dw) -> None:
        """X += x_scale dX, U += u_scale dU."""
        N, nx = self.N, self.nx
        W = dw[:N * (nx + self.nu)].reshape((nx + self.nu, N), order="F")
        self.X[:, :N] += self._sx * W[:nx]
        self.X[:, N] += self.x_scale * dw[N * (nx + self.nu):]
        self.U += self._su * W[nx:]


class MatrixShift:
    """The warm-start shift as matrices cached per shift: X linearly interpolated in time between
    nodes, U piecewise constant, the end held."""

    def __init__(self, buffers: HorizonBuffers, N: int):
        self.X, self.U, self.N = buffers.X, buffers.U, N
        self._cache = {}

    def shift(self, key: float) -> None:
        """Move X and U forward by ``key`` shooting intervals (any key >= 0)."""
        maps = self._cache.get(key)
        if maps is None:
            maps = self._cache[key] = self._maps(key)
        Mx, Mu, noop = maps
        if noop:
            return
        self.X[...] = self.X @ Mx
        self.U[...] = self.U @ Mu

    def _maps(self, key: float):
        N = self.N
        pos = np.clip(np.arange(N + 1) + key, 0, N)
        i0 = np.minimum(np.floor(pos + 1e-9).astype(int), N)
        i1 = np.minimum(i0 + 1, N)
        w = pos - i0
        Mx = np.zeros((N + 1, N + 1))
        Mx[i0, np.arange(N + 1)] += 1.0 - w
        Mx[i1, np.arange(N + 1)] += w
        Mu = np.zeros((N, N))
        Mu[np.minimum(np.floor(pos[:-1] + 1e-9).astype(int), N - 1), np.arange(N)] = 1.0
        return Mx, Mu, key == 0


__all__ = ["MatrixShift", "QpPath", "ScaledStep", "TickResult"]
