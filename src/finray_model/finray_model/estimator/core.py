"""The per-sample FREM estimator: :class:`Estimator` (no rclpy).

It holds the scene's static problem and the warm start, dispatches each :class:`~.types.Sample`
to the compiled sensorless path (:mod:`.kernels`), the fused Gauss-Newton (:mod:`.fused`) or the
dynamic stepping (:mod:`.dynamic`), and reads the :class:`~.types.Estimate` out.  See
:mod:`finray_model.estimator` and docs/frem.md.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from finray_model.frem import jit_dynamics as _jd
from finray_model.frem.chain import Chain
from finray_model.frem.loads import Contact, Load, MotorTorque
from finray_model.frem.statics import STATUS_MESSAGES, EquilibriumResult, StaticProblem

from . import kernels
from .config import EstimatorConfig, StaticSolverConfig
from .coupled import check_coupled
from .dynamic import DynamicModel
from .errors import EstimatorError
from .fused import fuse, fuse_core, warmup_fused
from .state import SolveState
from .types import Estimate, Sample, SensorlessBatch, tracker_rms

__all__ = ["Estimator"]

_DEFAULT_CONFIG = EstimatorConfig()
#: The compiled single-sample path's arrays: lengths, base offset, stiffness, own load table,
#: contact table, solver parameters (the arguments of kernels.sensorless_one before tau).
_CompiledScene = tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _scene_parts(scene: Any) -> tuple[Chain, list[Load | Contact], str, str]:
    """Chain, loads (+contacts), name and layout of a scene object (frem/scene.py) or a dict."""
    get = scene.get if isinstance(scene, dict) else (lambda k, d=None: getattr(scene, k, d))
    chain = get("chain")
    if not isinstance(chain, Chain):
        raise EstimatorError(f"scene has no chain (got {type(chain).__name__})")
    loads = list(get("loads", None) or [])
    for extra in ("contacts",):
        loads += [c for c in (get(extra, None) or []) if c not in loads]
    return chain, loads, str(get("name", "") or ""), str(get("layout", "paper") or "paper")


class Estimator:
    """Per-sample FREM estimator (see :mod:`finray_model.estimator`).

    Args:
        chain: the finger's chain (geometry, stiffness, damping).
        loads: the scene's loads and unilateral contacts (frem/loads.py).  MotorTorque loads
            are replaced by each sample's measured torque; other applied loads stay as given.
        config: fidelity, mode, noise model and tolerances (:class:`EstimatorConfig`).
        scene_name: ModelEstimate.scene.
        layout: ModelEstimate.layout ("paper" or "hencky": how the chain was built).
    """

    def __init__(
        self,
        chain: Chain,
        loads: Sequence[Load | Contact] = (),
        config: EstimatorConfig = _DEFAULT_CONFIG,
        *,
        scene_name: str = "",
        layout: str = "paper",
    ) -> None:
        #: notes on how this estimator runs (the model node logs them): a coupled chain's routing
        self.notes: list[str] = []
        self.coupled = bool(chain.coupled)
        if self.coupled:
            self.notes.append(check_coupled(config))
        self.config = config
        self.chain = chain
        self.scene_name = scene_name
        self.layout = layout
        self.fidelity = config.fidelity
        self.mode = config.mode
        #: whether tracker frames are fused (mode auto or fused; never for a coupled chain)
        self._fuses = self.mode != "sensorless" and not self.coupled
        self.max_tracker_age_ns = int(config.max_tracker_age * 1e9)
        self.loads = [ld for ld in loads if not isinstance(ld, MotorTorque)]
        solver = config.solver if config.solver is not None else StaticSolverConfig()
        self.problem = StaticProblem(chain, self.loads, **solver.as_kwargs())
        self.contacts = list(self.problem.contacts)
        self._dynamic: DynamicModel | None = None
        if self.fidelity != "quasi_static":
            self._dynamic = DynamicModel(
                chain, self.loads, self.contacts, self.fidelity, config.dynamics, self._static
            )
        self._last_res: EquilibriumResult | None = None
        self._warm: tuple[Any, ...] | None = (
            None  # the compiled path's last solution (sensorless_one's output)
        )
        self._warm_tau = math.nan
        self._fused_frame_ns: int | None = None
        self._n = chain.n
        #: 0-based contact carrying the last estimate's force (-1: none), for the batch passes
        self._contact_index = -1
        # a dynamic estimate's contact-force sigma (no torque sensitivity: NaN with contacts)
        self._row_sigma = math.nan if self.contacts else 0.0
        packed = (
            kernels.packed_tables(self.problem)
            if self.fidelity == "quasi_static" and not self.coupled
            else None
        )  # a coupled chain: StaticProblem.solve per sample (the compiled path takes diag(k))
        # the compiled single-sample path (see _CompiledScene)
        self._one: _CompiledScene | None = (
            None
            if packed is None
            else (
                chain.lengths,
                float(chain.base_offset),
                chain.stiffness,
                packed[0].copy(),
                packed[1],
                packed[2],
            )
        )
        kernels.warmup_single()  # compile (or load from numba's cache) outside the hot path
        if self.coupled:
            kernels.motor_torque_sensitivity(
                np.eye(2), np.zeros((1, 2)), np.ones(1, dtype=np.bool_), np.ones(2)
            )
        warmup_fused()
        if self._one is not None:  # this scene's specialisation too
            nc = len(self.contacts)
            lengths, base_offset, stiffness, table, contacts, params = self._one
            kernels.sensorless_one(
                lengths,
                base_offset,
                stiffness,
                table,
                contacts,
                params,
                0.0,
                np.zeros(self._n),
                np.zeros(nc),
                np.zeros(nc, dtype=np.bool_),
                config.uncertainty,
                config.torque_sigma,
            )

    @property
    def _last(self) -> EquilibriumResult | None:
        """The last converged static solution (the warm start), as a result object.

        The compiled path (:func:`~.kernels.sensorless_one`) keeps only its arrays; the result
        object is
        made from them when something asks for it (a fused or failed sample, the batch, a reset).
        """
        w = self._warm
        if w is not None:
            st, nit, sw, rn, th, lm, ac, R, info, fixed = w[:10]
            self._last_res = EquilibriumResult(
                th,
                True,
                int(st),
                STATUS_MESSAGES[int(st)],
                int(nit),
                float(rn),
                R,
                lm,
                ac,
                1.0,
                0,
                self._warm_tau,
                self.problem,
                info,
                fixed,
                "",
                (),
                int(sw),
            )
            self._warm = None
        return self._last_res

    @_last.setter
    def _last(self, res: EquilibriumResult | None) -> None:
        self._last_res = res
        self._warm = None

    @classmethod
    def from_scene(cls, scene: Any, config: EstimatorConfig = _DEFAULT_CONFIG) -> Estimator:
        """Build from a scene (frem/scene.py object, or a dict with chain/loads/name/layout/solver).

        The static solver's tolerances are ``config.solver``, or when that is None the scene's
        ``solver:`` section.
        """
        chain, loads, name, layout = _scene_parts(scene)
        if config.solver is None:
            spec = (
                getattr(scene, "solver", None)
                if not isinstance(scene, dict)
                else scene.get("solver")
            )
            config = replace(config, solver=StaticSolverConfig.from_mapping(spec or {}))
        return cls(chain, loads, config, scene_name=name, layout=layout)

    def warm_kernels(self) -> None:
        """Load every compiled kernel the hot paths use, specialised for this scene's arrays.

        numba compiles (or loads from its cache) one specialisation per argument types, and a
        scene's arrays (read-only chain arrays, say) may differ from the generic warm-up's: the
        first update of each kind would pay for the loading.  Call this before timing.
        """
        kernels.warmup_batch()
        packed = None if self.coupled else kernels.packed_tables(self.problem)
        n, nc = self._n, len(self.contacts)
        theta = np.zeros(n)
        if packed is not None:
            z = np.zeros((0, n))
            kernels.warm_run(
                self.chain.lengths,
                self.chain.base_offset,
                self.chain.stiffness,
                packed[0].copy(),
                packed[1],
                packed[2],
                np.zeros(0),
                0,
                theta.copy(),
                np.zeros(nc),
                np.zeros(nc, dtype=np.bool_),
                z,
                np.zeros((0, nc)),
                np.zeros((0, nc), dtype=np.bool_),
                np.zeros((0, nc, 2)),
                np.zeros(0, dtype=np.int64),
                np.zeros(0),
                np.zeros(0, dtype=np.bool_),
            )
            fuse_core(
                self.chain.lengths,
                self.chain.base_offset,
                self.chain.stiffness,
                packed[0].copy(),
                packed[1],
                theta.copy(),
                np.zeros(nc),
                np.zeros(nc, dtype=np.bool_),
                np.full(n, np.nan),
                np.zeros(n),
                np.ones(n),
                0.0,
                1.0,
                1e-9,
                0,
                0.2,
            )
        for contact in self.contacts:  # the fused read-out evaluates the contact geometry
            contact.contact_point(self.chain, theta)
        self.problem.residual(theta, np.zeros(nc), np.zeros(nc, dtype=np.bool_))

    def reset(self) -> None:
        """Forget the warm start and the dynamic state (e.g. after a gap in the input)."""
        self._last = None
        self._fused_frame_ns = None
        if self._dynamic is not None:
            self._dynamic.reset()

    # ------------------------------------------------------------------ helpers
    def _tracked_usable(self, sample: Sample) -> tuple[np.ndarray, np.ndarray] | None:
        tr = sample.tracked
        if tr is None:
            return None
        age = sample.stamp_ns - tr.stamp_ns
        if abs(age) > self.max_tracker_age_ns:
            return None
        if self.mode == "auto" and tr.stamp_ns == self._fused_frame_ns:
            return None  # this frame was fused already
        theta = np.asarray(tr.theta, dtype=float).reshape(-1)
        if theta.size != self._n or not np.any(np.isfinite(theta)):
            return None
        sig = np.full(self._n, self.config.tracker_sigma)
        if tr.sigma is not None:
            s = np.asarray(tr.sigma, dtype=float).reshape(-1)
            if s.size == self._n:
                ok = np.isfinite(s) & (s > 0)
                sig[ok] = s[ok]
        return theta, sig

    def _static(self, tau: float) -> tuple[EquilibriumResult, int]:
        """Sensorless static solve, warm-started; a failed warm start is retried cold."""
        last = self._last
        nit = 0
        if last is not None and last.success:
            res = self.problem.solve(tau, warm_start=last)
            nit += res.nit
            if res.success:
                return res, nit
        res = self.problem.solve(tau)
        return res, nit + res.nit

    def _force_sigmas(self, res: EquilibriumResult) -> np.ndarray:
        """1-sigma of each contact force from torque_sigma: |d lam / d tau| (bordered tangent)."""
        if not res.success or not self.config.uncertainty:
            return np.full(len(self.contacts), math.nan)
        if not res.active.any():
            return np.zeros(len(self.contacts))
        _, T, G, _ = self.problem.residual(
            res.theta, res.multipliers, res.active, motor_torque=res.motor_torque
        )
        if self.coupled:  # dR/dtau = -b, not -e_1
            return (
                kernels.motor_torque_sensitivity(
                    T, G, res.active, self.chain.motor_generalised_force
                )
                * self.config.torque_sigma
            )
        return kernels.torque_sensitivity(T, G, res.active) * self.config.torque_sigma

    # ------------------------------------------------------------------ the update
    def update(self, sample: Sample) -> Estimate:
        """Estimate the finger state and contact force from one input sample."""
        t0 = time.perf_counter()
        tau = float(sample.motor_torque)
        problems: list[str] = []
        if not math.isfinite(tau):
            return self._failed(sample, t0, "motor torque is not finite")
        if sample.status & self.config.invalid_status:
            problems.append(f"DAQ status {sample.status:#x} marks the torque unusable")
        usable = self._tracked_usable(sample) if self._fuses else None
        if self.mode == "fused" and usable is None:
            problems.append("no fresh tracked angles to fuse")

        if usable is None and self._one is not None:  # the 1 kHz path, compiled
            est = self._compiled_estimate(sample, tau, t0)
            if est is not None:
                if problems:
                    est.valid = False
                    est.message = "; ".join(
                        ([est.message] if est.message != "converged" else []) + problems
                    )
                return est

        if self._dynamic is not None:
            row = self._dynamic.step_row(sample, tau) if usable is None else None
            if row is not None:  # the 1 kHz path of the dynamic models: one compiled call
                if int(row[self._n + _jd.ROW_STATUS]) == _jd.OK:
                    est = self._row_estimate(sample, row, t0)
                else:
                    est = self._estimate(
                        sample, self._dynamic.failed_state(row), "sensorless", self.fidelity, t0
                    )
                if problems:
                    est.valid = False
                    est.message = "; ".join(
                        ([est.message] if est.message != "converged" else []) + problems
                    )
                return est
            state = self._dynamic.step(sample, tau)
            if self._dynamic.restarted is not None and self._dynamic.restarted.success:
                self._last = self._dynamic.restarted  # a (re)start's equilibrium: the warm start
            nit0, ok = state.iterations, state.converged
            start = (state.theta, state.magnitudes.copy(), state.active.copy())
        else:
            res, nit = self._static(tau)
            self._last = res if res.success else self._last
            if usable is None or not res.success:  # the 1 kHz path: straight from the static result
                est = self._static_estimate(sample, res, nit, t0)
                if usable is not None:
                    problems.append("sensorless solve failed: nothing to fuse with")
                if problems:
                    est.valid = False
                    est.message = "; ".join(
                        ([est.message] if est.message != "converged" else []) + problems
                    )
                return est
            state, nit0, ok = None, nit, True
            start = (res.theta, res.multipliers, res.active)
            # (the static path reaches the fusion below with ok: state is set there)

        source, fidelity = "sensorless", self.fidelity
        if usable is not None and ok:
            theta_t, sig_t = usable
            cfg = self.config
            fr = fuse(
                self.problem,
                tau,
                theta_t,
                sig_t,
                *start,
                torque_sigma=cfg.torque_sigma,
                model_sigma=cfg.model_sigma,
                gap_sigma=cfg.gap_sigma,
                xtol=cfg.fuse_xtol,
                max_iter=cfg.fuse_max_iter,
            )
            state = SolveState.from_fused(self.chain, self.contacts, fr, nit0)
            source, fidelity = "fused", "quasi_static"
            assert sample.tracked is not None  # usable angles come from sample.tracked
            self._fused_frame_ns = int(sample.tracked.stamp_ns)
        elif usable is not None:
            problems.append("sensorless solve failed: nothing to fuse with")
        assert state is not None  # dynamic: stepped; static: fused (its failure returned above)

        est = self._estimate(sample, state, source, fidelity, t0)
        if problems:
            est.valid = False
            est.message = "; ".join(
                ([est.message] if est.message != "converged" else []) + problems
            )
        return est

    @property
    def batch_available(self) -> bool:
        """:meth:`sensorless_batch` takes this estimator's fidelity (quasi-static, or a dynamic
        one with the compiled read-out)."""
        return self._dynamic is None or self._dynamic.compiled_readout

    def sensorless_batch(
        self,
        stamp_ns: ArrayLike,
        seq: ArrayLike,
        motor_torque: ArrayLike,
        status: ArrayLike | None = None,
        *,
        timing_samples: int = 256,
    ) -> SensorlessBatch:
        """Sensorless estimates of a run of samples, as arrays (replay's fast path).

        Dynamic fidelities (compiled read-out): :meth:`_dynamic_batch`, the same estimates as
        :meth:`update` sample after sample, runs of samples in one compiled call.  Quasi-static:

        The same solves, warm starts, flags and forces as :meth:`update` on
        ``Sample(stamp_ns[i], seq[i], motor_torque[i], status=status[i])`` one after the other
        (mode ``sensorless``), without an :class:`Estimate` per sample: the warm-started solves
        run in one compiled loop (:func:`~.kernels.warm_run`); a solve that fails there, and the
        first
        sample without a warm start, go through :meth:`StaticProblem.solve` as in
        :meth:`update` (continuation, cold start).  ``solve_time`` is what :meth:`update` costs
        (the live node's per-sample time), measured on ``timing_samples`` samples spread over
        the run, each warm-started from its predecessor's solution; NaN for the others.  The
        estimator's warm start afterwards is that of the last sample, as after :meth:`update`.

        Raises:
            EstimatorError: a dynamic estimator without the compiled read-out, or arrays of
                different lengths.
        """
        tq = np.ascontiguousarray(motor_torque, dtype=float).reshape(-1)
        S, n, nc = tq.size, self._n, len(self.contacts)
        t = np.asarray(stamp_ns, dtype=np.int64).reshape(-1)
        sq = np.asarray(seq, dtype=np.int64).reshape(-1)
        stat = (
            np.zeros(S, dtype=np.int64)
            if status is None
            else np.asarray(status, dtype=np.int64).reshape(-1)
        )
        if not (t.size == sq.size == stat.size == S):
            raise EstimatorError(
                f"stamp_ns, seq, motor_torque and status must have one entry per sample, got "
                f"{t.size}, {sq.size}, {S}, {stat.size}"
            )
        if self._dynamic is not None:
            if not self._dynamic.compiled_readout:
                raise EstimatorError(
                    f"sensorless_batch of the {self.fidelity} model needs the compiled read-out "
                    "(DynamicsConfig(compiled=True, compiled_readout=True))"
                )
            return self._dynamic_batch(tq, t, sq, stat, timing_samples)
        TH = np.full((S, n), np.nan)
        LAM = np.zeros((S, nc))
        ACT = np.zeros((S, nc), dtype=np.bool_)
        NRM = np.full((S, nc, 2), np.nan)
        NIT = np.zeros(S, dtype=np.int64)
        RN = np.full(S, np.nan)
        OK = np.zeros(S, dtype=np.bool_)
        sigma = np.full(S, np.nan)
        prob = self.problem
        # a coupled chain: every sample through StaticProblem.solve as update (warm_run takes
        # diag(k)); ~5 us a sample compiled, the per-sample solve's cost otherwise
        packed = None if self.coupled else kernels.packed_tables(prob)
        table = np.zeros((0, 6))
        if packed is not None:
            kernels.warmup_batch()
            table = packed[0].copy()
        finite = np.isfinite(tq)
        i = 0
        while i < S:
            last = self._last
            if packed is not None and last is not None and last.success:
                theta, lam, active = last.theta.copy(), last.multipliers.copy(), last.active.copy()
                j = kernels.warm_run(
                    prob.chain.lengths,
                    prob.chain.base_offset,
                    prob.chain.stiffness,
                    table,
                    packed[1],
                    packed[2],
                    tq,
                    i,
                    theta,
                    lam,
                    active,
                    TH,
                    LAM,
                    ACT,
                    NRM,
                    NIT,
                    RN,
                    OK,
                )
                if j > i:
                    k = int(np.flatnonzero(OK[i:j])[-1]) + i if OK[i:j].any() else -1
                    if k >= 0:
                        # the warm start for what follows: the last solution as a result object
                        self._last = prob.solve(
                            float(tq[k]), theta0=TH[k], multipliers0=LAM[k], active0=ACT[k]
                        )
                    i = j
                    continue
            # one sample the Python way (no warm start yet, a failed warm solve, or no fast path)
            if finite[i]:
                res, nit = self._static(float(tq[i]))
                if res.success:
                    self._last = res
                TH[i] = res.theta
                LAM[i] = res.multipliers
                ACT[i] = res.active
                if nc:
                    NRM[i] = [cp.normal for cp in res.contact_points]
                NIT[i] = nit
                RN[i] = res.residual_norm
                OK[i] = res.success
            i += 1
        # as update: the contact with the largest multiplier carries the force (also when not
        # converged); no contact: zero force if converged, NaN if not
        force = np.full((S, 2), np.nan)
        cidx = np.full(S, -1, dtype=np.int64)
        hit = np.zeros(S, dtype=bool)
        if nc:
            c = LAM.argmax(axis=1)
            mag = LAM[np.arange(S), c]
            hit = finite & (mag > 0)
            cidx[hit] = c[hit]
            force[hit] = mag[hit, None] * NRM[np.flatnonzero(hit), c[hit]]
        force[OK & ~hit] = 0.0
        if self.config.uncertainty:
            for k in np.flatnonzero(OK).tolist():
                if cidx[k] < 0:
                    sigma[k] = 0.0
                else:
                    res = prob.solve(
                        float(tq[k]), theta0=TH[k], multipliers0=LAM[k], active0=ACT[k]
                    )
                    sigma[k] = self._force_sigmas(res)[cidx[k]]
        solve_time = self._time_updates(tq, t, sq, stat, TH, LAM, ACT, OK, timing_samples)
        valid = OK & ((stat & self.config.invalid_status) == 0)
        return SensorlessBatch(
            t, sq, TH, force, sigma, cidx, cidx >= 0, OK.copy(), valid, RN, NIT, solve_time
        )

    def _dynamic_batch(
        self, tq: np.ndarray, t: np.ndarray, sq: np.ndarray, stat: np.ndarray, count: int
    ) -> SensorlessBatch:
        """:meth:`sensorless_batch` of a dynamic fidelity: the runs of samples that continue the
        state go through :meth:`.dynamic.DynamicModel.run_rows` (one compiled call per run), the
        others (a (re)start, a torque that is not finite) and ``count`` timing samples spread
        over the batch through :meth:`update`, whose compiled path is the same kernel on one
        sample: the states, and so the estimates, are those of :meth:`update` sample after
        sample."""
        dyn = self._dynamic
        assert dyn is not None  # the caller checked
        S, n = tq.size, self._n
        rows = np.full((S, dyn.row_width), np.nan)
        ok = np.zeros(S, dtype=np.bool_)
        cidx = np.full(S, -1, dtype=np.int64)
        solve_time = np.full(S, np.nan)
        timed = np.zeros(S, dtype=np.bool_)
        if count > 0 and S > 1:
            timed[np.unique(np.linspace(1, S - 1, min(count, S - 1)).round().astype(np.int64))] = 1
        finite = np.isfinite(tq)
        # sample k may follow sample k - 1 inside one compiled run
        links = np.zeros(S, dtype=np.bool_)
        if S > 1:
            gap = np.diff(t)
            links[1:] = (gap > 0) & (gap <= dyn.max_gap_ns) & finite[1:] & finite[:-1]
        links &= ~timed
        stops = np.flatnonzero(~links)  # runs end before these samples
        i = 0
        while i < S:
            if finite[i] and not timed[i] and dyn.continues(int(t[i])):
                j = int(stops[np.searchsorted(stops, i, side="right")]) if stops[-1] > i else S
                done = dyn.run_rows(t[i:j], tq[i:j], rows[i:j])
                ok[i : i + done] = True
                hit = rows[i : i + done, n + _jd.ROW_MAGNITUDE] > 0
                cidx[i : i + done][hit] = rows[i : i + done, n + _jd.ROW_CONTACT][hit]
                if done < j - i:  # a failed step: nothing estimated, the state reset
                    rows[i + done, :n] = np.nan
                    rows[i + done, n + _jd.ROW_FORCE_X : n + _jd.ROW_FORCE_Y + 1] = np.nan
                    i += done + 1
                else:
                    i = j
                continue
            e = self.update(
                Sample(int(t[i]), int(sq[i]), float(tq[i]), None, math.nan, int(stat[i]))
            )
            rows[i, :n] = e.joint_angles
            rows[i, n + _jd.ROW_FORCE_X : n + _jd.ROW_FORCE_Y + 1] = e.contact_force
            rows[i, n + _jd.ROW_RESIDUAL] = e.residual_norm
            rows[i, n + _jd.ROW_NSTEPS] = e.iterations
            ok[i] = e.converged
            cidx[i] = self._contact_index if e.in_contact else -1
            if timed[i]:
                solve_time[i] = e.solve_time
            i += 1
        sigma = np.where(ok, self._row_sigma, np.nan)
        force = rows[:, n + _jd.ROW_FORCE_X : n + _jd.ROW_FORCE_Y + 1].copy()
        valid = ok & ((stat & self.config.invalid_status) == 0)
        return SensorlessBatch(
            t,
            sq,
            rows[:, :n].copy(),
            force,
            sigma,
            cidx,
            cidx >= 0,
            ok,
            valid,
            np.where(ok, rows[:, n + _jd.ROW_RESIDUAL], np.nan),
            np.where(
                np.isfinite(rows[:, n + _jd.ROW_NSTEPS]), rows[:, n + _jd.ROW_NSTEPS], 0
            ).astype(np.int64),
            solve_time,
        )

    def _time_updates(
        self,
        tq: np.ndarray,
        t: np.ndarray,
        sq: np.ndarray,
        stat: np.ndarray,
        TH: np.ndarray,
        LAM: np.ndarray,
        ACT: np.ndarray,
        OK: np.ndarray,
        count: int,
    ) -> np.ndarray:
        """:meth:`update`'s wall time on ``count`` samples spread over a batch (NaN elsewhere),
        each warm-started from its predecessor's solution; the warm start is restored after."""
        out = np.full(tq.size, np.nan)
        cand = np.flatnonzero(OK[:-1] & OK[1:]) + 1 if tq.size > 1 else np.zeros(0, dtype=np.int64)
        if count <= 0 or cand.size == 0:
            return out
        pick = cand[
            np.unique(np.linspace(0, cand.size - 1, min(count, cand.size)).round().astype(np.int64))
        ]
        keep, keep_frame = self._last, self._fused_frame_ns
        prob = self.problem
        try:
            for k in pick.tolist():
                self._last = prob.solve(
                    float(tq[k - 1]), theta0=TH[k - 1], multipliers0=LAM[k - 1], active0=ACT[k - 1]
                )
                if not self._last.success:
                    continue
                e = self.update(
                    Sample(int(t[k]), int(sq[k]), float(tq[k]), None, math.nan, int(stat[k]))
                )
                out[k] = e.solve_time
        finally:
            self._last, self._fused_frame_ns = keep, keep_frame
        return out

    def _compiled_estimate(self, sample: Sample, tau: float, t0: float) -> Estimate | None:
        """:meth:`_static_estimate` of the warm-started solve, both in one compiled call
        (:func:`~.kernels.sensorless_one`); None when there is no warm start or the warm solve
        failed (the
        caller then takes the Python path: the same warm solve, then a cold one)."""
        w = self._warm
        if w is not None:
            theta0, lam0, act0 = w[4], w[5], w[6]
        else:
            last = self._last_res
            if last is None or not last.success:
                return None
            theta0, lam0, act0 = last.theta, last.multipliers, last.active
        assert self._one is not None  # the caller checked: the compiled path exists
        lengths, base_offset, stiffness, table, contacts, params = self._one
        out = kernels.sensorless_one(
            lengths,
            base_offset,
            stiffness,
            table,
            contacts,
            params,
            tau,
            theta0,
            lam0,
            act0,
            self.config.uncertainty,
            self.config.torque_sigma,
        )
        if out[0] != 0:
            return None
        self._warm = out
        self._warm_tau = tau
        theta, force, point, tip = out[4], out[10], out[11], out[12]
        c, link, offset, sigma = out[13].tolist()
        return self._sensorless(
            sample,
            theta,
            force,
            sigma,
            int(link),
            offset,
            point,
            tip,
            c >= 0,
            True,
            float(out[3]),
            int(out[1]),
            t0,
            STATUS_MESSAGES[0],
        )

    def _static_estimate(
        self, sample: Sample, res: EquilibriumResult, nit: int, t0: float
    ) -> Estimate:
        """Sensorless quasi-static estimate straight from the static solve (the 1 kHz path)."""
        theta = res.theta
        ok = bool(res.success)
        lam = res.multipliers
        c = int(np.argmax(lam)) if lam.size else -1
        if c >= 0 and lam[c] > 0:
            cp = res.contact_points[c]
            force = lam[c] * cp.normal
            link, offset, point = cp.link, cp.offset, cp.point
            sigma = float(self._force_sigmas(res)[c]) if self.config.uncertainty else math.nan
            in_contact = True
        else:
            force = np.zeros(2) if ok else np.full(2, np.nan)
            link, offset, point, in_contact = 0, 0.0, np.full(2, np.nan), False
            sigma = (0.0 if self.config.uncertainty else math.nan) if ok else math.nan
        return self._sensorless(
            sample,
            theta,
            force,
            sigma,
            int(link),
            float(offset),
            point,
            self._fingertip(theta),
            in_contact,
            ok,
            float(res.residual_norm),
            int(nit),
            t0,
            res.message,
        )

    def _sensorless(
        self,
        sample: Sample,
        theta: np.ndarray,
        force: np.ndarray,
        sigma: float,
        link: int,
        offset: float,
        point: np.ndarray,
        tip: np.ndarray,
        in_contact: bool,
        ok: bool,
        residual_norm: float,
        iterations: int,
        t0: float,
        message: str,
    ) -> Estimate:
        """A sensorless Estimate of this estimator's fidelity (the compiled or Python static
        path, the dynamic models' compiled read-out) with its residuals."""
        lc = float(sample.load_cell_force)
        load_res = math.hypot(force[0], force[1]) - lc if math.isfinite(lc) else math.nan
        return Estimate(
            int(sample.stamp_ns),
            int(sample.seq),
            self.scene_name,
            self.fidelity,
            "sensorless",
            self._n,
            self.layout,
            theta,
            float(sample.motor_torque),
            force,
            sigma,
            link,
            offset,
            point,
            tip,
            in_contact,
            ok,
            ok,
            residual_norm,
            iterations,
            time.perf_counter() - t0,
            load_res,
            self._tracker_rms(sample, theta),
            self.config.frame_id,
            message,
        )

    def _fingertip(self, theta: np.ndarray) -> np.ndarray:
        """Fingertip position (eq. 3) [m]."""
        tip: np.ndarray = self.chain.fingertip(theta)[0]
        return tip

    def _tracker_rms(self, sample: Sample, theta: np.ndarray) -> float:
        tracked = sample.tracked
        return math.nan if tracked is None else tracker_rms(theta, tracked, self._n)

    def _estimate(
        self, sample: Sample, st: SolveState, source: str, fidelity: str, t0: float
    ) -> Estimate:
        theta = st.theta
        c = st.primary
        sigma: float
        self._contact_index = c if c is not None and st.magnitudes[c] > 0 else -1
        if c is not None and st.magnitudes[c] > 0:
            in_contact = True
            force = st.forces[c]
            link, offset, point = st.links[c], st.offsets[c], st.points[c]
            sigma = float(st.sigmas[c])
        else:  # ModelEstimate: contact_link 0 = no contact; the force is zero, no contact point
            in_contact = False
            force = np.zeros(2) if st.converged else np.full(2, np.nan)
            link, offset, point = 0, 0.0, np.full(2, np.nan)
            sigma = (float(st.sigmas[c]) if c is not None else 0.0) if st.converged else math.nan
        tip = self._fingertip(theta) if np.all(np.isfinite(theta)) else np.full(2, np.nan)
        lc = float(sample.load_cell_force)
        mag = float(math.hypot(force[0], force[1]))
        load_res = mag - lc if math.isfinite(lc) else math.nan
        tr_rms = self._tracker_rms(sample, theta)
        return Estimate(
            stamp_ns=int(sample.stamp_ns),
            input_seq=int(sample.seq),
            scene=self.scene_name,
            fidelity=fidelity,
            source=source,
            num_elements=self._n,
            layout=self.layout,
            joint_angles=theta,
            motor_torque=float(sample.motor_torque),
            contact_force=force,
            contact_force_sigma=float(sigma),
            contact_link=int(link),
            contact_offset=float(offset),
            contact_point=point,
            fingertip=tip,
            in_contact=in_contact,
            converged=st.converged,
            valid=st.converged,
            residual_norm=st.residual_norm,
            iterations=int(st.iterations),
            solve_time=time.perf_counter() - t0,
            load_cell_residual=load_res,
            tracker_residual_rms=tr_rms,
            frame_id=self.config.frame_id,
            message=st.message,
        )

    def _row_estimate(self, sample: Sample, row: np.ndarray, t0: float) -> Estimate:
        """The Estimate of a compiled read-out row (:meth:`.dynamic.DynamicModel.step_row`): the
        fields of :meth:`_estimate`, the arrays views of the row."""
        n = self._n
        (_, _, _, _, mag, link, offset, _, _, residual, _, nsteps, c) = row[n:].tolist()
        self._contact_index = int(c) if mag > 0 else -1
        return self._sensorless(
            sample,
            row[:n],
            row[n + _jd.ROW_FORCE_X : n + _jd.ROW_FORCE_Y + 1],
            self._row_sigma,
            int(link),
            offset,
            row[n + _jd.ROW_POINT_X : n + _jd.ROW_POINT_Y + 1],
            row[n + _jd.ROW_TIP_X : n + _jd.ROW_TIP_Y + 1],
            mag > 0,
            True,
            residual,
            int(nsteps),
            t0,
            "converged",
        )

    def _failed(self, sample: Sample, t0: float, why: str) -> Estimate:
        nan2 = np.full(2, np.nan)
        return Estimate(
            stamp_ns=int(sample.stamp_ns),
            input_seq=int(sample.seq),
            scene=self.scene_name,
            fidelity=self.fidelity,
            source="sensorless",
            num_elements=self._n,
            layout=self.layout,
            joint_angles=np.full(self._n, np.nan),
            motor_torque=float(sample.motor_torque),
            contact_force=nan2,
            contact_force_sigma=math.nan,
            contact_link=0,
            contact_offset=0.0,
            contact_point=nan2,
            fingertip=nan2.copy(),
            in_contact=False,
            converged=False,
            valid=False,
            residual_norm=math.nan,
            iterations=0,
            solve_time=time.perf_counter() - t0,
            load_cell_residual=math.nan,
            tracker_residual_rms=math.nan,
            frame_id=self.config.frame_id,
            message=why,
        )
