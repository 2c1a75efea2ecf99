"""The RTI's QP through the project's HPIPM binding (``hpipm_direct``) on the dense stage blocks:
``DirectQpPath`` evaluates the model from Python, ``DirectTickPath`` makes the whole tick one C call.
"""
from __future__ import annotations

import math

import numpy as np

from . import hpipm_direct, slacks
from ..codegen import bind_function_buffer
from .qp_common import MatrixShift, ScaledStep, TickResult
from .qp_functions import STAGE_OUTPUTS
from .rti_build import QP_DEFAULTS, HorizonBuffers, RTIBuild


class HpipmStages:
    """The stage-block buffers the stage function writes (``STAGE_OUTPUTS``), the step dw and the
    HPIPM QP bound to them with the build's condensing and soft slacks (memory created once)."""

    def __init__(self, build: RTIBuild):
        fun = build.function
        self.build = build
        self.outs = [np.zeros(fun.size_out(i), order="F") for i in range(fun.n_out())]
        self.blocks = dict(zip(STAGE_OUTPUTS, self.outs))
        self.dw = np.zeros(build.nw)
        opts = build.opts
        self.qp = self.new_qp(build.condensing, opts.qp_cond_stages, opts.qp_eliminate_x0, soft=build.soft_slacks)
        self.qp.bind(self.blocks, self.dw)

    def new_qp(self, condensing: str, cond_stages: int, eliminate_x0: bool, options: dict | None = None,
               build=None, soft=None) -> hpipm_direct.HpipmOcpQp:
        """An unbound HpipmOcpQp of this OCP; states bounded at stages 1..N where the OCP's default
        lbx/ubx is finite on either side; ``options`` replace the solver's HPIPM options; ``soft``:
        the slacks.SoftSlacks taken as soft constraints (None: none)."""
        b = self.build
        d = b.ocp.defaults()
        idxbx = [i for i in range(b.nx) if np.isfinite(d["lbx"][i]) or np.isfinite(d["ubx"][i])]
        hp = {**QP_DEFAULTS["hpipm"]["hpipm"], **b.opts.qp_options.get("hpipm", {})} if options is None \
            else dict(options)
        mode = hp.pop("mode", "speed_abs")
        return hpipm_direct.HpipmOcpQp(hpipm_direct.QpLayout(b.N, b.nx, b.nu, b.nh, tuple(idxbx)), mode=mode,
                                       options=hp, compiler=b.opts.compiler, directory=b.opts.cache_dir,
                                       form=hpipm_direct.QpForm(condensing=condensing, cond_stages=cond_stages,
                                                                eliminate_x0=eliminate_x0, soft=soft),
                                       build=build)

    def stage_blocks(self, copy: bool = False) -> dict:
        """{STAGE_OUTPUTS name: array} of the last step's QP (views into the buffers unless ``copy``)."""
        return {k: (np.array(v, order="F", copy=True) if copy else v) for k, v in self.blocks.items()}

    def copied_qp(self, condensing: str, cond_stages: int, eliminate_x0: bool, options: dict | None,
                  build, soft: bool):
        """(HpipmOcpQp, {name: bound block}, dw): a new QP bound to copies of the current stage blocks."""
        qp = self.new_qp(condensing, cond_stages, eliminate_x0, options, build,
                         slacks.find_soft_slacks(self.build.ocp) if soft else None)
        blocks = self.stage_blocks(copy=True)
        dw = np.zeros(self.build.nw)
        qp.bind(blocks, dw)
        return qp, blocks, dw

    def nan_in_linearisation(self) -> bool:
        """A non-finite dynamics gap, sensitivity or gradient (one sum per array; the bounds may be infinite)."""
        b = self.blocks
        return not math.isfinite(b["gaps"].sum() + b["gs"].sum() + b["Gs"].sum())

    def describe(self) -> dict:
        """Condensing, soft slacks and HPIPM build of the solver's QP."""
        soft = self.build.soft_slacks
        return {"condensing": self.build.condensing, "cond_stages": self.qp.cond_stages,
                "soft_slacks": soft.n if soft else 0, "hpipm": self.qp.build.describe(),
                "blasfeo_target": self.qp.build.target}


class DirectQpPath:
    """HPIPM on the stage blocks with the model function evaluated by casadi from Python (the direct
    interface where the model function is not compiled)."""
    fused = False

    def __init__(self, build: RTIBuild, buffers: HorizonBuffers):
        self.hpipm = HpipmStages(build)
        self.buf, self.eval = bind_function_buffer(build.function, buffers.inputs, self.hpipm.outs)
        self.nx, self.opts = build.nx, build.opts
        self.step = ScaledStep(build, buffers)
        self.shifter = MatrixShift(buffers, build.N)
        self.injected_failures = 0

    def run(self) -> TickResult:
        """Evaluate, check, solve, apply the step where it is good."""
        self.eval()
        st = self.hpipm
        if st.nan_in_linearisation():   # the model diverged on some stage: no QP solver can use this
            return TickResult(False, float("nan"), "none", None)
        if self.injected_failures > 0:    # test hook: after the model check, so the QP path runs
            self.injected_failures -= 1
            st.blocks["gs"][self.nx, 0] = np.nan      # stage 0's input gradient (x0 may be eliminated)
        qp = st.qp
        qp.solve()
        viol = float(qp.info[2])
        ok = viol < self.opts.qp_feas_tol and np.isfinite(st.dw).all()
        if ok:
            self.step.apply(st.dw)
        return TickResult(ok, viol, self.opts.qp_solver, float(qp.info[1]))

    def shift(self, key: float) -> None:
        self.shifter.shift(key)

    def describe(self) -> dict:
        return self.hpipm.describe()


class DirectTickPath:
    """The whole tick in one C call (``hpipm_direct.HpipmOcpQp.tick``): the compiled model function,
    the checks, the QP and the step; the warm-start shift in C too."""
    fused = True

    def __init__(self, build: RTIBuild, buffers: HorizonBuffers):
        self.hpipm = st = HpipmStages(build)
        self.opts = build.opts
        self._x_scale = np.ascontiguousarray(build.x_scale, float)
        self._u_scale = np.ascontiguousarray(build.u_scale, float)
        st.qp.bind_model(build.library, build.function.name(),
                         hpipm_direct.TickBuffers(buffers.inputs, st.outs, buffers.X, buffers.U,
                                                  self._x_scale, self._u_scale), build.opts.qp_feas_tol)
        self.injected_failures = 0

    def run(self) -> TickResult:
        """One C call: evaluate, check, solve, apply."""
        inject = self.injected_failures > 0
        if inject:
            self.injected_failures -= 1
        qp = self.hpipm.qp          # looked up per tick: benchmarks wrap qp.tick
        rc = qp.tick(inject)
        info = qp.info
        model_ok = rc in (hpipm_direct.TICK_OK, hpipm_direct.TICK_QP_FAILED)
        return TickResult(rc == hpipm_direct.TICK_OK, float(info[2]), self.opts.qp_solver if model_ok else "none",
                          float(info[1]))

    def shift(self, key: float) -> None:
        if key:
            self.hpipm.qp.shift(key)

    def bind_pre(self, library, name: str, inputs: list, x_pred, x0, x_meas, x_lo, x_hi) -> None:
        """A compiled state predictor run first in the tick (``HpipmOcpQp.bind_pre``)."""
        self.hpipm.qp.bind_pre(library, name, inputs, x_pred, x0, x_meas, x_lo, x_hi)

    def bind_inputs(self, library, name: str, inputs: list, outputs: list, copies: list) -> None:
        """Stage inputs run first in the tick (``HpipmOcpQp.bind_inputs``)."""
        self.hpipm.qp.bind_inputs(library, name, inputs, outputs, copies)

    def describe(self) -> dict:
        return self.hpipm.describe()


__all__ = ["DirectQpPath", "DirectTickPath", "HpipmStages"]
