"""The fused estimate: Gauss-Newton over the joint angles and contact forces (no rclpy).

Weighted least squares of the equilibrium (eq. 18), the tracked angles and the closed contacts'
gaps (the objective is written out in docs/frem.md and in :mod:`finray_model.estimator`'s
docstring): :func:`fuse` runs the whole loop compiled (:func:`fuse_core`) on the static problem's
packed tables, or, for a problem without them, the reference loop :func:`fuse_python` through
:meth:`~finray_model.frem.statics.StaticProblem.residual`; both take the same steps.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from finray_model.frem.compiled import compiled
from finray_model.frem.kernels import LOAD_JOINT_TORQUE, residual_and_tangent
from finray_model.frem.statics import StaticProblem

from . import kernels
from .errors import EstimatorError
from .kernels import solve_small

__all__ = ["FusedResult", "fuse", "fuse_core", "fuse_python", "warmup_fused"]


@compiled
def gn_update(
    A: np.ndarray,
    b: np.ndarray,
    theta: np.ndarray,
    lam: np.ndarray,
    active: np.ndarray,
    lam_scale: float,
    xtol: float,
    max_step: float,
) -> int:
    """One Gauss-Newton step of :func:`fuse` from the normal equations A x = -b, applied to theta
    and the closed contacts' lam in place (the joint-angle part limited to ``max_step``).

    Returns 2 if A is singular or the step not finite, 0 if the step was below ``xtol`` with every
    lam >= 0 (converged), 1 to iterate on -- after opening the closed contact with the most
    negative lam when a small step left some lam < 0.
    """
    n = theta.size
    step, ok = solve_small(A, -b)
    if not ok or not np.all(np.isfinite(step)):
        return 2
    big = np.abs(step[:n]).max()
    if big > max_step:
        step *= max_step / big
    ai = np.flatnonzero(active)
    theta += step[:n]
    for a in range(ai.size):
        lam[ai[a]] += step[n + a]
    m2 = np.abs(step[n:]).max() * lam_scale if ai.size else 0.0
    small = max(big, m2) < xtol
    if ai.size and small:
        worst = ai[0]
        for a in range(ai.size):
            if lam[ai[a]] < lam[worst]:
                worst = ai[a]
        if lam[worst] < 0:  # lam >= 0: open this contact, keep iterating
            active[worst] = False
            lam[worst] = 0.0
            return 1
    if small:
        return 0
    return 1


@compiled
def multiplier_sigmas(A: np.ndarray, n: int, active: np.ndarray) -> np.ndarray:
    """sigma_lam of every contact at the fused optimum: sqrt of the lam diagonal of (J^T J)^-1 for
    the closed contacts (NaN where the normal matrix ``A`` is singular), 0 for the open ones."""
    msig = np.full(active.size, np.nan)
    ai = np.flatnonzero(active)
    for c in range(active.size):
        if not active[c]:
            msig[c] = 0.0
    for a in range(ai.size):
        e = np.zeros(A.shape[0])
        e[n + a] = 1.0
        x, ok = solve_small(A, e)
        if ok:
            msig[ai[a]] = np.sqrt(max(x[n + a], 0.0))
    return msig


@compiled
def gn_normal(
    R: np.ndarray,
    T: np.ndarray,
    G: np.ndarray,
    gaps: np.ndarray,
    active: np.ndarray,
    theta: np.ndarray,
    tracked: np.ndarray,
    wt: np.ndarray,
    wrv: np.ndarray,
    wg: float,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Normal equations (J^T J, J^T r) and cost |r|^2 of the fused least squares (see :func:`fuse`).

    Unknowns x = [theta (n), lam of the closed contacts (na)]; rows: wrv_k R_k (equilibrium),
    wt_i (theta_i - tracked_i) for measured i (finite tracked_i), wg g_c for closed contacts.
    dR/dtheta = T, dR/dlam_c = -G_c, dg_c/dtheta = G_c.
    """
    n = R.size
    cidx = np.flatnonzero(active)
    na = cidx.size
    m = n + na
    A = np.zeros((m, m))
    b = np.zeros(m)
    cost = 0.0
    wg2 = wg * wg
    for k in range(n):  # equilibrium rows
        wr2 = wrv[k] * wrv[k]
        cost += wr2 * R[k] * R[k]
        for i in range(n):
            b[i] += wr2 * T[k, i] * R[k]
            for j in range(n):
                A[i, j] += wr2 * T[k, i] * T[k, j]
        for a in range(na):
            gk = G[cidx[a], k]
            b[n + a] -= wr2 * gk * R[k]
            for i in range(n):
                A[i, n + a] -= wr2 * T[k, i] * gk
            for a2 in range(na):
                A[n + a, n + a2] += wr2 * gk * G[cidx[a2], k]
    for i in range(n):  # tracker rows
        if tracked[i] == tracked[i]:
            w2 = wt[i] * wt[i]
            d = theta[i] - tracked[i]
            cost += w2 * d * d
            A[i, i] += w2
            b[i] += w2 * d
    if wg > 0.0:  # gap rows
        for a in range(na):
            c = cidx[a]
            cost += wg2 * gaps[c] * gaps[c]
            for i in range(n):
                b[i] += wg2 * G[c, i] * gaps[c]
                for j in range(n):
                    A[i, j] += wg2 * G[c, i] * G[c, j]
    for i in range(n):  # symmetric: the theta-lam block
        for a in range(na):
            A[n + a, i] = A[i, n + a]
    return A, b, cost


@dataclass
class FusedResult:
    """Outcome of :func:`fuse` (SciPy style)."""

    theta: np.ndarray
    multipliers: np.ndarray
    active: np.ndarray
    success: bool
    status: int  # 0 converged, 1 max iterations, 2 singular normal equations, 3 not finite
    message: str
    nit: int
    cost: float
    residual_norm: float  # max |R| of the equilibrium at the result [N m]
    multiplier_sigma: np.ndarray  # 1-sigma of each multiplier [N] (NaN when not converged)


def fuse(
    problem: StaticProblem,
    motor_torque: float,
    tracked: np.ndarray,
    sigma: np.ndarray,
    theta0: np.ndarray,
    multipliers0: np.ndarray,
    active0: np.ndarray,
    *,
    torque_sigma: float,
    gap_sigma: float,
    model_sigma: float | None = None,
    xtol: float = 1e-10,
    max_iter: int = 30,
    max_step: float = 0.2,
) -> FusedResult:
    """Weighted least squares of equilibrium, tracked angles and contact gaps (module docstring).

    Gauss-Newton on the normal equations with the analytic tangent of the statics; a closed
    contact whose multiplier turns negative is opened (lam >= 0) and the iteration continues.

    Args:
        problem: the scene's static problem (residual and analytic tangent, eqs. 16-18).
        motor_torque: measured motor torque [N m].
        tracked: (N,) tracked angles, NaN where not measured.
        sigma: (N,) their 1-sigma uncertainty [rad].
        theta0, multipliers0, active0: start (the sensorless solution).
        torque_sigma: 1-sigma of the measured motor torque (joint 1's balance) [N m].
        gap_sigma: 1-sigma of a closed contact's gap [m] (inf: the gap is not used).
        model_sigma: 1-sigma model error of every joint's torque balance [N m] (default:
            torque_sigma, i.e. all rows weighted alike).
        xtol: converged when the largest step, in rad for the angles and in torque_sigma-scaled
            N for the multipliers, falls below this.
        max_iter: Gauss-Newton iterations allowed (over all active-set changes).
        max_step: largest change of any angle per iteration [rad].
    """
    if problem.chain.coupled:  # fuse_core and fuse_python take diag(k) and the motor on joint 1
        raise EstimatorError(
            "the fused estimate takes the paper's diagonal joint stiffness with the motor on "
            "joint 1; this chain has a coupled stiffness_matrix or motor_vector "
            "(docs/frem_coupled.md): estimate it sensorless"
        )
    n = problem.chain.n
    tracked = np.ascontiguousarray(tracked, dtype=float)
    wt = np.where(np.isfinite(tracked), 1.0 / np.asarray(sigma, dtype=float), 0.0)
    ms = torque_sigma if model_sigma is None else float(model_sigma)
    wrv = np.full(n, 1.0 / ms)
    wrv[0] = (
        1.0 / math.sqrt(torque_sigma**2 + ms**2) if model_sigma is not None else 1.0 / torque_sigma
    )
    lam_scale = 1.0 / wrv.max()
    wg = 0.0 if not math.isfinite(gap_sigma) else 1.0 / gap_sigma
    theta = np.array(theta0, dtype=float)
    lam = np.array(multipliers0, dtype=float)
    active = np.array(active0, dtype=np.bool_)
    nc = len(problem.contacts)
    if not math.isfinite(motor_torque):
        raise EstimatorError(f"motor torque must be finite, got {motor_torque!r}")
    if (
        theta.shape != (n,)
        or not np.all(np.isfinite(theta))
        or tracked.shape != (n,)
        or wt.shape != (n,)
    ):
        raise EstimatorError(f"theta0, tracked and sigma must be {n} values (theta0 finite)")
    if lam.shape != (nc,) or active.shape != (nc,) or not np.all(np.isfinite(lam)):
        raise EstimatorError(
            f"multipliers0 and active0 must have {nc} entries (one per contact), finite"
        )
    lam[~active] = 0.0
    packed = kernels.packed_tables(problem)
    if packed is not None:  # the whole Gauss-Newton loop compiled (same steps as fuse_python)
        table = packed[0].copy()
        table[0, 3] = float(motor_torque)
        status, nit, cost, rn, msig = fuse_core(
            problem.chain.lengths,
            problem.chain.base_offset,
            problem.chain.stiffness,
            table,
            packed[1],
            theta,
            lam,
            active,
            tracked,
            wt,
            wrv,
            wg,
            lam_scale,
            float(xtol),
            int(max_iter),
            float(max_step),
        )
        return FusedResult(
            theta,
            lam,
            active,
            status == 0,
            status,
            FUSE_MESSAGES[status],
            nit,
            float(cost),
            float(rn),
            msig,
        )
    return fuse_python(
        problem,
        motor_torque,
        tracked,
        theta,
        lam,
        active,
        wt,
        wrv,
        wg,
        lam_scale,
        xtol=xtol,
        max_iter=max_iter,
        max_step=max_step,
    )


FUSE_MESSAGES = {
    0: "converged",
    1: "maximum number of Gauss-Newton iterations reached",
    2: "singular normal equations (angles and force not observable)",
    3: "non-finite residual",
}


def fuse_python(
    problem: StaticProblem,
    motor_torque: float,
    tracked: np.ndarray,
    theta: np.ndarray,
    lam: np.ndarray,
    active: np.ndarray,
    wt: np.ndarray,
    wrv: np.ndarray,
    wg: float,
    lam_scale: float,
    *,
    xtol: float,
    max_iter: int,
    max_step: float,
) -> FusedResult:
    """:func:`fuse`'s Gauss-Newton loop through StaticProblem.residual (the reference path)."""
    n = problem.chain.n
    nit = 0
    status = 1
    A = None
    cost = math.nan
    while nit < max_iter:
        nit += 1
        R, T, G, gaps = problem.residual(theta, lam, active, motor_torque=motor_torque)
        A, b, cost = gn_normal(R, T, G, gaps, active, theta, tracked, wt, wrv, wg)
        if not math.isfinite(cost):
            status = 3
            break
        code = gn_update(A, b, theta, lam, active, lam_scale, xtol, max_step)
        if code != 1:
            status = code
            break
    R, T, G, gaps = problem.residual(theta, lam, active, motor_torque=motor_torque)
    msig = np.full(lam.size, np.nan)
    if status == 0:
        A, _, cost = gn_normal(R, T, G, gaps, active, theta, tracked, wt, wrv, wg)
        msig = multiplier_sigmas(A, n, active)
    return FusedResult(
        theta,
        lam,
        active,
        status == 0,
        status,
        FUSE_MESSAGES[status],
        nit,
        float(cost),
        float(np.abs(R).max()) if R.size else 0.0,
        msig,
    )


@compiled
def fuse_core(
    lengths: np.ndarray,
    base_offset: float,
    k: np.ndarray,
    table: np.ndarray,
    contacts: np.ndarray,
    theta: np.ndarray,
    lam: np.ndarray,
    active: np.ndarray,
    tracked: np.ndarray,
    wt: np.ndarray,
    wrv: np.ndarray,
    wg: float,
    lam_scale: float,
    xtol: float,
    max_iter: int,
    max_step: float,
) -> tuple[int, int, float, float, np.ndarray]:
    """:func:`fuse_python` compiled: the residual and tangent of eq. 18 straight from the statics
    kernel (frem/kernels.residual_and_tangent).  theta, lam, active: start, updated in place.
    Returns (status, nit, cost, max |R|, multiplier sigmas)."""
    n = lengths.size
    nit = 0
    status = 1
    cost = np.nan
    while nit < max_iter:
        nit += 1
        R, _, T, G, info = residual_and_tangent(
            lengths, base_offset, k, table, contacts, 1.0, theta, lam, active
        )
        gaps = info[:, 0].copy()
        A, b, cost = gn_normal(R, T, G, gaps, active, theta, tracked, wt, wrv, wg)
        if not np.isfinite(cost):
            status = 3
            break
        code = gn_update(A, b, theta, lam, active, lam_scale, xtol, max_step)
        if code != 1:
            status = code
            break
    R, _, T, G, info = residual_and_tangent(
        lengths, base_offset, k, table, contacts, 1.0, theta, lam, active
    )
    gaps = info[:, 0].copy()
    msig = np.full(lam.size, np.nan)
    if status == 0:
        A, _, cost = gn_normal(R, T, G, gaps, active, theta, tracked, wt, wrv, wg)
        msig = multiplier_sigmas(A, n, active)
    rn = np.abs(R).max() if R.size else 0.0
    return status, nit, cost, rn, msig


@functools.cache
def warmup_fused() -> None:
    """Compile (or load from numba's cache) the fused kernels once, outside the hot path."""
    multiplier_sigmas(np.eye(2), 1, np.ones(1, dtype=np.bool_))
    gn_update(
        np.eye(2), np.zeros(2), np.zeros(1), np.zeros(1), np.ones(1, dtype=np.bool_), 1.0, 1e-9, 0.2
    )
    gn_normal(
        np.zeros(2),
        np.eye(2),
        np.zeros((1, 2)),
        np.zeros(1),
        np.ones(1, dtype=np.bool_),
        np.zeros(2),
        np.array([0.0, np.nan]),
        np.ones(2),
        np.ones(2),
        1.0,
    )
    table = np.array([[LOAD_JOINT_TORQUE, 0, 0.0, 0.001, 0.0, 0.0]])
    fuse_core(
        np.array([0.01]),
        0.0,
        np.array([1.0]),
        table,
        np.zeros((0, 7)),
        np.zeros(1),
        np.zeros(0),
        np.zeros(0, dtype=np.bool_),
        np.zeros(1),
        np.ones(1),
        np.ones(1),
        0.0,
        1.0,
        1e-9,
        5,
        0.2,
    )
