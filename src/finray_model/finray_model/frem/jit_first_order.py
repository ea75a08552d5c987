"""The FREM scene packed for the compiled integrator: loads and input signals as flat tables.

:func:`compile_scene` turns a :class:`~.dynamics.FingerDynamics` into the arrays the compiled
TR-BDF2 of :mod:`.jit_dynamics` takes (the first-order model C theta' = tau_m(t) e_1 +
sum_g s_g(t) Q_g(theta) - K theta of :mod:`.fidelity`, and the full model's loads): the load rows
of :mod:`.kernels` (the one place the load equations are written) grouped by signal, the penalty
contacts, and every signal as piecewise-linear knots (:func:`_pwl`).  Applicable when every load
is a kernel load (joint torque, fixed-direction or follower force) or a penalty contact, and
every signal is piecewise linear (Constant, Step, Ramp, Samples), for up to
:data:`MAX_JOINTS` joints (beyond, the Python integrator's LAPACK LU wins); :func:`compile_scene`
returns None otherwise and the caller uses the Python integrator.  The integrator itself is
:func:`.jit_dynamics.integrate_first_order`.  See docs/frem-dynamics.md.
"""

from __future__ import annotations

import numpy as np

from . import kernels as _k
from . import loads as _loads
from .compiled import compiled
from .dynamics import FingerDynamics
from .signals import Constant, Ramp, Samples, Step

__all__ = ["MAX_JOINTS", "MESSAGES", "CompiledScene", "compile_scene"]

_CACHE_KEY = "jit_first_order.scene"  # in FingerDynamics.derived

# status codes of the compiled integrator
OK, MAX_STEPS, NOT_FINITE, UNDERFLOW_NEWTON, UNDERFLOW_ERROR, INCONSISTENT, SINGULAR = range(7)
MESSAGES = {
    OK: "The solver successfully reached the end of the integration interval.",
    MAX_STEPS: "maximum number of steps reached",
    NOT_FINITE: "right-hand side or state not finite",
    UNDERFLOW_NEWTON: "step size underflow (Newton failures)",
    UNDERFLOW_ERROR: "step size underflow (error test)",
    INCONSISTENT: "could not make the algebraic equations consistent",
    SINGULAR: "iteration matrix singular or not finite",
}


def _knots(sig: object) -> tuple[np.ndarray, np.ndarray] | None:
    """Piecewise-linear knots (t, u) of a signal; duplicate times encode jumps.  None: not
    representable."""
    if type(sig) is Constant:
        return np.array([0.0]), np.array([sig.value])
    if type(sig) is Step:
        if sig.rise_time == 0:
            return np.array([sig.time, sig.time]), np.array([sig.before, sig.after])
        return np.array([sig.time, sig.time + sig.rise_time]), np.array([sig.before, sig.after])
    if type(sig) is Ramp:
        return np.array([sig.t_start, sig.t_end]), np.array([sig.start, sig.end])
    if type(sig) is Samples:
        if sig.kind == "linear":
            return np.array(sig.t), np.array(sig.values)
        t, u = sig.t, sig.values
        tt = np.repeat(t, 2)[1:]
        uu = np.repeat(u, 2)[:-1]
        return tt, uu
    return None


class CompiledScene:
    """The first-order model of a :class:`~.dynamics.FingerDynamics`, packed for the compiled
    integrator."""

    def __init__(
        self,
        lengths: np.ndarray,
        base_offset: float,
        k: np.ndarray,
        motor: int,
        tables: np.ndarray,
        group_start: np.ndarray,
        group_sig: np.ndarray,
        crows: np.ndarray,
        crow_sig: np.ndarray,
        kpen: np.ndarray,
        sig_start: np.ndarray,
        sig_end: np.ndarray,
        kt: np.ndarray,
        ku: np.ndarray,
    ) -> None:
        self.args = (
            lengths,
            float(base_offset),
            k,
            int(motor),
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


MAX_JOINTS = 64


def compile_scene(dyn: FingerDynamics) -> CompiledScene | None:
    """Pack ``dyn`` (a FingerDynamics) for :func:`integrate_first_order`, or None if not
    representable."""
    if dyn.n > MAX_JOINTS:
        return None
    if _CACHE_KEY not in dyn.derived:
        dyn.derived[_CACHE_KEY] = _compile(dyn)
    result: CompiledScene | None = dyn.derived[_CACHE_KEY]
    return result


def _compile(dyn: FingerDynamics) -> CompiledScene | None:
    signals: list[tuple[np.ndarray, np.ndarray]] = []
    index: dict[int, int] = {}

    def sig_id(sig: object) -> int | None:
        if id(sig) not in index:
            kn = _knots(sig)
            if kn is None:
                return None
            index[id(sig)] = len(signals)
            signals.append(kn)
        return index[id(sig)]

    motor = sig_id(dyn.motor)
    if motor is None:
        return None
    groups: dict[int, list[np.ndarray]] = {}
    crows, crow_sig, kpen = [], [], []
    load_signals = dyn.load_signals
    assert load_signals is not None  # FingerDynamics fills them in
    for load, sig in zip(dyn.loads, load_signals, strict=False):
        s = sig_id(sig)
        if s is None:
            return None
        if isinstance(load, _loads.PenaltyContact):
            crows.append(load.contact.row(dyn.chain))
            crow_sig.append(s)
            kpen.append(load.stiffness)
        elif isinstance(load, (_loads.JointTorque, _loads.FixedForce, _loads.FollowerForce)):
            groups.setdefault(s, []).append(load.row(dyn.chain))
        else:
            return None
    rows, group_start, group_sig = [], [0], []
    for s, rr in groups.items():
        rows.extend(rr)
        group_start.append(len(rows))
        group_sig.append(s)
    tables = np.ascontiguousarray(np.array(rows, dtype=float).reshape(-1, _k.LOAD_COLS))
    crows_a = np.ascontiguousarray(np.array(crows, dtype=float).reshape(-1, _k.CONTACT_COLS))
    lens = np.array([kn[0].size for kn in signals], dtype=np.int64)
    sig_start = np.concatenate(([0], np.cumsum(lens)[:-1])).astype(np.int64)
    sig_end = (sig_start + lens).astype(np.int64)
    kt = np.ascontiguousarray(np.concatenate([kn[0] for kn in signals]), dtype=float)
    ku = np.ascontiguousarray(np.concatenate([kn[1] for kn in signals]), dtype=float)
    return CompiledScene(
        np.ascontiguousarray(dyn.chain.lengths, dtype=float),
        dyn.chain.base_offset,
        np.ascontiguousarray(dyn.chain.stiffness, dtype=float),
        motor,
        tables,
        np.array(group_start, dtype=np.int64),
        np.array(group_sig, dtype=np.int64),
        crows_a,
        np.array(crow_sig, dtype=np.int64),
        np.array(kpen, dtype=float),
        sig_start,
        sig_end,
        kt,
        ku,
    )


# ====================================================================== signals, compiled
@compiled
def _pwl(t: float, kt: np.ndarray, ku: np.ndarray, a: int, b: int) -> float:
    """Piecewise-linear interpolation of knots kt[a:b], ku[a:b] (duplicate times: a jump)."""
    if b - a == 1 or t <= kt[a]:
        return float(ku[a])
    if t >= kt[b - 1]:
        return float(ku[b - 1])
    lo = a
    hi = b - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if kt[mid] <= t:
            lo = mid
        else:
            hi = mid
    t0 = kt[lo]
    t1 = kt[hi]
    if t1 <= t0:
        return float(ku[hi])
    return float(ku[lo] + (ku[hi] - ku[lo]) * (t - t0) / (t1 - t0))
