"""The estimator with a coupled joint stiffness (docs/frem_coupled.md, "The estimator").

Sensorless quasi-static only, through StaticProblem.solve per sample: its estimates are the
scene's statics solved directly; everything that takes diag(k) (the compiled kernels, the fused
Gauss-Newton, the dynamic models) refuses the chain instead of running on its diagonal.
"""

from __future__ import annotations

import numpy as np
import pytest

from finray_model.estimator import Estimator, EstimatorConfig, Sample, TrackedAngles, fuse
from finray_model.estimator.errors import EstimatorError
from finray_model.frem.chain import Chain
from finray_model.frem.scene import load_scene, scene_path

TORQUES = np.concatenate([np.linspace(0.0, 0.55, 60), np.linspace(0.55, 0.1, 30)])


@pytest.fixture(scope="module")
def coupled_scene():
    scene = load_scene(scene_path("load_cell_test_fitted_coupled"))
    assert scene.chain.coupled
    return scene


def _diagonal_of(scene):
    """The coupled scene's chain with K replaced by diag(K) and b by e_1 (the wrong model)."""
    c = scene.chain
    return Chain(c.lengths, np.diag(c.stiffness_dense).copy(), c.damping, c.base_offset)


def test_coupled_estimates_are_the_statics_solved_per_sample(coupled_scene) -> None:
    est = Estimator.from_scene(coupled_scene, EstimatorConfig(mode="sensorless"))
    assert any("StaticProblem.solve" in n for n in est.notes)
    problem = coupled_scene.problem()
    for i, tau in enumerate(TORQUES.tolist()):
        e = est.update(Sample(i * 1_000_000, i, tau))
        ref = problem.solve(tau)  # cold: an independent solve of the same equations
        assert e.converged and ref.success
        np.testing.assert_allclose(e.joint_angles, ref.theta, atol=1e-9)
        lam = float(ref.multipliers.max()) if ref.multipliers.size else 0.0
        assert np.hypot(*e.contact_force) == pytest.approx(lam, abs=1e-8)
    # the coupled model is not its diagonal: the same torque bends the chain differently
    diag = Estimator(_diagonal_of(coupled_scene), list(coupled_scene.contacts))
    d = diag.update(Sample(0, 0, 0.4))
    c = est.update(Sample(10**9, 999, 0.4))
    assert np.max(np.abs(d.joint_angles - c.joint_angles)) > 0.05


def test_coupled_force_sigma_is_the_finite_difference_of_the_statics(coupled_scene) -> None:
    cfg = EstimatorConfig(mode="sensorless", torque_sigma=0.005)
    est = Estimator.from_scene(coupled_scene, cfg)
    e = est.update(Sample(0, 0, 0.4))
    problem, h = coupled_scene.problem(), 1e-6
    dlam = (problem.solve(0.4 + h).multipliers.max() - problem.solve(0.4 - h).multipliers.max()) / (
        2 * h
    )
    assert e.contact_force_sigma == pytest.approx(abs(dlam) * 0.005, rel=1e-5)


def test_coupled_batch_equals_update_sample_by_sample(coupled_scene) -> None:
    S = TORQUES.size
    batch = Estimator.from_scene(coupled_scene, EstimatorConfig(mode="sensorless"))
    b = batch.sensorless_batch(np.arange(S) * 1_000_000, np.arange(S), TORQUES, timing_samples=4)
    one = Estimator.from_scene(coupled_scene, EstimatorConfig(mode="sensorless"))
    for i, tau in enumerate(TORQUES.tolist()):
        e = one.update(Sample(i * 1_000_000, i, tau))
        assert b.converged[i] == e.converged
        np.testing.assert_allclose(b.theta[i], e.joint_angles, atol=1e-12)
        np.testing.assert_allclose(b.contact_force[i], e.contact_force, atol=1e-10)
        assert b.contact_force_sigma[i] == pytest.approx(e.contact_force_sigma, rel=1e-9, abs=1e-15)
    assert np.isfinite(b.solve_time).sum() == 4


def test_auto_mode_estimates_sensorless_and_says_so(coupled_scene) -> None:
    est = Estimator.from_scene(coupled_scene, EstimatorConfig(mode="auto"))
    assert any("mode auto estimates sensorless only" in n for n in est.notes)
    ref = coupled_scene.problem().solve(0.3)
    frame = TrackedAngles(0, np.zeros(coupled_scene.chain.n))  # a frame far from the state
    e = est.update(Sample(0, 0, 0.3, frame))
    assert e.source == "sensorless" and e.converged
    np.testing.assert_allclose(e.joint_angles, ref.theta, atol=1e-9)


@pytest.mark.parametrize(
    "config",
    [
        EstimatorConfig(mode="fused"),
        EstimatorConfig(fidelity="first_order"),
        EstimatorConfig(fidelity="full_dynamics"),
    ],
    ids=["fused", "first_order", "full_dynamics"],
)
def test_paths_without_k_refuse_a_coupled_chain(coupled_scene, config) -> None:
    with pytest.raises(EstimatorError, match="coupled"):
        Estimator.from_scene(coupled_scene, config)


def test_fuse_refuses_a_coupled_problem(coupled_scene) -> None:
    problem = coupled_scene.problem()
    res = problem.solve(0.3)
    n = coupled_scene.chain.n
    with pytest.raises(EstimatorError, match="coupled"):
        fuse(
            problem,
            0.3,
            res.theta,
            np.full(n, 0.005),
            res.theta,
            res.multipliers,
            res.active,
            torque_sigma=0.005,
            gap_sigma=1e-3,
        )
