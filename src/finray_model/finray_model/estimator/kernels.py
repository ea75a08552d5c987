"""Compiled (numba) kernels of the estimator's sensorless quasi-static path: one sample and a batch.

:func:`sensorless_one` is the 1 kHz path of :meth:`~.core.Estimator.update` (warm-started static
solve of eqs. 16-18 and its read-out in one call), :func:`warm_run` the replay's batch of
warm-started solves, :func:`torque_sensitivity` the force uncertainty from the bordered tangent.
They run on the packed tables of :class:`~finray_model.frem.statics.StaticProblem`
(:func:`packed_tables`).  See docs/frem.md.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from finray_model.frem.compiled import compiled
from finray_model.frem.kernels import INFO_COLS, lu_solve, residual_and_tangent, solve_static
from finray_model.frem.statics import StaticProblem

__all__ = [
    "motor_torque_sensitivity",
    "packed_tables",
    "sensorless_one",
    "solve_small",
    "torque_sensitivity",
    "warm_run",
    "warmup_batch",
    "warmup_single",
]


def packed_tables(problem: StaticProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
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


@compiled
def solve_small(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, bool]:
    """Solve A x = b (A square, tiny) by Gaussian elimination with partial pivoting; (x, ok).

    No row equilibration; singular when a pivot is not finite or not > 1e-300.
    """
    x, ok = lu_solve(A, b, 1e-300, False)
    return x, ok


@compiled
def motor_torque_sensitivity(
    T: np.ndarray, G: np.ndarray, active: np.ndarray, motor_vector: np.ndarray
) -> np.ndarray:
    """|d lam_c / d tau| for every contact (0 for open ones) at a static equilibrium.

    Differentiating R(theta, lam; tau) = K theta - tau b - Q - G^T lam = 0 and g_c(theta) = 0
    (closed contacts) with respect to the motor torque gives the bordered system
    [T, -G_a^T; G_a, 0] [dtheta; dlam] = [b; 0], b = ``motor_vector`` (e_1: the paper's motor on
    joint 1; a coupled chain's b, docs/frem_coupled.md).  Joints whose row and column are empty
    (zero-stiffness joints with no distal load, held at rest by the solver) are left out.  NaN
    when the system is singular.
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
        b[a] = motor_vector[idx[a]]
    out = np.zeros(nc)
    x, ok = solve_small(A, b)
    if not ok:
        out[:] = np.nan
        return out
    for k in range(cidx.size):
        out[cidx[k]] = abs(x[idx.size + k])
    return out


@compiled
def torque_sensitivity(T: np.ndarray, G: np.ndarray, active: np.ndarray) -> np.ndarray:
    """:func:`motor_torque_sensitivity` with the motor on joint 1 (b = e_1)."""
    e1 = np.zeros(T.shape[0])
    e1[0] = 1.0
    out: np.ndarray = motor_torque_sensitivity(T, G, active, e1)
    return out


@compiled
def sensorless_one(
    lengths: np.ndarray,
    base_offset: float,
    k: np.ndarray,
    table: np.ndarray,
    contacts: np.ndarray,
    params: np.ndarray,
    tau: float,
    theta0: np.ndarray,
    lam0: np.ndarray,
    active0: np.ndarray,
    uncertainty: bool,
    torque_sigma: float,
) -> tuple[Any, ...]:
    """One warm-started sensorless quasi-static solve and its read-out, compiled (the 1 kHz path).

    The solve of :meth:`StaticProblem.solve` with ``warm_start`` (frem/kernels.solve_static,
    eqs. 16-18, on copies of ``theta0``, ``lam0``, ``active0``) and, when it converged, what
    :meth:`Estimator.update` reads from it: the contact with the largest multiplier,
    its force lam n, link, offset and point, the force's 1-sigma (|d lam / d tau| torque_sigma
    from the bordered tangent, as the Python path) and the fingertip (eq. 3),
    in the same operations.  ``table`` is the caller's copy of the load table (row 0 gets tau).

    Returns (status, nit, switches, max |R|, theta, lam, active, R, info, fixed, force, point, tip,
    [contact index (-1 none), link (0 none), offset, sigma]); the read-out is NaN unless status
    is 0.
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
    st, nit, sw, rn = solve_static(
        lengths, base_offset, k, table, contacts, 1.0, th, lm, ac, params, R, info, fixed
    )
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
                _, _, T, G, _ = residual_and_tangent(
                    lengths, base_offset, k, table, contacts, 1.0, th, lm, ac
                )
                scal[3] = torque_sensitivity(T, G, ac)[c] * torque_sigma
            else:
                scal[3] = 0.0
    else:
        force[0] = 0.0
        force[1] = 0.0
        if uncertainty:
            scal[3] = 0.0
    x, y, phi = 0.0, 0.0, 0.0
    for i in range(n):  # eq. 3, summed in the order of Chain.fingertip (same rounding)
        phi += th[i]
        x += lengths[i] * np.cos(phi)
        y += lengths[i] * np.sin(phi)
    tip[0] = base_offset + x
    tip[1] = y
    return st, nit, sw, rn, th, lm, ac, R, info, fixed, force, point, tip, scal


@compiled
def warm_run(
    lengths: np.ndarray,
    base_offset: float,
    k: np.ndarray,
    table: np.ndarray,
    contacts: np.ndarray,
    params: np.ndarray,
    torques: np.ndarray,
    start: int,
    theta: np.ndarray,
    lam: np.ndarray,
    active: np.ndarray,
    TH: np.ndarray,
    LAM: np.ndarray,
    ACT: np.ndarray,
    NRM: np.ndarray,
    NIT: np.ndarray,
    RN: np.ndarray,
    OK: np.ndarray,
) -> int:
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
        st, nit, _sw, rn = solve_static(
            lengths, base_offset, k, table, contacts, 1.0, th, lm, ac, params, R, info, fixed
        )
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


@functools.cache
def warmup_single() -> None:
    """Compile (or load from numba's cache) the single-sample helpers once, outside the hot path."""
    torque_sensitivity(np.eye(2), np.zeros((1, 2)), np.ones(1, dtype=np.bool_))
    solve_small(np.eye(2), np.ones(2))


@functools.cache
def warmup_batch() -> None:
    """Compile (or load from numba's cache) the replay's batch kernel, outside timed code."""
    z = np.zeros(1)
    e = np.zeros((1, 0))
    warm_run(
        np.array([0.01]),
        0.0,
        np.array([1.0]),
        np.zeros((1, 6)),
        np.zeros((0, 7)),
        np.array([1e-10, 1e-12, 1e-12, 10.0, 0.5, 8.0]),
        np.array([0.001]),
        0,
        z.copy(),
        np.zeros(0),
        np.zeros(0, dtype=np.bool_),
        np.zeros((1, 1)),
        e,
        np.zeros((1, 0), dtype=np.bool_),
        np.zeros((1, 0, 2)),
        np.zeros(1, dtype=np.int64),
        np.zeros(1),
        np.zeros(1, dtype=np.bool_),
    )
