"""Inverse estimate of the contact force from measured link angles and motor torque.

At a measured configuration theta (tracker) with motor torque tau (current sensor), the joint
equilibrium (eqs. 17, 18, 24 with the motor on joint 1 only)

    b(theta) = K theta - tau e_1 - Q_other(theta) = J(theta)^T f        (N equations)

is linear in the unknown contact force f at a known point (link, offset).  It is solved by
(generalised) least squares through J^T:

- ``direction="free"``: f = (fx, fy), both components;
- ``direction="normal"``: f = F n_L (the follower / frictionless-object assumption of Fig. 7);
- ``direction=(ux, uy)``: f = F u, a known fixed direction (the load cell, Fig. 6);
- ``direction="auto"`` (default): "free" when both components are observable (weighted design
  matrix condition number <= ``cond_max``), else "normal".  For a nearly straight finger the
  force component along the finger has almost no lever arm, so only the normal part is
  observable.

Uncertainty: with a noise model (``theta_sigma``, ``torque_sigma``) the residual covariance is
propagated to first order, C_r = T_f Sigma_theta T_f^T + sigma_tau^2 e_1 e_1^T with T_f the
tangent K - dQ/dtheta at the estimate (it includes the theta-dependence of J), the estimate is
the GLS one (iterated, since T_f depends on f) and Cov(f) = (A^T C_r^+ A)^-1.  Without a noise
model, Cov(f) = s^2 (A^T A)^-1 from the residual variance s^2 = RSS / (m - p).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import kernels as _k
from .chain import Chain
from .loads import FremError, Load, MotorTorque, _theta, check_link

__all__ = ["ForceEstimate", "estimate_contact_force", "locate_contact"]


@dataclass(frozen=True)
class ForceEstimate:
    """Least-squares contact force estimate.

    Attributes:
        force: force the environment applies to the finger (2,) [N], in finray_base.
        magnitude, magnitude_sigma: |force| [N] and its 1-sigma uncertainty (delta method).
        covariance: covariance of ``force`` (2, 2) [N^2] (rank 1 for one-parameter directions).
        direction: "free", "normal" or "fixed" (the model used).
        observable: the fitted parameters are well determined (condition <= cond_max).
        condition: condition number of the (weighted) design matrix.
        residual: equation residual b - A p (N,) [N m]; residual_norm its max-abs.
        chi2, dof: weighted squared residual and degrees of freedom (chi2 ~ dof when the noise
            model is right); without a noise model chi2 = RSS [N^2 m^2].
        link, offset, point: where the force acts (1-based link, metres, position).
        success, message: False with a reason when the estimate is not meaningful.
    """

    force: np.ndarray
    magnitude: float
    magnitude_sigma: float
    covariance: np.ndarray
    direction: str
    observable: bool
    condition: float
    residual: np.ndarray
    residual_norm: float
    chi2: float
    dof: int
    link: int
    offset: float
    point: np.ndarray
    success: bool
    message: str


def _theta_cov(n: int, theta_sigma) -> np.ndarray | None:
    if theta_sigma is None:
        return None
    s = np.asarray(theta_sigma, dtype=float)
    if not np.all(np.isfinite(s)) or np.any(s < 0) and s.ndim < 2:
        raise FremError(f"theta_sigma must be finite and >= 0, got {theta_sigma!r}")
    if s.ndim == 0:
        return np.eye(n) * float(s) ** 2
    if s.shape == (n,):
        return np.diag(s ** 2)
    if s.shape == (n, n):
        if not np.allclose(s, s.T) or np.linalg.eigvalsh(s).min() < -1e-15 * max(1.0, np.abs(s).max()):
            raise FremError("theta covariance must be symmetric positive semi-definite")
        return s
    raise FremError(f"theta_sigma must be a scalar, ({n},) sigmas or an ({n}, {n}) covariance, got shape {s.shape}")


def _pack(chain: Chain, loads: Sequence[Load]):
    rows = [ld.row(chain) for ld in loads if not isinstance(ld, MotorTorque)]
    return np.array(rows, dtype=float).reshape(-1, _k.LOAD_COLS)


def estimate_contact_force(chain: Chain, theta, motor_torque: float, link: int, offset: float, *,
                           direction="auto", theta_sigma=None, torque_sigma: float = 0.0,
                           other_loads: Sequence[Load] = (), joints: Sequence[int] | None = None,
                           cond_max: float = 1e4, iterations: int = 3) -> ForceEstimate:
    """Contact force at (``link``, ``offset``) from measured ``theta`` and ``motor_torque``.

    Args:
        chain: the FREM chain (stiffness included).
        theta: measured relative joint angles (N,) [rad].
        motor_torque: measured motor torque [N m] (generalised force on joint 1).
        link, offset: where the contact acts (1-based link, metres from its proximal joint).
        direction: "auto", "free", "normal" or a unit 2-vector (see module docstring).
        theta_sigma: angle noise: scalar, per-joint sigmas (N,) or an (N, N) covariance [rad].
        torque_sigma: motor-torque noise sigma [N m].
        other_loads: further known loads (their torques are subtracted from b).
        joints: 1-based joint equations to use (default all N).
        cond_max: largest acceptable condition number of the weighted design matrix.
        iterations: GLS re-weighting passes (the weight depends on the estimate).
    """
    th = _theta(chain, theta)
    n = chain.n
    tau = float(motor_torque)
    if not np.isfinite(tau):
        raise FremError(f"motor torque must be finite, got {motor_torque!r}")
    link = int(link)
    if link < 1:
        raise FremError(f"link numbers start at 1, got {link}")
    check_link(chain, link, float(offset))
    sig_tau = float(torque_sigma)
    if not np.isfinite(sig_tau) or sig_tau < 0:
        raise FremError(f"torque_sigma must be finite and >= 0, got {torque_sigma!r}")
    cov_th = _theta_cov(n, theta_sigma)
    rows = np.arange(n) if joints is None else np.asarray(sorted({int(j) - 1 for j in joints}))
    if rows.size == 0 or rows.min() < 0 or rows.max() >= n:
        raise FremError(f"joints must be 1-based joint numbers within 1..{n}, got {joints!r}")
    other = _pack(chain, other_loads)
    tau += sum(ld.torque for ld in other_loads if isinstance(ld, MotorTorque))
    Q0, dQ0, _, _ = _k.generalized_force(chain.lengths, chain.base_offset, other, np.zeros((0, _k.CONTACT_COLS)),
                                         th, np.zeros(0))
    b = chain.stiffness * th - Q0
    b[0] -= tau
    # unit-force generalised torques (columns of A) and their theta-derivatives
    def unit(fx, fy, follower=False):
        row = np.array([[_k.LOAD_FOLLOWER if follower else _k.LOAD_FIXED_FORCE, link - 1, float(offset),
                         fx, fy, 0.0]])
        Q, dQ, _, _ = _k.generalized_force(chain.lengths, chain.base_offset, row,
                                           np.zeros((0, _k.CONTACT_COLS)), th, np.zeros(0))
        return Q, dQ

    phi_l = chain.link_orientations(th)[link - 1]
    normal = np.array([-np.sin(phi_l), np.cos(phi_l)])
    ex, dex = unit(1.0, 0.0)
    ey, dey = unit(0.0, 1.0)
    en, den = unit(1.0, 0.0, follower=True)
    if isinstance(direction, str):
        if direction not in ("auto", "free", "normal"):
            raise FremError(f"direction must be 'auto', 'free', 'normal' or a 2-vector, got {direction!r}")
        modes = ["free", "normal"] if direction == "auto" else [direction]
    else:
        u = np.asarray(direction, dtype=float).reshape(-1)
        if u.size != 2 or not np.all(np.isfinite(u)) or np.hypot(*u) < 1e-12:
            raise FremError(f"direction vector must be a finite non-zero 2-vector, got {direction!r}")
        u = u / np.hypot(*u)
        modes = ["fixed"]
    T0 = np.diag(chain.stiffness) - dQ0
    point = chain.point_on_link(th, link, float(offset))

    for mode in modes:
        if mode == "free":
            A = np.column_stack((ex, ey))
            dA = (dex, dey)
            to_force = np.eye(2)
        elif mode == "normal":
            A = en[:, None]
            dA = (den,)
            to_force = normal[:, None]
        else:
            A = (u[0] * ex + u[1] * ey)[:, None]
            dA = (u[0] * dex + u[1] * dey,)
            to_force = u[:, None]
        Ar, br = A[rows], b[rows]
        p = np.linalg.lstsq(Ar, br, rcond=None)[0]
        W = None
        if cov_th is not None or sig_tau > 0:
            for _ in range(max(1, iterations)):
                Tf = T0 - sum(pi * d for pi, d in zip(p, dA))
                C = Tf @ (cov_th if cov_th is not None else np.zeros((n, n))) @ Tf.T
                C[0, 0] += sig_tau ** 2
                Cr = C[np.ix_(rows, rows)]
                W = np.linalg.pinv(Cr, rcond=1e-12, hermitian=True)
                Mw = Ar.T @ W @ Ar
                p = np.linalg.lstsq(Mw, Ar.T @ W @ br, rcond=None)[0]
        r = br - Ar @ p
        if W is not None:
            Mw = Ar.T @ W @ Ar
            chi2 = float(r @ W @ r)
            dof = int(np.linalg.matrix_rank(W, hermitian=True)) - p.size
        else:
            Mw = Ar.T @ Ar
            chi2 = float(r @ r)
            dof = rows.size - p.size
        sv = np.linalg.svd(Mw, compute_uv=False)
        cond = float(np.sqrt(sv.max() / sv.min())) if sv.min() > 0 else np.inf
        observable = bool(cond <= cond_max)
        if mode == "free" and not observable and direction == "auto":
            continue  # the along-finger component has no lever arm: fall back to "normal"
        if W is not None:
            cov_p = np.linalg.pinv(Mw)
        else:
            s2 = chi2 / dof if dof > 0 else np.nan
            cov_p = s2 * np.linalg.pinv(Mw)
        force = to_force @ p
        cov_f = to_force @ cov_p @ to_force.T
        mag = float(np.hypot(*force))
        g = force / mag if mag > 0 else np.array([1.0, 0.0]) if mode == "free" else to_force[:, 0]
        msig = float(np.sqrt(max(0.0, g @ cov_f @ g))) if np.all(np.isfinite(cov_f)) else np.nan
        res_full = np.zeros(n)
        res_full[rows] = r
        ok = observable and bool(np.all(np.isfinite(force)))
        msg = "ok" if ok else (f"force not observable at this configuration (condition {cond:.3g} > {cond_max:g}); "
                               "give a direction")
        return ForceEstimate(force, mag, msig, cov_f, mode, observable, cond, res_full,
                             float(np.abs(r).max()), chi2, int(dof), link, float(offset), point, ok, msg)
    raise AssertionError("unreachable")  # pragma: no cover


def locate_contact(chain: Chain, theta, motor_torque: float, *, links: Sequence[int] | None = None,
                   offsets_per_link: int = 5, **kwargs) -> ForceEstimate:
    """Contact location unknown: try a grid of (link, offset) and keep the smallest chi2.

    Uses ``direction="normal"`` unless given.  Links beyond the last joint that is bent by a load
    cannot be distinguished from each other; ties go to the most proximal candidate.
    """
    kwargs.setdefault("direction", "normal")
    cands = range(1, chain.n + 1) if links is None else links
    best: ForceEstimate | None = None
    for link in cands:
        a = chain.lengths[int(link) - 1]
        for off in np.linspace(0.0, a, max(2, int(offsets_per_link))):
            est = estimate_contact_force(chain, theta, motor_torque, int(link), float(off), **kwargs)
            if not est.success:
                continue
            if best is None or est.chi2 < best.chi2 * (1 - 1e-9):
                best = est
    if best is None:
        raise FremError("no candidate contact location gave an observable force")
    return best
