"""The live model node's model: the smallest model a scene needs, and why (no rclpy).

:func:`build_live_model` reads a scene (frem/scene.py, with its optional ``experiment:`` section:
which inputs exist, the accuracy wanted, the sample rate and the input bandwidth) and takes four
decisions, each with its reasons (``LiveModel.report_lines()`` is what the node logs):

1. **Elements** (N, layout).  A chain given by its elements (``preset``, ``lengths`` or a
   ``calibration`` file) is the identified model: its N and layout are kept.  A continuum
   (``chain.rod``) without ``num_elements`` is discretised with the fewest joints whose estimated
   discretisation error of the tip position meets the accuracy, over the allowed layouts
   (``fidelity.select_elements``: Richardson estimate from N and 2N, paper layout O(1/N), Hencky
   O(1/N^2), frem/layouts.py); with ``num_elements`` given, its error is estimated and reported.
2. **Fidelity** (quasi-static statics vs first-order vs full dynamics, eq. 27).  At the operating
   point (the scene's motor torque; contacts as penalty springs of ``contact_stiffness``) the
   linearised time scales (``fidelity.timescales``) are compared with the input time scale
   1/(2 pi bandwidth) and the sample period: if the slowest mode, inertial or spring-damper, is
   shorter than ``tol`` times the input time scale, every mode has settled within the accuracy
   and the quasi-static model serves; otherwise ``fidelity.select_fidelity`` decides.  ``tol`` is
   the relative accuracy (a tip tolerance in metres is divided by the tip deflection at the
   operating point).  A free hinge (k = c = 0, the last joint of eq. 19) that carries no load at
   the operating point is left out of the time-scale analysis: the quasi-static model holds it
   at rest.  ``fidelity`` other than "auto" forces the model.
3. **Truncation.**  Links beyond the last loaded link carry no load; in the inertia-free models
   their joints are at rest (statics: K theta = 0; first order: they decay from rest, i.e. stay
   there), so only joints 1..n_s are solved and the estimate still reports all N angles, the
   truncated ones at rest (:class:`LiveEstimator`).  A contact that may touch any link (a sphere)
   loads every link: no truncation.  The full dynamics never truncates (distal links carry their
   own inertial load).
4. **Mode.**  With tracked angles among the inputs, estimates fuse them with the torque whenever
   they are fresh (``auto``); without, ``sensorless``.  ``mode`` other than "auto" forces it.

A short probe (a few samples at the operating torque, timed) checks the model converges and
measures its per-sample cost against the sample period.  Errors are
:class:`~finray_model.estimator.errors.EstimatorError` (or the scene's
:class:`~finray_model.frem.errors.SceneError`) with the file and what is wrong.
See docs/replay.md and README.md (the model node).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import scipy.optimize

from finray_model.estimator import (
    FIDELITIES,
    MODES,
    DynamicsConfig,
    Estimate,
    Estimator,
    EstimatorConfig,
    Sample,
    StaticSolverConfig,
    TrackedAngles,
    tracker_rms,
)
from finray_model.estimator.errors import EstimatorError
from finray_model.frem import elastica as el
from finray_model.frem import layouts
from finray_model.frem.chain import Chain
from finray_model.frem.dynamics import FingerDynamics
from finray_model.frem.fidelity import FidelityChoice, select_elements, select_fidelity, timescales
from finray_model.frem.loads import PenaltyContact
from finray_model.frem.scene import Experiment, Scene, load_scene, rod_and_base, scene_from_mapping
from finray_model.frem.statics import solve_equilibrium

__all__ = [
    "MODES",
    "LiveEstimator",
    "LiveModel",
    "ModelChoice",
    "build_live_model",
    "contact_moment",
]

_DEFAULT_EXPERIMENT = Experiment()


# ====================================================================== the estimator the node runs
class LiveEstimator:
    """An :class:`~finray_model.estimator.Estimator` on joints 1..n_s that reports all N joints.

    The inner estimator solves the chain truncated after the last loaded link (and, for a
    chain discretised from a rod in the paper layout with a compliant base, with the motor
    torque scaled by ``motor_gain``, the share that reaches joint 1: frem/layouts.py).  Each
    estimate is completed to the whole chain: the truncated joints at rest (NaN if the solve
    failed), the fingertip carried along the straight distal links, ``num_elements`` = N, the
    measured motor torque, and the tracker residual over all N angles.  With nothing truncated
    and unit gain :meth:`update` is the inner estimator's.

    Attributes:
        inner: the Estimator (on ``solved_joints`` joints).
        chain: the whole chain (N joints).
        solved_joints: n_s.
        motor_gain: generalised torque on joint 1 per N m of motor torque.
    """

    def __init__(self, inner: Estimator, chain: Chain, *, motor_gain: float = 1.0) -> None:
        ns = inner.chain.n
        if not 1 <= ns <= chain.n or not np.allclose(inner.chain.lengths, chain.lengths[:ns]):
            raise EstimatorError(
                f"the inner estimator's chain ({ns} joints) is not the start of the chain "
                f"({chain.n})"
            )
        if not (math.isfinite(motor_gain) and motor_gain > 0):
            raise EstimatorError(f"motor_gain must be finite and > 0, got {motor_gain!r}")
        self.inner = inner
        self.chain = chain
        #: how the inner estimator runs (Estimator.notes: a coupled chain's routing)
        self.notes = list(inner.notes)
        self.solved_joints = ns
        self.motor_gain = float(motor_gain)
        self._tail = float(chain.lengths[ns:].sum())
        self._pad = np.zeros(chain.n - ns)
        self._plain = ns == chain.n and self.motor_gain == 1.0

    @property
    def scene_name(self) -> str:
        return self.inner.scene_name

    @property
    def fidelity(self) -> str:
        return self.inner.fidelity

    @property
    def mode(self) -> str:
        return self.inner.mode

    @property
    def truncated_joints(self) -> tuple[int, ...]:
        """1-based joints not solved (held at rest)."""
        return tuple(range(self.solved_joints + 1, self.chain.n + 1))

    def reset(self) -> None:
        """Forget the warm start and any dynamic state."""
        self.inner.reset()

    def update(self, sample: Sample) -> Estimate:
        """One estimate of the whole chain from one input sample."""
        if self._plain:
            return self.inner.update(sample)
        tau = sample.motor_torque
        ns, n = self.solved_joints, self.chain.n
        tracked = sample.tracked
        inner_sample = sample
        if self.motor_gain != 1.0:
            inner_sample = replace(inner_sample, motor_torque=tau * self.motor_gain)
        if ns < n and tracked is not None:
            theta_t = np.asarray(tracked.theta, dtype=float).reshape(-1)
            sig = (
                None
                if tracked.sigma is None
                else np.asarray(tracked.sigma, dtype=float).reshape(-1)
            )
            if theta_t.size == n:
                inner_sample = replace(
                    inner_sample,
                    tracked=TrackedAngles(
                        tracked.stamp_ns,
                        theta_t[:ns],
                        None if sig is None or sig.size != n else sig[:ns],
                    ),
                )
        est = self.inner.update(inner_sample)
        est.motor_torque = float(tau)
        if ns == n:
            return est
        theta = est.joint_angles
        ok = bool(np.all(np.isfinite(theta)))
        full = np.concatenate((theta, self._pad if ok else np.full(n - ns, np.nan)))
        est.joint_angles = full
        est.num_elements = n
        if ok:  # the distal links are straight along link n_s
            phi = float(theta.sum())
            est.fingertip = est.fingertip + self._tail * np.array([math.cos(phi), math.sin(phi)])
        else:
            est.fingertip = np.full(2, np.nan)
        est.tracker_residual_rms = tracker_rms(full, tracked, n)
        return est


def contact_moment(est: Estimate) -> float:
    """z moment of the contact force about the ``finray_base`` origin, p x f [N m] (0 without
    contact): the torque of the contact wrench (as ``convert.wrench_fields``)."""
    if not est.in_contact:
        return 0.0
    f, p = est.contact_force, est.contact_point
    return float(p[0] * f[1] - p[1] * f[0])


def _joints(first: int, last: int) -> str:
    """'joint 8' or 'joints 6..8' (1-based)."""
    return f"joint {first}" if first == last else f"joints {first}..{last}"


# ====================================================================== what was chosen
@dataclass(frozen=True)
class ModelChoice:
    """What :func:`build_live_model` chose, and why.

    Attributes:
        num_elements: N, joints of the chain (the length of every estimate's joint angles).
        layout: "paper" or "hencky".
        fidelity: "quasi_static", "first_order" or "full_dynamics".
        solved_joints: joints solved (1..solved_joints); the rest are held at rest.
        mode: "auto", "sensorless" or "fused".
        tolerance: the relative accuracy used (of the tip deflection at the operating point).
        tip_tolerance: the same in metres.
        tip_deflection: |tip - straight tip| at the operating point [m].
        operating_torque: the motor torque of the operating point (the scene's) [N m].
        accuracy_met: False if the element choice could not meet the accuracy (see reasons).
        forced: which decisions the caller forced ("fidelity", "mode").
        reasons: per decision ("inputs", "accuracy", "elements", "fidelity", "truncation", "mode"),
            the reasons in the order they were taken.
        element_choice: the ``fidelity.ElementChoice`` (None for a chain given by its elements).
        fidelity_choice: the ``fidelity.FidelityChoice``.
    """

    num_elements: int
    layout: str
    fidelity: str
    solved_joints: int
    mode: str
    tolerance: float
    tip_tolerance: float
    tip_deflection: float
    operating_torque: float
    accuracy_met: bool
    forced: frozenset[str]
    reasons: Mapping[str, tuple[str, ...]]
    element_choice: Any = None
    fidelity_choice: Any = None

    @property
    def truncated_joints(self) -> tuple[int, ...]:
        """1-based joints not solved (held at rest)."""
        return tuple(range(self.solved_joints + 1, self.num_elements + 1))


@dataclass
class LiveModel:
    """The live model: the estimator, what was chosen and why, and which inputs to subscribe.

    Attributes:
        estimator: the per-sample estimator (:class:`LiveEstimator`; ``update``, ``reset``,
            ``chain`` (all N joints), ``scene_name``, ``fidelity``, ``mode``).
        choice: :class:`ModelChoice`.
        scene: the scene as built (its chain has all N joints).
        experiment: the scene's experiment section (defaults if it has none).
        use_tracker: subscribe to the tracked link angles (an input, or fused mode forced).
        use_load_cell: take the DAQ's load-cell force for the residual.
        probe: per-sample cost measured at build time: {"samples", "converged", "solve_p50",
            "solve_p99", "update_p50", "update_max", "force"} (seconds, newtons).
    """

    estimator: LiveEstimator
    choice: ModelChoice
    scene: Scene
    experiment: Experiment
    use_tracker: bool
    use_load_cell: bool
    probe: dict[str, float] = field(default_factory=dict)

    def report_lines(self) -> list[str]:
        """Human-readable lines: what was chosen and why (the node logs them at start-up)."""
        c, x, sc = self.choice, self.experiment, self.scene
        src = f" ({sc.source})" if sc.source else ""
        lines = [f"scene {sc.name}{src}" + (f": {sc.description}" if sc.description else "")]
        for key in ("inputs", "accuracy"):
            lines.append(f"{key}: " + "; ".join(c.reasons.get(key, ())))
        lines.append(
            f"elements: N = {c.num_elements}, layout {c.layout}: "
            + "; ".join(c.reasons.get("elements", ()))
        )
        forced = " (forced)" if "fidelity" in c.forced else ""
        lines.append(f"fidelity: {c.fidelity}{forced}: " + "; ".join(c.reasons.get("fidelity", ())))
        lines.append(
            f"truncation: solving joints 1..{c.solved_joints} of {c.num_elements}: "
            + "; ".join(c.reasons.get("truncation", ()))
        )
        forced = " (forced)" if "mode" in c.forced else ""
        lines.append(f"mode: {c.mode}{forced}: " + "; ".join(c.reasons.get("mode", ())))
        p = self.probe
        if p:
            period = 1.0 / x.sample_rate
            lines.append(
                f"probe: {p['samples']:.0f} samples at {c.operating_torque:.4g} N m: converged "
                f"{p['converged']:.0f}/{p['samples']:.0f}, contact force {p['force']:.4g} N; "
                f"update median {1e6 * p['update_p50']:.0f} us, max {1e6 * p['update_max']:.0f} us "
                f"against the sample period {1e6 * period:.0f} us"
                + (
                    ""
                    if p["update_p50"] < 0.5 * period
                    else " - WARNING: too slow to keep up with the input"
                )
            )
        if not c.accuracy_met:
            lines.append("WARNING: the accuracy wanted is not met (see elements)")
        return lines


# ====================================================================== building
class _InputSignal:
    """The motor torque as a signal for the fidelity analysis: the operating value, varying on
    the input time scale (signals.Signal protocol: breakpoints, timescale, call)."""

    breakpoints: tuple[float, ...] = ()

    def __init__(self, value: float, timescale: float) -> None:
        self.value = float(value)
        self.timescale = float(timescale)

    def __call__(self, t):
        return np.full(np.shape(t), self.value) if np.ndim(t) else self.value


def build_live_model(
    scene: str | Path,
    *,
    fidelity: str = "auto",
    mode: str = "auto",
    max_tracker_age: float = 0.05,
    frame_id: str = "finray_base",
    probe: int = 20,
    estimator_options: Mapping[str, Any] | None = None,
) -> LiveModel:
    """Build the live node's model from a scene file or shipped scene name (module docstring).

    Args:
        scene: scene YAML path, or the name of a scene shipped in finray_model/config/scenes.
        fidelity: "auto" (chosen from the scene) or one of "quasi_static", "first_order",
            "full_dynamics" (forced; logged as forced).
        mode: "auto" (chosen from the scene's inputs), "sensorless" or "fused" (forced).
        max_tracker_age: tracked angles older than this are not fused [s].
        frame_id: frame of the estimates.
        probe: samples of the build-time probe (0: none).
        estimator_options: further :class:`~finray_model.estimator.EstimatorConfig` fields
            (torque_sigma, model_sigma, tracker_sigma, gap_sigma, ...).

    Raises:
        SceneError: unreadable or invalid scene.
        EstimatorError: an experiment the live model cannot serve (no
            motor torque input, a clamped rod base), a scene without equilibrium at its motor
            torque, unknown fidelity or mode.
    """
    if fidelity != "auto" and fidelity not in FIDELITIES:
        raise EstimatorError(f"unknown fidelity {fidelity!r}; choose 'auto' or one of {FIDELITIES}")
    if mode not in MODES:
        raise EstimatorError(f"unknown mode {mode!r}; choose one of {MODES}")
    sc = load_scene(scene)
    where = str(sc.source) if sc.source else sc.name
    exp = sc.experiment or _DEFAULT_EXPERIMENT
    reasons: dict[str, list[str]] = {
        k: [] for k in ("inputs", "accuracy", "elements", "fidelity", "truncation", "mode")
    }
    forced = frozenset(k for k, v in (("fidelity", fidelity), ("mode", mode)) if v != "auto")

    # -- inputs
    if "motor_torque" not in exp.inputs:
        raise EstimatorError(
            f"{where}: the live model estimates from the motor torque: experiment.inputs must "
            f"include motor_torque (has {list(exp.inputs)})"
        )
    reasons["inputs"].append(
        ", ".join(exp.inputs) + ("" if exp.given else " (no experiment section: defaults)")
    )
    rate = f"sample rate {exp.sample_rate:g} Hz"
    if exp.bandwidth:
        reasons["inputs"].append(
            f"{rate}, bandwidth {exp.bandwidth:g} Hz (input time scale {exp.input_timescale:.3g} s)"
        )
    else:
        reasons["inputs"].append(f"{rate}, no bandwidth given: inputs taken as quasi-static")

    # -- elements (and the scene as it will be solved)
    sc, element_choice, accuracy_met, deflection, tol = _choose_elements(sc, exp, where, reasons)
    tip_tol = tol * deflection

    # -- fidelity and truncation
    fchoice = _choose_fidelity(sc, exp, tol, fidelity, where, reasons)
    model = fchoice.model
    solved = int(fchoice.solved_joints)
    n = sc.chain.n
    if solved < n:
        reasons["truncation"].append(
            f"{_joints(solved + 1, n)} beyond the last loaded link {solved}: no load, held at rest "
            f"({'K theta = 0' if model == 'quasi_static' else 'they decay from rest'}), reported "
            f"as 0"
        )
    elif sc.chain.coupled:
        reasons["truncation"].append("none: the coupled joint stiffness turns every joint")
    elif model == "full_dynamics":
        reasons["truncation"].append(
            "none: the distal links carry their own inertial load in the full dynamics"
        )
    else:
        last = _last_loaded(sc)
        reasons["truncation"].append(
            "none: "
            + (
                "a contact may touch any link"
                if last is None
                else f"the last loaded link is link {last} = N"
            )
        )

    # -- mode
    tracked = "tracked_angles" in exp.inputs
    if mode == "auto":
        mode_used = "auto" if tracked else "sensorless"
        reasons["mode"].append(
            f"tracked angles are an input: fused with the torque when at most {max_tracker_age:g} "
            f"s old, sensorless otherwise"
            if tracked
            else "no tracked_angles input: motor torque only"
        )
    else:
        mode_used = mode
        reasons["mode"].append("forced by the caller")
        if mode == "fused" and not tracked:
            reasons["mode"].append(
                "the scene lists no tracked_angles input: estimates without fresh "
                "tracked angles are marked not valid"
            )
    if mode_used == "auto" and sc.chain.coupled:
        reasons["mode"].append(
            "coupled joint stiffness: sensorless only (the fused estimate takes diag(k))"
        )
    if mode_used != "sensorless" and model != "quasi_static":
        reasons["mode"].append("fused estimates are quasi-static whatever the fidelity")
    if tracked and solved < n and mode_used != "sensorless":
        reasons["mode"].append(
            f"tracked angles of {_joints(solved + 1, n)} enter the tracker residual only"
        )

    # -- the estimator
    est = _make_estimator(
        sc, solved, model, mode_used, max_tracker_age, frame_id, exp, estimator_options
    )
    choice = ModelChoice(
        num_elements=n,
        layout=sc.layout,
        fidelity=model,
        solved_joints=solved,
        mode=mode_used,
        tolerance=float(tol),
        tip_tolerance=float(tip_tol),
        tip_deflection=float(deflection),
        operating_torque=float(sc.motor_torque),
        accuracy_met=bool(accuracy_met),
        forced=forced,
        reasons={k: tuple(v) for k, v in reasons.items()},
        element_choice=element_choice,
        fidelity_choice=fchoice,
    )
    live = LiveModel(
        est,
        choice,
        sc,
        exp,
        use_tracker=tracked or mode_used == "fused",
        use_load_cell="load_cell" in exp.inputs,
    )
    if probe > 0:
        live.probe = _probe(est, sc.motor_torque, exp.sample_rate, int(probe), where)
    return live


# ---------------------------------------------------------------------- elements
def _tip_deflection(sc: Scene, where: str) -> float:
    res = sc.solve()
    if not res.success:
        raise EstimatorError(
            f"{where}: no static equilibrium at the scene's motor torque {sc.motor_torque:g} N m: "
            f"{res.message}"
        )
    return float(np.hypot(*(res.fingertip - np.array([sc.chain.total_length, 0.0]))))


def _relative_tolerance(exp: Experiment, deflection: float, where: str, reasons: dict) -> float:
    if exp.tip_tolerance is None:
        tol = float(exp.relative_tolerance)  # type: ignore[arg-type]  # Experiment sets one of the two
        reasons["accuracy"].append(
            f"relative {tol:.3g} of the tip deflection {1e3 * deflection:.3g} mm "
            f"(= {1e3 * tol * deflection:.3g} mm)"
        )
        return tol
    if not deflection > 0:
        raise EstimatorError(
            f"{where}: experiment.accuracy.tip_position needs a finger that deflects at the "
            f"operating point: set the scene's motor_torque (or loads) to a typical operating value"
        )
    tol = exp.tip_tolerance / deflection
    reasons["accuracy"].append(
        f"tip position {1e3 * exp.tip_tolerance:.3g} mm = {tol:.3g} of the tip deflection "
        f"{1e3 * deflection:.3g} mm"
    )
    return tol


def _choose_elements(sc: Scene, exp: Experiment, where: str, reasons: dict):
    """(scene to solve, ElementChoice | None, accuracy met, tip deflection, relative tolerance)."""
    spec = (sc.spec or {}).get("chain") or {"preset": "paper"}
    if not (isinstance(spec, Mapping) and "rod" in spec):
        deflection = _tip_deflection(sc, where)
        tol = _relative_tolerance(exp, deflection, where, reasons)
        what = (
            "calibration file"
            if isinstance(spec, Mapping) and "calibration" in spec
            else "explicit link lengths"
            if isinstance(spec, Mapping) and "lengths" in spec
            else "Table III preset"
        )
        reasons["elements"].append(
            f"the chain is given by its elements ({what}): the identified model, kept as is; "
            "its discretisation error needs a continuum description (chain.rod)"
        )
        return sc, None, True, deflection, tol

    rod, base = rod_and_base(spec, f"{where}: chain")
    if base.clamped:
        raise EstimatorError(
            f"{where}: chain.base is a clamp: the motor torque does no work on the rod, and the "
            f"live model is driven by the motor torque; give chain.base.stiffness (the compliant "
            "base)"
        )
    base = replace(base, motor_torque=sc.motor_torque)
    items = _continuum_items(sc.spec or {}, where)
    if items is None:  # only the scene's own discretisation can be solved
        deflection = _tip_deflection(sc, where)
    else:  # the deflection of the rod itself, from a fine second-order discretisation
        fine = layouts.discretise(rod, 32, "hencky", base)
        res = solve_equilibrium(fine.chain, fine.loads(items))
        if not res.success:
            raise EstimatorError(
                f"{where}: no static equilibrium at the scene's motor torque {sc.motor_torque:g} N "
                f"m (rod discretised with N = 32, hencky): {res.message}"
            )
        deflection = float(np.hypot(*(res.fingertip - np.array([rod.length, 0.0]))))
    tol = _relative_tolerance(exp, deflection, where, reasons)

    if "num_elements" in spec:
        n, layout = int(spec["num_elements"]), str(spec.get("layout", "paper"))
        if items is None:
            reasons["elements"].append(
                f"N = {n} and layout {layout} given in the scene; loads not all given by "
                "arc length: discretisation error not estimated"
            )
            return sc, None, True, deflection, tol
        ec = select_elements(rod, items, base, accuracy=tol, layout=layout, n_start=n, n_max=n)
        ok = ec.history[0][1] <= tol
        reasons["elements"].append(
            f"N = {n} and layout {layout} given in the scene; estimated tip error "
            f"{ec.history[0][1]:.3g} {'<=' if ok else '>'} {tol:.3g}"
        )
        return sc, ec, ok, deflection, tol
    if items is None:
        raise EstimatorError(
            f"{where}: to choose N the builder re-discretises the rod: give every load and contact "
            f"by arc length s (or a sphere), or set chain.num_elements"
        )
    candidates = []
    for layout in exp.layouts:
        ec = select_elements(
            rod, items, base, accuracy=tol, layout=layout, n_start=4, n_max=exp.max_elements
        )
        joints = layouts.discretise(rod, ec.n, layout, base).chain.n
        err = ec.estimated_error if math.isfinite(ec.estimated_error) else math.inf
        candidates.append((not ec.success, joints if ec.success else err, layout, ec))
        reasons["elements"].append(
            f"{layout}: "
            + (
                f"N = {ec.n} ({joints} joints), estimated tip error {ec.estimated_error:.3g}"
                if ec.success
                else ec.message
            )
        )
    failed, _, layout, ec = min(candidates, key=lambda c: c[:2])
    reasons["elements"].append(
        (
            "fewest joints meeting the accuracy: "
            if not failed
            else "WARNING: no allowed layout meets the accuracy within max_elements = "
            f"{exp.max_elements}; smallest error: "
        )
        + f"{layout}, N = {ec.n}"
    )
    data = copy.deepcopy(dict(sc.spec or {}))
    data["chain"] = {**dict(data["chain"]), "num_elements": int(ec.n), "layout": layout}
    base_dir = sc.source.parent if sc.source else None
    chosen = scene_from_mapping(data, base_dir, sc.source)
    return chosen, ec, not failed, deflection, tol


def _continuum_items(spec: Mapping, where: str) -> list | None:
    """The scene's loads and contacts as continuum (frem.elastica) items, None if one has no arc
    length."""
    items: list = []
    for d in list(spec.get("loads") or []) + list(spec.get("contacts") or []):
        kind = d.get("type") if isinstance(d, Mapping) else None
        if kind == "sphere":
            items.append(el.SphereContact(d.get("center", d.get("centre")), float(d["radius"])))
            continue
        if kind in ("point", "joint_torque") or "s" not in d:
            return None
        s = float(d["s"])
        if kind == "fixed_force":
            items.append(el.PointForce(s, d.get("force")))
        elif kind == "follower_force":
            items.append(el.FollowerForce(s, float(d["magnitude"])))
        elif kind == "plane":
            items.append(el.PlaneContact(s, d.get("point"), d.get("normal", (0.0, -1.0))))
        else:
            return None
    return items


# ---------------------------------------------------------------------- fidelity
def _last_loaded(sc: Scene) -> int | None:
    """Highest link a load or contact acts on (the motor: 1); None if a contact may touch any
    link."""
    last = 1
    for item in [*sc.loads, *sc.contacts]:
        link = getattr(item, "link", getattr(item, "joint", None))
        if link is None:
            return None
        last = max(last, int(link))
    return last


def _dynamics(sc: Scene, exp: Experiment):
    loads = [*sc.loads, *(PenaltyContact(c, exp.contact_stiffness) for c in sc.contacts)]
    return FingerDynamics(
        sc.chain,
        loads=loads,
        motor=_InputSignal(sc.motor_torque * sc.motor_gain, exp.input_timescale),
    )


def _operating_point(dyn, sc: Scene, where: str, reasons: dict) -> tuple[np.ndarray, np.ndarray]:
    """Equilibrium of the penalty model at the operating torque, and the mask of the joints
    analysed.

    Started from the exact (unilateral) equilibrium; free hinges (k = 0, empty row and column of
    the tangent) are held at rest, as the static solver does.
    """
    res = sc.solve()
    if not res.success:
        raise EstimatorError(
            f"{where}: no static equilibrium at the scene's motor torque {sc.motor_torque:g} N m: "
            f"{res.message}"
        )
    theta = res.theta.copy()
    _, dq = dyn.applied_force(0.0, theta)
    k = dyn.chain.stiffness
    keep = ~((k == 0) & ~dq.any(axis=0) & ~dq.any(axis=1))
    if sc.contacts:  # the penalty springs shift the equilibrium by their compression

        def fun(x):
            th = theta.copy()
            th[keep] = x
            q, d = dyn.applied_force(0.0, th)
            return q[keep], d[np.ix_(keep, keep)]

        sol = scipy.optimize.root(
            fun, theta[keep], jac=True, method="hybr", options={"xtol": 1e-12}
        )
        if sol.success and np.all(np.isfinite(sol.x)):
            theta[keep] = sol.x
        else:
            reasons["fidelity"].append(
                f"no equilibrium of the penalty model ({sol.message}): linearised at the "
                "rigid-contact equilibrium"
            )
    return theta, keep


def _choose_fidelity(
    sc: Scene, exp: Experiment, tol: float, fidelity: str, where: str, reasons: dict
):
    if sc.chain.coupled:  # no dynamic model takes K (docs/frem_coupled.md): statics, all joints
        if fidelity not in ("auto", "quasi_static"):
            raise EstimatorError(
                f"{where}: a coupled joint stiffness takes the quasi_static fidelity only, not "
                f"{fidelity}"
            )
        reasons["fidelity"].append(
            "coupled joint stiffness: quasi-static (the dynamic models take diag(k)); every "
            "joint solved (coupled joints turn without a load of their own)"
        )
        return FidelityChoice("quasi_static", sc.chain.n, sc.chain.n, tuple(reasons["fidelity"]))
    dyn = _dynamics(sc, exp)
    if fidelity != "auto":
        fc = FidelityChoice.forced(dyn, fidelity)
        reasons["fidelity"].append(
            f"forced by the caller (accuracy tolerance {tol:.3g} not checked)"
        )
        return fc
    tau_in, t_res = exp.input_timescale, exp.resolution
    theta, keep = _operating_point(dyn, sc, where, reasons)
    free = np.flatnonzero(~keep) + 1
    analysed = int(np.flatnonzero(keep).max()) + 1 if keep.any() else 1
    if analysed < dyn.n:
        reasons["fidelity"].append(
            f"{_joints(analysed + 1, dyn.n)}: free hinge (k = 0) carrying no load at the "
            "operating point, left out of the time-scale analysis (held at rest)"
        )
    elif free.size:
        reasons["fidelity"].append(
            f"free hinges {free.tolist()} carry no load at the operating point"
        )
    ts = timescales(dyn, theta, 0.0, joints=analysed)
    slowest = max(ts.inertial, ts.damping_max)
    horizon = max(tau_in, t_res)
    eps = slowest / horizon if math.isfinite(slowest) else math.inf
    reasons["fidelity"].append(
        f"at {sc.motor_torque:.4g} N m: inertial modes "
        f"{ts.inertial_fastest:.3g}..{ts.inertial:.3g} s, spring-damper modes "
        f"{ts.damping_min:.3g}..{ts.damping_max:.3g} s; input time scale {tau_in:.3g} s, sample "
        f"period {t_res:.3g} s"
    )
    last = dyn.last_loaded_link()
    if eps <= tol:
        reasons["fidelity"].append(
            f"slowest mode {slowest:.3g} s settles within the accuracy: estimated error "
            f"{eps:.2g} <= tol {tol:.3g}, quasi-static"
        )
        return FidelityChoice(
            "quasi_static",
            dyn.n,
            last,
            tuple(reasons["fidelity"]),
            ts,
            float(tau_in),
            float(t_res),
            {"quasi_static": float(eps)},
            float(tol),
        )
    reasons["fidelity"].append(
        f"slowest mode {slowest:.3g} s: quasi-static error {eps:.2g} > tol {tol:.3g}; "
        "fidelity.select_fidelity decides"
    )
    fc = select_fidelity(
        dyn,
        t_span=(0.0, max(1.0, 10.0 * slowest if math.isfinite(slowest) else 1.0)),
        theta0=theta,
        t_resolution=t_res,
        tol=tol,
    )
    reasons["fidelity"].extend(
        r for r in fc.reasons if not r.startswith("joints ") or "carry no load" not in r
    )
    return fc


# ---------------------------------------------------------------------- estimator
def _make_estimator(
    sc: Scene,
    solved: int,
    model: str,
    mode: str,
    max_tracker_age: float,
    frame_id: str,
    exp: Experiment,
    options: Mapping[str, Any] | None,
) -> LiveEstimator:
    chain = sc.chain
    sub = (
        chain
        if solved == chain.n
        else Chain(
            chain.lengths[:solved],
            chain.stiffness[:solved],
            chain.damping[:solved],
            chain.base_offset,
        )
    )
    opts = dict(options or {})
    if model != "quasi_static" and "dynamics" not in opts:
        opts["dynamics"] = DynamicsConfig(penalty_stiffness=exp.contact_stiffness)
    if "solver" not in opts:
        opts["solver"] = StaticSolverConfig.from_mapping(sc.solver)
    config = EstimatorConfig(
        fidelity=model, mode=mode, max_tracker_age=max_tracker_age, frame_id=frame_id, **opts
    )
    inner = Estimator(sub, [*sc.loads, *sc.contacts], config, scene_name=sc.name, layout=sc.layout)
    return LiveEstimator(inner, chain, motor_gain=sc.motor_gain)


def _probe(
    est: LiveEstimator, torque: float, rate: float, samples: int, where: str
) -> dict[str, float]:
    """Run ``samples`` estimates around the operating torque (+-1 %), timed; then reset."""
    period_ns = round(1e9 / rate)
    upd, solve, conv = [], [], 0
    force = math.nan
    scale = max(abs(torque), 1e-3)
    for i in range(samples + 1):
        tau = torque + 0.01 * scale * math.sin(2.0 * math.pi * i / 8.0)
        t0 = time.perf_counter()
        e = est.update(Sample(stamp_ns=i * period_ns, seq=i, motor_torque=tau))
        dt = time.perf_counter() - t0
        if i == 0:  # the cold start (and any compilation) is not the per-sample cost
            force = e.contact_force_magnitude
            continue
        upd.append(dt)
        solve.append(e.solve_time)
        conv += bool(e.converged)
    if est.mode != "sensorless" and np.all(np.isfinite(e.joint_angles)):
        # a fused update too, so that its compiled kernels load now and not at the first camera
        # frame (at 1 kHz a first-use compilation would overflow the input queue)
        for i in range(samples + 1, samples + 3):
            stamp = i * period_ns
            est.update(
                Sample(
                    stamp_ns=stamp,
                    seq=i,
                    motor_torque=torque,
                    tracked=TrackedAngles(
                        stamp_ns=stamp, theta=np.asarray(e.joint_angles, dtype=float)
                    ),
                )
            )
    est.reset()
    if conv == 0:
        raise EstimatorError(
            f"{where}: the model does not converge at the scene's motor torque {torque:g} N m"
        )
    return {
        "samples": float(samples),
        "converged": float(conv),
        "force": float(force),
        "solve_p50": float(np.median(solve)),
        "solve_p99": float(np.percentile(solve, 99)),
        "update_p50": float(np.median(upd)),
        "update_max": float(np.max(upd)),
    }
