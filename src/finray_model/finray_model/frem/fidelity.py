"""Model only what a scene needs: choose the dynamics fidelity, with logged reasons.

Three models of the same finger (eq. 27), from the most to the least complete:

``full_dynamics``
    M(theta) theta'' + b + C theta' + K theta = tau_m e_1 + Q(theta): every joint, state
    (theta, theta'), 2N equations.
``first_order``
    C theta' = tau_m e_1 + Q(theta) - K theta: inertia dropped (valid when the inertial modes are
    much faster than the response); joints with c_i = 0 become algebraic (an index-1 DAE).
``quasi_static``
    0 = tau_m(t) e_1 + Q(theta) - K theta at every output time (the static solver of
    :mod:`.statics`): damping dropped as well (valid when the damping time constants are short
    against the input's time scale at the requested resolution).

The decision uses the linearisation about the initial state and about the quasi-static state
for the final inputs (M, C and K_eff = K - dQ/dtheta):

- inertial time scale tau_M: 1/|lambda| of the slowest *fast* eigenvalue of
  M s^2 + C s + K_eff (the N_d fastest-decaying of the 2N eigenvalues are the inertial ones,
  N_d = number of damped joints); the first-order model's slow eigenvalues (of -C^-1 K_eff) are
  compared with the full model's slow ones;
- damping time scales tau_C: 1/Re(mu) over the first-order model's eigenvalues mu;
- input time scale tau_in: the shortest of the input signals' ``timescale`` (0 for a step).

Estimated relative errors (first-order perturbation arguments, checked in the benchmark):
``eps_inertia = max_i shift_i * min(1, tau_i / tau_in)``, where inertia moves slow mode i
(time scale tau_i) by the relative amount shift_i, i.e. delays it by shift_i * tau_i (1 if the
spectrum is not separated); ``eps_damping = tau_C,max / max(tau_in, t_res)`` (dropping damping
shifts the response by ~tau_C; a step is seen at the output resolution t_res).  Inertia is dropped
when eps_inertia <= tol, damping too when eps_damping <= tol.  Free hinges (k = c = 0 beyond every
load, eq. 19's last joint) have a zero-frequency rigid mode in the full model and are held at rest
by the inertia-free ones; they are left out of the mode analysis.

Links beyond the last loaded link carry no load in the inertia-free models: their equations
decouple (theta_j' = -k_j theta_j / c_j) and are solved in closed form instead of integrated.
In the full model they carry the inertial load of their own acceleration and are integrated.

:func:`select_elements` picks the number of elements N for a requested accuracy of the
quasi-static tip position from a Richardson estimate of the discretisation error (layout order
p = 1 for the paper's layout, 2 for Hencky's, :mod:`.layouts`).
See docs/frem-dynamics.md.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from . import elastica as el
from . import layouts as _lay
from .dynamics import FingerDynamics
from .errors import DiscretisationError, DynamicsError, FremError
from .statics import solve_equilibrium

__all__ = [
    "MODELS",
    "ElementChoice",
    "FidelityChoice",
    "Timescales",
    "select_elements",
    "select_fidelity",
    "timescales",
]

LOG = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
#: eigenvalues: numpy.linalg.eigvals gives a real array when every eigenvalue is real
Eigenvalues = npt.NDArray[np.inexact[Any]]

#: Model names, most complete first (the ModelEstimate message uses the same strings).
MODELS = ("full_dynamics", "first_order", "quasi_static")


@dataclass(frozen=True)
class Timescales:
    """Time scales of the linearised scene [s] (inf where a mode does not decay)."""

    inertial: float  # slowest inertial mode, 1/|lambda|
    inertial_fastest: float  # fastest inertial mode (what limits an explicit method)
    damping_min: float  # fastest first-order (spring-damper) mode
    damping_max: float  # slowest first-order mode
    slow_shift: tuple[
        tuple[float, float], ...
    ]  # (mode time scale, relative eigenvalue shift by inertia)
    undamped_joints: tuple[int, ...]  # 1-based active joints with c = 0
    well_posed_first_order: bool  # the first-order model's algebraic part is regular


@dataclass(frozen=True)
class FidelityChoice:
    """Which model to run, on how many joints, and why.

    Attributes:
        model: "full_dynamics", "first_order" or "quasi_static".
        n_joints: N of the chain.
        solved_joints: joints integrated / solved (1..solved_joints); the rest have closed forms.
        reasons: human-readable reasons, in the order the decisions were taken (also logged).
        timescales: the linearised time scales used (:class:`Timescales`), None if forced.
        input_timescale: tau_in [s]; resolution: t_res [s].
        estimated_error: {"inertia": eps_inertia, "damping": eps_damping} (relative).
        tol: the tolerance the estimates were compared with.
    """

    model: str
    n_joints: int
    solved_joints: int
    reasons: tuple[str, ...]
    timescales: Timescales | None = None
    input_timescale: float = math.nan
    resolution: float = math.nan
    estimated_error: Mapping[str, float] = field(default_factory=dict)
    tol: float = math.nan

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise DynamicsError(f"unknown model {self.model!r}; choose one of {MODELS}")

    @property
    def reduced_joints(self) -> tuple[int, ...]:
        """1-based joints not integrated (beyond the last loaded link, closed form)."""
        return tuple(range(self.solved_joints + 1, self.n_joints + 1))

    def summary(self) -> str:
        """One line: model, joints, the deciding reasons."""
        red = (
            f", joints {self.reduced_joints[0]}..{self.n_joints} in closed form"
            if self.reduced_joints
            else ""
        )
        return f"{self.model} on {self.solved_joints}/{self.n_joints} joints{red}: " + "; ".join(
            self.reasons
        )

    @classmethod
    def forced(
        cls, dynamics: FingerDynamics, model: str, *, reduce_unloaded: bool = True
    ) -> FidelityChoice:
        """The user's choice, with the unloaded-link reduction applied where valid."""
        if model not in MODELS:
            raise DynamicsError(f"unknown fidelity {model!r}; choose 'auto' or one of {MODELS}")
        n = dynamics.n
        reasons = [f"{model} requested"]
        solved = n
        if model != "full_dynamics" and reduce_unloaded:
            solved = dynamics.last_loaded_link()
            if solved < n:
                reasons.append(
                    f"joints {solved + 1}..{n} carry no load (last loaded link {solved}): closed "
                    f"form"
                )
        elif model == "full_dynamics" and dynamics.last_loaded_link() < n:
            reasons.append(
                "distal links carry their own inertial load in the full model: all joints "
                "integrated"
            )
        return cls(model, n, solved, tuple(reasons))


def _first_order_modes(c: FloatArray, k: FloatArray) -> tuple[Eigenvalues, bool]:
    """Eigenvalues of the first-order model C x' = -K x with diagonal C (zeros: algebraic rows)."""
    d = c > 0
    u = ~d
    if not np.any(d):
        return np.zeros(0, dtype=complex), bool(np.all(np.isfinite(k)))
    kdd = k[np.ix_(d, d)]
    if np.any(u):
        kuu = k[np.ix_(u, u)]
        if np.linalg.cond(kuu) > 1e12:
            return np.zeros(0, dtype=complex), False
        kdd = kdd - k[np.ix_(d, u)] @ np.linalg.solve(kuu, k[np.ix_(u, d)])
    return np.linalg.eigvals(-kdd / c[d][:, None]), True


def timescales(
    dynamics: FingerDynamics, theta: npt.ArrayLike, t: float = 0.0, joints: int | None = None
) -> Timescales:
    """Linearised time scales of ``dynamics`` about ``theta`` at rest, inputs at time ``t``.

    ``joints``: analyse joints 1..joints with the distal ones locked (default: the whole chain).
    Free hinges (k = c = 0, no load beyond them: the paper's last joint) have a zero-frequency
    rigid mode in the full model and no equation in the first-order one; both are left out.
    """
    theta = np.asarray(theta, dtype=float)
    m, c, k = dynamics.linearization(t, theta)
    na = dynamics.n if joints is None else int(joints)
    m, k = m[:na, :na], k[:na, :na]
    cd = np.diag(c)[:na].copy()
    kd = np.diag(k)
    beyond_load = np.arange(1, na + 1) > dynamics.last_loaded_link()
    free = (cd == 0) & (kd == 0) & ~k.any(axis=0) & ~k.any(axis=1) & beyond_load
    keep = ~free
    undamped = tuple(int(j) + 1 for j in np.flatnonzero((cd == 0) & keep))
    mu, regular = _first_order_modes(cd[keep], k[np.ix_(keep, keep)])
    # full quadratic eigenvalues via the companion form (M regular: masses > 0)
    minv_k = np.linalg.solve(m, k)
    minv_c = np.linalg.solve(m, np.diag(cd))
    comp = np.block([[np.zeros((na, na)), np.eye(na)], [-minv_k, -minv_c]])
    lam = np.linalg.eigvals(comp)
    lam = lam[np.argsort(np.abs(lam))][2 * int(free.sum()) :]  # drop the free hinges' zero modes
    n_slow = mu.size
    slow, fast = lam[:n_slow], lam[n_slow:]
    absfast = np.abs(fast)
    tau_m = float(1.0 / absfast.min()) if absfast.size and absfast.min() > 0 else math.inf
    tau_m_fast = float(1.0 / absfast.max()) if absfast.size and absfast.max() > 0 else math.inf
    re = -mu.real
    if mu.size and np.all(re > 0):
        tau_c_min, tau_c_max = float(1.0 / re.max()), float(1.0 / re.min())
    else:
        tau_c_min, tau_c_max = (math.inf, math.inf) if mu.size else (0.0, 0.0)
    if mu.size:
        ms = mu[np.argsort(np.abs(mu))]
        shift = np.abs(slow - ms) / np.maximum(np.abs(ms), 1e-300)  # per slow mode
        # inertia lags each slow mode by ~shift/|mu|: relative error shift for inputs faster than
        # the mode, shift * tau_mode / tau_in for slower ones (see select_fidelity)
        shift_modes = tuple(
            zip((1.0 / np.maximum(np.abs(ms), 1e-300)).tolist(), shift.tolist(), strict=False)
        )
    else:
        shift_modes = ()
    return Timescales(tau_m, tau_m_fast, tau_c_min, tau_c_max, shift_modes, undamped, regular)


def _inertia_error(ts: Timescales, tau_in: float) -> float:
    """Relative error of dropping inertia (first-order eigenvalue perturbation).

    Inertia delays slow mode i by tau_lag,i = shift_i * tau_i (its eigenvalue moves by the
    relative amount shift_i); the response to an input of time scale tau_in is off by
    tau_lag,i / max(tau_in, tau_i).  If the spectrum is not separated (slowest inertial mode
    within a factor 2 of the fastest spring-damper mode) the split is meaningless: 1.
    """
    if not ts.slow_shift:
        return 0.0
    if ts.inertial > 0.5 * ts.damping_min:
        return max(1.0, ts.inertial / max(ts.damping_min, 1e-300))
    return max(shift * tau / max(tau_in, tau) for tau, shift in ts.slow_shift)


def _input_timescale(dynamics: FingerDynamics) -> float:
    """The shortest time scale among the scene's input signals (inf if all are constant)."""
    return min((float(s.timescale) for s in dynamics.signals), default=math.inf)


def select_fidelity(
    dynamics: FingerDynamics,
    *,
    t_span: tuple[float, float],
    theta0: npt.ArrayLike | None = None,
    t_eval: npt.ArrayLike | None = None,
    t_resolution: float | None = None,
    tol: float = 0.05,
    reduce_unloaded: bool = True,
    allow: Sequence[str] = MODELS,
    logger: logging.Logger | None = None,
) -> FidelityChoice:
    """Choose the least expensive model whose estimated error is within ``tol``.

    Args:
        dynamics: the scene (:class:`~.dynamics.FingerDynamics`).
        t_span: the simulated interval [s].
        theta0: initial joint angles (default straight).
        t_eval: the output times; their spacing sets the resolution t_res.
        t_resolution: t_res [s] explicitly (default: the smallest t_eval spacing, else 1 % of the
        span). tol: acceptable relative error of a reduction (default 5 %: of the order of the
        FREM's
            own 3 % deviation from the experiment, paper abstract; the estimates are 0.9-1.2x the
            measured errors in the benchmark, docs/frem-dynamics.md).
        reduce_unloaded: solve the unloaded distal joints in closed form in the inertia-free models.
        allow: the models that may be chosen.
        logger: where the reasons go (INFO); default this module's logger.
    """
    log = logger or LOG
    allow = tuple(allow)
    for mname in allow:
        if mname not in MODELS:
            raise DynamicsError(f"unknown model {mname!r} in allow; choose from {MODELS}")
    if not allow:
        raise DynamicsError("allow must name at least one model")
    t0, t1 = float(t_span[0]), float(t_span[1])
    n = dynamics.n
    theta0 = np.zeros(n) if theta0 is None else np.asarray(theta0, dtype=float)
    if t_resolution is None:
        if t_eval is not None and np.size(t_eval) > 1:
            t_resolution = float(np.min(np.diff(np.asarray(t_eval, dtype=float))))
        else:
            t_resolution = 0.01 * (t1 - t0)
    if not (t_resolution > 0):
        raise DynamicsError(f"t_resolution must be > 0, got {t_resolution}")
    reasons: list[str] = []
    last = dynamics.last_loaded_link() if reduce_unloaded else n
    tau_in = _input_timescale(dynamics)
    q0, _ = dynamics.applied_force(t0, theta0)
    k_scale = max(float(np.max(dynamics.chain.stiffness)), 1e-300)
    if float(np.max(np.abs(q0))) > 1e-9 * k_scale and tau_in > 0:
        tau_in = 0.0
        reasons.append(
            "the initial state is not in equilibrium with the inputs at t0: a step at t0"
        )
    # linearise at the start and at the quasi-static state for the final inputs
    scales = [timescales(dynamics, theta0, t0)]
    qs = _quasi_static_state(dynamics, t1, theta0)
    if qs is not None:
        scales.append(timescales(dynamics, qs, t1))
    ts = Timescales(
        inertial=max(s.inertial for s in scales),
        inertial_fastest=min(s.inertial_fastest for s in scales),
        damping_min=min(s.damping_min for s in scales),
        damping_max=max(s.damping_max for s in scales),
        slow_shift=tuple(m for s in scales for m in s.slow_shift),
        undamped_joints=scales[0].undamped_joints,
        well_posed_first_order=all(s.well_posed_first_order for s in scales),
    )
    eps_inertia = _inertia_error(ts, tau_in)
    eps_damping = ts.damping_max / max(tau_in, t_resolution) if ts.damping_max > 0 else 0.0
    est = {"inertia": float(eps_inertia), "damping": float(eps_damping)}
    reasons.append(f"input time scale {tau_in:.3g} s, resolution {t_resolution:.3g} s")
    reasons.append(
        f"inertial modes {ts.inertial_fastest:.3g}..{ts.inertial:.3g} s, spring-damper modes "
        f"{ts.damping_min:.3g}..{ts.damping_max:.3g} s"
    )
    model: str | None = None
    if not ts.well_posed_first_order:
        reasons.append(
            f"undamped joints {list(ts.undamped_joints)} have no stiffness against their load: "
            "the inertia-free model is singular"
        )
    elif ts.undamped_joints:
        reasons.append(
            f"joints {list(ts.undamped_joints)} have no damping: algebraic in the inertia-free "
            f"models"
        )
    ch = dynamics.chain
    free = [
        j + 1
        for j in range(n)
        if ch.stiffness[j] == 0 and ch.damping[j] == 0 and j + 1 > dynamics.last_loaded_link()
    ]
    if free:
        reasons.append(
            f"joints {free} are free, undamped hinges (k = c = 0): the inertia-free models hold "
            f"them; in the full model they swing freely and never settle (left out of the estimate)"
        )
    inertia_ok = ts.well_posed_first_order and eps_inertia <= tol
    if not inertia_ok and ts.well_posed_first_order:
        reasons.append(f"inertia matters: estimated error {eps_inertia:.2g} > tol {tol:g}")
    if inertia_ok:
        reasons.append(f"inertia negligible: estimated error {eps_inertia:.2g} <= tol {tol:g}")
        if eps_damping <= tol and "quasi_static" in allow:
            reasons.append(
                f"damping negligible too: estimated error {eps_damping:.2g} <= tol {tol:g}"
            )
            model = "quasi_static"
        elif "first_order" in allow:
            if eps_damping > tol:
                reasons.append(f"damping matters: estimated error {eps_damping:.2g} > tol {tol:g}")
            model = "first_order"
    if model is None:
        for cand in ("full_dynamics", "first_order", "quasi_static"):
            if cand in allow:
                model = cand
                break
        if model != "full_dynamics":
            reasons.append(f"full dynamics not allowed: {model} used beyond its estimated validity")
    assert model is not None  # allow names at least one known model (checked above)
    solved = n
    if model != "full_dynamics" and reduce_unloaded and last < n:
        solved = last
        reasons.append(
            f"joints {last + 1}..{n} carry no load (last loaded link {last}): closed form, not "
            f"integrated"
        )
    elif model == "full_dynamics" and last < n:
        reasons.append(
            "distal links carry their own inertial load in the full model: all joints integrated"
        )
    choice = FidelityChoice(
        model, n, solved, tuple(reasons), ts, float(tau_in), float(t_resolution), est, float(tol)
    )
    log.info("fidelity: %s", choice.summary())
    return choice


def _quasi_static_state(
    dynamics: FingerDynamics, t: float, theta0: npt.ArrayLike
) -> FloatArray | None:
    """Quasi-static equilibrium for the inputs at time t (None if the static solver fails)."""
    try:
        problem, tau = dynamics.static_problem_at(t)
        res = problem.solve(tau, theta0=np.asarray(theta0, dtype=float))
    except FremError:
        return None
    return res.theta if res.success else None


# ====================================================================== number of elements
@dataclass(frozen=True)
class ElementChoice:
    """Number of elements chosen for an accuracy target.

    Attributes:
        n: the chosen N.
        layout: the element layout ("paper" or "hencky").
        order: the layout's convergence order p.
        estimated_error: Richardson estimate of the relative tip-position error at ``n``.
        accuracy: the requested relative accuracy.
        history: (N, relative error estimate) pairs evaluated.
        success: the estimate met ``accuracy`` within ``n_max``.
        message: what happened.
        reasons: human-readable reasons (also logged).
    """

    n: int
    layout: str
    order: int
    estimated_error: float
    accuracy: float
    history: tuple[tuple[int, float], ...]
    success: bool
    message: str
    reasons: tuple[str, ...] = ()


_ORDERS = {"paper": 1, "hencky": 2}


def select_elements(
    rod: el.Rod,
    items: Sequence[el.Load] = (),
    base: el.Base | None = None,
    *,
    accuracy: float = 0.01,
    layout: str = "paper",
    n_start: int = 4,
    n_max: int = 256,
    logger: logging.Logger | None = None,
) -> ElementChoice:
    """Smallest N whose quasi-static tip position is within ``accuracy`` (relative) of the
    continuum.

    The error of the chain with N elements is estimated by Richardson extrapolation from the
    solutions at N and 2N: e_N = |x_N - x_2N| 2^p / (2^p - 1) relative to the tip
    displacement, p the layout's order (1 paper, 2 Hencky).  Starting from ``n_start``, N is
    predicted from e_N ~ N^-p and verified the same way, doubling if the prediction falls short.

    Args:
        rod, items, base: the continuum description (:mod:`.elastica` ``Rod``, its loads, ``Base``).
        accuracy: relative tip-position accuracy wanted.
        layout: "paper" (first order) or "hencky" (second order).
        n_start, n_max: first N tried and the largest allowed.
    """
    log = logger or LOG
    if layout not in _ORDERS:
        raise DiscretisationError(
            f"select_elements knows layouts {sorted(_ORDERS)}, got {layout!r}"
        )
    if not (accuracy > 0):
        raise DiscretisationError(f"accuracy must be > 0, got {accuracy}")
    p = _ORDERS[layout]
    cache: dict[int, FloatArray | None] = {}

    def tip(nn: int) -> FloatArray | None:
        if nn not in cache:
            disc = _lay.discretise(rod, nn, layout, base)
            res = solve_equilibrium(disc.chain, disc.loads(items))
            cache[nn] = res.fingertip.copy() if res.success else None
        return cache[nn]

    straight = np.array([rod.length, 0.0])

    def estimate(nn: int) -> float:
        a, b = tip(nn), tip(2 * nn)
        if a is None or b is None:
            return math.nan
        scale = max(float(np.linalg.norm(b - straight)), 1e-12 * rod.length)
        return float(np.linalg.norm(a - b) * 2**p / (2**p - 1) / scale)

    history: list[tuple[int, float]] = []
    nn = max(1, int(n_start))
    while True:
        e = estimate(nn)
        history.append((nn, e))
        if not math.isfinite(e):
            msg = f"static solve failed at N = {nn} or {2 * nn}"
            break
        if e <= accuracy:
            msg = f"N = {nn}: estimated error {e:.3g} <= {accuracy:g}"
            break
        pred = math.ceil(nn * (e / accuracy) ** (1.0 / p))
        nxt = max(nn + 1, pred)
        if nxt > n_max:
            if nn >= n_max:
                msg = (
                    f"accuracy {accuracy:g} needs N > n_max = {n_max} "
                    f"(estimate {e:.3g} at N = {nn})"
                )
                break
            nxt = n_max
        nn = nxt
    ok = math.isfinite(history[-1][1]) and history[-1][1] <= accuracy
    reasons = (
        f"{layout} layout converges as N^-{p}",
        "Richardson estimates " + ", ".join(f"N={a}: {b:.3g}" for a, b in history),
        msg,
    )
    choice = ElementChoice(
        history[-1][0], layout, p, history[-1][1], float(accuracy), tuple(history), ok, msg, reasons
    )
    log.info("elements: %s", "; ".join(reasons))
    return choice
