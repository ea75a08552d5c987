"""O(N) statics of the serial chain: residual, tangent products, Newton step without N x N matrices.

The equilibrium R(theta) = K theta - Q(theta) = 0 (eqs. 16-18, motor on joint 1) of
:mod:`.statics`, for applied loads (motor and joint torques, fixed-direction and follower forces;
unilateral contacts stay with the active-set solver of :mod:`.kernels`), solved with the structure
of the serial chain (docs/frem.md, "O(N) statics"):

- in absolute angles phi = L theta (L lower-triangular ones) a load's generalised force is a
  suffix sum, Q = L^T q with q_t = l_t u(phi_t) x f (eq. 24) - the per-link moment of the force;
- its derivative is L^T A L with A = diag(D) (fixed forces: D_t = -l_t u(phi_t) . f) plus one
  rank-one column per follower force (A e_L += -d, d_t = -F l_t sin(phi_t - phi_L));
- so the Newton system T delta = -R, T = K - L^T A L, becomes, for psi = L delta,
  (L^-T K L^-1 - A) psi = -L^-T R: a tridiagonal matrix (the spring chain, k_i + k_{i+1} on the
  diagonal, -k_{i+1} beside it) minus diag(D), minus p rank-one terms (p followers), solved by
  the Thomas algorithm and the Sherman-Morrison-Woodbury formula in O(N p); delta = L^-1 psi.

Joints beyond the last loaded link carry nothing: they rest at 0 (the limit k -> 0+ for
zero-stiffness ones, as :mod:`.statics` takes it).  Newton with a backtracking line search on
1/2 |R|^2 and a step limit, the same convergence test as the dense solver.
"""

# The numba kernels take positional, unannotated arrays (numba types them at the call):
# mypy: disable-error-code="no-untyped-def, no-untyped-call"
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from . import kernels as _k
from .chain import Chain
from .compiled import compiled
from .errors import StaticsError
from .loads import Contact, Load, MotorTorque, PenaltyContact
from .statics import STATUS_MESSAGES

__all__ = ["CROSSOVER", "ChainStatics", "ChainStaticsResult", "residual", "tangent_product"]

#: From this N on the structured Newton beats the dense kernel on a warm solve (benchmark
#: bench_dynamics_compiled.py, section 3; below it both cost about the same).
CROSSOVER = 16


@compiled
def _evaluate(lengths, k, loads, theta, nact, tangent, R, Q, D, U, ulink):
    """R = K theta - Q and (``tangent``) D, the follower columns U (p, N) and links; returns p."""
    n = lengths.size
    phi = np.empty(n)
    cs = np.empty(n)
    sn = np.empty(n)
    acc = 0.0
    for i in range(n):
        acc += theta[i]
        phi[i] = acc
        cs[i] = math.cos(acc)
        sn[i] = math.sin(acc)
    q = np.zeros(n)
    jt = np.zeros(n)
    for i in range(n):
        D[i] = 0.0
    p = 0
    for r in range(loads.shape[0]):
        code = int(loads[r, 0])
        link = int(loads[r, 1])
        off = loads[r, 2]
        if code == _k.LOAD_JOINT_TORQUE:
            jt[link] += loads[r, 3]
        elif code == _k.LOAD_FIXED_FORCE:
            fx = loads[r, 3]
            fy = loads[r, 4]
            for t in range(link + 1):
                lt = off if t == link else lengths[t]
                q[t] += lt * (cs[t] * fy - sn[t] * fx)  # eq. 24: l_t u_t x f
                if tangent:
                    D[t] -= lt * (cs[t] * fx + sn[t] * fy)
        else:  # follower force F along z x u(phi_L)
            f = loads[r, 3]
            pl = phi[link]
            if tangent:
                for t in range(n):
                    U[p, t] = 0.0
                ulink[p] = link
            for t in range(link + 1):
                lt = off if t == link else lengths[t]
                q[t] += f * lt * math.cos(phi[t] - pl)
                if tangent and t < link:
                    d = -f * lt * math.sin(phi[t] - pl)
                    D[t] += d
                    U[p, t] = -d
            if tangent:
                p += 1
    acc = 0.0
    for i in range(n - 1, -1, -1):
        acc += q[i]
        Q[i] = acc + jt[i]
        R[i] = k[i] * theta[i] - Q[i] if i < nact else 0.0
    return p


@compiled
def _tridiag_factor(k, D, nact):
    """LU of the tridiagonal L^-T K L^-1 - diag(D) on the first ``nact`` joints (no pivoting)."""
    diag = np.empty(nact)
    lower = np.empty(nact)  # multipliers l_i (row i, column i-1)
    for i in range(nact):
        kn = k[i + 1] if i + 1 < nact else 0.0
        diag[i] = k[i] + kn - D[i]
    upper = np.empty(nact)
    for i in range(nact - 1):
        upper[i] = -k[i + 1]
    ok = True
    for i in range(nact):
        if i > 0:
            lower[i] = -k[i] / diag[i - 1]
            diag[i] -= lower[i] * upper[i - 1]
        if not (abs(diag[i]) > 1e-300) or not math.isfinite(diag[i]):
            ok = False
    return diag, lower, upper, ok


@compiled
def _tridiag_solve(diag, lower, upper, b):
    n = diag.size
    x = b.copy()
    for i in range(1, n):
        x[i] -= lower[i] * x[i - 1]
    x[n - 1] /= diag[n - 1]
    for i in range(n - 2, -1, -1):
        x[i] = (x[i] - upper[i] * x[i + 1]) / diag[i]
    return x


@compiled
def _newton_step(k, R, D, U, ulink, p, nact):
    """delta with T delta = -R (T = K - L^T A L) in O(N p); returns (delta, ok)."""
    diag, lower, upper, ok = _tridiag_factor(k, D, nact)
    delta = np.zeros(k.size)
    if not ok:
        return delta, False
    b = np.empty(nact)  # -L^-T R
    for i in range(nact):
        b[i] = -(R[i] - (R[i + 1] if i + 1 < nact else 0.0))
    psi = _tridiag_solve(diag, lower, upper, b)
    if p > 0:  # Woodbury: (B - U E^T)^-1 b = y + Z (I - E^T Z)^-1 E^T y, Z = B^-1 U
        z = np.empty((p, nact))
        for f in range(p):
            z[f] = _tridiag_solve(diag, lower, upper, U[f, :nact].copy())
        cap = np.empty((p, p))
        rhs = np.empty(p)
        for f in range(p):
            rhs[f] = psi[ulink[f]]
            for g in range(p):
                cap[f, g] = (1.0 if f == g else 0.0) - z[g, ulink[f]]
        w, good = _k.lu_solve(cap, rhs)
        if not good:
            return delta, False
        for g in range(p):
            for i in range(nact):
                psi[i] += z[g, i] * w[g]
    prev = 0.0
    for i in range(nact):
        delta[i] = psi[i] - prev  # delta = L^-1 psi
        prev = psi[i]
    return delta, True


@compiled
def solve(lengths, k, loads, theta, nact, rtol, atol, max_iter, max_step):
    """Newton with line search from ``theta`` (in place); returns (status, iterations, max |R|)."""
    n = lengths.size
    R = np.empty(n)
    Q = np.empty(n)
    D = np.empty(n)
    nfol = 0
    for r in range(loads.shape[0]):
        if int(loads[r, 0]) == _k.LOAD_FOLLOWER:
            nfol += 1
    U = np.zeros((nfol, n))
    ulink = np.zeros(nfol, dtype=np.int64)
    Rt = np.empty(n)
    Qt = np.empty(n)
    Dt = np.empty(n)
    Ut = np.zeros((nfol, n))
    ut = np.zeros(nfol, dtype=np.int64)
    trial = np.empty(n)
    for j in range(nact, n):
        theta[j] = 0.0
    yes = n >= 0
    no = n < 0
    p = _evaluate(lengths, k, loads, theta, nact, yes, R, Q, D, U, ulink)
    for it in range(max_iter + 1):
        scale = 0.0
        rmax = 0.0
        merit = 0.0
        for j in range(nact):
            scale = max(scale, abs(k[j] * theta[j]), abs(Q[j]))
            rmax = max(rmax, abs(R[j]))
            merit += R[j] * R[j]
        if not math.isfinite(rmax):
            return _k.STATUS_NOT_FINITE, it, rmax
        if rmax <= atol + rtol * scale:
            return _k.STATUS_CONVERGED, it, rmax
        if it == max_iter:
            return _k.STATUS_MAX_ITER, it, rmax
        delta, ok = _newton_step(k, R, D, U, ulink, p, nact)
        if not ok:
            return _k.STATUS_SINGULAR, it, rmax
        big = 0.0
        for j in range(nact):
            big = max(big, abs(delta[j]))
        if not math.isfinite(big):
            return _k.STATUS_SINGULAR, it, rmax
        if big > max_step:
            for j in range(nact):
                delta[j] *= max_step / big
        alpha = 1.0
        while True:
            for j in range(n):
                trial[j] = theta[j] + alpha * delta[j]
            _evaluate(lengths, k, loads, trial, nact, no, Rt, Qt, Dt, Ut, ut)
            mt = 0.0
            for j in range(nact):
                mt += Rt[j] * Rt[j]
            if math.isfinite(mt) and mt <= (1.0 - 1e-4 * alpha) * merit:
                break
            alpha *= 0.5
            if alpha < 1e-10:
                return _k.STATUS_LINE_SEARCH, it, rmax
        for j in range(n):
            theta[j] = trial[j]
        p = _evaluate(lengths, k, loads, theta, nact, yes, R, Q, D, U, ulink)
    return _k.STATUS_MAX_ITER, max_iter, 0.0


@compiled
def _residual(lengths, k, loads, theta):
    n = lengths.size
    R = np.empty(n)
    Q = np.empty(n)
    D = np.empty(n)
    U = np.zeros((0, n))
    ulink = np.zeros(0, dtype=np.int64)
    _evaluate(lengths, k, loads, theta, n, n < 0, R, Q, D, U, ulink)
    return R


@compiled
def _tangent_product(lengths, k, loads, theta, v):
    n = lengths.size
    nfol = 0
    for r in range(loads.shape[0]):
        if int(loads[r, 0]) == _k.LOAD_FOLLOWER:
            nfol += 1
    R = np.empty(n)
    Q = np.empty(n)
    D = np.empty(n)
    U = np.zeros((nfol, n))
    ulink = np.zeros(nfol, dtype=np.int64)
    p = _evaluate(lengths, k, loads, theta, n, n >= 0, R, Q, D, U, ulink)
    lv = np.cumsum(v)  # L v
    av = D * lv  # A L v
    for f in range(p):
        av += U[f] * lv[ulink[f]]
    out = np.empty(n)
    acc = 0.0
    for i in range(n - 1, -1, -1):  # K v - L^T (A L v)
        acc += av[i]
        out[i] = k[i] * v[i] - acc
    return out


def _table(chain: Chain, loads: Iterable[Load | Contact]) -> tuple[np.ndarray, float]:
    if chain.coupled:  # the tridiagonal spring chain below is diag(k) in relative angles
        raise StaticsError(
            "the O(N) statics takes the paper's diagonal joint stiffness; solve a coupled "
            "chain (stiffness_matrix / motor_vector) with StaticProblem"
        )
    rows = [np.array([_k.LOAD_JOINT_TORQUE, 0, 0.0, 0.0, 0.0, 0.0])]
    motor = 0.0
    for ld in loads:
        if isinstance(ld, (Contact, PenaltyContact)):
            raise StaticsError(
                "the O(N) statics takes applied loads only; solve contacts with StaticProblem"
            )
        if isinstance(ld, MotorTorque):
            motor += ld.torque
        elif isinstance(ld, Load):
            rows.append(ld.row(chain))
        else:
            raise StaticsError(f"not a load: {ld!r}")
    table = np.ascontiguousarray(np.array(rows, dtype=float))
    table[0, 3] = motor
    return table, motor


def residual(
    chain: Chain, loads: Iterable[Load], theta: np.ndarray, motor_torque: float = 0.0
) -> np.ndarray:
    """R(theta) = K theta - Q(theta) in O(N) (suffix sums), motor torque on joint 1."""
    table, motor = _table(chain, loads)
    table[0, 3] = motor + motor_torque
    return np.asarray(
        _residual(chain.lengths, chain.stiffness, table, np.ascontiguousarray(theta, dtype=float))
    )


def tangent_product(
    chain: Chain, loads: Iterable[Load], theta: np.ndarray, v: np.ndarray
) -> np.ndarray:
    """dR/dtheta v = K v - L^T A L v in O(N p), without forming the tangent."""
    table, _ = _table(chain, loads)
    return np.asarray(
        _tangent_product(
            chain.lengths,
            chain.stiffness,
            table,
            np.ascontiguousarray(theta, dtype=float),
            np.ascontiguousarray(v, dtype=float),
        )
    )


@dataclass
class ChainStaticsResult:
    """A structured static solve: ``theta``, converged or why not, iterations, max |R|."""

    theta: np.ndarray
    success: bool
    status: int
    message: str
    nit: int
    residual_norm: float


class ChainStatics:
    """The chain with applied loads, packed once; ``solve(motor_torque, theta0)``, O(N) per step.

    Args:
        chain: the FREM chain; loads: motor/joint torques, fixed-direction and follower forces.
        rtol, atol, max_iter, max_step: as :class:`.statics.StaticProblem`.
    """

    def __init__(
        self,
        chain: Chain,
        loads: Iterable[Load] = (),
        *,
        rtol: float = 1e-10,
        atol: float = 1e-12,
        max_iter: int = 100,
        max_step: float = 0.5,
    ) -> None:
        self.chain = chain
        self._table, self.motor_torque = _table(chain, loads)
        if not (rtol > 0 and atol >= 0 and max_iter >= 1 and max_step > 0):
            raise StaticsError("rtol > 0, atol >= 0, max_iter >= 1 and max_step > 0 are required")
        self.rtol, self.atol, self.max_iter, self.max_step = (
            float(rtol),
            float(atol),
            int(max_iter),
            float(max_step),
        )
        # the last loaded link (the motor loads link 1): joints beyond carry nothing
        self.active_joints = int(max([1, *(int(r[1]) + 1 for r in self._table[1:])]))
        self._zero = np.zeros(chain.n)

    def solve(
        self, motor_torque: float | None = None, *, theta0: np.ndarray | None = None
    ) -> ChainStaticsResult:
        """Equilibrium for ``motor_torque`` (default: the MotorTorque loads) from ``theta0``."""
        if motor_torque is not None:
            self._table[0, 3] = float(motor_torque)
        theta = (self._zero if theta0 is None else np.asarray(theta0, dtype=float)).copy()
        if theta.shape != (self.chain.n,) or not np.all(np.isfinite(theta)):
            raise StaticsError(f"theta0 must be {self.chain.n} finite values")
        st, nit, rn = solve(
            self.chain.lengths,
            self.chain.stiffness,
            self._table,
            theta,
            self.active_joints,
            self.rtol,
            self.atol,
            self.max_iter,
            self.max_step,
        )
        return ChainStaticsResult(
            theta,
            st == _k.STATUS_CONVERGED,
            int(st),
            STATUS_MESSAGES.get(int(st), "failed"),
            int(nit),
            float(rn),
        )
