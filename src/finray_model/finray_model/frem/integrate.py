"""Stiff-safe time integration of the FREM dynamics (eq. 27) and of its reduced forms.

The finger is a very stiff system (link masses of grams against k_1 ~ 0.9 N m/rad and
c_1 ~ 0.09 N m s/rad, Table V): its fast inertial modes decay in microseconds while the
spring-damper modes take ~0.1 s.  Explicit methods are limited by the fast modes; this module
uses implicit, L-stable schemes with the analytic Jacobian of :mod:`.dynamics`:

- :func:`trbdf2`: TR-BDF2 (Bank et al. 1985; Hosea & Shampine 1996): a trapezoidal stage to
  t + gamma h and a BDF2 stage to t + h, gamma = 2 - sqrt(2), both with the iteration matrix
  B - (gamma/2) h J, so one LU per step.  Second order, L-stable, stiffly accurate, so it also
  takes the index-1 DAE B y' = f(t, y) with a singular constant B (the first-order model with
  undamped joints).  Adaptive (embedded error estimate C h^3 y''', C = (3 g^2 - 4 g + 2) /
  (12 (2 - g)), filtered through (B - g h J / 2)^-1 as Shampine recommends) or fixed-step (for
  the order-of-convergence test).  Dense output is the quadratic through the last three step ends.
- :func:`solve_ivp_segments`: scipy.integrate.solve_ivp (Radau, BDF, LSODA with the analytic
  Jacobian; RK45 etc. for the explicit comparison) restarted at every input breakpoint.

Both restart at input breakpoints (steps, ramp corners) and evaluate the inputs inside the
open interval between them, so a step is never smeared over an integration step.
:func:`simulate` is the entry point: it picks the model fidelity (see :mod:`.fidelity`), builds
the equations and returns a :class:`DynamicsResult`.
See docs/frem-dynamics.md.
"""

from __future__ import annotations

import itertools
import math
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
import scipy.integrate
import scipy.linalg
from numpy.typing import ArrayLike

from . import fidelity as _fid
from . import jit_dynamics as _jd
from . import jit_first_order as _jit
from .chain import Chain
from .dynamics import FingerDynamics
from .errors import DynamicsError
from .oderesult import OdeResult

#: f(t, y) and (f, df/dy) of the integrators
Rhs = Callable[[float, np.ndarray], np.ndarray]
RhsJac = Callable[[float, np.ndarray], tuple[np.ndarray, np.ndarray]]
_T = TypeVar("_T")

__all__ = ["DynamicsResult", "OdeResult", "simulate", "solve_ivp_segments", "trbdf2"]

_GAMMA = 2.0 - np.sqrt(2.0)
_D = _GAMMA / 2.0
_W1 = 1.0 / (_GAMMA * (2.0 - _GAMMA))
_W0 = -((1.0 - _GAMMA) ** 2) / (_GAMMA * (2.0 - _GAMMA))
_C_LTE = (3.0 * _GAMMA**2 - 4.0 * _GAMMA + 2.0) / (12.0 * (2.0 - _GAMMA))
_EPS = np.finfo(float).eps
_STAT_KEYS = ("nfev", "njev", "nlu", "nsteps", "nreject", "nit")


def _segments(
    t0: float, t1: float, breakpoints: Sequence[float] | np.ndarray
) -> list[tuple[float, float]]:
    pts = [t0, *sorted(b for b in breakpoints if t0 < b < t1), t1]
    return [(a, b) for a, b in itertools.pairwise(pts) if b > a]


def _nudged(
    fun: Callable[[float, np.ndarray], _T], a: float, b: float
) -> Callable[[float, np.ndarray], _T]:
    """fun with its time argument kept inside the open interval (a, b).

    The inputs' one-sided limits at the segment ends are what the integrator sees.
    """
    delta = 8.0 * _EPS * max(1.0, abs(a), abs(b))
    lo, hi = float(a + delta), float(b - delta)
    if hi <= lo:
        lo = hi = 0.5 * (a + b)

    def wrapped(t: float, y: np.ndarray) -> _T:
        return fun(min(max(t, lo), hi), y)

    return wrapped


class _IterationMatrix:
    """(B - d h J) factorised once per step: explicit inverse for small systems (a mat-vec per
    Newton iteration is far cheaper than a LAPACK call from Python), LU beyond."""

    def __init__(self, a: np.ndarray) -> None:
        if not np.all(np.isfinite(a)):
            raise np.linalg.LinAlgError("iteration matrix not finite")
        self._inv: np.ndarray | None
        self._lu: Any
        if a.shape[0] <= 48:
            self._inv = np.linalg.inv(a)
            self._lu = None
        else:
            self._inv = None
            self._lu = scipy.linalg.lu_factor(a, check_finite=False)

    def solve(self, r: np.ndarray) -> np.ndarray:
        if self._inv is not None:
            out: np.ndarray = self._inv @ r
            return out
        x: np.ndarray = scipy.linalg.lu_solve(self._lu, r, check_finite=False)
        return x


def _wrms(v: np.ndarray, scale: np.ndarray) -> float:
    w = v / scale
    return math.sqrt(float(w @ w) / w.size)


def trbdf2(
    fun: Rhs,
    fun_jac: RhsJac,
    t_span: tuple[float, float],
    y0: ArrayLike,
    *,
    mass: ArrayLike | None = None,
    rtol: float = 1e-6,
    atol: float | np.ndarray = 1e-9,
    h: float | None = None,
    first_step: float | None = None,
    max_step: float = np.inf,
    t_eval: ArrayLike | None = None,
    breakpoints: Sequence[float] | np.ndarray = (),
    max_steps: int = 200_000,
    newton_maxiter: int = 6,
    newton_tol: float | None = None,
) -> OdeResult:
    """Integrate B y' = f(t, y) with TR-BDF2 (adaptive, or fixed step ``h``).

    Args:
        fun: f(t, y) -> (n,).
        fun_jac: (f(t, y), df/dy (n, n)) together (the models compute both at once).
        t_span: (t0, t1), t1 > t0.
        y0: initial state (n,).  Algebraic components (zero entries of B) are made consistent
            first by Newton on their equations.
        mass: constant diagonal B as a vector (n,), zeros allowed (algebraic rows); None: identity.
        rtol, atol: local error tolerances (adaptive mode), per component for atol.
        h: fixed step size; then no error control (each stage is solved to a tight Newton
            tolerance and the last step of each segment is shortened to land on its end).
        first_step, max_step: initial and largest step (adaptive mode).
        t_eval: output times (sorted, within t_span); default every accepted step.
        breakpoints: times where f is not smooth in t; integration restarts there.
        max_steps: give up (status -1) after this many steps.
        newton_maxiter, newton_tol: simplified-Newton limits (tolerance on the weighted
            increment, default max(10 eps / rtol, min(0.03, sqrt(rtol)))).

    Returns an :class:`OdeResult`; ``yp`` holds y' at the outputs (the dense output's slope).
    """
    t0, t1 = float(t_span[0]), float(t_span[1])
    if not (np.isfinite(t0) and np.isfinite(t1) and t1 > t0):
        raise DynamicsError(f"t_span must be finite with t1 > t0, got {t_span}")
    y = np.array(y0, dtype=float).reshape(-1)
    n = y.size
    if mass is None:
        bdiag = np.ones(n)
    else:
        bdiag = np.array(mass, dtype=float).reshape(-1)
        if bdiag.shape != (n,) or not np.all(np.isfinite(bdiag)) or np.any(bdiag < 0):
            raise DynamicsError(f"mass must be a diagonal of {n} finite values >= 0, got {mass!r}")
    alg = bdiag == 0.0
    bmat = np.diag(bdiag)
    binv = np.where(alg, 0.0, 1.0 / np.where(alg, 1.0, bdiag))
    fixed = h is not None
    if h is not None and not (np.isfinite(h) and h > 0):
        raise DynamicsError(f"fixed step h must be finite and > 0, got {h}")
    if not (rtol > 0 and np.all(np.asarray(atol) > 0)):
        raise DynamicsError("rtol and atol must be > 0")
    if newton_tol is None:
        newton_tol = 1e-3 * min(1.0, rtol) if fixed else max(10 * _EPS / rtol, min(0.03, rtol**0.5))
    atol_v = np.broadcast_to(np.asarray(atol, dtype=float), (n,)).copy()
    if t_eval is not None:
        t_eval = np.asarray(t_eval, dtype=float)
        if (
            t_eval.ndim != 1
            or np.any(np.diff(t_eval) < 0)
            or (t_eval.size and (t_eval[0] < t0 - 1e-12 or t_eval[-1] > t1 + 1e-12))
        ):
            raise DynamicsError("t_eval must be sorted and inside t_span")
    stats: dict[str, Any] = {"nfev": 0, "njev": 0, "nlu": 0, "nsteps": 0, "nreject": 0, "nit": 0}
    ts_out: list[np.ndarray] = []
    ys_out: list[np.ndarray] = []
    yp_out: list[np.ndarray] = []
    want_t0 = t_eval is None or (t_eval.size > 0 and t_eval[0] <= t0)

    def result(ok: bool, msg: str, t_now: float) -> OdeResult:
        tt = np.concatenate(ts_out) if ts_out else np.zeros(0)
        yy = np.concatenate(ys_out) if ys_out else np.zeros((0, n))
        yp = np.concatenate(yp_out) if yp_out else np.zeros((0, n))
        if not ok:
            msg = f"{msg} at t = {t_now:.6g}"
        return OdeResult(
            tt, yy, ok, 0 if ok else -1, msg, yp=yp, **{k: stats[k] for k in _STAT_KEYS}
        )

    for seg, (a, b) in enumerate(_segments(t0, t1, breakpoints)):
        f_seg = _nudged(fun, a, b)
        fj_seg = _nudged(fun_jac, a, b)
        if np.any(alg):
            ok, y = _make_consistent(fj_seg, a, y, alg, stats)
            if not ok:
                return result(False, "could not make the algebraic equations consistent", a)
        f0, jac = fj_seg(a, y)
        stats["nfev"] += 1
        stats["njev"] += 1
        if not math.isfinite(float(np.sum(f0))):
            return result(False, "right-hand side not finite", a)
        slope = binv * f0
        prev = None  # (t, y) of the previous step end in this segment, for the dense output
        if seg == 0 and want_t0:
            ts_out.append(np.array([t0]))
            ys_out.append(y[None, :].copy())
            yp_out.append(slope[None, :].copy())
        t = a
        if fixed:
            step = min(h if h is not None else b - a, b - a)
        elif first_step is not None:
            step = min(first_step, b - a, max_step)
        else:
            scale = atol_v + rtol * np.abs(y)
            d0, d1 = _wrms(y, scale), _wrms(slope, scale)
            step = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
            step = min(max(step, 1e-12 * (b - a)), b - a, max_step, 0.1 * (b - a))
        while t < b:
            if stats["nsteps"] + stats["nreject"] >= max_steps:
                return result(False, f"maximum number of steps ({max_steps}) reached", t)
            last = t + step >= b - 1e-12 * max(1.0, abs(b))
            if last:
                step = b - t
            try:
                itm = _IterationMatrix(bmat - _D * step * jac)
            except np.linalg.LinAlgError:
                return result(False, "iteration matrix singular or not finite", t)
            stats["nlu"] += 1
            scale = atol_v + rtol * np.abs(y)
            tg = t + _GAMMA * step
            dh = _D * step
            # stage 1 (trapezoid, eq.): B (yg - y) = d h (f0 + f(tg, yg))
            rhs = bdiag * y + dh * f0
            yg, fg, ok = _newton(
                f_seg,
                tg,
                y + _GAMMA * step * slope,
                bdiag,
                rhs,
                dh,
                itm,
                jac,
                scale,
                newton_tol,
                newton_maxiter,
                stats,
            )
            if ok:
                # stage 2 (BDF2): B (y1 - w1 yg - w0 y) = d h f(t1, y1)
                rhs = bdiag * (_W1 * yg + _W0 * y)
                y1, f1, ok = _newton(
                    f_seg,
                    t + step,
                    y + (yg - y) / _GAMMA,
                    bdiag,
                    rhs,
                    dh,
                    itm,
                    jac,
                    scale,
                    newton_tol,
                    newton_maxiter,
                    stats,
                )
            if not ok:
                if fixed:
                    return result(False, "Newton iteration did not converge with the fixed step", t)
                stats["nreject"] += 1
                step *= 0.25
                if step < 1e-14 * max(1.0, abs(t)):
                    return result(False, "step size underflow (Newton failures)", t)
                f0, jac = fj_seg(t, y)
                stats["nfev"] += 1
                stats["njev"] += 1
                continue
            if fixed:
                err = 0.0
            else:
                est = itm.solve(
                    2.0 * _C_LTE * step * ((f1 - fg) / (1.0 - _GAMMA) - (fg - f0) / _GAMMA)
                )
                err = _wrms(est, atol_v + rtol * np.maximum(np.abs(y), np.abs(y1)))
                if not math.isfinite(err):
                    err = math.inf
            if err > 1.0:
                stats["nreject"] += 1
                step *= min(0.9, max(0.2, 0.9 * err ** (-1.0 / 3.0)))
                if step < 1e-14 * max(1.0, abs(t)):
                    return result(False, "step size underflow (error test)", t)
                continue
            t_new = b if last else t + step
            if not math.isfinite(float(np.sum(y1))):
                return result(False, "state not finite", t_new)
            if t_eval is not None:
                sel = (t_eval > t) & (t_eval <= t_new)
                if np.any(sel):
                    yy, yp = _dense(t_eval[sel], prev, t, y, tg, yg, t_new, y1)
                    ts_out.append(t_eval[sel])
                    ys_out.append(yy)
                    yp_out.append(yp)
            else:
                ts_out.append(np.array([t_new]))
                ys_out.append(y1[None, :].copy())
                yp_out.append(_dense(np.array([t_new]), prev, t, y, tg, yg, t_new, y1)[1])
            slope = (y1 - y) / step
            prev = (t, y)
            t, y = t_new, y1
            stats["nsteps"] += 1
            if t < b:
                f0, jac = fj_seg(t, y)
                stats["nfev"] += 1
                stats["njev"] += 1
            if not fixed:
                fac = 5.0 if err == 0 else min(5.0, max(0.2, 0.9 * err ** (-1.0 / 3.0)))
                step = min(step * fac, max_step)
    return result(True, "The solver successfully reached the end of the integration interval.", t1)


def _dense(
    ts: np.ndarray,
    prev: tuple[float, np.ndarray] | None,
    t0: float,
    y0: np.ndarray,
    tg: float,
    yg: np.ndarray,
    t1: float,
    y1: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Dense output on [t0, t1]: the quadratic through the previous, current and new step ends.

    The step-end values are the accurate ones: the trapezoidal stage value yg carries an O(h^2)
    error in stiff components (the trapezoidal rule is not L-stable), so it is used only for the
    first step of a segment, where there is no previous point (and the step is small).
    """
    if prev is None:
        return _quad_interp(ts, t0, y0, tg, yg, t1, y1)
    return _quad_interp(ts, prev[0], prev[1], t0, y0, t1, y1)


def _quad_interp(
    ts: ArrayLike,
    t0: float,
    y0: np.ndarray,
    tg: float,
    yg: np.ndarray,
    t1: float,
    y1: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Quadratic through (t0, y0), (tg, yg), (t1, y1).

    Returns its values and slopes at ``ts`` (k,) -> (k, n).
    """
    tc = np.asarray(ts, dtype=float)[:, None]
    d0 = (t0 - tg) * (t0 - t1)
    dg = (tg - t0) * (tg - t1)
    d1 = (t1 - t0) * (t1 - tg)
    val = (
        ((tc - tg) * (tc - t1) / d0) * y0
        + ((tc - t0) * (tc - t1) / dg) * yg
        + ((tc - t0) * (tc - tg) / d1) * y1
    )
    der = (
        ((2 * tc - tg - t1) / d0) * y0
        + ((2 * tc - t0 - t1) / dg) * yg
        + ((2 * tc - t0 - tg) / d1) * y1
    )
    return val, der


def _newton(
    fun: Rhs,
    t: float,
    z: np.ndarray,
    bdiag: np.ndarray,
    rhs: np.ndarray,
    dh: float,
    itm: _IterationMatrix,
    jac: np.ndarray,
    scale: np.ndarray,
    tol: float,
    maxiter: int,
    stats: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Simplified Newton for B z - dh f(t, z) = rhs with the factorised B - dh J.

    Convergence test as Hairer & Wanner's RADAU5: ``faccon * |dz| < tol`` with
    faccon = rate / (1 - rate) from the current iteration, or carried over from the previous
    solve (``stats["faccon"]``, relaxed as faccon**0.8) so that a predictor that is already good
    converges in one iteration.  On convergence f at the final iterate is extrapolated with J
    (f + J dz), saving one evaluation per stage; the error this leaves is below the Newton
    tolerance.
    """
    faccon = max(stats.get("faccon", 1.0), _EPS) ** 0.8
    dz_norm_old: float | None = None
    f = np.full(z.size, np.nan)
    for _ in range(maxiter):
        f = fun(t, z)
        stats["nfev"] += 1
        stats["nit"] += 1
        if not math.isfinite(float(np.sum(f))):
            return z, f, False
        dz = -itm.solve(bdiag * z - dh * f - rhs)
        z = z + dz
        dz_norm = _wrms(dz, scale)
        if dz_norm_old is not None:
            rate = dz_norm / dz_norm_old
            if rate >= 1.0:
                stats["faccon"] = 1.0
                return z, f, False
            faccon = rate / (1.0 - rate)
        if dz_norm == 0.0 or faccon * dz_norm < tol:
            stats["faccon"] = faccon
            return z, f + jac @ dz, True
        dz_norm_old = dz_norm
    stats["faccon"] = 1.0
    return z, f, False


def _make_consistent(
    fun_jac: RhsJac,
    t: float,
    y: np.ndarray,
    alg: np.ndarray,
    stats: dict[str, Any],
    maxiter: int = 50,
    tol: float = 1e-12,
) -> tuple[bool, np.ndarray]:
    """Newton on the algebraic rows f_a(t, y) = 0 over the algebraic components."""
    y = y.copy()
    idx = np.flatnonzero(alg)
    for _ in range(maxiter):
        f, jac = fun_jac(t, y)
        stats["nfev"] += 1
        stats["njev"] += 1
        fa = f[idx]
        if np.all(np.isfinite(fa)) and np.max(np.abs(fa)) <= tol * max(
            1.0, float(np.max(np.abs(f)))
        ):
            return True, y
        step = np.linalg.lstsq(jac[np.ix_(idx, idx)], -fa, rcond=None)[0]
        y[idx] += np.clip(step, -0.5, 0.5)
    return False, y


def solve_ivp_segments(
    fun: Rhs,
    t_span: tuple[float, float],
    y0: ArrayLike,
    *,
    method: str = "Radau",
    jac: Callable[[float, np.ndarray], np.ndarray] | None = None,
    rtol: float = 1e-6,
    atol: float | ArrayLike = 1e-9,
    t_eval: ArrayLike | None = None,
    breakpoints: Sequence[float] | np.ndarray = (),
    max_nfev: int | None = None,
    **options: Any,
) -> OdeResult:
    """scipy.integrate.solve_ivp restarted at each breakpoint, with an evaluation budget.

    Args:
        fun, jac: right-hand side and (for the implicit methods) its Jacobian.
        method: any solve_ivp method ("Radau", "BDF", "LSODA", "RK45", "DOP853", ...).
        max_nfev: stop (status -1, honest message) after this many evaluations of ``fun`` - how
            the explicit-method comparison reports a method that would need too many steps.
    """
    t0, t1 = float(t_span[0]), float(t_span[1])
    y = np.array(y0, dtype=float).reshape(-1)
    stats: dict[str, Any] = {"nfev": 0, "njev": 0, "nlu": 0, "nsteps": 0, "nreject": 0, "nit": 0}
    te = None if t_eval is None else np.asarray(t_eval, dtype=float)
    ts: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    if te is None or (te.size and te[0] <= t0):
        ts.append(np.array([t0]))
        ys.append(y[None, :].copy())

    class _Budget(Exception):
        pass

    count = [0]
    for a, b in _segments(t0, t1, breakpoints):
        f_seg = _nudged(fun, a, b)

        def f_counted(t: float, yy: np.ndarray, f_seg: Rhs = f_seg) -> np.ndarray:
            count[0] += 1
            if max_nfev is not None and count[0] > max_nfev:
                raise _Budget
            return f_seg(t, yy)

        kw = dict(options)
        if jac is not None and method in ("Radau", "BDF", "LSODA"):
            kw["jac"] = _nudged(jac, a, b)
        try:
            sol = scipy.integrate.solve_ivp(
                f_counted,
                (a, b),
                y,
                method=method,
                rtol=rtol,
                atol=atol,
                dense_output=te is not None,
                **kw,
            )
        except _Budget:
            stats["nfev"] = count[0]
            tt = np.concatenate(ts) if ts else np.zeros(0)
            yy = np.concatenate(ys) if ys else np.zeros((0, y.size))
            return OdeResult(
                tt,
                yy,
                False,
                -1,
                f"{method}: evaluation budget of {max_nfev} exhausted "
                f"in [{a:.6g}, {b:.6g}] (stiff problem)",
                **stats,
            )
        stats["njev"] += int(sol.njev)
        stats["nlu"] += int(sol.nlu)
        stats["nsteps"] += max(len(sol.t) - 1, 0)
        if te is not None:
            sel = (te > a) & (te <= b)
            if np.any(sel):
                ts.append(te[sel])
                ys.append(sol.sol(te[sel]).T)
        else:
            ts.append(sol.t[1:])
            ys.append(sol.y[:, 1:].T)
        if sol.status != 0:
            stats["nfev"] = count[0]
            return OdeResult(
                np.concatenate(ts),
                np.concatenate(ys),
                False,
                -1,
                f"{method}: {sol.message} (segment [{a:.6g}, {b:.6g}])",
                **stats,
            )
        y = sol.y[:, -1].copy()
    stats["nfev"] = count[0]
    return OdeResult(
        np.concatenate(ts),
        np.concatenate(ys),
        True,
        0,
        "The solver successfully reached the end of the integration interval.",
        **stats,
    )


# ====================================================================== high-level entry point
@dataclass
class DynamicsResult:
    """A simulated motion of the finger.

    Attributes:
        t: output times (T,) [s].
        theta: joint angles (T, N) of the full chain (joints not solved are filled in: see
            ``choice``) [rad]; dtheta: their rates (T, N) [rad/s] (from the model's equations for
            the reduced models).
        fidelity: "full_dynamics", "first_order" or "quasi_static" (the model actually used).
        choice: the fidelity selector's decision with its reasons
            (:class:`~.fidelity.FidelityChoice`).
        method: integrator used.
        success, status, message: as SciPy (never success for an unfinished run).
        nfev, njev, nlu, nsteps, nreject, nit: integrator statistics.
        wall_time: seconds spent in :func:`simulate` (selection included).
        solved_joints: number of joints actually integrated (the rest have closed forms).
    """

    t: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    fidelity: str
    method: str
    success: bool
    status: int
    message: str
    choice: Any = None
    nfev: int = 0
    njev: int = 0
    nlu: int = 0
    nsteps: int = 0
    nreject: int = 0
    nit: int = 0
    wall_time: float = 0.0
    solved_joints: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def tip(self, chain: Chain) -> np.ndarray:
        """Fingertip positions (T, 2) [m]."""
        tip: np.ndarray = chain.joint_positions(self.theta)[..., -1, :]
        return tip


def simulate(
    dynamics: FingerDynamics,
    t_span: tuple[float, float],
    theta0: ArrayLike | None = None,
    dtheta0: ArrayLike | None = None,
    *,
    fidelity: str = "auto",
    t_eval: ArrayLike | None = None,
    method: str = "trbdf2",
    rtol: float = 1e-4,
    atol: float = 1e-8,
    reduce_unloaded: bool = True,
    selection: dict[str, Any] | None = None,
    max_steps: int = 200_000,
    compiled: bool = True,
    hinge: str = "free",
    **options: Any,
) -> DynamicsResult:
    """Simulate the finger from (theta0, dtheta0) over ``t_span``.

    See :mod:`.fidelity` for the models.

    Args:
        dynamics: the scene (:class:`~.dynamics.FingerDynamics`).
        t_span: (t0, t1) [s].
        theta0, dtheta0: initial joint angles and rates (default rest, straight finger).
        fidelity: "auto" (let :func:`~.fidelity.select_fidelity` decide, with logged reasons),
            "full_dynamics", "first_order" or "quasi_static".
        t_eval: output times (default: the integrator's steps; quasi-static: 101 points).
        method: "trbdf2" (own, adaptive) or a solve_ivp method ("Radau", "BDF", "LSODA",
            "RK45", ...; the first-order and full models only).
        rtol, atol: integrator tolerances (angles in rad, rates in rad/s).
        reduce_unloaded: integrate only the joints up to the last loaded link when the model is
            inertia-free (the distal ones then have closed forms).
        compiled: run the first-order and the full model with the compiled TR-BDF2 of
            :mod:`.jit_dynamics` (the scene packed by :mod:`.jit_first_order`) when the scene
            allows it (kernel loads, piecewise-linear signals, ``t_eval`` given, no integrator
            options); the same
            algorithm as :func:`trbdf2` (same steps), 10-100x faster.
        hinge: full model: "free" (eq. 19's free tip joint swings, the paper-literal model every
            method solves) or "hold" (free hinges beyond every load held, the links still carried:
            docs/frem-dynamics.md section 4; the compiled TR-BDF2 only).
        selection: keyword arguments for :func:`~.fidelity.select_fidelity` (e.g.
            ``t_resolution``, ``tol``); only with ``fidelity="auto"``.
        max_steps, options: passed to the integrator (e.g. ``h`` for a fixed step, ``max_nfev``).
    """
    start = _time.perf_counter()
    n = dynamics.n
    th0 = np.zeros(n) if theta0 is None else np.array(theta0, dtype=float).reshape(n)
    dth0 = np.zeros(n) if dtheta0 is None else np.array(dtheta0, dtype=float).reshape(n)
    if not (np.all(np.isfinite(th0)) and np.all(np.isfinite(dth0))):
        raise DynamicsError("initial state must be finite")
    if fidelity == "auto":
        choice = _fid.select_fidelity(
            dynamics, t_span=t_span, theta0=th0, t_eval=t_eval, **(selection or {})
        )
    else:
        if selection:
            raise DynamicsError("selection options only apply to fidelity='auto'")
        choice = _fid.FidelityChoice.forced(dynamics, fidelity, reduce_unloaded=reduce_unloaded)
    res = _run_model(
        dynamics,
        choice,
        t_span,
        th0,
        dth0,
        t_eval=t_eval,
        method=method,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        compiled=compiled,
        hinge=hinge,
        **options,
    )
    res.wall_time = _time.perf_counter() - start
    return res


def _distal(
    dynamics: FingerDynamics,
    first: int,
    t: np.ndarray,
    t0: float,
    theta0: np.ndarray,
    model: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form angles/rates of the unloaded joints first+1..N (inertia-free models)."""
    k = dynamics.chain.stiffness[first:]
    c = dynamics.chain.damping[first:]
    th0 = theta0[first:]
    dt = (t - t0)[:, None]
    if model == "quasi_static":
        th = np.where(k > 0, 0.0, th0)[None, :] * np.ones_like(dt)
        return th, np.zeros_like(th)
    rate = np.where(c > 0, np.divide(k, c, out=np.zeros_like(k), where=c > 0), 0.0)
    th = th0[None, :] * np.exp(-rate[None, :] * dt)
    th = np.where(((c == 0) & (k > 0))[None, :], 0.0, th)
    return th, -rate[None, :] * th


def _run_model(
    dynamics: FingerDynamics,
    choice: _fid.FidelityChoice,
    t_span: tuple[float, float],
    theta0: np.ndarray,
    dtheta0: np.ndarray,
    *,
    t_eval: ArrayLike | None,
    method: str,
    rtol: float,
    atol: float,
    max_steps: int,
    compiled: bool = True,
    hinge: str = "free",
    **options: Any,
) -> DynamicsResult:
    t0, t1 = float(t_span[0]), float(t_span[1])
    n = dynamics.n
    ns = choice.solved_joints
    sub = dynamics.truncated(ns) if ns < n else dynamics
    bps = dynamics.breakpoints(t0, t1)
    model = choice.model
    extra: dict[str, Any] = {}
    if model == "quasi_static":
        tt = np.linspace(t0, t1, 101) if t_eval is None else np.asarray(t_eval, dtype=float)
        th = np.zeros((tt.size, ns))
        prev = None
        ok, msg, nit = True, "quasi-static equilibria found at every output time", 0
        for i, ti in enumerate(tt):
            problem, tau = sub.static_problem_at(float(ti))
            res = (
                problem.solve(tau, warm_start=prev)
                if prev is not None and prev.problem is problem
                else problem.solve(tau, theta0=theta0[:ns] if prev is None else prev.theta)
            )
            nit += res.nit
            if not res.success:
                ok, msg = False, f"static solve failed at t = {ti:.6g}: {res.message}"
                tt, th = tt[:i], th[:i]
                break
            th[i] = res.theta
            prev = res
        dth = np.asarray(np.gradient(th, tt, axis=0)) if tt.size > 1 else np.zeros_like(th)
        ode = OdeResult(tt, th, ok, 0 if ok else -1, msg, nit=nit)
        used = "statics"
        y_theta, y_dtheta = th, dth
    elif model == "first_order":
        c = sub.chain.damping

        def fun(t: float, y: np.ndarray) -> np.ndarray:
            return sub.applied_force(t, y)[0]

        # free hinges beyond the last loaded link (k = c = 0, nothing acts on them: 0 = 0) keep
        # their angle (the k, c -> 0+ limit): theta_j' = 0, i.e. unit "mass" on a zero force
        free = (
            (c == 0) & (sub.chain.stiffness == 0) & (np.arange(1, ns + 1) > sub.last_loaded_link())
        )
        mass = np.where(free, 1.0, c)
        packed = None
        if compiled and method == "trbdf2" and t_eval is not None and not options:
            packed = _jit.compile_scene(sub)
        if packed is not None:
            ode = _jd.integrate_first_order(
                packed,
                (t0, t1),
                theta0[:ns],
                mass,
                np.asarray(t_eval, dtype=float),
                bps,
                rtol=rtol,
                atol=atol,
                max_steps=max_steps,
            )
            method = "trbdf2 (compiled)"
        elif method == "trbdf2":
            ode = trbdf2(
                fun,
                sub.applied_force,
                (t0, t1),
                theta0[:ns],
                mass=mass,
                rtol=rtol,
                atol=atol,
                t_eval=t_eval,
                breakpoints=bps,
                max_steps=max_steps,
                **options,
            )
        else:
            if np.any(mass == 0):
                raise DynamicsError(
                    f"{method} cannot integrate the first-order model with undamped joints "
                    f"{[int(j) + 1 for j in np.flatnonzero(mass == 0)]}; use method='trbdf2'"
                )
            ode = solve_ivp_segments(
                lambda t, y: fun(t, y) / mass,
                (t0, t1),
                theta0[:ns],
                method=method,
                jac=lambda t, y: sub.applied_force(t, y)[1] / mass[:, None],
                rtol=rtol,
                atol=atol,
                t_eval=t_eval,
                breakpoints=bps,
                **options,
            )
        used = method
        y_theta = ode.y
        if ode.yp is not None and ode.yp.shape == ode.y.shape:
            y_dtheta = ode.yp  # slope of the dense output
        elif ode.t.size:
            y_dtheta = np.array([fun(ti, yi) for ti, yi in zip(ode.t, ode.y, strict=False)]) / mass
        else:
            y_dtheta = np.zeros((0, ns))
        extra["dtheta0_ignored"] = bool(np.any(dtheta0 != 0))
    else:
        y0 = np.concatenate((theta0, dtheta0))
        packed_full = None
        if compiled and method == "trbdf2" and t_eval is not None and not options:
            packed_full = _jd.compile_full(sub, hinge=hinge)
        if hinge != "free" and packed_full is None:
            raise DynamicsError(
                f"hinge={hinge!r} needs the compiled TR-BDF2 (method 'trbdf2', "
                "t_eval given, kernel loads and signals, no integrator options)"
            )
        if packed_full is not None:
            ode = _jd.integrate_full(
                packed_full,
                (t0, t1),
                theta0,
                dtheta0,
                np.asarray(t_eval, dtype=float),
                bps,
                rtol=rtol,
                atol=atol,
                max_steps=max_steps,
            )
            method = "trbdf2 (compiled)"
        elif method == "trbdf2":
            ode = trbdf2(
                sub.full_rhs,
                sub.full_rhs_jacobian,
                (t0, t1),
                y0,
                rtol=rtol,
                atol=atol,
                t_eval=t_eval,
                breakpoints=bps,
                max_steps=max_steps,
                **options,
            )
        else:
            ode = solve_ivp_segments(
                sub.full_rhs,
                (t0, t1),
                y0,
                method=method,
                jac=lambda t, y: sub.full_rhs_jacobian(t, y)[1],
                rtol=rtol,
                atol=atol,
                t_eval=t_eval,
                breakpoints=bps,
                **options,
            )
        used = method
        y_theta, y_dtheta = ode.y[:, :n], ode.y[:, n:]
    tt = ode.t
    if ns < n:
        dth_d, ddth_d = _distal(dynamics, ns, tt, t0, theta0, model)
        y_theta = np.concatenate((y_theta, dth_d), axis=1)
        y_dtheta = np.concatenate((y_dtheta, ddth_d), axis=1)
    return DynamicsResult(
        tt,
        y_theta,
        y_dtheta,
        model,
        used,
        ode.success,
        ode.status,
        ode.message,
        choice,
        ode.nfev,
        ode.njev,
        ode.nlu,
        ode.nsteps,
        ode.nreject,
        ode.nit,
        0.0,
        ns,
        extra,
    )
