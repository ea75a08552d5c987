"""Per-sample stepping of the dynamic fidelities (first-order and full model) for the estimator.

Between two samples the motor torque is interpolated linearly and the compiled TR-BDF2 of
:mod:`finray_model.frem.stepping` integrates the interval (the same kernels as the offline
integrators; ``DynamicsConfig(compiled=False)``: the Python :func:`finray_model.frem.integrate.
trbdf2`, the path before); unilateral contacts become penalty springs.  See
docs/frem-dynamics.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from finray_model.frem import jit_dynamics as _jd
from finray_model.frem.chain import Chain
from finray_model.frem.dynamics import FingerDynamics
from finray_model.frem.integrate import trbdf2
from finray_model.frem.loads import Contact, Load, PenaltyContact
from finray_model.frem.statics import EquilibriumResult
from finray_model.frem.stepping import (
    FirstOrderStepper,
    FullDynamicsStepper,
    Stepper,
    StepState,
    make_stepper,
)

from .config import DynamicsConfig
from .errors import EstimatorError
from .state import SolveState
from .types import Sample

__all__ = ["DynamicModel", "HoldSignal", "StaticSolve"]

#: The estimator's warm-started static solve: motor torque -> (result, Newton iterations).
StaticSolve = Callable[[float], tuple[EquilibriumResult, int]]


class HoldSignal:
    """Motor torque between two samples: linear from (t0, tau0) to (t1, tau1) (signals.Signal)."""

    breakpoints: tuple[float, ...] = ()
    timescale: float = math.inf

    def __init__(self) -> None:
        self.t0, self.t1, self.tau0, self.tau1 = 0.0, 1.0, 0.0, 0.0

    def set(self, t0: float, t1: float, tau0: float, tau1: float) -> None:
        self.t0, self.t1, self.tau0, self.tau1 = t0, t1, tau0, tau1

    def __call__(self, t: float) -> float:
        span = self.t1 - self.t0
        a = 1.0 if span <= 0 else min(1.0, max(0.0, (t - self.t0) / span))
        return self.tau0 + a * (self.tau1 - self.tau0)


class DynamicModel:
    """The dynamic fidelities, stepped from one sample to the next (frem/dynamics.py, integrate.py).

    ``first_order``: C theta' = tau_m e_1 + Q(theta) - K theta (inertia dropped, undamped joints
    algebraic); ``full_dynamics``: eq. 27 with M(theta) theta'' + b.  Unilateral contacts become
    :class:`~finray_model.frem.loads.PenaltyContact` springs of ``penalty_stiffness`` (the load
    cell's stiffness; its force is the contact force estimate).  Between samples the motor torque
    is interpolated linearly and TR-BDF2 (adaptive, ``rtol``/``atol``) integrates the interval.
    The state starts at (and, after a gap longer than ``max_gap`` s, restarts from) the
    quasi-static equilibrium of the current torque.

    ``static_solve(tau) -> (EquilibriumResult, iterations)`` is the estimator's warm-started
    static solve; the equilibrium of a (re)start is left in :attr:`restarted` for the caller.
    Options: :class:`~.config.DynamicsConfig`.
    """

    # the state (reset() sets them): angles, rates, stamp [ns] and torque of the last sample
    theta: np.ndarray | None
    dtheta: np.ndarray | None
    t_ns: int | None
    tau: float
    #: the equilibrium of a (re)start at the last sample (None: the sample was stepped)
    restarted: EquilibriumResult | None

    def __init__(
        self,
        chain: Chain,
        loads: Sequence[Load | Contact],
        contacts: Sequence[Contact],
        fidelity: str,
        config: DynamicsConfig,
        static_solve: StaticSolve,
    ) -> None:
        self.chain = chain
        self.contacts = list(contacts)
        self.fidelity = fidelity
        self.penalty = float(config.penalty_stiffness)
        self.rtol, self.atol, self.max_gap_ns = (
            float(config.rtol),
            float(config.atol),
            int(config.max_gap * 1e9),
        )
        self.fixed_step = bool(config.fixed_step)
        self.compiled = bool(config.compiled) and not self.fixed_step
        self.static_solve = static_solve
        self.signal = HoldSignal()
        applied = [ld for ld in loads if isinstance(ld, Load)]
        pen = [PenaltyContact(c, self.penalty) for c in self.contacts]
        self.full = FingerDynamics(chain, loads=[*applied, *pen], motor=self.signal)
        # the inertia-free model leaves the unloaded distal joints at rest (closed form, as
        # frem/fidelity.py does): integrate only up to the last loaded link
        self.ns = self.full.last_loaded_link() if fidelity == "first_order" else chain.n
        self.dyn = self.full.truncated(self.ns) if self.ns < chain.n else self.full
        if fidelity == "first_order":
            c, k = chain.damping[: self.ns], chain.stiffness[: self.ns]
            free = [int(j) + 1 for j in np.flatnonzero((c == 0) & (k == 0))]
            if free:
                raise EstimatorError(
                    f"the first-order model is ill-posed for this scene: joint(s) {free} have "
                    "neither stiffness nor damping and lie within reach of a load (their angle is "
                    "undetermined "
                    "while the contact is open); use quasi_static or full_dynamics"
                )
        self.stepper: Stepper | None = None
        self._run: FirstOrderStepper | FullDynamicsStepper | None = None
        if self.compiled:
            options = {"rtol": self.rtol, "atol": self.atol}
            if fidelity == "full_dynamics" and config.rate_atol is not None:
                options["rate_atol"] = float(config.rate_atol)
            scene = FingerDynamics(chain, loads=[*applied, *pen])
            self.stepper = make_stepper(scene, fidelity, **options)
            if config.compiled_readout:
                assert isinstance(self.stepper, (FirstOrderStepper, FullDynamicsStepper))
                self._run = self.stepper
                _jd.warmup()  # load the compiled kernels outside the hot path
        self._dts = np.zeros(1)
        self._taus = np.zeros(1)
        #: width of a read-out row (:meth:`step_row`, :meth:`run_rows`)
        self.row_width = chain.n + _jd.ROW_EXTRA
        self._step_state: StepState | None = None
        self.reset()

    @property
    def compiled_readout(self) -> bool:
        """Steps and read-outs run as one compiled call per sample (:meth:`step_row`)."""
        return self._run is not None

    def continues(self, stamp_ns: int) -> bool:
        """A sample at ``stamp_ns`` continues the state (no (re)start)."""
        if self.t_ns is None:
            return False
        dt_ns = int(stamp_ns) - self.t_ns
        return 0 < dt_ns <= self.max_gap_ns

    def step_row(self, sample: Sample, tau: float) -> np.ndarray | None:
        """The compiled per-sample path: step to ``sample`` and read it out in one compiled call.

        Returns the read-out row (N + ``jit_dynamics.ROW_EXTRA``: angles, then the ``ROW_*``
        columns), or None when this sample needs :meth:`step` (a (re)start, no compiled
        read-out).  A failed step resets the state; its row has the status (``ROW_STATUS`` not
        ``jit_dynamics.OK``), :meth:`failed_state` its SolveState.
        """
        if self._run is None or self.t_ns is None:
            return None
        dt_ns = int(sample.stamp_ns) - self.t_ns
        if not 0 < dt_ns <= self.max_gap_ns:  # a (re)start: step()
            return None
        self.restarted = None
        self._dts[0] = dt_ns * 1e-9
        self._taus[0] = tau
        rows = np.empty((1, self.row_width))
        row: np.ndarray = rows[0]
        if self._run.run(self._dts, self._taus, rows):
            self.t_ns, self.tau = int(sample.stamp_ns), tau
        else:
            self.reset()
        return row

    def run_rows(self, stamp_ns: np.ndarray, taus: np.ndarray, rows: np.ndarray) -> int:
        """:meth:`step_row` over consecutive samples in one compiled call (the replay's batch pass).

        ``stamp_ns`` (S,) must continue the state sample after sample (the caller checked the
        gaps), ``taus`` (S,) finite; ``rows`` (S, row_width) receives the read-outs.  Stops at the
        first failed interval, which resets the state; returns the number of samples done.
        """
        assert self._run is not None and self.t_ns is not None  # the caller checked
        t = np.asarray(stamp_ns, dtype=np.int64)
        dts = np.diff(t, prepend=np.int64(self.t_ns)) * 1e-9
        done = self._run.run(dts, np.ascontiguousarray(taus, dtype=float), rows)
        if done:
            self.t_ns, self.tau = int(t[done - 1]), float(taus[done - 1])
        if done < t.size:
            self.reset()
        return done

    def failed_state(self, row: np.ndarray) -> SolveState:
        """The SolveState of a failed :meth:`step_row` (the state has been reset)."""
        n = self.chain.n
        status = int(row[n + _jd.ROW_STATUS])
        return self._state(
            False, f"integration failed: {_jd.MESSAGES[status]}", int(row[n + _jd.ROW_NSTEPS])
        )

    def reset(self) -> None:
        self.theta = None
        self.dtheta = None
        self.t_ns = None
        self.tau = 0.0
        self.restarted = None
        self._step_state = None

    def _restart(self, sample: Sample, tau: float) -> tuple[bool, str, int]:
        res, nit = self.static_solve(tau)
        if res.success:
            self.theta = res.theta.copy()
            self.dtheta = np.zeros_like(self.theta)
            self.t_ns, self.tau = int(sample.stamp_ns), tau
            if self.stepper is not None:  # at rest in the equilibrium; times local to a sample
                self._step_state = self.stepper.start(0.0, tau, res.theta)
                if self._run is not None:
                    self._run.load(self._step_state)
        else:
            self.reset()
        self.restarted = res
        return (
            bool(res.success),
            (
                "started at the quasi-static equilibrium"
                if res.success
                else f"start failed: {res.message}"
            ),
            nit,
        )

    def step(self, sample: Sample, tau: float) -> SolveState:
        """Advance the state to ``sample`` (motor torque ``tau``); (re)start when there is none."""
        dt_ns = None if self.t_ns is None else int(sample.stamp_ns) - self.t_ns
        self.restarted = None
        if dt_ns is None or dt_ns <= 0 or dt_ns > self.max_gap_ns:
            ok, msg, nit = self._restart(sample, tau)
        elif self._run is not None:  # the compiled read-out's state (the fused mode comes here)
            row = self.step_row(sample, tau)
            assert row is not None  # the sample continues the state (checked above)
            n = self.chain.n
            ok = int(row[n + _jd.ROW_STATUS]) == _jd.OK
            nit = int(row[n + _jd.ROW_NSTEPS])
            msg = (
                "converged"
                if ok
                else f"integration failed: {_jd.MESSAGES[int(row[n + _jd.ROW_STATUS])]}"
            )
            if ok:
                self._step_state = self._run.current(0.0)
                self.theta, self.dtheta = self._step_state.theta, self._step_state.dtheta
        elif self.stepper is not None and self._step_state is not None:
            # the scene's loads are constant: each interval runs over [0, h] (no absolute time)
            prev = self._step_state
            prev.t = 0.0
            new = self.stepper.step(prev, 0.0, dt_ns * 1e-9, tau)
            ok = bool(new.success)
            msg = "converged" if ok else f"integration failed: {new.message}"
            nit = new.nsteps
            if ok:
                self._step_state = new
                self.theta, self.dtheta = new.theta, new.dtheta
                self.t_ns, self.tau = int(sample.stamp_ns), tau
            else:
                self.reset()
        else:
            h = dt_ns * 1e-9
            self.signal.set(0.0, h, self.tau, tau)
            dyn = self.dyn
            assert self.theta is not None and self.dtheta is not None  # a state exists: t_ns is set
            # fixed: one step of h, no error control; else adaptive with rtol/atol
            fixed_h, rtol, atol = (
                (h, 1e-6, 1e-9) if self.fixed_step else (None, self.rtol, self.atol)
            )
            if self.fidelity == "first_order":
                ns = self.ns
                ode = trbdf2(
                    lambda t, y: dyn.applied_force(t, y)[0],
                    dyn.applied_force,
                    (0.0, h),
                    self.theta[:ns],
                    mass=dyn.chain.damping,
                    h=fixed_h,
                    rtol=rtol,
                    atol=atol,
                )
                y = ode.y[-1] if ode.t.size else self.theta[:ns]
                theta = self.theta.copy()
                theta[:ns] = y
                c, k = self.chain.damping[ns:], self.chain.stiffness[ns:]
                rate = np.divide(k, c, out=np.zeros_like(k), where=c > 0)
                theta[ns:] = np.where((c == 0) & (k > 0), 0.0, theta[ns:] * np.exp(-rate * h))
                dtheta = np.zeros_like(theta)
            else:
                y0: np.ndarray = np.concatenate((self.theta, self.dtheta))
                ode = trbdf2(
                    dyn.full_rhs,
                    dyn.full_rhs_jacobian,
                    (0.0, h),
                    y0,
                    h=fixed_h,
                    rtol=rtol,
                    atol=atol,
                )
                y = ode.y[-1] if ode.t.size else y0
                n = self.theta.size
                theta, dtheta = y[:n], y[n:]
            ok = bool(ode.success and np.all(np.isfinite(y)))
            msg = "converged" if ok else f"integration failed: {ode.message}"
            nit = int(getattr(ode, "nsteps", 0))
            if ok:
                self.theta, self.dtheta = np.array(theta), np.array(dtheta)
                self.t_ns, self.tau = int(sample.stamp_ns), tau
            else:
                self.reset()
        return self._state(ok, msg, nit)

    def _state(self, ok: bool, msg: str, nit: int) -> SolveState:
        if self.theta is None or not ok:
            nan = np.full(len(self.contacts), np.nan)
            return SolveState(
                np.full(self.chain.n, np.nan),
                False,
                msg,
                nit,
                math.nan,
                nan,
                np.full((nan.size, 2), np.nan),
                [0] * nan.size,
                [0.0] * nan.size,
                [np.full(2, np.nan)] * nan.size,
                nan.copy(),
                np.zeros(nan.size, dtype=bool),
            )
        theta = self.theta
        if self.stepper is not None and self._step_state is not None:
            return self._compiled_state(ok, msg, nit)
        infos, mags, forces = [], [], []
        static = self.restarted  # a (re)start sample: the rigid-contact equilibrium's forces
        for c, contact in enumerate(self.contacts):
            cp = contact.contact_point(self.chain, theta)
            lam = (
                float(static.multipliers[c])
                if static is not None
                else self.penalty * max(0.0, -cp.gap)
            )
            infos.append(cp)
            mags.append(lam)
            forces.append(lam * cp.normal)
        mags_a = np.array(mags, dtype=float)
        q, _ = self.full.applied_force(0.0, theta)
        # residual of the model's own balance: the quasi-static part it leaves to damping/inertia
        return SolveState(
            theta.copy(),
            ok,
            msg,
            nit,
            float(np.abs(q).max()),
            mags_a,
            np.array(forces, dtype=float).reshape(-1, 2),
            [cp.link for cp in infos],
            [cp.offset for cp in infos],
            [cp.point.copy() for cp in infos],
            np.full(mags_a.size, np.nan),
            mags_a > 0,
        )

    def _compiled_state(self, ok: bool, msg: str, nit: int) -> SolveState:
        """The read-out of :meth:`_state` from the compiled stepper (one call for all contacts)."""
        # compiled steppers are made for the dynamic fidelities only: both have a read-out
        assert isinstance(self.stepper, (FirstOrderStepper, FullDynamicsStepper))
        assert self._step_state is not None
        lam, info, fmax = self.stepper.readout(self._step_state)
        static = self.restarted  # a (re)start sample: the rigid-contact equilibrium's forces
        mags = static.multipliers.astype(float) if static is not None else lam
        normals = info[:, 5:7]
        return SolveState(
            self._step_state.theta.copy(),
            ok,
            msg,
            nit,
            fmax,
            mags,
            mags[:, None] * normals,
            [int(v) + 1 for v in info[:, 1]],
            [float(v) for v in info[:, 2]],
            [row.copy() for row in info[:, 3:5]],
            np.full(mags.size, np.nan),
            mags > 0,
        )
