"""Compiled TR-BDF2 for the FREM models with inertia and without: one driver, two right-hand sides.

The same algorithm as :func:`.integrate.trbdf2` (trapezoidal stage to t + gamma h, BDF2 stage to
t + h, one LU of B - (gamma/2) h J per step, embedded estimate C h^3 y''' filtered by that LU,
simplified Newton with the RADAU5 convergence test, dense output through the last three step
ends, restarts at input breakpoints), compiled with numba for

- ``MODEL_FULL``: eq. 27, y = [theta, theta'], B = I,
  theta'' = M^-1 (tau_m e_1 + sum s_g Q_g + penalty contacts - K theta - C theta' - b),
  with M, b from the recursions of :mod:`.recursions` and the analytic Jacobian
  d theta''/d theta = M^-1 (dF/d theta - d tau_RB/d theta),
  d theta''/d theta' = -M^-1 (C + db/d theta');
- ``MODEL_FIRST_ORDER``: C theta' = F(t, theta) (inertia dropped; zero entries of B algebraic,
  made consistent at each segment start).

F and dF/d theta are :func:`applied_force` (the loads through :mod:`.kernels`, the one place the
load equations are written), on the scene packed by :func:`.jit_first_order.compile_scene`.
:func:`integrate_first_order` and :func:`integrate_full` are the offline entry points
(:func:`.integrate.simulate`); :func:`run_samples` steps sample after sample AND reads each one
out (angles, fingertip, contact force, residual) for the estimator and the replay.

*Held joints* (``held``): joints whose angle the model holds fixed, theta'_j = theta''_j = 0 (their
equation is dropped, the rest of the chain still carries their links' inertia).  The full model
holds the free hinges beyond every load (k = c = 0: eq. 19's last joint), the k, c -> 0+ limit the
inertia-free models and the statics take (docs/frem-dynamics.md, "the free tip joint"); ``hinge=
"free"`` keeps the paper-literal free hinge instead.

:func:`step_flat` is one sample interval for the per-sample steppers of :mod:`.stepping` (the same
compiled driver, its step size carried over).
"""

# The numba kernels take positional, unannotated arrays (numba types them at the call):
# mypy: disable-error-code="no-untyped-def, no-untyped-call"
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import jit_first_order as _jfo
from . import kernels as _k
from . import recursions as _rec
from .compiled import compiled
from .errors import DynamicsError
from .oderesult import OdeResult

__all__ = [
    "MODEL_FIRST_ORDER",
    "MODEL_FULL",
    "ST_THETA",
    "FullScene",
    "compile_full",
    "held_joints",
    "integrate_first_order",
    "integrate_full",
    "newton_tol",
    "pack_flat",
    "pack_readout",
    "read_row",
    "readout",
    "run_samples",
    "step_flat",
    "warmup",
]

MODEL_FIRST_ORDER = 0
MODEL_FULL = 1

_GAMMA = 2.0 - math.sqrt(2.0)
_D = _GAMMA / 2.0
_W1 = 1.0 / (_GAMMA * (2.0 - _GAMMA))
_W0 = -((1.0 - _GAMMA) ** 2) / (_GAMMA * (2.0 - _GAMMA))
_C_LTE = (3.0 * _GAMMA**2 - 4.0 * _GAMMA + 2.0) / (12.0 * (2.0 - _GAMMA))
_EPS = float(np.finfo(float).eps)
OK, MAX_STEPS, NOT_FINITE, UNDERFLOW_NEWTON, UNDERFLOW_ERROR, INCONSISTENT, SINGULAR = range(7)
MESSAGES = _jfo.MESSAGES


# ====================================================================== right-hand sides
@compiled
def applied_force(
    t,
    theta,
    tangent,
    lengths,
    b0,
    k,
    motor,
    tables,
    group_start,
    group_sig,
    crows,
    crow_sig,
    kpen,
    sig_start,
    sig_end,
    kt,
    ku,
):
    """F = tau_m e_1 + sum_g s_g Q_g - K theta + penalty contacts (eqs. 21, 24, 27) and, if
    ``tangent``, dF/dtheta ((0, 0) otherwise), as FingerDynamics.applied_force, in one pass of
    the kernels' load terms (:func:`.kernels.load_eval`, :func:`.kernels.contact_eval`), without
    the dense tangent when it is not wanted (the Newton iterations).
    """
    n = theta.size
    phi = np.empty(n)
    cs = np.empty(n)
    sn = np.empty(n)
    o = np.empty((n + 1, 2))
    _k.kinematics(lengths, b0, theta, phi, cs, sn, o)
    F = np.empty(n)
    # -K theta with K diagonal (the joint springs, eq. 19).  A coupled stiffness matrix would
    # enter here and in dF below (packed by pack_flat; the first-order stepper's closed-form
    # distal joints, decay() and _read_row's k_j theta_j, assume a diagonal K too).
    for j in range(n):
        F[j] = -k[j] * theta[j]
    dF = np.zeros((n, n)) if tangent else np.zeros((0, 0))
    if tangent:
        for j in range(n):
            dF[j, j] = -k[j]
    F[0] += _jfo._pwl(t, kt, ku, sig_start[motor], sig_end[motor])
    for g in range(group_sig.size):
        sg = group_sig[g]
        s = _jfo._pwl(t, kt, ku, sig_start[sg], sig_end[sg])
        if s != 0.0:
            for r in range(group_start[g], group_start[g + 1]):
                _k.load_eval(int(tables[r, 0]), tables[r], lengths, phi, cs, sn, s, F, dF, tangent)
    if crow_sig.size:
        grad = np.empty(n)
        info = np.empty(_k.INFO_COLS)
        no = n < 0  # a run-time False (see kernels.contact_eval)
        for c in range(crow_sig.size):
            sc = crow_sig[c]
            s = _jfo._pwl(t, kt, ku, sig_start[sc], sig_end[sc])
            if s == 0.0:
                continue
            code = int(crows[c, 0])
            gap = _k.contact_eval(
                code, crows[c], lengths, phi, cs, sn, o, 0.0, grad, F, dF, no, info
            )
            if (
                gap < 0.0
            ):  # penetrating: lam = k_p (-g), Q = lam grad g, dQ = lam hess g - k_p grad grad^T
                _k.contact_eval(
                    code,
                    crows[c],
                    lengths,
                    phi,
                    cs,
                    sn,
                    o,
                    -s * kpen[c] * gap,
                    grad,
                    F,
                    dF,
                    tangent,
                    info,
                )
                if tangent:
                    w = s * kpen[c]
                    for j in range(n):
                        for i in range(n):
                            dF[j, i] -= w * grad[j] * grad[i]
    return F, dF


@compiled
def _solve_rows(mm, rhs, keep):
    """x with M_kk x_k = rhs_k on the kept rows/columns (x = 0 elsewhere), rhs (n,) or (n, m)."""
    idx = np.flatnonzero(keep)
    nk = idx.size
    sub = np.empty((nk, nk))
    for p in range(nk):
        for q in range(nk):
            sub[p, q] = mm[idx[p], idx[q]]
    lu, piv, ok = _k.lu_factor(sub)
    return idx, lu, piv, ok


@compiled
def _full_eval(t, y, want_jac, scene, body, damping, keep):
    """f(t, y) of eq. 27 in first-order form, and (if ``want_jac``) the blocks of df/dy:
    (N, 2N) [d theta''/d theta, d theta''/d theta'] (the upper half is [0, diag(keep)])."""
    a, m, c, e, izz = body
    n = a.size
    th = y[:n].copy()
    om = y[n:].copy()
    for j in range(n):
        if not keep[j]:
            om[j] = 0.0
    F, dF = applied_force(t, th, want_jac, *scene)
    if want_jac:
        w, wp, omega, mm, b = _rec.absolute_terms(th, om, a, m, c, e, izz)
    else:
        mm, b = _rec.mass_matrix_and_bias(th, om, a, m, c, e, izz)
    idx, lu, piv, ok = _solve_rows(mm, F, keep)
    f = np.zeros(2 * n)
    if not ok:
        f[:] = np.nan
        return f, np.zeros((n, 2 * n))
    r = np.empty(idx.size)
    for p in range(idx.size):
        j = idx[p]
        r[p] = F[j] - damping[j] * om[j] - b[j]
    x = _k.lu_substitute(lu, piv, r)
    acc = np.zeros(n)
    for p in range(idx.size):
        acc[idx[p]] = x[p]
    for j in range(n):
        f[j] = om[j]
        f[n + j] = acc[j]
    if not want_jac:
        return f, np.zeros((0, 0))
    dtau_dth, db_dom = _rec.derivatives(w, wp, omega, acc)
    jac = np.zeros((n, 2 * n))
    col = np.empty(idx.size)
    for q in range(2 * n):
        for p in range(idx.size):
            j = idx[p]
            if q < n:
                col[p] = dF[j, q] - dtau_dth[j, q]
            else:
                col[p] = -db_dom[j, q - n] - (damping[j] if q - n == j else 0.0)
        x = _k.lu_substitute(lu, piv, col)
        for p in range(idx.size):
            jac[idx[p], q] = x[p]
    return f, jac


@compiled
def _eval(model, t, y, want_jac, scene, body, damping, keep):
    if model == MODEL_FULL:
        return _full_eval(t, y, want_jac, scene, body, damping, keep)
    return applied_force(t, y, want_jac, *scene)


# ====================================================================== iteration matrix
@compiled
def _factor(model, bmat, dh, jac, keep):
    """Factorise the iteration matrix B - dh J.

    Full model (B = I, J = [[0, K], [X, Y]], K = diag(keep)): only the Schur complement
    S = I - dh Y - dh^2 X K (N x N) is factorised, see :func:`_solve`.
    """
    if model != MODEL_FULL:
        return _k.lu_factor(bmat - dh * jac)
    n = jac.shape[0]
    s = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            v = -dh * jac[i, n + j]
            if keep[j]:
                v -= dh * dh * jac[i, j]
            s[i, j] = v
        s[i, i] += 1.0
    return _k.lu_factor(s)


@compiled
def _solve(model, lu, piv, r, dh, jac, keep):
    """x with (B - dh J) x = r from :func:`_factor` (full model: z2 = S^-1 (r2 + dh X r1),
    z1 = r1 + dh K z2)."""
    if model != MODEL_FULL:
        return _k.lu_substitute(lu, piv, r)
    n = jac.shape[0]
    rhs = np.empty(n)
    for i in range(n):
        acc = r[n + i]
        for j in range(n):
            acc += dh * jac[i, j] * r[j]
        rhs[i] = acc
    z2 = _k.lu_substitute(lu, piv, rhs)
    x = np.empty(2 * n)
    for j in range(n):
        x[j] = r[j] + (dh * z2[j] if keep[j] else 0.0)
        x[n + j] = z2[j]
    return x


@compiled
def _jv(model, jac, v, keep):
    """J v (full model: J from its lower blocks, the upper half is [0, diag(keep)])."""
    if model != MODEL_FULL:
        return jac @ v
    n = jac.shape[0]
    out = np.empty(2 * n)
    for j in range(n):
        out[j] = v[n + j] if keep[j] else 0.0
    low = jac @ v
    for j in range(n):
        out[n + j] = low[j]
    return out


# ====================================================================== the driver
@compiled
def _wrms(v, scale):
    acc = 0.0
    for i in range(v.size):
        w = v[i] / scale[i]
        acc += w * w
    return math.sqrt(acc / v.size)


@compiled
def _finite(v):
    return math.isfinite(np.sum(v))


@compiled
def _clamp(t, lo, hi):
    return min(max(t, lo), hi)


@compiled
def _newton(
    model,
    t,
    z,
    bdiag,
    rhs,
    dh,
    lu,
    piv,
    jac,
    scale,
    tol,
    maxiter,
    faccon_in,
    stats,
    scene,
    body,
    damping,
    keep,
):
    """Simplified Newton for B z - dh f(t, z) = rhs (RADAU5 test; f extrapolated with J)."""
    faccon = max(faccon_in, 2.220446049250313e-16) ** 0.8
    dz_old = -1.0
    f = np.zeros(z.size)
    for _ in range(maxiter):
        f, _ = _eval(model, t, z, False, scene, body, damping, keep)
        stats[0] += 1
        stats[5] += 1
        if not _finite(f):
            return z, f, False, 1.0
        dz = -_solve(model, lu, piv, bdiag * z - dh * f - rhs, dh, jac, keep)
        z = z + dz
        dzn = _wrms(dz, scale)
        if dz_old >= 0.0:
            rate = dzn / dz_old
            if rate >= 1.0:
                return z, f, False, 1.0
            faccon = rate / (1.0 - rate)
        if dzn == 0.0 or faccon * dzn < tol:
            return z, f + _jv(model, jac, dz, keep), True, faccon
        dz_old = dzn
    return z, f, False, 1.0


@compiled
def _quad(ts, t0, y0, tg, yg, t1, y1, out_y, out_p, row):
    d0 = (t0 - tg) * (t0 - t1)
    dg = (tg - t0) * (tg - t1)
    d1 = (t1 - t0) * (t1 - tg)
    a0 = (ts - tg) * (ts - t1) / d0
    ag = (ts - t0) * (ts - t1) / dg
    a1 = (ts - t0) * (ts - tg) / d1
    b0 = (2 * ts - tg - t1) / d0
    bg = (2 * ts - t0 - t1) / dg
    b1 = (2 * ts - t0 - tg) / d1
    for j in range(y0.size):
        out_y[row, j] = a0 * y0[j] + ag * yg[j] + a1 * y1[j]
        out_p[row, j] = b0 * y0[j] + bg * yg[j] + b1 * y1[j]


@compiled
def _consistent(model, t, y, alg, stats, scene, body, damping, keep):
    """Newton on the algebraic rows (zero entries of B) over the algebraic components."""
    idx = np.flatnonzero(alg)
    for _ in range(50):
        f, jac = _eval(model, t, y, True, scene, body, damping, keep)
        stats[0] += 1
        stats[1] += 1
        fa = f[idx]
        if _finite(fa) and np.max(np.abs(fa)) <= 1e-12 * max(1.0, np.max(np.abs(f))):
            return True
        jaa = np.empty((idx.size, idx.size))
        for p in range(idx.size):
            for q in range(idx.size):
                jaa[p, q] = jac[idx[p], idx[q]]
        lu_a, piv_a, regular = _k.lu_factor(jaa)
        if not regular:
            return False
        dy = _k.lu_substitute(lu_a, piv_a, -fa)
        for p in range(idx.size):
            y[idx[p]] += min(0.5, max(-0.5, dy[p]))
    return False


@compiled
def _run(
    model,
    y0,
    bdiag,
    bounds,
    t_eval,
    rtol,
    atol,
    max_steps,
    maxiter,
    newton_tol,
    h0,
    faccon0,
    scene,
    body,
    damping,
    keep,
    carry,
):
    """TR-BDF2 over the segments ``bounds``; returns outputs at ``t_eval`` and the step to try next.

    ``atol`` is per component (n,).  ``carry``: a last step shortened to land on a segment end
    does not shrink the next one (the per-sample steppers and the full model; the first-order
    offline path keeps :func:`.integrate.trbdf2`'s step sequence exactly).
    """
    n = y0.size
    m = t_eval.size
    out_y = np.zeros((m, n))
    out_p = np.zeros((m, n))
    stats = np.zeros(6, dtype=np.int64)  # nfev, njev, nlu, nsteps, nreject, nit
    y = y0.copy()
    t0 = bounds[0]
    alg = bdiag == 0.0
    binv = np.zeros(n)
    for j in range(n):
        if not alg[j]:
            binv[j] = 1.0 / bdiag[j]
    bmat = np.diag(bdiag)
    nout = 0
    while nout < m and t_eval[nout] < t0:
        nout += 1
    faccon = faccon0
    step = h0
    for seg in range(bounds.size - 1):
        a = bounds[seg]
        b = bounds[seg + 1]
        delta = 8.0 * 2.220446049250313e-16 * max(1.0, abs(a), abs(b))
        lo = a + delta
        hi = b - delta
        if hi <= lo:
            lo = 0.5 * (a + b)
            hi = lo
        if np.any(alg) and not _consistent(
            model, _clamp(a, lo, hi), y, alg, stats, scene, body, damping, keep
        ):
            return out_y, out_p, nout, INCONSISTENT, a, stats, step, faccon
        f0, jac = _eval(model, _clamp(a, lo, hi), y, True, scene, body, damping, keep)
        stats[0] += 1
        stats[1] += 1
        if not _finite(f0):
            return out_y, out_p, nout, NOT_FINITE, a, stats, step, faccon
        slope = binv * f0
        if seg == 0 and nout < m and t_eval[nout] <= t0:
            out_y[nout] = y
            out_p[nout] = slope
            nout += 1
        t = a
        if seg > 0 or not step > 0.0:
            scale = atol + rtol * np.abs(y)
            d0 = _wrms(y, scale)
            d1 = _wrms(slope, scale)
            step = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
            step = min(max(step, 1e-12 * (b - a)), b - a, 0.1 * (b - a))
        step = min(step, b - a)
        have_prev = False
        tp = 0.0
        yp = y.copy()
        while t < b:
            if stats[3] + stats[4] >= max_steps:
                return out_y, out_p, nout, MAX_STEPS, t, stats, step, faccon
            last = t + step >= b - 1e-12 * max(1.0, abs(b))
            full_step = step
            if last:
                step = b - t
            lu, piv, regular = _factor(model, bmat, _D * step, jac, keep)
            if not regular:
                return out_y, out_p, nout, SINGULAR, t, stats, step, faccon
            stats[2] += 1
            scale = atol + rtol * np.abs(y)
            tg = t + _GAMMA * step
            dh = _D * step
            rhs = bdiag * y + dh * f0
            yg, fg, ok, faccon = _newton(
                model,
                _clamp(tg, lo, hi),
                y + _GAMMA * step * slope,
                bdiag,
                rhs,
                dh,
                lu,
                piv,
                jac,
                scale,
                newton_tol,
                maxiter,
                faccon,
                stats,
                scene,
                body,
                damping,
                keep,
            )
            y1 = yg
            f1 = fg
            if ok:
                rhs = bdiag * (_W1 * yg + _W0 * y)
                y1, f1, ok, faccon = _newton(
                    model,
                    _clamp(t + step, lo, hi),
                    y + (yg - y) / _GAMMA,
                    bdiag,
                    rhs,
                    dh,
                    lu,
                    piv,
                    jac,
                    scale,
                    newton_tol,
                    maxiter,
                    faccon,
                    stats,
                    scene,
                    body,
                    damping,
                    keep,
                )
            if not ok:
                stats[4] += 1
                step *= 0.25
                if step < 1e-14 * max(1.0, abs(t)):
                    return out_y, out_p, nout, UNDERFLOW_NEWTON, t, stats, step, faccon
                f0, jac = _eval(model, _clamp(t, lo, hi), y, True, scene, body, damping, keep)
                stats[0] += 1
                stats[1] += 1
                continue
            est = _solve(
                model,
                lu,
                piv,
                2.0 * _C_LTE * step * ((f1 - fg) / (1.0 - _GAMMA) - (fg - f0) / _GAMMA),
                _D * step,
                jac,
                keep,
            )
            err = _wrms(est, atol + rtol * np.maximum(np.abs(y), np.abs(y1)))
            if not math.isfinite(err):
                err = math.inf
            if err > 1.0:
                stats[4] += 1
                step *= min(0.9, max(0.2, 0.9 * err ** (-1.0 / 3.0)))
                if step < 1e-14 * max(1.0, abs(t)):
                    return out_y, out_p, nout, UNDERFLOW_ERROR, t, stats, step, faccon
                continue
            t_new = b if last else t + step
            if not _finite(y1):
                return out_y, out_p, nout, NOT_FINITE, t_new, stats, step, faccon
            while nout < m and t_eval[nout] <= t_new:
                if have_prev:
                    _quad(t_eval[nout], tp, yp, t, y, t_new, y1, out_y, out_p, nout)
                else:
                    _quad(t_eval[nout], t, y, tg, yg, t_new, y1, out_y, out_p, nout)
                nout += 1
            slope = (y1 - y) / step
            tp = t
            yp = y
            have_prev = True
            t = t_new
            y = y1
            stats[3] += 1
            if t < b:
                f0, jac = _eval(model, _clamp(t, lo, hi), y, True, scene, body, damping, keep)
                stats[0] += 1
                stats[1] += 1
            fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** (-1.0 / 3.0)))
            step = step * fac
            if last and carry:
                step = max(step, full_step)
    return out_y, out_p, nout, OK, bounds[-1], stats, step, faccon


# ====================================================================== scenes
@dataclass(frozen=True)
class FullScene:
    """A :class:`~.dynamics.FingerDynamics` packed for the compiled drivers.

    Attributes:
        scene: the loads and signals (:class:`.jit_first_order.CompiledScene` arguments).
        body: link parameters (:func:`.recursions.pack_body`).
        damping: joint damping c_i (N,).
        keep: joints integrated (False: held, see the module docstring).
    """

    scene: tuple[Any, ...]
    body: _rec.Body
    damping: np.ndarray
    keep: np.ndarray

    @property
    def n(self) -> int:
        return int(self.damping.size)


def held_joints(dyn: Any) -> np.ndarray:
    """Free hinges beyond every load (k = c = 0, joint > last loaded link): (N,) bool."""
    ch = dyn.chain
    beyond = np.arange(1, ch.n + 1) > dyn.last_loaded_link()
    return np.asarray((ch.stiffness == 0) & (ch.damping == 0) & beyond)


def compile_full(dyn: Any, *, hinge: str = "hold") -> FullScene | None:
    """Pack ``dyn`` for the compiled full model, or None (loads or signals the kernels lack).

    ``hinge``: "hold" (free hinges beyond every load held, the default) or "free".
    """
    if hinge not in ("hold", "free"):
        raise DynamicsError(f"hinge must be 'hold' or 'free', got {hinge!r}")
    key = f"jit_dynamics.full.{hinge}"
    derived = getattr(dyn, "derived", None)
    if derived is not None and key in derived:
        cached: FullScene | None = derived[key]
        return cached
    result = _compile_full(dyn, hinge)
    if derived is not None:
        derived[key] = result
    return result


def _compile_full(dyn: Any, hinge: str) -> FullScene | None:
    packed = _jfo._compile(dyn)
    if packed is None:
        return None
    keep = np.ones(dyn.n, dtype=np.bool_) if hinge == "free" else ~held_joints(dyn)
    assert dyn.inertia is not None  # FingerDynamics fills it in
    return FullScene(
        packed.args,
        _rec.pack_body(dyn.chain, dyn.inertia),
        np.ascontiguousarray(dyn.chain.damping, dtype=float),
        np.ascontiguousarray(keep),
    )


def _atol(atol: Any, n: int) -> np.ndarray:
    out = np.ascontiguousarray(
        np.broadcast_to(np.asarray(atol, dtype=float), (n,)), dtype=float
    ).copy()
    if not np.all(out > 0):
        raise DynamicsError(f"atol must be > 0, got {atol!r}")
    return out


def _as_any(signal: Any) -> Any:
    """A signal object as FingerDynamics takes it (signals.Signal's protocol is stricter than
    its classes: read-only dataclass fields against settable protocol members)."""
    return signal


def _newton_tol(rtol: float) -> float:
    return float(max(10 * _EPS / rtol, min(0.03, rtol**0.5)))


def _integrate(
    model: int,
    y0: np.ndarray,
    bdiag: np.ndarray,
    t_span: tuple[float, float],
    t_eval: Any,
    breakpoints: Any,
    rtol: float,
    atol: np.ndarray,
    max_steps: int,
    newton_maxiter: int,
    parts: tuple[Any, Any, np.ndarray, np.ndarray],
    carry: bool,
) -> OdeResult:
    """The offline drivers' common part: checks, segments, the compiled run, the OdeResult."""
    t0, t1 = float(t_span[0]), float(t_span[1])
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise DynamicsError(f"t_span must be finite with t1 > t0, got {t_span}")
    bounds = np.array([t0, *sorted(float(b) for b in breakpoints if t0 < b < t1), t1], dtype=float)
    te = np.ascontiguousarray(t_eval, dtype=float)
    if (
        te.ndim != 1
        or np.any(np.diff(te) < 0)
        or (te.size and (te[0] < t0 - 1e-12 or te[-1] > t1 + 1e-12))
    ):
        raise DynamicsError("t_eval must be sorted and inside t_span")
    scene, body, damping, keep = parts
    out_y, out_p, nout, status, t_stop, stats, _, _ = _run(
        model,
        np.ascontiguousarray(y0, dtype=float),
        np.ascontiguousarray(bdiag, dtype=float),
        bounds,
        te,
        float(rtol),
        atol,
        int(max_steps),
        int(newton_maxiter),
        _newton_tol(rtol),
        0.0,
        1.0,
        scene,
        body,
        damping,
        keep,
        carry,
    )
    ok = status == OK
    msg = MESSAGES[int(status)] if ok else f"{MESSAGES[int(status)]} at t = {t_stop:.6g}"
    keys = dict(
        zip(
            ("nfev", "njev", "nlu", "nsteps", "nreject", "nit"),
            (int(v) for v in stats),
            strict=True,
        )
    )
    start = int(np.searchsorted(te, t0, side="left"))
    return OdeResult(
        te[start:nout], out_y[start:nout], ok, 0 if ok else -1, msg, yp=out_p[start:nout], **keys
    )


def integrate_full(
    scene: FullScene,
    t_span: tuple[float, float],
    theta0: np.ndarray,
    dtheta0: np.ndarray,
    t_eval: np.ndarray,
    breakpoints: Any = (),
    *,
    rtol: float = 1e-4,
    atol: Any = 1e-8,
    max_steps: int = 200_000,
    newton_maxiter: int = 6,
) -> OdeResult:
    """Integrate eq. 27 with the compiled TR-BDF2; y = [theta, theta'] at ``t_eval`` (an OdeResult).

    ``atol``: a number or per component (2N,) (angles [rad], then rates [rad/s]).  Held joints
    keep their initial angle and have zero rate whatever ``dtheta0`` says.
    """
    n = scene.n
    y0 = np.concatenate(
        (np.asarray(theta0, dtype=float).reshape(n), np.asarray(dtheta0, dtype=float).reshape(n))
    )
    y0[n:][~scene.keep] = 0.0
    return _integrate(
        MODEL_FULL,
        y0,
        np.ones(2 * n),
        t_span,
        t_eval,
        breakpoints,
        rtol,
        _atol(atol, 2 * n),
        max_steps,
        newton_maxiter,
        (scene.scene, scene.body, scene.damping, scene.keep),
        True,
    )


def integrate_first_order(
    scene: _jfo.CompiledScene,
    t_span: tuple[float, float],
    y0: np.ndarray,
    mass: np.ndarray,
    t_eval: np.ndarray,
    breakpoints: Any = (),
    *,
    rtol: float = 1e-4,
    atol: float = 1e-8,
    max_steps: int = 200_000,
    newton_maxiter: int = 6,
) -> OdeResult:
    """Integrate B theta' = F(t, theta) (the first-order model, B = diag(``mass``): the damping,
    zero entries algebraic) with the compiled TR-BDF2 on ``scene``
    (:func:`.jit_first_order.compile_scene`); the same step sequence as
    :func:`.integrate.trbdf2`."""
    y = np.ascontiguousarray(y0, dtype=float).reshape(-1)
    return _integrate(
        MODEL_FIRST_ORDER,
        y,
        np.asarray(mass, dtype=float).reshape(y.size),
        t_span,
        t_eval,
        breakpoints,
        rtol,
        _atol(atol, y.size),
        max_steps,
        newton_maxiter,
        (scene.args, _NO_BODY, np.zeros(0), np.zeros(0, dtype=np.bool_)),
        False,
    )


_NO_BODY = (np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))


# ====================================================================== per-sample entry
#: layout of the integer header of a flat scene (:func:`pack_flat`)
_IH = 7
#: what :func:`step_flat` writes after the state: next step, Newton rate, status, steps, evaluations
OUT_NEXT, OUT_FACCON, OUT_STATUS, OUT_NSTEPS, OUT_NFEV = range(5)


def pack_flat(
    scene: tuple[Any, ...], body: _rec.Body, damping: np.ndarray, keep: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The compiled scene as one float and one integer array (:func:`step_flat`'s arguments).

    A call from Python pays for every argument numba checks (a tuple of arrays costs microseconds,
    two flat arrays nothing measurable): the per-sample path passes these.  The motor's two knots
    (t, t + dt) are rewritten inside :func:`step_flat`.
    """
    (
        lengths,
        b0,
        k,
        motor,
        tables,
        group_start,
        group_sig,
        crows,
        crow_sig,
        kpen,
        sig_start,
        sig_end,
        kt,
        ku,
    ) = scene
    n = int(lengths.size)
    if int(sig_end[motor] - sig_start[motor]) != 2:
        raise DynamicsError("the per-sample motor signal must have two knots (a ramp)")
    # the first-order model has no body: zeros in its place
    m, c, e, izz = (np.zeros(n) if x.size == 0 else x for x in body[1:])
    d = np.zeros(n) if damping.size == 0 else damping
    kp = (
        np.ones(n, dtype=np.int64)
        if np.asarray(keep).size == 0
        else np.asarray(keep, dtype=np.int64)
    )
    ints = [n, tables.shape[0], group_sig.size, crows.shape[0], sig_start.size, int(motor), kt.size]
    ip = np.concatenate(
        [np.array(ints, dtype=np.int64), group_start, group_sig, crow_sig, sig_start, sig_end, kp]
    ).astype(np.int64)
    fp = np.concatenate(
        [
            np.array([b0]),
            lengths,
            k,
            tables.reshape(-1),
            crows.reshape(-1),
            kpen,
            kt,
            ku,
            m,
            c,
            e,
            izz,
            d,
        ]
    ).astype(float)
    return np.ascontiguousarray(fp), np.ascontiguousarray(ip)


@compiled
def _unpack(fp, ip):
    """Views into a flat scene (inverse of :func:`pack_flat`)."""
    n, nl, ng, nc, nsig, motor, nk = ip[0], ip[1], ip[2], ip[3], ip[4], ip[5], ip[6]
    o = _IH
    group_start = ip[o : o + ng + 1]
    o += ng + 1
    group_sig = ip[o : o + ng]
    o += ng
    crow_sig = ip[o : o + nc]
    o += nc
    sig_start = ip[o : o + nsig]
    o += nsig
    sig_end = ip[o : o + nsig]
    o += nsig
    keep = ip[o : o + n] != 0
    b0 = fp[0]
    f = 1
    lengths = fp[f : f + n]
    f += n
    k = fp[f : f + n]
    f += n
    tables = fp[f : f + 6 * nl].reshape((nl, 6))
    f += 6 * nl
    crows = fp[f : f + 7 * nc].reshape((nc, 7))
    f += 7 * nc
    kpen = fp[f : f + nc]
    f += nc
    kt = fp[f : f + nk]
    f += nk
    ku = fp[f : f + nk]
    f += nk
    m = fp[f : f + n]
    c = fp[f + n : f + 2 * n]
    e = fp[f + 2 * n : f + 3 * n]
    izz = fp[f + 3 * n : f + 4 * n]
    damping = fp[f + 4 * n : f + 5 * n]
    scene = (
        lengths,
        b0,
        k,
        motor,
        tables,
        group_start,
        group_sig,
        crows,
        crow_sig,
        kpen,
        sig_start,
        sig_end,
        kt,
        ku,
    )
    return scene, (lengths, m, c, e, izz), damping, keep


@compiled
def _interval(model, scene, body, damping, keep, y, bdiag, t, dt, tau0, tau1, ctl, atol, out):
    """Integrate [t, t + dt] from ``y``, the motor linear from tau0 to tau1 (its two knots
    rewritten); ``ctl`` = [rtol, Newton tolerance, step to try, Newton rate], the last two
    updated.  The end state goes to ``out[:y.size]`` (``y`` itself on failure); returns
    (status, accepted steps, evaluations)."""
    kt = scene[12]
    ku = scene[13]
    k0 = scene[10][scene[3]]
    kt[k0] = t
    kt[k0 + 1] = t + dt
    ku[k0] = tau0
    ku[k0 + 1] = tau1
    bounds = np.empty(2)
    bounds[0] = t
    bounds[1] = t + dt
    te = bounds[1:]
    out_y, _, nout, status, _, stats, nxt, fc = _run(
        model,
        y,
        bdiag,
        bounds,
        te,
        ctl[0],
        atol,
        10_000,
        6,
        ctl[1],
        ctl[2],
        ctl[3],
        scene,
        body,
        damping,
        keep,
        True,
    )
    ok = status == OK and nout == 1
    for j in range(y.size):
        out[j] = out_y[0, j] if ok else y[j]
    ctl[2] = nxt
    ctl[3] = fc
    return (status if nout == 1 or status != OK else NOT_FINITE), stats[3], stats[0]


@compiled
def step_flat(model, fp, ip, y, bdiag, t, dt, tau0, tau1, rtol, atol, newton_tol, h0, faccon, out):
    """One sample interval [t, t + dt], the motor torque linear from tau0 to tau1.

    ``out`` (y.size + 5) receives the end state, then the step to try next, the Newton rate, the
    status (:data:`OK` ...), the accepted steps and the right-hand-side evaluations.
    """
    scene, body, damping, keep = _unpack(fp, ip)
    ctl = np.empty(4)
    ctl[0] = rtol
    ctl[1] = newton_tol
    ctl[2] = h0
    ctl[3] = faccon
    status, nsteps, nfev = _interval(
        model, scene, body, damping, keep, y, bdiag, t, dt, tau0, tau1, ctl, atol, out
    )
    n = y.size
    out[n + OUT_NEXT] = ctl[2]
    out[n + OUT_FACCON] = ctl[3]
    out[n + OUT_STATUS] = status
    out[n + OUT_NSTEPS] = nsteps
    out[n + OUT_NFEV] = nfev


@compiled
def _contacts(scene, th, tau, forces, info):
    """max |F| over the scene's joints (F = tau e_1 + Q - K theta, the motor at ``tau``) and the
    penalty contacts' forces lambda_c = k_c max(0, -g_c) [N] and [gap, link, offset, px, py,
    nx, ny] into ``forces`` (nc,), ``info`` (nc, INFO_COLS).  The motor's knots are set to
    ``tau`` (the next interval rewrites them)."""
    lengths, b0 = scene[0], scene[1]
    crows, kpen = scene[7], scene[9]
    kt, ku = scene[12], scene[13]
    k0 = scene[10][scene[3]]
    ku[k0] = tau
    ku[k0 + 1] = tau
    n = lengths.size
    f, _ = applied_force(kt[k0 + 1], th, False, *scene)
    fmax = 0.0
    for j in range(n):
        fmax = max(fmax, abs(f[j]))
    phi = np.empty(n)
    cs = np.empty(n)
    sn = np.empty(n)
    o = np.empty((n + 1, 2))
    _k.kinematics(lengths, b0, th, phi, cs, sn, o)
    grad = np.empty(n)
    q = np.zeros(n)
    dq = np.zeros((0, 0))
    for c in range(crows.shape[0]):
        gap = _k.contact_eval(
            int(crows[c, 0]), crows[c], lengths, phi, cs, sn, o, 0.0, grad, q, dq, n < 0, info[c]
        )
        forces[c] = kpen[c] * max(0.0, -gap)
    return fmax


@compiled
def readout(fp, ip, theta, tau):
    """What an estimate reads at ``theta`` on a flat scene, the motor torque ``tau``: the penalty
    contact forces lambda_c = k_c max(0, -g_c) [N], each contact's [gap, link, offset, px, py,
    nx, ny] and max |F| over the scene's joints (F = tau e_1 + Q - K theta)."""
    scene, _, _, _ = _unpack(fp, ip)
    nc = scene[7].shape[0]
    forces = np.zeros(nc)
    info = np.zeros((nc, _k.INFO_COLS))
    fmax = _contacts(scene, theta[: scene[0].size].copy(), tau, forces, info)
    return forces, info, fmax


# ====================================================================== per-sample read-out
#: columns of a read-out row (:func:`run_samples`) after the N joint angles
(
    ROW_TIP_X,
    ROW_TIP_Y,
    ROW_FORCE_X,
    ROW_FORCE_Y,
    ROW_MAGNITUDE,
    ROW_LINK,
    ROW_OFFSET,
    ROW_POINT_X,
    ROW_POINT_Y,
    ROW_RESIDUAL,
    ROW_STATUS,
    ROW_NSTEPS,
    ROW_CONTACT,
) = range(13)
ROW_EXTRA = 13


#: layout of a run state (:func:`run_samples`): [rtol, Newton tolerance, step to try, Newton rate,
#: motor torque], then the N angles from ST_THETA, then the integrated system's state
ST_THETA = 5


def pack_readout(
    lengths: np.ndarray,
    base_offset: float,
    integrated: int,
    distal_stiffness: np.ndarray,
    distal_rate: np.ndarray,
    distal_zero: np.ndarray,
    bdiag: np.ndarray,
    atol: np.ndarray,
) -> np.ndarray:
    """The constants of :func:`run_samples` besides the scene: the whole chain's geometry (the
    fingertip), the closed form of the joints the model does not integrate (first-order: the
    unloaded distal ones, theta_j e^{-rate_j t}, 0 where ``distal_zero``; their stiffness for
    the residual) and the integrated system's B diagonal and absolute tolerances.  Layout
    [N, integrated joints, base offset, state size, lengths, k, rate, zero, bdiag, atol]."""
    n = int(lengths.size)
    nd = n - int(integrated)
    ny = int(np.asarray(bdiag).size)
    parts = [
        np.array([n, integrated, base_offset, ny], dtype=float),
        np.asarray(lengths, dtype=float),
        np.asarray(distal_stiffness, dtype=float).reshape(nd),
        np.asarray(distal_rate, dtype=float).reshape(nd),
        np.asarray(distal_zero, dtype=float).reshape(nd),
        np.asarray(bdiag, dtype=float).reshape(ny),
        np.asarray(atol, dtype=float).reshape(ny),
    ]
    return np.ascontiguousarray(np.concatenate(parts))


_RP = 4  # header of pack_readout's layout


@compiled
def _read_row(scene, rp, theta, tau, row):
    """Fill one read-out row at ``theta`` (the whole chain), the motor at ``tau``: the angles,
    the fingertip (eq. 3), the contact carrying the largest force (its force lambda n, link,
    offset, point; none: zero force, link 0, point NaN), the residual max |F| over the whole
    chain (the integrated joints' F and the distal joints' k theta)."""
    n = int(rp[0])
    ns = int(rp[1])
    lengths = rp[_RP : _RP + n]
    kd = rp[_RP + n : _RP + 2 * n - ns]
    x = rp[2]
    y = 0.0
    phi = 0.0
    for j in range(n):
        row[j] = theta[j]
        phi += theta[j]
        x += lengths[j] * math.cos(phi)
        y += lengths[j] * math.sin(phi)
    row[n + ROW_TIP_X] = x
    row[n + ROW_TIP_Y] = y
    nc = scene[7].shape[0]
    forces = np.empty(nc)
    info = np.empty((nc, _k.INFO_COLS))
    fmax = _contacts(scene, theta[:ns].copy(), tau, forces, info)
    for j in range(n - ns):
        fmax = max(fmax, abs(kd[j] * theta[ns + j]))
    best = -1
    for c in range(nc):  # the first of the largest, as numpy's argmax
        if best < 0 or forces[c] > forces[best]:
            best = c
    if best >= 0 and forces[best] > 0.0:
        lam = forces[best]
        row[n + ROW_FORCE_X] = lam * info[best, 5]
        row[n + ROW_FORCE_Y] = lam * info[best, 6]
        row[n + ROW_MAGNITUDE] = lam
        row[n + ROW_LINK] = info[best, 1] + 1.0
        row[n + ROW_OFFSET] = info[best, 2]
        row[n + ROW_POINT_X] = info[best, 3]
        row[n + ROW_POINT_Y] = info[best, 4]
    else:
        row[n + ROW_FORCE_X] = 0.0
        row[n + ROW_FORCE_Y] = 0.0
        row[n + ROW_MAGNITUDE] = 0.0
        row[n + ROW_LINK] = 0.0
        row[n + ROW_OFFSET] = 0.0
        row[n + ROW_POINT_X] = np.nan
        row[n + ROW_POINT_Y] = np.nan
    row[n + ROW_CONTACT] = best
    row[n + ROW_RESIDUAL] = fmax


@compiled
def read_row(fp, ip, rp, theta, tau, row):
    """:func:`_read_row` on a flat scene (a state the caller set, e.g. a restart)."""
    scene, _, _, _ = _unpack(fp, ip)
    _read_row(scene, rp, theta, tau, row)
    row[int(rp[0]) + ROW_STATUS] = OK
    row[int(rp[0]) + ROW_NSTEPS] = 0


@compiled
def decay(theta, first, rate, zero, dt):
    """Unloaded distal joints of the inertia-free model over dt: theta_j e^{-k_j dt / c_j}
    (c_j > 0), 0 (c_j = 0 < k_j: no damping, relaxed at once), held (k_j = c_j = 0)."""
    for j in range(first, theta.size):
        if zero[j - first] != 0:
            theta[j] = 0.0
        else:
            theta[j] *= math.exp(-rate[j - first] * dt)


@compiled
def run_samples(model, fp, ip, rp, st, dts, taus, rows):
    """Step sample after sample and read each one out: one compiled call per sample (S = 1, the
    live node) or per run of samples (the replay's batch pass).

    ``rp``: the constants of :func:`pack_readout`.  ``st``: the run state, updated in place:
    [rtol, Newton tolerance, step to try, Newton rate, motor torque] (:data:`ST_THETA` values),
    the whole chain's N angles, the integrated system's state (first-order theta_1..ns, full
    model [theta, theta']).  Interval i lasts ``dts[i]`` seconds and ends at the torque
    ``taus[i]``; ``rows[i]`` (N + ROW_EXTRA) receives its read-out (:func:`_read_row`, then status
    and integrator steps).  Stops at the first failed interval (its row has the status, the state
    is that before it); returns the number of intervals done.
    """
    scene, body, damping, keep = _unpack(fp, ip)
    n = int(rp[0])
    ns = int(rp[1])
    ny = int(rp[3])
    nd = n - ns
    o = _RP + 2 * n - ns
    rate = rp[o : o + nd]
    zero = rp[o + nd : o + 2 * nd]
    bdiag = rp[o + 2 * nd : o + 2 * nd + ny]
    atol = rp[o + 2 * nd + ny : o + 2 * nd + 2 * ny]
    ctl = st[:ST_THETA]
    theta = st[ST_THETA : ST_THETA + n]
    y = st[ST_THETA + n : ST_THETA + n + ny]
    ynew = np.empty(ny)
    for i in range(dts.size):
        dt = dts[i]
        tau = taus[i]
        row = rows[i]
        if not (dt > 0.0 and math.isfinite(dt) and math.isfinite(tau)):
            row[n + ROW_STATUS] = NOT_FINITE
            row[n + ROW_NSTEPS] = 0
            return i
        status, nsteps, _ = _interval(
            model, scene, body, damping, keep, y, bdiag, 0.0, dt, ctl[4], tau, ctl, atol, ynew
        )
        row[n + ROW_STATUS] = status
        row[n + ROW_NSTEPS] = nsteps
        if status != OK:
            return i
        for j in range(ny):
            y[j] = ynew[j]
        for j in range(min(n, ny)):
            theta[j] = ynew[j]
        decay(theta, ns, rate, zero, dt)
        ctl[4] = tau
        _read_row(scene, rp, theta, tau, row)
    return dts.size


def newton_tol(rtol: float) -> float:
    """The simplified-Newton tolerance the drivers use for ``rtol`` (as integrate.trbdf2)."""
    return _newton_tol(rtol)


def warmup() -> None:
    """Compile (or load from numba's cache) both drivers once, outside any hot path."""
    from .chain import Chain
    from .dynamics import FingerDynamics
    from .loads import FixedForce
    from .signals import Step

    dyn = FingerDynamics(
        Chain(np.array([0.01, 0.01]), np.array([1.0, 0.0]), np.array([0.1, 0.0])),
        loads=[FixedForce(1, 0.005, (0.0, 0.1))],
        motor=_as_any(Step(0.01, 0.0, 0.01)),
    )
    fs = compile_full(dyn)
    assert fs is not None
    integrate_full(fs, (0.0, 0.02), np.zeros(2), np.zeros(2), np.linspace(0.0, 0.02, 3), [0.01])
    fp, ip = pack_flat(fs.scene, fs.body, fs.damping, fs.keep)
    out = np.zeros(9)
    step_flat(
        MODEL_FULL,
        fp,
        ip,
        np.zeros(4),
        np.ones(4),
        0.0,
        1e-3,
        0.0,
        0.01,
        1e-4,
        np.full(4, 1e-8),
        newton_tol(1e-4),
        0.0,
        1.0,
        out,
    )
    readout(fp, ip, np.zeros(2), 0.0)
    fp, ip = pack_flat(fs.scene, _NO_BODY, np.zeros(0), np.zeros(0, dtype=np.bool_))
    step_flat(
        MODEL_FIRST_ORDER,
        fp,
        ip,
        np.zeros(2),
        fs.damping + 0.1,
        0.0,
        1e-3,
        0.0,
        0.01,
        1e-4,
        np.full(2, 1e-8),
        newton_tol(1e-4),
        0.0,
        1.0,
        out[:5],
    )
    for model, y, scene_body in (
        (MODEL_FULL, np.zeros(4), (fs.body, fs.damping, fs.keep)),
        (MODEL_FIRST_ORDER, np.zeros(2), (_NO_BODY, np.zeros(0), np.zeros(0, dtype=np.bool_))),
    ):
        fp, ip = pack_flat(fs.scene, *scene_body)
        rp = pack_readout(
            fs.scene[0],
            0.0,
            2,
            np.zeros(0),
            np.zeros(0),
            np.zeros(0),
            np.ones(y.size),
            np.full(y.size, 1e-8),
        )
        st = np.concatenate(([1e-4, newton_tol(1e-4), 0.0, 1.0, 0.0], np.zeros(2), y))
        rows = np.zeros((1, 2 + ROW_EXTRA))
        run_samples(model, fp, ip, rp, st, np.full(1, 1e-3), np.full(1, 0.01), rows)
        read_row(fp, ip, rp, np.zeros(2), 0.0, rows[0])
