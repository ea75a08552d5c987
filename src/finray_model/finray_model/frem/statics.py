"""Quasi-static equilibrium of the FREM chain (paper eqs. 16-18, general N) with contacts.

Solves, for the relative joint angles theta (and one multiplier lam_c >= 0 per unilateral
contact),

    R(theta, lam) = K theta - tau_m e_1 - sum_loads Q(theta) - sum_c lam_c grad g_c(theta) = 0,
    g_c(theta) >= 0,  lam_c >= 0,  lam_c g_c = 0,

by Newton's method with the analytic tangent K - dQ/dtheta (the loads' geometric stiffness
included), a backtracking line search on 1/2 |R|^2, an active set for the contacts (an open
contact is never stepped through: the step is cut where it closes), load continuation when the
full-load Newton fails (or on request), and warm starts.  The compiled kernels doing this are in
:mod:`finray_model.frem.kernels`; this module validates, packs, runs continuation and reports.

Usage::

    problem = StaticProblem(Chain.paper(), [MotorTorque(0.4944), PlaneContact(5, 0.005, (0.048,
    0.0))]) res = problem.solve()                          # cold
    res = problem.solve(0.50, warm_start=res)      # 1 kHz path: new motor torque, warm start
    res.success, res.theta, res.contact_forces, res.residual_norm, res.nit, res.message

Zero-stiffness joints (the parabolic law's last joint): a joint with k_j = 0 whose distal part
carries no load has an indeterminate angle; the solver takes the limit k_j -> 0+, i.e. the
rest angle 0, and lists it in ``fixed_joints``.  A loaded zero-stiffness joint is a true hinge:
the distal load must have zero moment about it (a fixed-direction force aligns the distal links
with itself), and a follower force beyond such a hinge has no equilibrium: the result then says
so (``success`` False, message naming the joint).
See docs/frem.md.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, NamedTuple, cast

import numpy as np
from numpy.typing import ArrayLike

from . import kernels as _k
from .chain import Chain
from .errors import StaticsError
from .loads import (
    Contact,
    ContactPoint,
    FollowerForce,
    Load,
    MotorTorque,
    PenaltyContact,
)

__all__ = [
    "STATUS_MESSAGES",
    "EquilibriumResult",
    "PackedTables",
    "Stability",
    "StaticProblem",
    "solve_equilibrium",
]

STATUS_CONTINUATION = 6
STATUS_NO_EQUILIBRIUM = 7
STATUS_UNSTABLE = 8

STATUS_MESSAGES = {
    _k.STATUS_CONVERGED: "converged",
    _k.STATUS_MAX_ITER: "maximum number of Newton iterations reached",
    _k.STATUS_SINGULAR: "singular tangent (limit point, bifurcation or under-constrained chain)",
    _k.STATUS_LINE_SEARCH: (
        "line search could not reduce the residual "
        "(tolerance below round-off, or no equilibrium nearby)"
    ),
    _k.STATUS_ACTIVE_SET: "contact active set did not settle (cycling)",
    _k.STATUS_NOT_FINITE: "non-finite residual",
    STATUS_CONTINUATION: "load continuation failed: step became too small",
    STATUS_NO_EQUILIBRIUM: "no static equilibrium",
    STATUS_UNSTABLE: "converged to an unstable equilibrium and found no stable one",
}


#: what the compiled solver returns to :meth:`StaticProblem._kernel`'s callers: (theta, lam,
#: active, status, iterations, active-set switches, R, info, fixed, max |R|)
KernelOut = tuple[
    np.ndarray, np.ndarray, np.ndarray, int, int, int, np.ndarray, np.ndarray, np.ndarray, float
]


@functools.cache
def _ensure_compiled() -> None:
    """Compile (or load from numba's cache) the kernels once per process."""
    _k.warmup()


@dataclass(frozen=True)
class Stability:
    """Second-order information at an equilibrium (reduced to the closed contacts' tangent space).

    ``stable`` is True/False for conservative problems (positive definite reduced Hessian of the
    potential), None for non-conservative ones (follower loads: static analysis cannot decide
    between divergence and flutter); ``negative`` counts eigenvalues < 0 (real part).
    """

    eigenvalues: np.ndarray
    negative: int
    conservative: bool
    stable: bool | None
    mode: np.ndarray  # eigenvector (in theta) of the lowest eigenvalue

    @property
    def min_eigenvalue(self) -> float:
        return float(np.min(self.eigenvalues.real)) if self.eigenvalues.size else np.inf


@dataclass(eq=False)
class EquilibriumResult:
    """Outcome of a static solve (SciPy OptimizeResult style).

    Attributes:
        theta: relative joint angles theta_1..theta_N [rad] of the last iterate.
        success: True only if the tolerances were met (alias ``converged``).
        status: 0 converged; 1 max iterations; 2 singular tangent; 3 line search failed;
            4 active set cycling; 5 non-finite; 6 continuation failed; 7 no equilibrium;
            8 only an unstable equilibrium found (with ``require_stable``).
        message: human-readable reason.
        nit: Newton iterations (all continuation steps together).
        residual_norm: max_j |R_j| [N m] at ``theta``.
        fun: the residual vector R (N,) [N m].
        multipliers: contact force magnitudes lam_c [N] (0 for open contacts).
        active: which contacts are closed.
        gaps: contact gaps [m].
        fixed_joints: 1-based zero-stiffness joints with no distal load, held at the rest angle.
        load_factor: fraction of the loads reached (1.0 unless continuation failed).
        continuation_steps: number of load steps (0: direct solve).
        motor_torque: the motor torque used [N m].
        branch: for continuation solves, which equilibrium branch was followed (see ``Stability``).
    """

    theta: np.ndarray
    success: bool
    status: int
    message: str
    nit: int
    residual_norm: float
    fun: np.ndarray
    multipliers: np.ndarray
    active: np.ndarray
    load_factor: float
    continuation_steps: int
    motor_torque: float
    problem: StaticProblem = field(repr=False)
    _info: np.ndarray = field(repr=False)
    _fixed: np.ndarray = field(repr=False)
    branch: str = ""
    bifurcations: tuple[float, ...] = ()
    active_set_changes: int = 0

    @property
    def converged(self) -> bool:
        return self.success

    @property
    def gaps(self) -> np.ndarray:
        """Contact gaps [m] (> 0 open, ~0 closed)."""
        return self._info[:, 0].copy()

    @property
    def fixed_joints(self) -> tuple[int, ...]:
        """1-based zero-stiffness joints with no distal load, held at the rest angle (k -> 0+)."""
        return tuple(int(j) + 1 for j in np.flatnonzero(self._fixed))

    @property
    def in_contact(self) -> bool:
        """Any unilateral contact closed with a positive force."""
        return bool(np.any(self.active & (self.multipliers > 0)))

    @property
    def x(self) -> np.ndarray:
        return self.theta

    @cached_property
    def contact_points(self) -> list[ContactPoint]:
        """Per contact: 1-based link, offset [m], point [m], normal n, gap [m]."""
        out = []
        for row in self._info:
            out.append(
                ContactPoint(
                    int(row[1]) + 1, float(row[2]), row[3:5].copy(), row[5:7].copy(), float(row[0])
                )
            )
        return out

    @cached_property
    def contact_forces(self) -> np.ndarray:
        """Force each contact applies to the finger, lam_c n_c, shape (nc, 2) [N]."""
        if self._info.shape[0] == 0:
            return np.zeros((0, 2))
        return np.asarray(self.multipliers[:, None] * self._info[:, 5:7])

    @cached_property
    def joint_positions(self) -> np.ndarray:
        """Joint and fingertip positions (N+1, 2) [m]."""
        return np.asarray(self.problem.chain.joint_positions(self.theta))

    @property
    def fingertip(self) -> np.ndarray:
        """Fingertip position (2,) [m]."""
        return np.asarray(self.joint_positions[-1])

    def stability(self) -> Stability:
        """Eigen-analysis of the reduced tangent at this state (computed on demand)."""
        return self.problem.stability(
            self.theta,
            self.multipliers,
            self.active,
            self.load_factor,
            motor_torque=self.motor_torque,
        )

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (SI units, 1-based link numbers)."""
        cps = self.contact_points
        return {
            "success": bool(self.success),
            "status": int(self.status),
            "message": self.message,
            "nit": int(self.nit),
            "residual_norm": float(self.residual_norm),
            "theta": [float(v) for v in self.theta],
            "fingertip": [float(v) for v in self.fingertip],
            "motor_torque": float(self.motor_torque),
            "fixed_joints": list(self.fixed_joints),
            "load_factor": float(self.load_factor),
            "continuation_steps": int(self.continuation_steps),
            "branch": self.branch,
            "bifurcations": [float(b) for b in self.bifurcations],
            "contacts": [
                {
                    "active": bool(a),
                    "force_magnitude": float(m),
                    "force": [float(v) for v in f],
                    "link": cp.link,
                    "offset": cp.offset,
                    "point": [float(v) for v in cp.point],
                    "normal": [float(v) for v in cp.normal],
                    "gap": cp.gap,
                }
                for a, m, f, cp in zip(
                    self.active, self.multipliers, self.contact_forces, cps, strict=False
                )
            ],
        }


def _positive(name: str, value: float, allow_zero: bool = False) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise StaticsError(
            f"{name} must be a finite {'non-negative' if allow_zero else 'positive'} number, got "
            f"{value!r}"
        )
    return v


class PackedTables(NamedTuple):
    """A :class:`StaticProblem`'s packed tables, as its compiled kernels take them (do not modify).

    Attributes:
        loads: load table (row 0 the motor torque; columns as in :mod:`.kernels`).
        contacts: contact table (one row per unilateral contact).
        params: solver parameters [rtol, atol, gap_tol, max_iter, max_step, max_active_set_changes].
        no_equilibrium: why no equilibrium exists for any motor torque, or None.
    """

    loads: np.ndarray
    contacts: np.ndarray
    params: np.ndarray
    no_equilibrium: str | None


class StaticProblem:
    """A chain with its loads and contacts, packed once; ``solve`` many times (warm starts).

    Args:
        chain: the FREM chain (geometry and joint stiffness).
        loads: applied loads (:class:`MotorTorque`, :class:`JointTorque`, :class:`FixedForce`,
            :class:`FollowerForce`) and unilateral contacts (:class:`PlaneContact`,
            :class:`SphereContact`); motor torques are summed into the motor torque.
        rtol: residual tolerance relative to the largest joint torque in play.
        atol: absolute residual floor [N m].
        gap_tol: tolerance on closed contacts' gaps (and on penetration of open ones) [m].
        max_iter: Newton iterations allowed per solve (per load step under continuation).
        max_step: largest joint-angle change per Newton step [rad].
        max_active_set_changes: contact open/close switches allowed per solve.

    ``solve`` never modifies the packed tables, so one problem may be solved from several
    threads (each call works on its own arrays).
    """

    def __init__(
        self,
        chain: Chain,
        loads: Iterable[Load | Contact] = (),
        *,
        rtol: float = 1e-10,
        atol: float = 1e-12,
        gap_tol: float = 1e-12,
        max_iter: int = 100,
        max_step: float = 0.5,
        max_active_set_changes: int = 8,
    ) -> None:
        if not isinstance(chain, Chain):
            raise StaticsError(f"chain must be a Chain, got {type(chain).__name__}")
        self.chain = chain
        self.rtol = _positive("rtol", rtol)
        self.atol = _positive("atol", atol, allow_zero=True)
        self.gap_tol = _positive("gap_tol", gap_tol)
        self.max_step = _positive("max_step", max_step)
        if int(max_iter) < 1:
            raise StaticsError(f"max_iter must be >= 1, got {max_iter}")
        self.max_iter = int(max_iter)
        self.max_active_set_changes = int(max_active_set_changes)
        rows = [np.array([_k.LOAD_JOINT_TORQUE, 0, 0.0, 0.0, 0.0, 0.0])]  # row 0: the motor
        crows = []
        self.loads: list[Load] = []
        self.contacts: list[Contact] = []
        motor = 0.0
        for ld in loads:
            if isinstance(ld, PenaltyContact):
                raise StaticsError(
                    "PenaltyContact is for the dynamics; give the static solver the Contact itself"
                )
            if isinstance(ld, MotorTorque):
                motor += ld.torque
                self.loads.append(ld)
            elif isinstance(ld, Load):
                rows.append(ld.row(chain))
                self.loads.append(ld)
            elif isinstance(ld, Contact):
                crows.append(ld.row(chain))
                self.contacts.append(ld)
            else:
                raise StaticsError(f"not a load or contact: {ld!r}")
        self.motor_torque = motor
        self._loads = np.ascontiguousarray(np.array(rows, dtype=float))
        self._loads[0, 3] = motor
        self._contacts = np.ascontiguousarray(
            np.array(crows, dtype=float).reshape(-1, _k.CONTACT_COLS)
        )
        self._nc = len(self.contacts)
        self.conservative = all(ld.conservative for ld in self.loads)
        self._params = np.array(
            [
                self.rtol,
                self.atol,
                self.gap_tol,
                self.max_iter,
                self.max_step,
                self.max_active_set_changes,
            ],
            dtype=float,
        )
        self._no_equilibrium = self._hinge_check()
        # a coupled chain's dense K and motor vector beyond e_1 (kernels.assemble); empty: diagonal
        self._kc = (
            _k.NO_COUPLING
            if chain.stiffness_matrix is None
            else np.ascontiguousarray(chain.stiffness_matrix)
        )
        self._mv = _k.NO_MOTOR_VECTOR
        if chain.motor_vector is not None:
            self._mv = np.ascontiguousarray(chain.motor_vector - np.eye(chain.n)[0])
            if chain.stiffness_matrix is None:  # the kernels apply b with a dense K
                self._kc = np.ascontiguousarray(np.diag(chain.stiffness))
        self._zero_theta = np.zeros(chain.n)
        self._zero_lam = np.zeros(self._nc)
        self._no_active = np.zeros(self._nc, dtype=np.bool_)
        _ensure_compiled()

    def packed(self) -> PackedTables:
        """The packed load and contact tables and solver parameters (shared, not copies: callers
        that change the motor torque copy ``loads`` first) and the no-equilibrium diagnosis."""
        return PackedTables(self._loads, self._contacts, self._params, self._no_equilibrium)

    # ------------------------------------------------------------------ evaluation
    def _motor(self, motor_torque: float | None) -> float:
        """The motor torque of a solve: the problem's, or ``motor_torque`` (checked finite)."""
        if motor_torque is None:
            return float(self.motor_torque)
        tau = float(motor_torque)
        if not math.isfinite(tau):
            raise StaticsError(f"motor torque must be finite, got {motor_torque!r}")
        return tau

    def _table(self, motor_torque: float | None) -> np.ndarray:
        if motor_torque is None:
            return self._loads
        tau = float(motor_torque)
        if not np.isfinite(tau):
            raise StaticsError(f"motor torque must be finite, got {motor_torque!r}")
        table = self._loads.copy()
        table[0, 3] = tau
        return table

    def residual(
        self,
        theta: ArrayLike,
        multipliers: ArrayLike | None = None,
        active: ArrayLike | None = None,
        load_factor: float = 1.0,
        *,
        motor_torque: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """R (N,), tangent dR/dtheta (N, N), contact gradients G (nc, N) and gaps (nc,) at a state.

        Closed contacts (``active``, default: those with a non-zero multiplier) add
        lam_c grad g_c to the generalised forces and lam_c hess g_c to their derivative.
        """
        th = np.ascontiguousarray(theta, dtype=float)
        if th.shape != (self.chain.n,) or not np.all(np.isfinite(th)):
            raise StaticsError(f"theta must be {self.chain.n} finite values, got {theta!r}")
        lam = (
            self._zero_lam
            if multipliers is None
            else np.ascontiguousarray(multipliers, dtype=float)
        )
        if lam.shape != (self._nc,):
            raise StaticsError(f"multipliers must have shape ({self._nc},), got {lam.shape}")
        act = (lam != 0.0) if active is None else np.ascontiguousarray(active, dtype=np.bool_)
        R, _Q, T, G, info = _k.residual_and_tangent_coupled(
            self.chain.lengths,
            self.chain.base_offset,
            self.chain.stiffness,
            self._kc,
            self._mv,
            self._table(motor_torque),
            self._contacts,
            float(load_factor),
            th,
            lam,
            act,
        )
        return R, T, G, info[:, 0].copy()

    def stability(
        self,
        theta: ArrayLike,
        multipliers: ArrayLike | None = None,
        active: ArrayLike | None = None,
        load_factor: float = 1.0,
        *,
        motor_torque: float | None = None,
    ) -> Stability:
        """Eigenvalues of the tangent reduced to free joints and the closed contacts' tangent
        space."""
        lam = self._zero_lam if multipliers is None else np.asarray(multipliers, dtype=float)
        act = (lam != 0.0) if active is None else np.asarray(active, dtype=bool)
        _, T, G, _ = self.residual(theta, lam, act, load_factor, motor_torque=motor_torque)
        n = self.chain.n
        free = np.ones(n, dtype=bool)
        k = self.chain.stiffness
        for j in range(n):  # zero-stiffness joints with nothing beyond them: k -> 0+ limit, skip
            if k[j] == 0 and not T[j].any() and not T[:, j].any() and not G[act][:, j].any():
                free[j] = False
        Z = np.eye(n)[:, free]
        Ga = G[act][:, free] if act.any() else np.zeros((0, free.sum()))
        if Ga.shape[0]:
            _, s, vt = np.linalg.svd(Ga)
            rank = int((s > 1e-12 * max(1.0, s.max())).sum())
            Z = Z @ vt[rank:].T
        Tr = Z.T @ T @ Z
        conservative = self.conservative
        if conservative:
            w, v = np.linalg.eigh(0.5 * (Tr + Tr.T))
        else:
            w, v = np.linalg.eig(Tr)
            order = np.argsort(w.real)
            w, v = w[order], v[:, order]
        scale = max(1e-300, float(np.abs(k).max()))
        negative = int((w.real < -1e-10 * scale).sum())
        mode = (Z @ v[:, 0]).real if w.size else np.zeros(n)
        stable = (negative == 0 and bool(w.size == 0 or w.real.min() > 0)) if conservative else None
        return Stability(w, negative, conservative, stable, mode)

    # ------------------------------------------------------------------ solving
    def _kernel(
        self, tau: float, lf: float, theta: np.ndarray, lam: np.ndarray, active: np.ndarray
    ) -> KernelOut:
        """Run the compiled solver at motor torque ``tau`` on copies of the start state; returns
        (theta, lam, active, status, nit, switches, R, info, fixed, max |R|)."""
        n = self.chain.n
        table = self._loads.copy()
        table[0, 3] = tau
        theta = theta.copy()
        lam = lam.copy()
        active = active.copy()
        R = np.empty(n)
        info = np.empty((self._nc, _k.INFO_COLS))
        fixed = np.empty(n, dtype=np.bool_)
        st, nit, sw, rn = _k.solve_static_coupled(
            self.chain.lengths,
            self.chain.base_offset,
            self.chain.stiffness,
            self._kc,
            self._mv,
            table,
            self._contacts,
            lf,
            theta,
            lam,
            active,
            self._params,
            R,
            info,
            fixed,
        )
        return theta, lam, active, st, nit, sw, R, info, fixed, rn

    def _result(
        self,
        out: KernelOut,
        tau: float,
        lf: float,
        steps: int,
        nit_total: int | None = None,
        status: int | None = None,
        branch: str = "",
        bif: Iterable[float] = (),
        extra: str = "",
    ) -> EquilibriumResult:
        theta, lam, active, st, nit, switches, R, info, fixed, rn = out
        if status is not None:
            st = status
        ok = st == 0
        msg = STATUS_MESSAGES.get(st, "unknown status")
        if st == STATUS_NO_EQUILIBRIUM:
            msg = f"{msg}: {extra}"
        else:
            if not ok:
                msg = self._diagnose(msg, theta, R)
            if extra:
                msg = f"{msg}; {extra}"
        return EquilibriumResult(
            theta,
            ok,
            st,
            msg,
            nit if nit_total is None else nit_total,
            rn,
            R,
            lam,
            active,
            lf,
            steps,
            tau,
            self,
            info,
            fixed,
            branch,
            tuple(bif),
            switches,
        )

    def _diagnose(self, msg: str, theta: np.ndarray, R: np.ndarray) -> str:
        k = self.chain.stiffness
        if R.size == 0 or not np.all(np.isfinite(R)):
            return msg
        j = int(np.argmax(np.abs(R)))
        if k[j] == 0 and any(
            isinstance(ld, FollowerForce) and ld.magnitude != 0 and ld.link >= j + 1
            for ld in self.loads
        ):
            return (
                f"no static equilibrium: joint {j + 1} has zero stiffness and the follower force "
                f"beyond it keeps a moment of {R[j]:.3g} N m about it ({msg})"
            )
        if k[j] == 0:
            return (
                f"{msg}; largest residual {R[j]:.3g} N m at zero-stiffness joint {j + 1} "
                "(a free hinge)"
            )
        return f"{msg}; largest residual {R[j]:.3g} N m at joint {j + 1}"

    def solve(
        self,
        motor_torque: float | None = None,
        *,
        theta0: ArrayLike | None = None,
        multipliers0: ArrayLike | None = None,
        active0: ArrayLike | None = None,
        warm_start: EquilibriumResult | None = None,
        continuation: bool | str = "auto",
        branch: str = "follow",
        initial_steps: int = 8,
        min_step: float = 1e-4,
        require_stable: bool = False,
    ) -> EquilibriumResult:
        """Solve for the equilibrium.

        Args:
            motor_torque: motor torque on joint 1 [N m]; default: the sum of the MotorTorque loads.
            theta0: start configuration (default: straight, theta = 0).
            multipliers0, active0: start contact multipliers / closed set.
            warm_start: a previous result: its theta, multipliers and active set are the start.
            continuation: "auto" (direct Newton first, load continuation from the rest state if
                that fails), True (always continue from the rest state, tracking the branch) or
                False (never).
            branch: under continuation, "follow" the branch continuously connected to the rest
                state (reporting its stability and any bifurcation crossed) or "stable": at a
                bifurcation of a conservative problem switch to a stable branch by perturbing along
                the critical mode.
            initial_steps: first continuation step is 1/initial_steps of the load.
            min_step: smallest load-factor step before continuation gives up.
            require_stable: conservative problems only: if the equilibrium found is unstable
                (e.g. a warm start across a load reversal landed on another branch), continue from
                the rest state with ``branch="stable"``; if no stable equilibrium is found the
                result has ``success`` False and status 8.  Costs an eigen-analysis per solve.
        """
        tau = self._motor(motor_torque)
        if warm_start is not None:  # the hot path: arrays we produced ourselves
            if warm_start.problem is not self and (
                warm_start.theta.shape != (self.chain.n,)
                or warm_start.multipliers.shape != (self._nc,)
            ):
                raise StaticsError("warm_start comes from a problem of a different size")
            theta, lam, active = warm_start.theta, warm_start.multipliers, warm_start.active
        else:
            theta, lam, active = self._start(theta0, multipliers0, active0)
        if require_stable and self.conservative:
            res = self.solve(
                motor_torque,
                theta0=theta,
                multipliers0=lam,
                active0=active,
                continuation=continuation,
                branch=branch,
                initial_steps=initial_steps,
                min_step=min_step,
            )
            if not res.success or res.stability().stable:
                return res
            alt = self._continuation(tau, "stable", initial_steps, min_step, res.nit)
            if alt.success and alt.stability().stable:
                alt.message += (
                    "; the first equilibrium found was unstable: "
                    "continued from rest onto a stable branch"
                )
                return alt
            res.success = False
            res.status = STATUS_UNSTABLE
            res.message = (
                f"{STATUS_MESSAGES[STATUS_UNSTABLE]} (branch: {res.branch or 'direct solve'})"
            )
            return res
        if continuation == "auto" and branch == "follow" and self._no_equilibrium is None:
            out = self._kernel(tau, 1.0, theta, lam, active)
            if out[3] == 0:
                return self._result(out, tau, 1.0, 0)
            return self._continuation(tau, branch, initial_steps, min_step, out[4], fallback=out)
        if branch not in ("follow", "stable"):
            raise StaticsError(f"branch must be 'follow' or 'stable', got {branch!r}")
        if continuation not in ("auto", True, False):
            raise StaticsError(f"continuation must be 'auto', True or False, got {continuation!r}")
        if self._no_equilibrium is not None:
            out = self._kernel(tau, 1.0, theta, lam, active)
            return self._result(
                out, tau, 1.0, 0, status=STATUS_NO_EQUILIBRIUM, extra=self._no_equilibrium
            )
        if continuation is not True:
            out = self._kernel(tau, 1.0, theta, lam, active)
            if out[3] == 0 or continuation is False:
                return self._result(out, tau, 1.0, 0)
            return self._continuation(tau, branch, initial_steps, min_step, out[4], fallback=out)
        return self._continuation(tau, branch, initial_steps, min_step, 0)

    def _start(
        self,
        theta0: ArrayLike | None,
        multipliers0: ArrayLike | None,
        active0: ArrayLike | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n, nc = self.chain.n, self._nc
        theta = self._zero_theta if theta0 is None else np.asarray(theta0, dtype=float)
        lam = self._zero_lam if multipliers0 is None else np.asarray(multipliers0, dtype=float)
        if active0 is None:
            active = self._no_active if multipliers0 is None else (lam > 0)
        else:
            active = np.asarray(active0, dtype=np.bool_)
        if theta.shape != (n,) or not np.all(np.isfinite(theta)):
            raise StaticsError(f"theta0 must be {n} finite values, got {theta0!r}")
        if lam.shape != (nc,) or active.shape != (nc,) or not np.all(np.isfinite(lam)):
            raise StaticsError(
                f"multipliers0/active0 must have {nc} finite entries (one per contact)"
            )
        return (
            np.ascontiguousarray(theta),
            np.ascontiguousarray(lam),
            np.ascontiguousarray(active),
        )

    def _hinge_check(self) -> str | None:
        """Structural test: a zero-stiffness joint j whose distal part carries only follower forces
        on link j itself (no contact can reach it) feels the constant moment sum F s: if that is
        non-zero, no configuration is in equilibrium."""
        k = self.chain.stiffness
        for j in np.flatnonzero(k == 0) + 1:  # 1-based
            distal = [ld for ld in self.loads if getattr(ld, "link", getattr(ld, "joint", 0)) >= j]
            if not distal or not all(
                isinstance(ld, FollowerForce) and ld.link == j for ld in distal
            ):
                continue
            if any(not hasattr(c, "link") or c.link >= j for c in self.contacts):
                continue
            # every distal load is a FollowerForce (checked above)
            followers = [cast(FollowerForce, ld) for ld in distal]
            moment = sum(ld.magnitude * ld.offset for ld in followers)
            if moment != 0:
                return (
                    f"joint {j} has zero stiffness (a free hinge) and the follower force on link "
                    f"{j} keeps a moment of {moment:.4g} N m about it whatever the angle"
                )
        return None

    def _continuation(
        self,
        tau: float,
        branch: str,
        initial_steps: int,
        min_step: float,
        nit0: int,
        fallback: KernelOut | None = None,
    ) -> EquilibriumResult:
        """Load continuation 0 -> 1 from the rest state, adaptive steps, branch tracking."""
        out = self._kernel(tau, 0.0, self._zero_theta, self._zero_lam, self._no_active)
        nit = nit0 + out[4]
        if out[3] != 0:
            return self._result(
                out, tau, 0.0, 0, nit, extra="could not find the unloaded rest state"
            )
        track = self.conservative
        lf, ds, steps = 0.0, 1.0 / max(1, int(initial_steps)), 0
        neg_prev = 0
        bif: list[float] = []
        switched = False
        last = out
        direct = (
            ""
            if fallback is None
            else f"direct Newton failed ({STATUS_MESSAGES.get(fallback[3])}); "
        )
        while lf < 1.0:
            target = min(1.0, lf + ds)
            trial = self._kernel(tau, target, last[0], last[1], last[2])
            nit += trial[4]
            if trial[3] != 0:
                ds *= 0.5
                if ds < min_step:
                    return self._result(
                        trial,
                        tau,
                        lf,
                        steps,
                        nit,
                        status=STATUS_CONTINUATION,
                        branch=self._branch_name(neg_prev, switched) if track else "",
                        bif=bif,
                        extra=f"{direct}stuck at load factor {lf:.4g} "
                        f"({STATUS_MESSAGES.get(trial[3])})",
                    )
                continue
            steps += 1
            if track:
                stab = self.stability(trial[0], trial[1], trial[2], target, motor_torque=tau)
                if stab.negative > neg_prev:
                    where, extra_nit = self._locate_bifurcation(tau, lf, last, target, neg_prev)
                    nit += extra_nit
                    bif.append(where)
                    if branch == "stable":
                        alt = self._switch_branch(target, trial, stab, tau)
                        if alt is not None:
                            trial, stab = alt
                            nit += trial[4]
                            switched = True
                neg_prev = stab.negative
            lf, last = target, trial
            if trial[4] <= 4:
                ds = min(2.0 * ds, 0.25)
        return self._result(
            last,
            tau,
            1.0,
            steps,
            nit,
            branch=self._branch_name(neg_prev, switched)
            if track
            else "non-conservative: stability not assessed",
            bif=bif,
        )

    def _locate_bifurcation(
        self,
        tau: float,
        lo: float,
        lo_state: KernelOut,
        hi: float,
        neg_lo: int,
        rel_tol: float = 1e-6,
    ) -> tuple[float, int]:
        """Bisect the load factor where the branch's count of negative eigenvalues rises."""
        nit = 0
        state = lo_state
        while hi - lo > rel_tol * max(hi, 1e-12):
            mid = 0.5 * (lo + hi)
            trial = self._kernel(tau, mid, state[0], state[1], state[2])
            nit += trial[4]
            if trial[3] != 0:
                break
            if (
                self.stability(trial[0], trial[1], trial[2], mid, motor_torque=tau).negative
                > neg_lo
            ):
                hi = mid
            else:
                lo, state = mid, trial
        return 0.5 * (lo + hi), nit

    @staticmethod
    def _branch_name(negative: int, switched: bool) -> str:
        base = "stable" if negative == 0 else f"unstable (index {negative})"
        return base + (
            ", switched at a bifurcation" if switched else ", continuous from the rest state"
        )

    def _switch_branch(
        self, lf: float, trial: KernelOut, stab: Stability, tau: float
    ) -> tuple[KernelOut, Stability] | None:
        """Perturb along the critical mode(s) and re-solve; keep a state with fewer unstable
        modes."""
        mode = stab.mode / max(1e-300, np.abs(stab.mode).max())
        best = None
        for amp in (0.3, 0.1, 1.0):
            for sign in (1.0, -1.0):
                th = trial[0] + sign * amp * mode
                alt = self._kernel(tau, lf, th, trial[1], trial[2])
                if alt[3] != _k.STATUS_CONVERGED:
                    continue
                s2 = self.stability(alt[0], alt[1], alt[2], lf, motor_torque=tau)
                if s2.negative < stab.negative and (best is None or s2.negative < best[1].negative):
                    best = (alt, s2)
            if best is not None and best[1].negative == 0:
                break
        return best


def solve_equilibrium(
    chain: Chain, loads: Sequence[Load | Contact] = (), **kwargs: Any
) -> EquilibriumResult:
    """One-shot :meth:`StaticProblem.solve`; solver options (rtol, atol, gap_tol, max_iter,
    max_step) go to the problem, the rest (motor_torque, theta0, warm_start, continuation, ...) to
    solve."""
    popts = {
        k: kwargs.pop(k)
        for k in ("rtol", "atol", "gap_tol", "max_iter", "max_step", "max_active_set_changes")
        if k in kwargs
    }
    return StaticProblem(chain, loads, **popts).solve(**kwargs)
