"""Configuration of the FREM estimator: one validated, immutable object instead of many arguments.

:class:`EstimatorConfig` holds what the estimate depends on besides the scene (fidelity, mode,
noise model, tolerances); :class:`StaticSolverConfig` the static solver's tolerances (a scene's
``solver:`` section), :class:`DynamicsConfig` the per-sample stepping of the dynamic fidelities.
Change a copy with :func:`dataclasses.replace`.  See docs/frem.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from .errors import EstimatorError
from .types import DAQ_INVALID_STATUS, FIDELITIES, MODES

__all__ = ["DynamicsConfig", "EstimatorConfig", "StaticSolverConfig"]


def _positive(owner: str, **values: float) -> None:
    for name, v in values.items():
        if not (v > 0):
            raise EstimatorError(f"{owner}.{name} must be > 0, got {v!r}")


@dataclass(frozen=True)
class StaticSolverConfig:
    """Tolerances of the static solver (:class:`~finray_model.frem.statics.StaticProblem`).

    Attributes:
        rtol, atol: residual tolerances; gap_tol: contact gap tolerance [m].
        max_iter: Newton iterations per solve.
        max_step: largest joint-angle change per Newton iteration [rad].
        max_active_set_changes: contact open/close switches per solve.
    """

    rtol: float = 1e-10
    atol: float = 1e-12
    gap_tol: float = 1e-12
    max_iter: int = 100
    max_step: float = 0.5
    max_active_set_changes: int = 8

    def __post_init__(self) -> None:
        _positive(
            "StaticSolverConfig",
            rtol=self.rtol,
            atol=self.atol,
            gap_tol=self.gap_tol,
            max_iter=self.max_iter,
            max_step=self.max_step,
        )
        if self.max_active_set_changes < 0:
            raise EstimatorError(
                "StaticSolverConfig.max_active_set_changes must be >= 0, got "
                f"{self.max_active_set_changes!r}"
            )

    @classmethod
    def from_mapping(cls, spec: Mapping[str, Any]) -> StaticSolverConfig:
        """From a scene's ``solver:`` section (unknown keys are an error)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(spec) - known)
        if unknown:
            raise EstimatorError(f"unknown static solver options {unknown}; known: {sorted(known)}")
        return cls(**dict(spec))

    def as_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :class:`~finray_model.frem.statics.StaticProblem`."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class DynamicsConfig:
    """Per-sample stepping of the dynamic fidelities (:class:`~.dynamic.DynamicModel`).

    Attributes:
        penalty_stiffness: stiffness of the penalty springs replacing the unilateral contacts
            (the load cell's stiffness; its force is the contact force estimate) [N/m].
        rtol, atol: tolerances of the adaptive TR-BDF2 between two samples.
        max_gap: a longer gap between samples restarts from the quasi-static equilibrium [s].
        fixed_step: one TR-BDF2 step per sample interval instead of the adaptive integration
            (L-stable, second order; Newton may fail at contact switches; the Python path).
        compiled: step with the compiled kernels of :mod:`finray_model.frem.stepping` (the same
            as the offline integrators; the full model holds the free tip hinge); False: the
            Python TR-BDF2 of :mod:`finray_model.frem.integrate` on the paper-literal model (the
            path before, kept for comparison).
        rate_atol: absolute tolerance on the full model's rates [rad/s] (compiled path; None:
            10^3 atol, an angle error over a millisecond).
        compiled_readout: with ``compiled``, step AND read the estimate out (angles, fingertip,
            contact force, residual) in one compiled call per sample, no intermediate Python
            objects (:meth:`~.dynamic.DynamicModel.step_row`); False: the compiled step with the
            Python read-out (the path before, kept for comparison).
    """

    penalty_stiffness: float = 1e5
    rtol: float = 1e-5
    atol: float = 1e-9
    max_gap: float = 0.1
    fixed_step: bool = False
    compiled: bool = True
    rate_atol: float | None = None
    compiled_readout: bool = True

    def __post_init__(self) -> None:
        _positive(
            "DynamicsConfig",
            penalty_stiffness=self.penalty_stiffness,
            rtol=self.rtol,
            atol=self.atol,
            max_gap=self.max_gap,
        )


@dataclass(frozen=True)
class EstimatorConfig:
    """What an :class:`~.core.Estimator` estimates with, besides the scene.

    Attributes:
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
        max_tracker_age: tracked angles older than this (or from the future by more than it)
            are not fused [s].
        invalid_status: DaqSample.status bits that make a sample invalid.
        uncertainty: compute ``contact_force_sigma`` (one extra tangent evaluation and a small
            linear solve per sample); False leaves it NaN.
        fuse_xtol, fuse_max_iter: Gauss-Newton tolerances of the fused estimate.
        frame_id: frame of the estimates.
        solver: static solver tolerances; None: the scene's ``solver:`` section
            (:meth:`Estimator.from_scene`), else the defaults.
        dynamics: per-sample stepping of the dynamic fidelities.
    """

    fidelity: str = "quasi_static"
    mode: str = "auto"
    torque_sigma: float = 0.005
    model_sigma: float = 0.002
    tracker_sigma: float = 0.005
    gap_sigma: float = 1e-3
    max_tracker_age: float = 0.05
    invalid_status: int = DAQ_INVALID_STATUS
    uncertainty: bool = True
    fuse_xtol: float = 1e-9
    fuse_max_iter: int = 30
    frame_id: str = "finray_base"
    solver: StaticSolverConfig | None = None
    dynamics: DynamicsConfig = DynamicsConfig()

    def __post_init__(self) -> None:
        if self.fidelity not in FIDELITIES:
            raise EstimatorError(f"unknown fidelity {self.fidelity!r}; choose one of {FIDELITIES}")
        if self.mode not in MODES:
            raise EstimatorError(f"mode must be one of {MODES}, got {self.mode!r}")
        _positive(
            "EstimatorConfig",
            torque_sigma=self.torque_sigma,
            model_sigma=self.model_sigma,
            tracker_sigma=self.tracker_sigma,
            gap_sigma=self.gap_sigma,
            max_tracker_age=self.max_tracker_age,
            fuse_xtol=self.fuse_xtol,
        )
        if not math.isfinite(self.torque_sigma):
            raise EstimatorError(
                f"EstimatorConfig.torque_sigma must be finite, got {self.torque_sigma!r}"
            )
        if self.fuse_max_iter < 0:
            raise EstimatorError(
                f"EstimatorConfig.fuse_max_iter must be >= 0, got {self.fuse_max_iter!r}"
            )
