"""The per-sample FREM estimator used by the live model node and by the bag replay (no rclpy).

One :class:`Estimator` is built from a scene (chain + loads + unilateral contacts) and a model
fidelity; :meth:`Estimator.update` takes one input :class:`Sample` (motor torque, stamp, DAQ
sequence number, optionally the tracked link angles and the load-cell force) and returns an
:class:`Estimate` carrying every field of ``finray_interfaces/msg/ModelEstimate``.

Two sources (``Estimate.source``):

- ``"sensorless"``: motor torque only.  Quasi-static fidelity: the unilateral-contact solve of
  :class:`finray_model.frem.statics.StaticProblem` (eqs. 16-18 with the motor on joint 1, active
  set on the contact's gap), warm-started from the previous solution, which gives the
  configuration and the contact force together.  Its 1-sigma force uncertainty propagates the
  torque uncertainty ``torque_sigma`` through the equilibrium (implicit-function theorem:
  d lam / d tau from the bordered tangent ``[T, -G^T; G, 0]``).  The dynamic fidelities step the
  dynamics engineer's models (eq. 27 or its first-order reduction) from sample to sample.
- ``"fused"``: motor torque **and** tracked angles, as a maximum-a-posteriori weighted least
  squares over the joint angles theta and the closed contacts' force magnitudes lam::

      min  sum_j R_j(theta, lam; tau)^2 / s_j^2               equilibrium (eq. 18), N rows
         + sum_i (theta_i - theta_i^tracked)^2 / sigma_i^2    measured angles only
         + sum_c g_c(theta)^2 / gap_sigma^2                   closed contacts stay closed

  with s_1^2 = torque_sigma^2 + model_sigma^2 (the measured motor torque acts on joint 1 only)
  and s_j = model_sigma for the other joints (model error of each joint's torque balance),

  solved by Gauss-Newton with the analytic tangent of the statics (T = dR/dtheta, dR/dlam =
  -grad g), started from the sensorless solution, with lam >= 0 enforced by opening a contact
  whose multiplier turns negative.  The force uncertainty is sqrt of the lam entry of
  (J^T J)^-1.  It is a static estimate whatever the estimator's fidelity (``fidelity`` of a
  fused estimate reads ``quasi_static``: the model actually used).

An estimate is ``converged`` only if its solver met its tolerance and ``valid`` only if, in
addition, the inputs were usable (finite torque, no INA219 fault / out-of-range flag, tracked
angles fresh); a non-converged solve is never reported as converged.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from numba import njit

from finray_model.frem.chain import Chain
from finray_model.frem.kernels import INFO_COLS, LOAD_JOINT_TORQUE, lu_solve, residual_and_tangent, solve_static
from finray_model.frem.loads import Contact, FremError, Load, MotorTorque
from finray_model.frem.statics import STATUS_MESSAGES, EquilibriumResult, StaticProblem

__all__ = [
    "FIDELITIES",
    "SOURCES",
    "DAQ_INVALID_STATUS",
    "TrackedAngles",
    "Sample",
    "Estimate",
    "Estimator",
    "FusedResult",
    "fuse",
    "SensorlessBatch",
    "warmup_batch",
]

#: Model fidelities (names as in ModelEstimate.fidelity and frem/fidelity.py).
FIDELITIES = ("quasi_static", "first_order", "full_dynamics")
#: Estimate sources.
SOURCES = ("sensorless", "fused")
#: DaqSample.status bits that make the motor torque unusable: INA219 fault, value out of range.
DAQ_INVALID_STATUS = 1 | 16
_NS = 1e-9


@dataclass(frozen=True)
class TrackedAngles:
    """Link angles measured by the tracker in one camera frame.

    Attributes:
        stamp_ns: capture time [ns].
        theta: relative joint angles theta_1..theta_N [rad]; NaN = not measured.
        sigma: 1-sigma uncertainty per angle [rad]; NaN/inf/None = tracker gave none (the
            estimator's default ``tracker_sigma`` is used for measured angles then).
    """

    stamp_ns: int
    theta: np.ndarray
    sigma: np.ndarray | None = None

    @property
    def measured(self) -> np.ndarray:
        """Mask of the measured angles."""
        return np.isfinite(np.asarray(self.theta, dtype=float))


@dataclass(frozen=True)
class Sample:
    """One estimator input (one DAQ sample).

    Attributes:
        stamp_ns: sample time [ns] (DaqSample.header.stamp).
        seq: DAQ sequence number.
        motor_torque: calibrated motor torque [N m].
        tracked: the tracked angles to fuse with (None: sensorless).
        load_cell_force: load-cell reading [N] for the residual (NaN: none / not fresh).
        status: DaqSample.status bits.
    """

    stamp_ns: int
    seq: int
    motor_torque: float
    tracked: TrackedAngles | None = None
    load_cell_force: float = math.nan
    status: int = 0


@dataclass
class Estimate:
    """One model estimate: the fields of ``finray_interfaces/msg/ModelEstimate`` (SI units).

    ``contact_force``, ``contact_point`` and ``fingertip`` are planar (x, y) in ``frame_id``;
    ``message`` (not in the ROS message) says why an estimate is not converged or not valid.
    """

    stamp_ns: int
    input_seq: int
    scene: str
    fidelity: str
    source: str
    num_elements: int
    layout: str
    joint_angles: np.ndarray
    motor_torque: float
    contact_force: np.ndarray
    contact_force_sigma: float
    contact_link: int
    contact_offset: float
    contact_point: np.ndarray
    fingertip: np.ndarray
    in_contact: bool
    converged: bool
    valid: bool
    residual_norm: float
    iterations: int
    solve_time: float
    load_cell_residual: float
    tracker_residual_rms: float
    frame_id: str = "finray_base"
    message: str = ""

    @property
    def contact_force_magnitude(self) -> float:
        """|contact force| [N]."""
        return float(math.hypot(float(self.contact_force[0]), float(self.contact_force[1])))


# ====================================================================== fused estimate
@njit(cache=True)
def _solve_small(A, b):
    """Solve A x = b (A square, tiny) by Gaussian elimination with partial pivoting; (x, ok).

    No row equilibration; singular when a pivot is not finite or not > 1e-300.
    """
    return lu_solve(A, b, 1e-300, False)


@njit(cache=True)
def _gn_update(A, b, theta, lam, active, lam_scale, xtol, max_step):
    """One Gauss-Newton step of :func:`fuse` from the normal equations A x = -b, applied to theta
    and the closed contacts' lam in place (the joint-angle part limited to ``max_step``).

    Returns 2 if A is singular or the step not finite, 0 if the step was below ``xtol`` with every
    lam >= 0 (converged), 1 to iterate on -- after opening the closed contact with the most
    negative lam when a small step left some lam < 0.
    """
    n = theta.size
    step, ok = _solve_small(A, -b)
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


@njit(cache=True)
def _multiplier_sigmas(A, n, active):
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
        x, ok = _solve_small(A, e)
        if ok:
            msig[ai[a]] = np.sqrt(max(x[n + a], 0.0))
    return msig


@njit(cache=True)
def _gn_normal(R, T, G, gaps, active, theta, tracked, wt, wrv, wg):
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


def fuse(problem: StaticProblem, motor_torque: float, tracked: np.ndarray, sigma: np.ndarray,
         theta0: np.ndarray, multipliers0: np.ndarray, active0: np.ndarray, *,
         torque_sigma: float, gap_sigma: float, model_sigma: float | None = None, xtol: float = 1e-10,
         max_iter: int = 30, max_step: float = 0.2) -> FusedResult:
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
    n = problem.chain.n
    tracked = np.ascontiguousarray(tracked, dtype=float)
    wt = np.where(np.isfinite(tracked), 1.0 / np.asarray(sigma, dtype=float), 0.0)
    ms = torque_sigma if model_sigma is None else float(model_sigma)
    wrv = np.full(n, 1.0 / ms)
    wrv[0] = 1.0 / math.sqrt(torque_sigma ** 2 + ms ** 2) if model_sigma is not None else 1.0 / torque_sigma
    lam_scale = 1.0 / wrv.max()
    wg = 0.0 if not math.isfinite(gap_sigma) else 1.0 / gap_sigma
    theta = np.array(theta0, dtype=float)
    lam = np.array(multipliers0, dtype=float)
    active = np.array(active0, dtype=np.bool_)
    nc = len(problem.contacts)
    if not math.isfinite(motor_torque):
        raise FremError(f"motor torque must be finite, got {motor_torque!r}")
    if theta.shape != (n,) or not np.all(np.isfinite(theta)) or tracked.shape != (n,) or wt.shape != (n,):
        raise FremError(f"theta0, tracked and sigma must be {n} values (theta0 finite)")
    if lam.shape != (nc,) or active.shape != (nc,) or not np.all(np.isfinite(lam)):
        raise FremError(f"multipliers0 and active0 must have {nc} entries (one per contact), finite")
    lam[~active] = 0.0
    packed = _packed(problem)
    if packed is not None:  # the whole Gauss-Newton loop compiled (same steps as _fuse_python)
        table = packed[0].copy()
        table[0, 3] = float(motor_torque)
        status, nit, cost, rn, msig = _fuse_core(
            problem.chain.lengths, problem.chain.base_offset, problem.chain.stiffness, table, packed[1], theta,
            lam, active, tracked, wt, wrv, wg, lam_scale, float(xtol), int(max_iter), float(max_step))
        return FusedResult(theta, lam, active, status == 0, status, _FUSE_MESSAGES[status], nit, float(cost),
                           float(rn), msig)
    return _fuse_python(problem, motor_torque, tracked, theta, lam, active, wt, wrv, wg, lam_scale,
                        xtol=xtol, max_iter=max_iter, max_step=max_step)


_FUSE_MESSAGES = {0: "converged", 1: "maximum number of Gauss-Newton iterations reached",
                  2: "singular normal equations (angles and force not observable)", 3: "non-finite residual"}


def _packed(problem: StaticProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The static problem's packed load table, contact table and solver parameters (as its
    compiled kernels take them), or None if this StaticProblem does not have them (then the
    callers take the plain Python path through its public methods)."""
    packed = getattr(problem, "packed", None)
    if not callable(packed):
        return None
    p = packed()
    if p.no_equilibrium is not None:
        return None
    return p.loads, p.contacts, p.params


def _fuse_python(problem, motor_torque, tracked, theta, lam, active, wt, wrv, wg, lam_scale, *, xtol, max_iter,
                 max_step) -> FusedResult:
    """:func:`fuse`'s Gauss-Newton loop through StaticProblem.residual (the reference path)."""
    n = problem.chain.n
    nit = 0
    status = 1
    A = None
    cost = math.nan
    while nit < max_iter:
        nit += 1
        R, T, G, gaps = problem.residual(theta, lam, active, motor_torque=motor_torque)
        A, b, cost = _gn_normal(R, T, G, gaps, active, theta, tracked, wt, wrv, wg)
        if not math.isfinite(cost):
            status = 3
            break
        code = _gn_update(A, b, theta, lam, active, lam_scale, xtol, max_step)
        if code != 1:
            status = code
            break
    R, T, G, gaps = problem.residual(theta, lam, active, motor_torque=motor_torque)
    msig = np.full(lam.size, np.nan)
    if status == 0:
        A, _, cost = _gn_normal(R, T, G, gaps, active, theta, tracked, wt, wrv, wg)
        msig = _multiplier_sigmas(A, n, active)
    return FusedResult(theta, lam, active, status == 0, status, _FUSE_MESSAGES[status], nit, float(cost),
                       float(np.abs(R).max()) if R.size else 0.0, msig)


@njit(cache=True)
def _fuse_core(lengths, base_offset, k, table, contacts, theta, lam, active, tracked, wt, wrv, wg, lam_scale,
               xtol, max_iter, max_step):
    """:func:`_fuse_python` compiled: the residual and tangent of eq. 18 straight from the statics
    kernel (frem/kernels.residual_and_tangent).  theta, lam, active: start, updated in place.
    Returns (status, nit, cost, max |R|, multiplier sigmas)."""
    n = lengths.size
    nit = 0
    status = 1
    cost = np.nan
    while nit < max_iter:
        nit += 1
        R, _, T, G, info = residual_and_tangent(lengths, base_offset, k, table, contacts, 1.0, theta, lam, active)
        gaps = info[:, 0].copy()
        A, b, cost = _gn_normal(R, T, G, gaps, active, theta, tracked, wt, wrv, wg)
        if not np.isfinite(cost):
            status = 3
            break
        code = _gn_update(A, b, theta, lam, active, lam_scale, xtol, max_step)
        if code != 1:
            status = code
            break
    R, _, T, G, info = residual_and_tangent(lengths, base_offset, k, table, contacts, 1.0, theta, lam, active)
    gaps = info[:, 0].copy()
    msig = np.full(lam.size, np.nan)
    if status == 0:
        A, _, cost = _gn_normal(R, T, G, gaps, active, theta, tracked, wt, wrv, wg)
        msig = _multiplier_sigmas(A, n, active)
    rn = np.abs(R).max() if R.size else 0.0
    return status, nit, cost, rn, msig


@njit(cache=True)
def _torque_sensitivity(T, G, active):
    """|d lam_c / d tau| for every contact (0 for open ones) at a static equilibrium.

    Differentiating R(theta, lam; tau) = 0 and g_c(theta) = 0 (closed contacts) with respect to
    the motor torque (dR/dtau = -e_1) gives the bordered system [T, -G_a^T; G_a, 0] [dtheta;
    dlam] = [e_1; 0].  Joints whose row and column are empty (zero-stiffness joints with no
    distal load, held at rest by the solver) are left out.  NaN when the system is singular.
    """
    n = T.shape[0]
    nc = G.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    for j in range(n):
        for i in range(n):
            if T[j, i] != 0.0 or T[i, j] != 0.0:
                keep[j] = True
        for c in range(nc):
            if active[c] and G[c, j] != 0.0:
                keep[j] = True
    idx = np.flatnonzero(keep)
    cidx = np.flatnonzero(active)
    m = idx.size + cidx.size
    A = np.zeros((m, m))
    b = np.zeros(m)
    for a in range(idx.size):
        for bb in range(idx.size):
            A[a, bb] = T[idx[a], idx[bb]]
        for k in range(cidx.size):
            A[a, idx.size + k] = -G[cidx[k], idx[a]]
            A[idx.size + k, a] = G[cidx[k], idx[a]]
        if idx[a] == 0:
            b[a] = 1.0
    out = np.zeros(nc)
    x, ok = _solve_small(A, b)
    if not ok:
        out[:] = np.nan
        return out
    for k in range(cidx.size):
        out[cidx[k]] = abs(x[idx.size + k])
    return out


@njit(cache=True)
def _sensorless_one(lengths, base_offset, k, table, contacts, params, tau, theta0, lam0, active0, uncertainty,
                    torque_sigma):
    """One warm-started sensorless quasi-static solve and its read-out, compiled (the 1 kHz path).

    The solve of :meth:`StaticProblem.solve` with ``warm_start`` (frem/kernels.solve_static,
    eqs. 16-18, on copies of ``theta0``, ``lam0``, ``active0``) and, when it converged, what
    :meth:`Estimator._static_estimate` reads from it: the contact with the largest multiplier,
    its force lam n, link, offset and point, the force's 1-sigma (|d lam / d tau| torque_sigma
    from the bordered tangent, as :meth:`Estimator._force_sigmas`) and the fingertip (eq. 3),
    in the same operations.  ``table`` is the caller's copy of the load table (row 0 gets tau).

    Returns (status, nit, switches, max |R|, theta, lam, active, R, info, fixed, force, point, tip,
    [contact index (-1 none), link (0 none), offset, sigma]); the read-out is NaN unless status is 0.
    """
    n = lengths.size
    nc = contacts.shape[0]
    table[0, 3] = tau
    th = theta0.copy()
    lm = lam0.copy()
    ac = active0.copy()
    R = np.empty(n)
    info = np.empty((nc, INFO_COLS))
    fixed = np.empty(n, dtype=np.bool_)
    st, nit, sw, rn = solve_static(lengths, base_offset, k, table, contacts, 1.0, th, lm, ac, params, R, info, fixed)
    force = np.full(2, np.nan)
    point = np.full(2, np.nan)
    tip = np.full(2, np.nan)
    scal = np.array([-1.0, 0.0, 0.0, np.nan])
    if st != 0:
        return st, nit, sw, rn, th, lm, ac, R, info, fixed, force, point, tip, scal
    c = -1
    if nc:
        c = 0
        for i in range(1, nc):  # np.argmax: the first largest
            if lm[i] > lm[c]:
                c = i
    if c >= 0 and lm[c] > 0:
        force[0] = lm[c] * info[c, 5]
        force[1] = lm[c] * info[c, 6]
        point[0] = info[c, 3]
        point[1] = info[c, 4]
        scal[0] = c
        scal[1] = int(info[c, 1]) + 1
        scal[2] = info[c, 2]
        if uncertainty:
            if ac.any():
                _, _, T, G, _ = residual_and_tangent(lengths, base_offset, k, table, contacts, 1.0, th, lm, ac)
                scal[3] = _torque_sensitivity(T, G, ac)[c] * torque_sigma
            else:
                scal[3] = 0.0
    else:
        force[0] = 0.0
        force[1] = 0.0
        if uncertainty:
            scal[3] = 0.0
    x, y, phi = base_offset, 0.0, 0.0
    for i in range(n):  # eq. 3, summed as Estimator._fingertip
        phi += th[i]
        x += lengths[i] * np.cos(phi)
        y += lengths[i] * np.sin(phi)
    tip[0] = x
    tip[1] = y
    return st, nit, sw, rn, th, lm, ac, R, info, fixed, force, point, tip, scal


@njit(cache=True)
def _warm_run(lengths, base_offset, k, table, contacts, params, torques, start, theta, lam, active,
              TH, LAM, ACT, NRM, NIT, RN, OK):
    """Warm-started static solves (eqs. 16-18, frem/kernels.solve_static) of ``torques[start:]``.

    Each solve starts from the previous converged solution (``theta``, ``lam``, ``active``: the
    start, updated in place).  Writes row i of TH (theta), LAM, ACT, NRM (contact normals),
    NIT, RN (max |R|), OK.  A non-finite torque is skipped (not converged, start kept).  Stops
    at the first solve that fails and returns its index (the caller takes that sample through
    StaticProblem.solve: continuation, cold start), else ``torques.size``.
    """
    n = lengths.size
    nc = contacts.shape[0]
    R = np.empty(n)
    info = np.empty((nc, INFO_COLS))
    fixed = np.empty(n, dtype=np.bool_)
    th = np.empty(n)
    lm = np.empty(nc)
    ac = np.empty(nc, dtype=np.bool_)
    for i in range(start, torques.size):
        tau = torques[i]
        if not np.isfinite(tau):
            continue
        table[0, 3] = tau
        th[:] = theta
        lm[:] = lam
        ac[:] = active
        st, nit, sw, rn = solve_static(lengths, base_offset, k, table, contacts, 1.0, th, lm, ac, params,
                                       R, info, fixed)
        NIT[i] = nit
        if st != 0:
            return i
        theta[:] = th
        lam[:] = lm
        active[:] = ac
        TH[i] = th
        LAM[i] = lm
        ACT[i] = ac
        for c in range(nc):
            NRM[i, c, 0] = info[c, 5]
            NRM[i, c, 1] = info[c, 6]
        RN[i] = rn
        OK[i] = True
    return torques.size


_BATCH_WARM = False


def warmup_batch() -> None:
    """Compile (or load from numba's cache) the replay's batch kernel, outside timed code."""
    global _BATCH_WARM
    if not _BATCH_WARM:
        z = np.zeros(1)
        e = np.zeros((1, 0))
        _warm_run(np.array([0.01]), 0.0, np.array([1.0]), np.zeros((1, 6)), np.zeros((0, 7)), np.array(
            [1e-10, 1e-12, 1e-12, 10.0, 0.5, 8.0]), np.array([0.001]), 0, z.copy(), np.zeros(0),
            np.zeros(0, dtype=np.bool_), np.zeros((1, 1)), e, np.zeros((1, 0), dtype=np.bool_), np.zeros((1, 0, 2)),
            np.zeros(1, dtype=np.int64), np.zeros(1), np.zeros(1, dtype=np.bool_))
        _BATCH_WARM = True


_WARM = False


def _warmup() -> None:
    global _WARM
    if not _WARM:
        _torque_sensitivity(np.eye(2), np.zeros((1, 2)), np.ones(1, dtype=np.bool_))
        _solve_small(np.eye(2), np.ones(2))
        _multiplier_sigmas(np.eye(2), 1, np.ones(1, dtype=np.bool_))
        _gn_update(np.eye(2), np.zeros(2), np.zeros(1), np.zeros(1), np.ones(1, dtype=np.bool_), 1.0, 1e-9, 0.2)
        _gn_normal(np.zeros(2), np.eye(2), np.zeros((1, 2)), np.zeros(1), np.ones(1, dtype=np.bool_),
                   np.zeros(2), np.array([0.0, np.nan]), np.ones(2), np.ones(2), 1.0)
        table = np.array([[LOAD_JOINT_TORQUE, 0, 0.0, 0.001, 0.0, 0.0]])
        _fuse_core(np.array([0.01]), 0.0, np.array([1.0]), table, np.zeros((0, 7)), np.zeros(1), np.zeros(0),
                   np.zeros(0, dtype=np.bool_), np.zeros(1), np.ones(1), np.ones(1), 0.0, 1.0, 1e-9, 5, 0.2)
        _WARM = True


@dataclass
class SensorlessBatch:
    """Sensorless quasi-static estimates of many samples (:meth:`Estimator.sensorless_batch`).

    Arrays over the S samples, in input order: the fields of :class:`Estimate` the replay's
    analysis uses.  ``solve_time`` is the wall time of each sample's solve and read-out [s].
    """

    stamp_ns: np.ndarray  # (S,) int64
    seq: np.ndarray  # (S,) int64
    theta: np.ndarray  # (S, N)
    contact_force: np.ndarray  # (S, 2), the environment on the finger
    contact_force_sigma: np.ndarray  # (S,) NaN unless the estimator computes the uncertainty
    contact_index: np.ndarray  # (S,) 0-based contact carrying the force, -1 none
    in_contact: np.ndarray
    converged: np.ndarray
    valid: np.ndarray
    residual_norm: np.ndarray
    iterations: np.ndarray
    solve_time: np.ndarray

    @property
    def size(self) -> int:
        return int(self.stamp_ns.size)


# ====================================================================== the estimator
def _scene_parts(scene: Any) -> tuple[Chain, list, str, str]:
    """Chain, loads (+contacts), name and layout of a scene object (frem/scene.py) or a dict."""
    get = scene.get if isinstance(scene, dict) else (lambda k, d=None: getattr(scene, k, d))
    chain = get("chain")
    if not isinstance(chain, Chain):
        raise FremError(f"scene has no chain (got {type(chain).__name__})")
    loads = list(get("loads", None) or [])
    for extra in ("contacts",):
        loads += [c for c in (get(extra, None) or []) if c not in loads]
    return chain, loads, str(get("name", "") or ""), str(get("layout", "paper") or "paper")


class Estimator:
    """Per-sample FREM estimator (see the module docstring).

    Args:
        chain: the finger's chain (geometry, stiffness, damping).
        loads: the scene's loads and unilateral contacts (frem/loads.py).  MotorTorque loads
            are replaced by each sample's measured torque; other applied loads stay as given.
        scene_name: ModelEstimate.scene.
        layout: ModelEstimate.layout ("paper" or "hencky": how the chain was built).
        fidelity: "quasi_static", "first_order" or "full_dynamics".
        mode: "auto" (fused when the sample carries a fresh tracker frame not fused before,
            else sensorless: a 60 fps frame held over 1 kHz samples is fused once, into the
            first sample that carries it, as the replay does), "sensorless" (tracked angles only
            enter the tracker residual) or "fused" (every sample with fresh tracked angles is
            fused, a sample without them gives an estimate marked not valid).
        torque_sigma: 1-sigma of the measured motor torque [N m].
        model_sigma: 1-sigma model error of each joint's torque balance in the fused estimate [N m].
        tracker_sigma: 1-sigma of a tracked angle when the tracker gives none [rad].
        gap_sigma: 1-sigma of a closed contact's gap in the fused estimate [m] (inf: unused).
        max_tracker_age: tracked angles older than this (or from the future by more than
            it) are not fused [s].
        invalid_status: DaqSample.status bits that make a sample invalid.
        rtol, atol, gap_tol, max_iter: static solver tolerances (StaticProblem).
        fuse_xtol, fuse_max_iter: Gauss-Newton tolerances of the fused estimate.
        frame_id: frame of the estimate (finray_base).
        dynamics_options: options of the dynamic fidelities (see :class:`_DynamicModel`).
        uncertainty: compute ``contact_force_sigma`` (one extra tangent evaluation and a small
            linear solve per sample); False leaves it NaN (the replay's analysis passes).
        solver_options: further StaticProblem options (max_step, max_active_set_changes).
    """

    def __init__(self, chain: Chain, loads: Sequence[Load | Contact] = (), *, scene_name: str = "",
                 layout: str = "paper", fidelity: str = "quasi_static", mode: str = "auto",
                 torque_sigma: float = 0.005, model_sigma: float = 0.002, tracker_sigma: float = 0.005,
                 gap_sigma: float = 1e-3,
                 max_tracker_age: float = 0.05, invalid_status: int = DAQ_INVALID_STATUS,
                 rtol: float = 1e-10, atol: float = 1e-12, gap_tol: float = 1e-12, max_iter: int = 100,
                 fuse_xtol: float = 1e-9, fuse_max_iter: int = 30, frame_id: str = "finray_base",
                 dynamics_options: dict | None = None, uncertainty: bool = True,
                 solver_options: dict | None = None) -> None:
        if fidelity not in FIDELITIES:
            raise FremError(f"unknown fidelity {fidelity!r}; choose one of {FIDELITIES}")
        if mode not in ("auto", "sensorless", "fused"):
            raise FremError(f"mode must be 'auto', 'sensorless' or 'fused', got {mode!r}")
        for name, v in (("torque_sigma", torque_sigma), ("model_sigma", model_sigma), ("tracker_sigma", tracker_sigma),
                        ("gap_sigma", gap_sigma), ("max_tracker_age", max_tracker_age)):
            if not (v > 0):
                raise FremError(f"{name} must be > 0, got {v!r}")
        self.chain = chain
        self.scene_name = scene_name
        self.layout = layout
        self.fidelity = fidelity
        self.mode = mode
        self.torque_sigma = float(torque_sigma)
        self.model_sigma = float(model_sigma)
        self.tracker_sigma = float(tracker_sigma)
        self.gap_sigma = float(gap_sigma)
        self.max_tracker_age_ns = int(max_tracker_age * 1e9)
        self.invalid_status = int(invalid_status)
        self.frame_id = frame_id
        self.fuse_xtol = float(fuse_xtol)
        self.fuse_max_iter = int(fuse_max_iter)
        self.uncertainty = bool(uncertainty)
        loads = [ld for ld in loads if not isinstance(ld, MotorTorque)]
        self.loads = loads
        popts = {"rtol": rtol, "atol": atol, "gap_tol": gap_tol, "max_iter": max_iter, **(solver_options or {})}
        self.problem = StaticProblem(chain, loads, **popts)
        self.contacts = list(self.problem.contacts)
        self._dynamic = None
        if fidelity != "quasi_static":
            self._dynamic = _DynamicModel(self, fidelity, **(dynamics_options or {}))
        self._last_res: EquilibriumResult | None = None
        self._warm: tuple | None = None  # the compiled path's last solution (_sensorless_one's output)
        self._warm_tau = math.nan
        self._fused_frame_ns: int | None = None
        self._n = chain.n
        self._lengths = np.asarray(chain.lengths, dtype=float)
        self._lengths_list = [float(a) for a in chain.lengths]
        packed = _packed(self.problem) if fidelity == "quasi_static" else None
        # the compiled single-sample path: (lengths, base offset, stiffness, own load table, contacts, params)
        self._one = None if packed is None else (chain.lengths, float(chain.base_offset), chain.stiffness,
                                                 packed[0].copy(), packed[1], packed[2])
        _warmup()  # compile (or load from numba's cache) outside the hot path
        if self._one is not None:  # this scene's specialisation too
            nc = len(self.contacts)
            _sensorless_one(*self._one, 0.0, np.zeros(self._n), np.zeros(nc), np.zeros(nc, dtype=np.bool_),
                            self.uncertainty, self.torque_sigma)

    @property
    def _last(self) -> EquilibriumResult | None:
        """The last converged static solution (the warm start), as a result object.

        The compiled path (:func:`_sensorless_one`) keeps only its arrays; the result object is
        made from them when something asks for it (a fused or failed sample, the batch, a reset).
        """
        w = self._warm
        if w is not None:
            st, nit, sw, rn, th, lm, ac, R, info, fixed = w[:10]
            self._last_res = EquilibriumResult(th, True, int(st), STATUS_MESSAGES[int(st)], int(nit), float(rn), R,
                                               lm, ac, 1.0, 0, self._warm_tau, self.problem, info, fixed, "", (),
                                               int(sw))
            self._warm = None
        return self._last_res

    @_last.setter
    def _last(self, res: EquilibriumResult | None) -> None:
        self._last_res = res
        self._warm = None

    @classmethod
    def from_scene(cls, scene: Any, **kwargs) -> "Estimator":
        """Build from a scene (frem/scene.py object, or a dict with chain/loads/name/layout)."""
        chain, loads, name, layout = _scene_parts(scene)
        kwargs.setdefault("scene_name", name)
        kwargs.setdefault("layout", layout)
        solver = dict(getattr(scene, "solver", None) or (scene.get("solver") if isinstance(scene, dict) else None) or {})
        for key in ("rtol", "atol", "gap_tol", "max_iter"):
            if key in solver:
                kwargs.setdefault(key, solver.pop(key))
        if solver:
            kwargs["solver_options"] = {**solver, **(kwargs.get("solver_options") or {})}
        return cls(chain, loads, **kwargs)

    def warm_kernels(self) -> None:
        """Load every compiled kernel the hot paths use, specialised for this scene's arrays.

        numba compiles (or loads from its cache) one specialisation per argument types, and a
        scene's arrays (read-only chain arrays, say) may differ from the generic warm-up's: the
        first update of each kind would pay for the loading.  Call this before timing.
        """
        warmup_batch()
        packed = _packed(self.problem)
        n, nc = self._n, len(self.contacts)
        theta = np.zeros(n)
        if packed is not None:
            z = np.zeros((0, n))
            _warm_run(self.chain.lengths, self.chain.base_offset, self.chain.stiffness, packed[0].copy(), packed[1],
                      packed[2], np.zeros(0), 0, theta.copy(), np.zeros(nc), np.zeros(nc, dtype=np.bool_), z,
                      np.zeros((0, nc)), np.zeros((0, nc), dtype=np.bool_), np.zeros((0, nc, 2)),
                      np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0, dtype=np.bool_))
            _fuse_core(self.chain.lengths, self.chain.base_offset, self.chain.stiffness, packed[0].copy(), packed[1],
                       theta.copy(), np.zeros(nc), np.zeros(nc, dtype=np.bool_), np.full(n, np.nan), np.zeros(n),
                       np.ones(n), 0.0, 1.0, 1e-9, 0, 0.2)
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
        sig = np.full(self._n, self.tracker_sigma)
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
        if not res.success or not self.uncertainty:
            return np.full(len(self.contacts), math.nan)
        if not res.active.any():
            return np.zeros(len(self.contacts))
        _, T, G, _ = self.problem.residual(res.theta, res.multipliers, res.active,
                                           motor_torque=res.motor_torque)
        return _torque_sensitivity(T, G, res.active) * self.torque_sigma

    # ------------------------------------------------------------------ the update
    def update(self, sample: Sample) -> Estimate:
        """Estimate the finger state and contact force from one input sample."""
        t0 = time.perf_counter()
        tau = float(sample.motor_torque)
        problems: list[str] = []
        if not math.isfinite(tau):
            return self._failed(sample, t0, "motor torque is not finite")
        if sample.status & self.invalid_status:
            problems.append(f"DAQ status {sample.status:#x} marks the torque unusable")
        usable = self._tracked_usable(sample) if self.mode != "sensorless" else None
        if self.mode == "fused" and usable is None:
            problems.append("no fresh tracked angles to fuse")

        if usable is None and self._one is not None:  # the 1 kHz path, compiled
            est = self._compiled_estimate(sample, tau, t0)
            if est is not None:
                if problems:
                    est.valid = False
                    est.message = "; ".join(([est.message] if est.message != "converged" else []) + problems)
                return est

        if self._dynamic is not None:
            state = self._dynamic.step(sample, tau)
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
                    est.message = "; ".join(([est.message] if est.message != "converged" else []) + problems)
                return est
            state, nit0, ok = None, nit, True
            start = (res.theta, res.multipliers, res.active)

        source, fidelity = "sensorless", self.fidelity
        if usable is not None and ok:
            theta_t, sig_t = usable
            fr = fuse(self.problem, tau, theta_t, sig_t, *start, torque_sigma=self.torque_sigma,
                      model_sigma=self.model_sigma, gap_sigma=self.gap_sigma, xtol=self.fuse_xtol,
                      max_iter=self.fuse_max_iter)
            state = _State.from_fused(self, fr, nit0)
            source, fidelity = "fused", "quasi_static"
            self._fused_frame_ns = int(sample.tracked.stamp_ns)
        elif usable is not None:
            problems.append("sensorless solve failed: nothing to fuse with")

        est = self._estimate(sample, state, source, fidelity, t0)
        if problems:
            est.valid = False
            est.message = "; ".join(([est.message] if est.message != "converged" else []) + problems)
        return est

    def sensorless_batch(self, stamp_ns, seq, motor_torque, status=None, *,
                         timing_samples: int = 256) -> SensorlessBatch:
        """Sensorless quasi-static estimates of a run of samples, as arrays (the replay's fast path).

        The same solves, warm starts, flags and forces as :meth:`update` on
        ``Sample(stamp_ns[i], seq[i], motor_torque[i], status=status[i])`` one after the other
        (mode ``sensorless``), without an :class:`Estimate` per sample: the warm-started solves
        run in one compiled loop (:func:`_warm_run`); a solve that fails there, and the first
        sample without a warm start, go through :meth:`StaticProblem.solve` as in
        :meth:`update` (continuation, cold start).  ``solve_time`` is what :meth:`update` costs
        (the live node's per-sample time), measured on ``timing_samples`` samples spread over
        the run, each warm-started from its predecessor's solution; NaN for the others.  The
        estimator's warm start afterwards is that of the last sample, as after :meth:`update`.

        Raises:
            FremError: not a quasi-static estimator, or arrays of different lengths.
        """
        if self._dynamic is not None:
            raise FremError(f"sensorless_batch is for the quasi-static fidelity, not {self.fidelity}")
        tq = np.ascontiguousarray(motor_torque, dtype=float).reshape(-1)
        S, n, nc = tq.size, self._n, len(self.contacts)
        t = np.asarray(stamp_ns, dtype=np.int64).reshape(-1)
        sq = np.asarray(seq, dtype=np.int64).reshape(-1)
        stat = np.zeros(S, dtype=np.int64) if status is None else np.asarray(status, dtype=np.int64).reshape(-1)
        if not (t.size == sq.size == stat.size == S):
            raise FremError(f"stamp_ns, seq, motor_torque and status must have one entry per sample, got "
                            f"{t.size}, {sq.size}, {S}, {stat.size}")
        TH = np.full((S, n), np.nan)
        LAM = np.zeros((S, nc))
        ACT = np.zeros((S, nc), dtype=np.bool_)
        NRM = np.full((S, nc, 2), np.nan)
        NIT = np.zeros(S, dtype=np.int64)
        RN = np.full(S, np.nan)
        OK = np.zeros(S, dtype=np.bool_)
        sigma = np.full(S, np.nan)
        prob = self.problem
        packed = _packed(prob)
        fast = packed is not None
        if fast:
            warmup_batch()
            table = packed[0].copy()
        finite = np.isfinite(tq)
        i = 0
        while i < S:
            last = self._last
            if fast and last is not None and last.success:
                theta, lam, active = last.theta.copy(), last.multipliers.copy(), last.active.copy()
                j = _warm_run(prob.chain.lengths, prob.chain.base_offset, prob.chain.stiffness, table, packed[1],
                              packed[2], tq, i, theta, lam, active, TH, LAM, ACT, NRM, NIT, RN, OK)
                if j > i:
                    k = int(np.flatnonzero(OK[i:j])[-1]) + i if OK[i:j].any() else -1
                    if k >= 0:  # the warm start for what follows: the last solution as a result object
                        self._last = prob.solve(float(tq[k]), theta0=TH[k], multipliers0=LAM[k], active0=ACT[k])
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
        if self.uncertainty:
            for k in np.flatnonzero(OK).tolist():
                if cidx[k] < 0:
                    sigma[k] = 0.0
                else:
                    res = prob.solve(float(tq[k]), theta0=TH[k], multipliers0=LAM[k], active0=ACT[k])
                    sigma[k] = self._force_sigmas(res)[cidx[k]]
        solve_time = self._time_updates(tq, t, sq, stat, TH, LAM, ACT, OK, timing_samples)
        valid = OK & ((stat & self.invalid_status) == 0)
        return SensorlessBatch(t, sq, TH, force, sigma, cidx, cidx >= 0, OK.copy(), valid, RN, NIT, solve_time)

    def _time_updates(self, tq, t, sq, stat, TH, LAM, ACT, OK, count: int) -> np.ndarray:
        """:meth:`update`'s wall time on ``count`` samples spread over a batch (NaN elsewhere),
        each warm-started from its predecessor's solution; the warm start is restored after."""
        out = np.full(tq.size, np.nan)
        cand = np.flatnonzero(OK[:-1] & OK[1:]) + 1 if tq.size > 1 else np.zeros(0, dtype=np.int64)
        if count <= 0 or cand.size == 0:
            return out
        pick = cand[np.unique(np.linspace(0, cand.size - 1, min(count, cand.size)).round().astype(np.int64))]
        keep, keep_frame = self._last, self._fused_frame_ns
        prob = self.problem
        try:
            for k in pick.tolist():
                self._last = prob.solve(float(tq[k - 1]), theta0=TH[k - 1], multipliers0=LAM[k - 1],
                                        active0=ACT[k - 1])
                if not self._last.success:
                    continue
                e = self.update(Sample(int(t[k]), int(sq[k]), float(tq[k]), None, math.nan, int(stat[k])))
                out[k] = e.solve_time
        finally:
            self._last, self._fused_frame_ns = keep, keep_frame
        return out

    def _compiled_estimate(self, sample: Sample, tau: float, t0: float) -> Estimate | None:
        """:meth:`_static_estimate` of the warm-started solve, both in one compiled call
        (:func:`_sensorless_one`); None when there is no warm start or the warm solve failed (the
        caller then takes the Python path: the same warm solve, then a cold one)."""
        w = self._warm
        if w is not None:
            theta0, lam0, act0 = w[4], w[5], w[6]
        else:
            last = self._last_res
            if last is None or not last.success:
                return None
            theta0, lam0, act0 = last.theta, last.multipliers, last.active
        out = _sensorless_one(*self._one, tau, theta0, lam0, act0, self.uncertainty, self.torque_sigma)
        if out[0] != 0:
            return None
        self._warm = out
        self._warm_tau = tau
        theta, force, point, tip = out[4], out[10], out[11], out[12]
        c, link, offset, sigma = out[13].tolist()
        lc = float(sample.load_cell_force)
        load_res = math.hypot(force[0], force[1]) - lc if lc == lc else math.nan
        tr_rms = math.nan if sample.tracked is None else self._tracker_rms(sample, theta)
        return Estimate(
            int(sample.stamp_ns), int(sample.seq), self.scene_name, self.fidelity, "sensorless", self._n,
            self.layout, theta, float(sample.motor_torque), force, sigma, int(link), offset, point,
            tip, c >= 0, True, True, float(out[3]), int(out[1]), time.perf_counter() - t0,
            load_res, tr_rms, self.frame_id, STATUS_MESSAGES[0])

    def _static_estimate(self, sample: Sample, res: EquilibriumResult, nit: int, t0: float) -> Estimate:
        """Sensorless quasi-static estimate straight from the static solve (the 1 kHz path)."""
        theta = res.theta
        ok = bool(res.success)
        lam = res.multipliers
        c = int(np.argmax(lam)) if lam.size else -1
        if c >= 0 and lam[c] > 0:
            cp = res.contact_points[c]
            force = lam[c] * cp.normal
            link, offset, point = cp.link, cp.offset, cp.point
            sigma = float(self._force_sigmas(res)[c]) if self.uncertainty else math.nan
            in_contact = True
        else:
            force = np.zeros(2) if ok else np.full(2, np.nan)
            link, offset, point, in_contact = 0, 0.0, np.full(2, np.nan), False
            sigma = (0.0 if self.uncertainty else math.nan) if ok else math.nan
        tip = self._fingertip(theta)
        lc = float(sample.load_cell_force)
        load_res = math.hypot(force[0], force[1]) - lc if lc == lc else math.nan
        tr_rms = self._tracker_rms(sample, theta)
        return Estimate(
            int(sample.stamp_ns), int(sample.seq), self.scene_name, self.fidelity, "sensorless", self._n,
            self.layout, theta, float(sample.motor_torque), force, sigma, int(link), float(offset), point,
            tip, in_contact, ok, ok, float(res.residual_norm), int(nit), time.perf_counter() - t0,
            load_res, tr_rms, self.frame_id, res.message)

    def _fingertip(self, theta: np.ndarray) -> np.ndarray:
        """Fingertip position (eq. 3): base + sum_i a_i (cos phi_i, sin phi_i) (scalar loop: N is small)."""
        x, y, phi = self.chain.base_offset, 0.0, 0.0
        for a, t in zip(self._lengths_list, theta.tolist()):
            phi += t
            x += a * math.cos(phi)
            y += a * math.sin(phi)
        return np.array([x, y])

    def _tracker_rms(self, sample: Sample, theta: np.ndarray) -> float:
        if sample.tracked is None:
            return math.nan
        tt = np.asarray(sample.tracked.theta, dtype=float).reshape(-1)
        if tt.size != self._n:
            return math.nan
        m = np.isfinite(tt)
        return float(np.sqrt(np.mean((theta[m] - tt[m]) ** 2))) if m.any() else math.nan

    def _estimate(self, sample: Sample, st: "_State", source: str, fidelity: str, t0: float) -> Estimate:
        theta = st.theta
        c = st.primary
        in_contact = bool(c is not None and st.magnitudes[c] > 0)
        if in_contact:
            force = st.forces[c]
            link, offset, point = st.links[c], st.offsets[c], st.points[c]
            sigma = st.sigmas[c]
        else:  # ModelEstimate: contact_link 0 = no contact; the force is zero, no contact point
            force = np.zeros(2) if st.converged else np.full(2, np.nan)
            link, offset, point = 0, 0.0, np.full(2, np.nan)
            sigma = (st.sigmas[c] if c is not None else 0.0) if st.converged else math.nan
        tip = self._fingertip(theta) if np.all(np.isfinite(theta)) else np.full(2, np.nan)
        lc = float(sample.load_cell_force)
        mag = float(math.hypot(force[0], force[1]))
        load_res = mag - lc if math.isfinite(lc) else math.nan
        tr_rms = self._tracker_rms(sample, theta)
        return Estimate(
            stamp_ns=int(sample.stamp_ns), input_seq=int(sample.seq), scene=self.scene_name,
            fidelity=fidelity, source=source, num_elements=self._n, layout=self.layout,
            joint_angles=theta, motor_torque=float(sample.motor_torque), contact_force=force,
            contact_force_sigma=float(sigma), contact_link=int(link), contact_offset=float(offset),
            contact_point=point, fingertip=tip, in_contact=in_contact, converged=st.converged,
            valid=st.converged, residual_norm=st.residual_norm, iterations=int(st.iterations),
            solve_time=time.perf_counter() - t0, load_cell_residual=load_res,
            tracker_residual_rms=tr_rms, frame_id=self.frame_id, message=st.message)

    def _failed(self, sample: Sample, t0: float, why: str) -> Estimate:
        nan2 = np.full(2, np.nan)
        return Estimate(
            stamp_ns=int(sample.stamp_ns), input_seq=int(sample.seq), scene=self.scene_name,
            fidelity=self.fidelity, source="sensorless", num_elements=self._n, layout=self.layout,
            joint_angles=np.full(self._n, np.nan), motor_torque=float(sample.motor_torque),
            contact_force=nan2, contact_force_sigma=math.nan, contact_link=0, contact_offset=0.0,
            contact_point=nan2, fingertip=nan2.copy(), in_contact=False, converged=False, valid=False,
            residual_norm=math.nan, iterations=0, solve_time=time.perf_counter() - t0,
            load_cell_residual=math.nan, tracker_residual_rms=math.nan, frame_id=self.frame_id,
            message=why)


@dataclass
class _State:
    """What an estimate needs from a solve (static, fused or dynamic)."""

    theta: np.ndarray
    converged: bool
    message: str
    iterations: int
    residual_norm: float
    magnitudes: np.ndarray
    forces: np.ndarray
    links: list[int]
    offsets: list[float]
    points: list[np.ndarray]
    sigmas: np.ndarray
    active: np.ndarray
    primary: int | None = field(default=None)

    def __post_init__(self) -> None:
        if self.magnitudes.size and self.primary is None:  # the contact carrying the largest force
            self.primary = int(np.argmax(self.magnitudes))

    @classmethod
    def _contacts(cls, est: Estimator, theta, lam):
        infos = [contact.contact_point(est.chain, theta) for contact in est.contacts]
        forces = np.array([lam[c] * infos[c].normal for c in range(len(infos))]).reshape(-1, 2)
        return infos, forces

    @classmethod
    def from_fused(cls, est: Estimator, fr: FusedResult, nit0: int) -> "_State":
        infos, forces = cls._contacts(est, fr.theta, fr.multipliers) if np.all(
            np.isfinite(fr.theta)) else ([], np.zeros((0, 2)))
        return cls(fr.theta.copy(), bool(fr.success), fr.message, nit0 + fr.nit, fr.residual_norm,
                   fr.multipliers.copy(), forces, [cp.link for cp in infos], [cp.offset for cp in infos],
                   [cp.point.copy() for cp in infos], fr.multiplier_sigma.copy(), fr.active.copy())


class _HoldSignal:
    """Motor torque between two samples: linear from (t0, tau0) to (t1, tau1) (signals.Signal)."""

    breakpoints: tuple[float, ...] = ()
    timescale: float = math.inf

    def __init__(self) -> None:
        self.t0, self.t1, self.tau0, self.tau1 = 0.0, 1.0, 0.0, 0.0

    def set(self, t0: float, t1: float, tau0: float, tau1: float) -> None:
        self.t0, self.t1, self.tau0, self.tau1 = t0, t1, tau0, tau1

    def __call__(self, t):
        span = self.t1 - self.t0
        a = 1.0 if span <= 0 else min(1.0, max(0.0, (t - self.t0) / span))
        return self.tau0 + a * (self.tau1 - self.tau0)


class _DynamicModel:
    """The dynamic fidelities, stepped from one sample to the next (frem/dynamics.py, integrate.py).

    ``first_order``: C theta' = tau_m e_1 + Q(theta) - K theta (inertia dropped, undamped joints
    algebraic); ``full_dynamics``: eq. 27 with M(theta) theta'' + b.  Unilateral contacts become
    :class:`~finray_model.frem.loads.PenaltyContact` springs of ``penalty_stiffness`` (the load
    cell's stiffness; its force is the contact force estimate).  Between samples the motor torque
    is interpolated linearly and TR-BDF2 (adaptive, ``rtol``/``atol``) integrates the interval.
    The state starts at (and, after a gap longer than ``max_gap`` s, restarts from) the
    quasi-static equilibrium of the current torque.

    Options: penalty_stiffness [N/m] (default 1e5); fixed_step (default False; True: one TR-BDF2 step
    per sample interval, L-stable, second order: the spring-damper time constants, ~0.1 s, are
    long against a 1 ms sample period, but Newton may fail at contact switches; False: adaptive
    TR-BDF2 with rtol (1e-5) / atol (1e-9));
    max_gap [s] (0.1).
    """

    def __init__(self, est: "Estimator", fidelity: str, *, penalty_stiffness: float = 1e5,
                 rtol: float = 1e-5, atol: float = 1e-9, max_gap: float = 0.1,
                 fixed_step: bool = False) -> None:
        from finray_model.frem.dynamics import FingerDynamics
        from finray_model.frem.loads import PenaltyContact

        self.est = est
        self.fidelity = fidelity
        self.penalty = float(penalty_stiffness)
        if not self.penalty > 0:
            raise FremError(f"penalty_stiffness must be > 0, got {penalty_stiffness!r}")
        self.rtol, self.atol, self.max_gap_ns = float(rtol), float(atol), int(max_gap * 1e9)
        self.fixed_step = bool(fixed_step)
        self.signal = _HoldSignal()
        applied = [ld for ld in est.loads if isinstance(ld, Load)]
        pen = [PenaltyContact(c, self.penalty) for c in est.contacts]
        self.full = FingerDynamics(est.chain, loads=[*applied, *pen], motor=self.signal)
        # the inertia-free model leaves the unloaded distal joints at rest (closed form, as
        # frem/fidelity.py does): integrate only up to the last loaded link
        self.ns = self.full.last_loaded_link() if fidelity == "first_order" else est.chain.n
        self.dyn = self.full.truncated(self.ns) if self.ns < est.chain.n else self.full
        if fidelity == "first_order":
            c, k = est.chain.damping[:self.ns], est.chain.stiffness[:self.ns]
            free = [int(j) + 1 for j in np.flatnonzero((c == 0) & (k == 0))]
            if free:
                raise FremError(
                    f"the first-order model is ill-posed for this scene: joint(s) {free} have neither "
                    "stiffness nor damping and lie within reach of a load (their angle is undetermined "
                    "while the contact is open); use quasi_static or full_dynamics")
        self.reset()

    def reset(self) -> None:
        self.theta: np.ndarray | None = None
        self.dtheta: np.ndarray | None = None
        self.t_ns: int | None = None
        self.tau = 0.0
        self._restarted: EquilibriumResult | None = None

    def _restart(self, sample: Sample, tau: float) -> tuple[bool, str, int]:
        res, nit = self.est._static(tau)
        if res.success:
            self.est._last = res
            self.theta = res.theta.copy()
            self.dtheta = np.zeros_like(self.theta)
            self.t_ns, self.tau = int(sample.stamp_ns), tau
        else:
            self.reset()
        self._restarted = res
        return bool(res.success), ("started at the quasi-static equilibrium" if res.success
                                   else f"start failed: {res.message}"), nit

    def step(self, sample: Sample, tau: float) -> "_State":
        from finray_model.frem.integrate import trbdf2

        dt_ns = None if self.t_ns is None else int(sample.stamp_ns) - self.t_ns
        self._restarted = None
        if dt_ns is None or dt_ns <= 0 or dt_ns > self.max_gap_ns:
            ok, msg, nit = self._restart(sample, tau)
        else:
            h = dt_ns * _NS
            self.signal.set(0.0, h, self.tau, tau)
            dyn = self.dyn
            step = {"h": h} if self.fixed_step else {"rtol": self.rtol, "atol": self.atol}
            if self.fidelity == "first_order":
                ns = self.ns
                ode = trbdf2(lambda t, y: dyn.applied_force(t, y)[0], dyn.applied_force, (0.0, h),
                             self.theta[:ns], mass=dyn.chain.damping, **step)
                y = ode.y[-1] if ode.t.size else self.theta[:ns]
                theta = self.theta.copy()
                theta[:ns] = y
                c, k = self.est.chain.damping[ns:], self.est.chain.stiffness[ns:]
                rate = np.divide(k, c, out=np.zeros_like(k), where=c > 0)
                theta[ns:] = np.where((c == 0) & (k > 0), 0.0, theta[ns:] * np.exp(-rate * h))
                dtheta = np.zeros_like(theta)
            else:
                y0 = np.concatenate((self.theta, self.dtheta))
                ode = trbdf2(dyn.full_rhs, dyn.full_rhs_jacobian, (0.0, h), y0, **step)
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

    def _state(self, ok: bool, msg: str, nit: int) -> "_State":
        est = self.est
        if self.theta is None or not ok:
            nan = np.full(len(est.contacts), np.nan)
            return _State(np.full(est.chain.n, np.nan), False, msg, nit, math.nan, nan,
                          np.full((nan.size, 2), np.nan), [0] * nan.size, [0.0] * nan.size,
                          [np.full(2, np.nan)] * nan.size, nan.copy(), np.zeros(nan.size, dtype=bool))
        theta = self.theta
        infos, mags, forces = [], [], []
        static = self._restarted  # a (re)start sample: the rigid-contact equilibrium's forces
        for c, contact in enumerate(est.contacts):
            cp = contact.contact_point(est.chain, theta)
            lam = float(static.multipliers[c]) if static is not None else self.penalty * max(0.0, -cp.gap)
            infos.append(cp)
            mags.append(lam)
            forces.append(lam * cp.normal)
        mags_a = np.array(mags, dtype=float)
        q, _ = self.full.applied_force(0.0, theta)
        # residual of the model's own balance: the quasi-static part it leaves to damping/inertia
        return _State(theta.copy(), ok, msg, nit, float(np.abs(q).max()), mags_a,
                      np.array(forces, dtype=float).reshape(-1, 2), [cp.link for cp in infos],
                      [cp.offset for cp in infos], [cp.point.copy() for cp in infos],
                      np.full(mags_a.size, np.nan), mags_a > 0)
