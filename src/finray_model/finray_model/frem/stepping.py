"""Per-sample stepping of the three FREM fidelities: ``step(state, t, dt, motor_torque) -> state``.

What the estimator's per-sample update and the replay's batch pass call: one sample interval
[t, t + dt] with the motor torque linear from the state's value to the new one, on the same
compiled kernels as the offline integrators (docs/frem-dynamics.md, section 4):

- :class:`QuasiStaticStepper`: the static equilibrium (eqs. 16-18, exact unilateral contacts) for
  the torque at t + dt, warm-started from the state (:func:`.kernels.solve_static`; without
  contacts and from N = :data:`.chain_statics.CROSSOVER` on the O(N) Newton of
  :mod:`.chain_statics`), cold with continuation (:meth:`.statics.StaticProblem.solve`) if the
  warm start fails;
- :class:`FirstOrderStepper`: C theta' = F(t, theta) by the compiled TR-BDF2 of
  :mod:`.jit_dynamics` on the loaded joints, the unloaded distal ones in closed form
  (theta_j e^{-k_j t / c_j}, as :func:`.integrate.simulate` does);
- :class:`FullDynamicsStepper`: eq. 27 by the same driver, free hinges beyond every load held.

The dynamic steppers carry the integrator's step size from one interval to the next, so a quiet
interval costs one step.  Contacts: exact (quasi-static) or the scene's penalty springs
(dynamic).  Build one with :func:`make_stepper`.
"""

# The numba kernels take positional, unannotated arrays (numba types them at the call):
# mypy: disable-error-code="no-untyped-def, no-untyped-call"
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import jit_dynamics as _jd
from . import jit_first_order as _jfo
from . import kernels as _k
from . import loads as _loads
from .chain_statics import CROSSOVER, ChainStatics
from .dynamics import FingerDynamics
from .errors import DynamicsError
from .signals import Constant, Ramp

__all__ = [
    "FIDELITIES",
    "FirstOrderStepper",
    "FullDynamicsStepper",
    "QuasiStaticStepper",
    "StepState",
    "Stepper",
    "make_stepper",
    "penalty_scene",
]

#: Fidelity names (as frem/fidelity.py and ModelEstimate.fidelity).
FIDELITIES = ("quasi_static", "first_order", "full_dynamics")


@dataclass
class StepState:
    """The model's state at time ``t`` after a step (or at the start).

    Attributes:
        t: time [s]; motor_torque: the input at t [N m].
        theta, dtheta: joint angles [rad] and rates [rad/s] of the whole chain (N,) (quasi-static:
            rates 0; first-order: the rates of the model's own equation are not kept, 0).
        success: the step met its tolerances; message: why not, if not.
        multipliers, active: contact force magnitudes [N] and closed contacts (quasi-static: the
            statics' multipliers, the warm start; dynamic: empty, see ``Stepper.contact_forces``).
        next_step, faccon: the integrator's next step size [s] and Newton rate (carried over).
        nsteps: integrator steps (dynamic) or Newton iterations (quasi-static) of this step.
    """

    t: float
    theta: np.ndarray
    dtheta: np.ndarray
    motor_torque: float
    success: bool = True
    message: str = "converged"
    multipliers: np.ndarray = field(default_factory=lambda: np.zeros(0))
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.bool_))
    next_step: float = 0.0
    faccon: float = 1.0
    nsteps: int = 0


class Stepper(ABC):
    """One fidelity's per-sample stepping on a scene (see the module docstring)."""

    fidelity: str

    def __init__(self, dynamics: FingerDynamics) -> None:
        if not isinstance(dynamics, FingerDynamics):
            raise DynamicsError(f"a stepper needs a FingerDynamics, got {type(dynamics).__name__}")
        self.dynamics = dynamics
        self.n = dynamics.n

    @abstractmethod
    def start(
        self,
        t: float,
        motor_torque: float,
        theta0: np.ndarray | None = None,
        dtheta0: np.ndarray | None = None,
    ) -> StepState:
        """The state at ``t``: the given one, or (theta0 None) the quasi-static equilibrium."""

    @abstractmethod
    def step(self, state: StepState, t: float, dt: float, motor_torque: float) -> StepState:
        """Advance ``state`` (at ``t``) over [t, t + dt] to the torque ``motor_torque``."""

    def contact_forces(self, state: StepState) -> np.ndarray:
        """Contact force magnitudes [N] at ``state`` (penalty springs for the dynamic models)."""
        return np.asarray(self.dynamics.contact_forces(state.theta), dtype=float)

    def _checked(self, x: np.ndarray | None, name: str) -> np.ndarray:
        if x is None:
            return np.zeros(self.n)
        arr = np.array(x, dtype=float).reshape(-1)
        if arr.shape != (self.n,) or not np.all(np.isfinite(arr)):
            raise DynamicsError(f"{name} must be {self.n} finite values, got {x!r}")
        return arr


# ====================================================================== quasi-static
class QuasiStaticStepper(Stepper):
    """Warm-started statics at each sample (exact unilateral contacts, the scene's loads at t)."""

    fidelity = "quasi_static"

    def __init__(self, dynamics: FingerDynamics) -> None:
        super().__init__(dynamics)
        if any(type(s) is not Constant for s in dynamics.load_signals):  # type: ignore[union-attr]
            raise DynamicsError(
                "the quasi-static stepper takes constant load signals (the motor is the input)"
            )
        self.problem, _ = dynamics.static_problem_at(0.0)
        loads, contacts, params, _ = self.problem.packed()
        self._table = loads.copy()
        self._contacts = contacts
        self._params = params
        self._nc = contacts.shape[0]
        ch = dynamics.chain
        self._chain = (ch.lengths, float(ch.base_offset), ch.stiffness)
        # no contact and a long chain: the O(N) Newton of chain_statics (docs/frem.md)
        self._structured = (
            ChainStatics(
                ch,
                self.problem.loads,
                rtol=self.problem.rtol,
                atol=self.problem.atol,
                max_iter=self.problem.max_iter,
                max_step=self.problem.max_step,
            )
            if self._nc == 0 and ch.n >= CROSSOVER
            else None
        )

    def _solve(
        self, tau: float, theta: np.ndarray, lam: np.ndarray, active: np.ndarray, t: float
    ) -> StepState:
        n, nc = self.n, self._nc
        if self._structured is not None:
            r = self._structured.solve(tau, theta0=theta)
            if r.success:
                return StepState(
                    t, r.theta, np.zeros(n), tau, True, "converged", lam, active, nsteps=r.nit
                )
        th, lm, ac = theta.copy(), lam.copy(), active.copy()
        self._table[0, 3] = tau
        st, nit, _, _ = _k.solve_static(
            *self._chain,
            self._table,
            self._contacts,
            1.0,
            th,
            lm,
            ac,
            self._params,
            np.empty(n),
            np.empty((nc, _k.INFO_COLS)),
            np.empty(n, dtype=np.bool_),
        )
        if st == _k.STATUS_CONVERGED:
            return StepState(t, th, np.zeros(n), tau, True, "converged", lm, ac, nsteps=int(nit))
        res = self.problem.solve(tau)  # cold, with load continuation
        return StepState(
            t,
            res.theta.copy(),
            np.zeros(n),
            tau,
            bool(res.success),
            res.message,
            res.multipliers.copy(),
            res.active.copy(),
            nsteps=int(nit + res.nit),
        )

    def start(
        self,
        t: float,
        motor_torque: float,
        theta0: np.ndarray | None = None,
        dtheta0: np.ndarray | None = None,
    ) -> StepState:
        return self._solve(
            float(motor_torque),
            self._checked(theta0, "theta0"),
            np.zeros(self._nc),
            np.zeros(self._nc, dtype=np.bool_),
            float(t),
        )

    def step(self, state: StepState, t: float, dt: float, motor_torque: float) -> StepState:
        return self._solve(
            float(motor_torque), state.theta, state.multipliers, state.active, t + dt
        )

    def contact_forces(self, state: StepState) -> np.ndarray:
        return state.multipliers.copy()


# ====================================================================== dynamic fidelities
class _Integrated(Stepper):
    """Shared part of the dynamic steppers: the scene recompiled with the motor as a ramp whose two
    knots each step rewrites (the torque linear over the sample interval), packed flat for
    :func:`.jit_dynamics.step_flat`."""

    model: int

    def __init__(
        self,
        dynamics: FingerDynamics,
        *,
        rtol: float = 1e-5,
        atol: float = 1e-9,
        rate_atol: float | None = None,
    ) -> None:
        super().__init__(dynamics)
        rate_atol = 1e3 * atol if rate_atol is None else rate_atol
        if not (rtol > 0 and atol > 0 and rate_atol > 0):
            raise DynamicsError("rtol, atol and rate_atol must be > 0")
        self.rtol, self.atol, self.rate_atol = float(rtol), float(atol), float(rate_atol)
        self._newton_tol = _jd.newton_tol(self.rtol)
        self.scene_dynamics = FingerDynamics(
            dynamics.chain,
            dynamics.inertia,
            dynamics.loads,
            _jd._as_any(Ramp(0.0, 1.0, 0.0, 0.0)),
            dynamics.load_signals,
        )
        self._init_model()

    def start(
        self,
        t: float,
        motor_torque: float,
        theta0: np.ndarray | None = None,
        dtheta0: np.ndarray | None = None,
    ) -> StepState:
        if theta0 is None:
            return _equilibrium_start(self, t, motor_torque)
        return StepState(
            float(t),
            self._checked(theta0, "theta0"),
            self._initial_rates(dtheta0),
            float(motor_torque),
        )

    def _initial_rates(self, dtheta0: np.ndarray | None) -> np.ndarray:
        """The model's initial rates (the inertia-free model has none of its own: 0)."""
        return np.zeros(self.n)

    @abstractmethod
    def _init_model(self) -> None:
        """Set the flat scene (``_fp``, ``_ip``), ``_bdiag``, ``_atol`` and ``_out``."""

    _fp: np.ndarray
    _ip: np.ndarray
    _y: np.ndarray  # the state run() continues from (the integrated system)
    _bdiag: np.ndarray
    _atol: np.ndarray
    _out: np.ndarray

    def _pack(
        self,
        scene: tuple[Any, ...] | None,
        body: Any,
        damping: np.ndarray,
        keep: np.ndarray,
        size: int,
    ) -> None:
        if scene is None:
            raise DynamicsError("the scene has loads or signals the compiled kernels do not take")
        self._fp, self._ip = _jd.pack_flat(scene, body, damping, keep)
        self._out = np.zeros(size + 5)

    def contact_forces(self, state: StepState) -> np.ndarray:
        """The penalty springs' forces [N] at ``state`` (compiled, on the packed scene)."""
        return np.asarray(self.readout(state)[0])

    def readout(self, state: StepState) -> tuple[np.ndarray, np.ndarray, float]:
        """Penalty forces [N], each contact's [gap, link, offset, px, py, nx, ny] (link 0-based)
        and max |tau_m e_1 + Q - K theta| [N m] over the whole chain at ``state`` (its own motor
        torque), compiled."""
        forces, info, fmax = _jd.readout(self._fp, self._ip, state.theta, state.motor_torque)
        return forces, info, max(float(fmax), self._distal_torque(state.theta))

    # ------------------------------------------------------------------ compiled read-out
    #: width of a read-out row (:meth:`run`): the N angles, then the columns ``jit_dynamics.ROW_*``
    @property
    def row_width(self) -> int:
        return self.n + _jd.ROW_EXTRA

    def load(self, state: StepState) -> None:
        """Make ``state`` the state :meth:`run` continues from."""
        self._theta[:] = state.theta
        self._y[:] = self._pack_state(state)
        self._ctl[2] = state.next_step
        self._ctl[3] = state.faccon
        self._ctl[4] = state.motor_torque

    def run(self, dts: np.ndarray, taus: np.ndarray, rows: np.ndarray) -> int:
        """Step from the loaded state over the intervals ``dts`` [s] (each ending at the torque
        ``taus[i]``) and read each sample out into ``rows[i]`` (:func:`.jit_dynamics.run_samples`:
        angles, fingertip, contact, residual, status, steps), in one compiled call; stops at the
        first failed interval.  Returns the number of intervals done."""
        return int(
            _jd.run_samples(
                self.model,
                self._fp,
                self._ip,
                self._rp,
                self._st,
                dts,
                taus,
                rows,
            )
        )

    def read(self, state: StepState, row: np.ndarray) -> None:
        """The read-out row of ``state`` (e.g. a restart), as :meth:`run` writes it."""
        _jd.read_row(self._fp, self._ip, self._rp, state.theta, state.motor_torque, row)

    def current(self, t: float) -> StepState:
        """The state :meth:`run` left, as a :class:`StepState` at time ``t``."""
        return StepState(
            float(t),
            self._theta.copy(),
            self._rates(),
            float(self._ctl[4]),
            next_step=float(self._ctl[2]),
            faccon=float(self._ctl[3]),
        )

    @abstractmethod
    def _pack_state(self, state: StepState) -> np.ndarray:
        """The integrated system's state vector of ``state``."""

    @abstractmethod
    def _rates(self) -> np.ndarray:
        """The joint rates of the state :meth:`run` left."""

    def _init_run(
        self, integrated: int, kd: np.ndarray, rate: np.ndarray, zero: np.ndarray
    ) -> None:
        ch = self.dynamics.chain
        self._rp = _jd.pack_readout(
            ch.lengths, float(ch.base_offset), integrated, kd, rate, zero, self._bdiag, self._atol
        )
        # the run state in one array (one argument per call): control, angles, integrated state
        self._st = np.zeros(_jd.ST_THETA + self.n + self._bdiag.size)
        self._st[: _jd.ST_THETA] = [self.rtol, self._newton_tol, 0.0, 1.0, 0.0]
        self._ctl = self._st[: _jd.ST_THETA]
        self._theta = self._st[_jd.ST_THETA : _jd.ST_THETA + self.n]
        self._y = self._st[_jd.ST_THETA + self.n :]

    def _distal_torque(self, theta: np.ndarray) -> float:
        """max |k_j theta_j| over the joints the packed scene leaves out (first-order: distal)."""
        return 0.0

    def _advance(self, y: np.ndarray, state: StepState, t: float, dt: float, tau: float) -> bool:
        """Integrate [t, t + dt] from y; the end state is ``_out[:y.size]``; True on success."""
        if not (dt > 0 and math.isfinite(dt)):
            raise DynamicsError(f"dt must be finite and > 0, got {dt!r}")
        _jd.step_flat(
            self.model,
            self._fp,
            self._ip,
            y,
            self._bdiag,
            t,
            dt,
            state.motor_torque,
            tau,
            self.rtol,
            self._atol,
            self._newton_tol,
            state.next_step,
            state.faccon,
            self._out,
        )
        return int(self._out[y.size + _jd.OUT_STATUS]) == _jd.OK

    def _finish(
        self, theta: np.ndarray, dtheta: np.ndarray, t: float, tau: float, ok: bool, size: int
    ) -> StepState:
        out = self._out
        msg = "converged" if ok else _jd.MESSAGES[int(out[size + _jd.OUT_STATUS])]
        return StepState(
            t,
            theta,
            dtheta,
            tau,
            ok,
            msg,
            next_step=float(out[size + _jd.OUT_NEXT]),
            faccon=float(out[size + _jd.OUT_FACCON]),
            nsteps=int(out[size + _jd.OUT_NSTEPS]),
        )


class FirstOrderStepper(_Integrated):
    """C theta' = tau_m e_1 + Q(theta) - K theta on the loaded joints, the distal ones closed."""

    fidelity = "first_order"
    model = _jd.MODEL_FIRST_ORDER

    def _init_model(self) -> None:
        full = self.scene_dynamics
        self.ns = full.last_loaded_link()
        sub = full.truncated(self.ns) if self.ns < full.n else full
        c, k = sub.chain.damping, sub.chain.stiffness
        free = [int(j) + 1 for j in np.flatnonzero((c == 0) & (k == 0))]
        if free:
            raise DynamicsError(
                f"the first-order model is ill-posed: joint(s) {free} have neither stiffness "
                "nor damping and carry a load (their angle is undetermined); use quasi_static "
                "or full_dynamics"
            )
        self._bdiag = np.ascontiguousarray(c, dtype=float)
        self._atol = np.full(self.ns, self.atol)
        packed = _jfo.compile_scene(sub)
        empty = np.zeros(0)
        self._pack(
            None if packed is None else packed.args,
            (empty,) * 5,
            empty,
            np.zeros(0, dtype=np.bool_),
            self.ns,
        )
        cd, kd = full.chain.damping[self.ns :], full.chain.stiffness[self.ns :]
        self._rate = np.divide(kd, cd, out=np.zeros_like(kd), where=cd > 0)
        self._zero = np.ascontiguousarray((cd == 0) & (kd > 0))
        self._kd = [float(v) for v in kd]
        self._init_run(self.ns, kd, self._rate, self._zero)

    def _pack_state(self, state: StepState) -> np.ndarray:
        return state.theta[: self.ns]

    def _rates(self) -> np.ndarray:
        return np.zeros(self.n)

    def _distal_torque(self, theta: np.ndarray) -> float:
        # a handful of joints: plain floats are cheaper than NumPy calls here
        return max(
            (abs(k * float(th)) for k, th in zip(self._kd, theta[self.ns :], strict=True)),
            default=0.0,
        )

    def step(self, state: StepState, t: float, dt: float, motor_torque: float) -> StepState:
        ns = self.ns
        ok = self._advance(np.ascontiguousarray(state.theta[:ns]), state, t, dt, motor_torque)
        theta = state.theta.copy()
        if ok:
            theta[:ns] = self._out[:ns]
            _jd.decay(theta, ns, self._rate, self._zero, dt)
        return self._finish(theta, np.zeros(self.n), t + dt, float(motor_torque), ok, ns)


class FullDynamicsStepper(_Integrated):
    """Eq. 27 with the inertia of every link; free hinges beyond every load held (``hinge``)."""

    fidelity = "full_dynamics"
    model = _jd.MODEL_FULL

    def __init__(
        self,
        dynamics: FingerDynamics,
        *,
        rtol: float = 1e-5,
        atol: float = 1e-9,
        rate_atol: float | None = None,
        hinge: str = "hold",
    ) -> None:
        self.hinge = hinge
        super().__init__(dynamics, rtol=rtol, atol=atol, rate_atol=rate_atol)

    def _init_model(self) -> None:
        fs = _jd.compile_full(self.scene_dynamics, hinge=self.hinge)
        n = self.n
        self._keep = np.ones(n, dtype=np.bool_) if fs is None else fs.keep
        self._pack(
            None if fs is None else fs.scene,
            None if fs is None else fs.body,
            np.zeros(0) if fs is None else fs.damping,
            self._keep,
            2 * n,
        )
        self._bdiag = np.ones(2 * n)
        self._atol = np.concatenate((np.full(n, self.atol), np.full(n, self.rate_atol)))
        self._init_run(n, np.zeros(0), np.zeros(0), np.zeros(0))
        self._ystep = np.zeros(2 * n)

    def _pack_state(self, state: StepState) -> np.ndarray:
        return np.concatenate((state.theta, state.dtheta))

    def _rates(self) -> np.ndarray:
        return self._y[self.n :].copy()

    def _initial_rates(self, dtheta0: np.ndarray | None) -> np.ndarray:
        dth = self._checked(dtheta0, "dtheta0")
        dth[~self._keep] = 0.0  # held joints do not move
        return dth

    def step(self, state: StepState, t: float, dt: float, motor_torque: float) -> StepState:
        n = self.n
        y = self._ystep
        y[:n] = state.theta
        y[n:] = state.dtheta
        ok = self._advance(y, state, t, dt, motor_torque)
        theta, dtheta = (
            (self._out[:n].copy(), self._out[n : 2 * n].copy())
            if ok
            else (state.theta, state.dtheta)
        )
        return self._finish(theta, dtheta, t + dt, float(motor_torque), ok, 2 * n)


def _equilibrium_start(stepper: Stepper, t: float, motor_torque: float) -> StepState:
    """At rest in the quasi-static equilibrium of the scene at ``t`` (exact contacts)."""
    problem, _ = stepper.dynamics.static_problem_at(float(t))
    res = problem.solve(float(motor_torque))
    theta = res.theta.copy() if res.success else np.full(stepper.n, np.nan)
    return StepState(
        float(t),
        theta,
        np.zeros(stepper.n),
        float(motor_torque),
        bool(res.success),
        "started at the quasi-static equilibrium"
        if res.success
        else f"start failed: {res.message}",
        nsteps=int(res.nit),
    )


def make_stepper(dynamics: FingerDynamics, fidelity: str, **options: Any) -> Stepper:
    """The stepper of ``fidelity`` ("quasi_static", "first_order", "full_dynamics") on ``dynamics``.

    Options (dynamic fidelities): ``rtol``, ``atol`` (angles, default 1e-5 / 1e-9 rad),
    ``rate_atol`` (rates, full model: default 1e3 atol, an angle error over a millisecond),
    ``hinge`` (full model).
    Penalty contacts of the scene are exact unilateral contacts in the quasi-static model.
    """
    if fidelity == "quasi_static":
        if options:
            raise DynamicsError(f"the quasi-static stepper takes no options, got {sorted(options)}")
        return QuasiStaticStepper(dynamics)
    if fidelity == "first_order":
        return FirstOrderStepper(dynamics, **options)
    if fidelity == "full_dynamics":
        return FullDynamicsStepper(dynamics, **options)
    raise DynamicsError(f"unknown fidelity {fidelity!r}; choose one of {FIDELITIES}")


def penalty_scene(
    chain: Any, loads: Any, *, penalty_stiffness: float, inertia: Any = None
) -> FingerDynamics:
    """A FingerDynamics for the steppers from a static scene: contacts become penalty springs."""
    items = []
    for ld in loads:
        if isinstance(ld, _loads.MotorTorque):
            continue  # the motor is the stepper's input
        items.append(
            _loads.PenaltyContact(ld, penalty_stiffness) if isinstance(ld, _loads.Contact) else ld
        )
    return FingerDynamics(chain, inertia, items)
