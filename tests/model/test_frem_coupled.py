"""Coupled joint stiffness of the FREM chain (docs/frem_coupled.md): validation, statics, scenes."""

from __future__ import annotations

import numpy as np
import pytest

from finray_model.frem.chain import PAPER_LENGTHS, Chain, parabolic_law
from finray_model.frem.errors import ChainError, FremError
from finray_model.frem.loads import FixedForce, MotorTorque, PlaneContact, SphereContact
from finray_model.frem.scene import scene_from_mapping
from finray_model.frem.statics import StaticProblem


def _coupled_k(n: int = 8, seed: int = 3) -> np.ndarray:
    """A random symmetric positive definite K with strong off-diagonal coupling [N m/rad]."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, n))
    return 0.3 * (a @ a.T) / n + np.diag(np.linspace(0.9, 0.1, n))


def test_diagonal_matrix_gives_exactly_the_diagonal_result():
    k = parabolic_law(0.897, 8)
    k[-1] = 0.02
    diag = Chain(PAPER_LENGTHS, k)
    dense = Chain(PAPER_LENGTHS, stiffness_matrix=np.diag(k))
    assert dense.coupled and not diag.coupled
    loads = [MotorTorque(0.4944), PlaneContact(5, 0.005, (0.048, 0.0), (0.0, -1.0))]
    a = StaticProblem(diag, loads).solve()
    b = StaticProblem(dense, loads).solve()
    assert a.success and b.success
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.multipliers, b.multipliers)
    assert a.nit == b.nit
    # and along a warm-started torque path
    pa, pb = StaticProblem(diag, loads), StaticProblem(dense, loads)
    ra, rb = pa.solve(0.1), pb.solve(0.1)
    for tau in (0.2, 0.35, 0.5, 0.3):
        ra, rb = pa.solve(tau, warm_start=ra), pb.solve(tau, warm_start=rb)
        np.testing.assert_array_equal(ra.theta, rb.theta)


def test_linear_limit_is_k_inverse_j_transpose_f():
    """A small fixed force: theta = K^-1 J^T F to first order (error O(F^2))."""
    kmat = _coupled_k()
    chain = Chain(PAPER_LENGTHS, stiffness_matrix=kmat)
    link, offset = 5, 0.004
    jac = chain.point_jacobian(np.zeros(8), link, offset)[:2]
    errors = []
    for f in (1e-3, 2e-3):
        force = np.array([0.2, -1.0]) * f
        res = StaticProblem(chain, [FixedForce(link, offset, tuple(force))]).solve()
        assert res.success
        linear = np.linalg.solve(kmat, jac.T @ force)
        errors.append(np.max(np.abs(res.theta - linear)) / np.max(np.abs(linear)))
    assert errors[0] < 1e-3
    assert errors[1] / errors[0] == pytest.approx(2.0, rel=0.05)  # first-order error: O(F)


def test_motor_vector_linear_limit():
    """The motor torque acts as tau b: theta = K^-1 b tau without contacts (exact: no geometry)."""
    kmat = _coupled_k()
    b = np.array([1.0, 0.5, 0.3, 0.2, 0.1, 0.0, 0.0, 0.0])
    chain = Chain(PAPER_LENGTHS, stiffness_matrix=kmat, motor_vector=b)
    res = StaticProblem(chain, [MotorTorque(0.01)]).solve()
    assert res.success
    np.testing.assert_allclose(res.theta, np.linalg.solve(kmat, 0.01 * b), rtol=1e-9, atol=1e-14)


def test_tangent_is_symmetric_for_conservative_loads_and_matches_finite_differences():
    kmat = _coupled_k()
    chain = Chain(PAPER_LENGTHS, stiffness_matrix=kmat)
    problem = StaticProblem(chain, [MotorTorque(0.3), FixedForce(6, 0.005, (0.5, -2.0))])
    theta = np.random.default_rng(1).normal(scale=0.1, size=8)
    R, T, _, _ = problem.residual(theta)
    np.testing.assert_allclose(T, T.T, rtol=0, atol=1e-12 * np.abs(T).max())
    h = 1e-7
    fd = np.column_stack(
        [
            (problem.residual(theta + h * e)[0] - problem.residual(theta - h * e)[0]) / (2 * h)
            for e in np.eye(8)
        ]
    )
    np.testing.assert_allclose(T, fd, rtol=0, atol=1e-6 * np.abs(T).max())
    # R = K theta - Q with Q from the loads alone: K enters as the dense matrix
    q = problem.residual(theta)[0] - kmat @ theta
    zero = StaticProblem(Chain(PAPER_LENGTHS, np.zeros(8)), problem.loads)
    np.testing.assert_allclose(q, zero.residual(theta)[0], rtol=0, atol=1e-15)
    assert np.linalg.norm(R) > 0


def test_coupled_equilibrium_is_a_stationary_point_of_the_potential():
    kmat = _coupled_k()
    chain = Chain(PAPER_LENGTHS, stiffness_matrix=kmat)
    f = np.array([0.3, -1.5])
    res = StaticProblem(chain, [MotorTorque(0.2), FixedForce(5, 0.005, tuple(f))]).solve()
    assert res.success

    def potential(th: np.ndarray) -> float:
        p = chain.point_on_link(th, 5, 0.005)
        return float(0.5 * th @ kmat @ th - 0.2 * th[0] - f @ p)

    h = 1e-6
    grad = [
        (potential(res.theta + h * e) - potential(res.theta - h * e)) / (2 * h) for e in np.eye(8)
    ]
    np.testing.assert_allclose(grad, 0.0, atol=1e-8)
    assert res.stability().stable


@pytest.mark.parametrize(
    ("matrix", "message"),
    [
        (np.ones((7, 7)), "8 x 8"),
        (np.diag([1.0] * 7 + [-0.1]), "positive definite"),
        (np.ones((8, 8)), "positive definite"),
        (np.triu(np.ones((8, 8))), "symmetric"),
        (np.full((8, 8), np.nan), "finite"),
    ],
)
def test_bad_stiffness_matrix_rejected(matrix, message):
    with pytest.raises(ChainError, match=message):
        Chain(PAPER_LENGTHS, stiffness_matrix=matrix)


def test_free_hinge_rows_allowed_and_diagonal_must_match():
    kmat = _coupled_k()
    kmat[0, :] = kmat[:, 0] = 0.0  # joint 1 a free hinge (a free hub)
    chain = Chain(PAPER_LENGTHS, stiffness_matrix=kmat)
    assert chain.stiffness[0] == 0.0
    with pytest.raises(ChainError, match="diagonal"):
        Chain(PAPER_LENGTHS, np.ones(8), stiffness_matrix=_coupled_k())
    with pytest.raises(ChainError, match="b_1 = 1"):
        Chain(PAPER_LENGTHS, stiffness_matrix=_coupled_k(), motor_vector=np.zeros(8))
    # the free hub on a plane contact: the whole motor torque goes into the contact
    res = StaticProblem(
        chain, [MotorTorque(0.3), PlaneContact(5, 0.005, (0.048, 0.0), (0.0, -1.0))]
    ).solve()
    assert res.success
    p, f = res.contact_points[0].point, res.contact_forces[0]
    moment = p[0] * f[1] - p[1] * f[0]
    assert moment == pytest.approx(-0.3, rel=1e-9)


def test_scene_yaml_stiffness_matrix_round_trip():
    kmat = _coupled_k()
    spec = {
        "name": "coupled",
        "chain": {
            "lengths": PAPER_LENGTHS.tolist(),
            "stiffness_matrix": kmat.tolist(),
            "motor_vector": [1.0, 0.2, 0, 0, 0, 0, 0, 0],
        },
        "motor_torque": 0.3,
        "contacts": [{"type": "sphere", "center": [0.077, 0.032], "radius": 0.03, "side": 1}],
    }
    scene = scene_from_mapping(spec)
    np.testing.assert_array_equal(scene.chain.stiffness_matrix, kmat)
    assert scene.chain.motor_vector[1] == 0.2
    assert scene.solve().success
    bad = {**spec, "chain": {**spec["chain"], "stiffness_matrix": (-kmat).tolist()}}
    with pytest.raises(FremError, match="positive definite"):
        scene_from_mapping(bad)
    both = {**spec, "chain": {**spec["chain"], "stiffness": [1.0] * 8}}
    with pytest.raises(FremError, match="stiffness"):
        scene_from_mapping(both)


def test_sphere_contact_solves_with_coupled_k():
    chain = Chain(PAPER_LENGTHS, stiffness_matrix=_coupled_k())
    res = StaticProblem(chain, [MotorTorque(0.3), SphereContact((0.077, 0.032), 0.03, 1)]).solve()
    assert res.success and res.in_contact
    R, _, _, _ = res.problem.residual(res.theta, res.multipliers, res.active)
    assert np.max(np.abs(R)) < 1e-9


def test_paths_that_take_a_diagonal_k_refuse_a_coupled_chain():
    from finray_model.estimator.core import Estimator
    from finray_model.estimator.errors import EstimatorError
    from finray_model.frem.chain_statics import ChainStatics
    from finray_model.frem.dynamics import FingerDynamics
    from finray_model.frem.errors import DynamicsError, StaticsError

    chain = Chain(PAPER_LENGTHS, stiffness_matrix=_coupled_k())
    with pytest.raises(StaticsError, match="O\\(N\\) statics"):
        ChainStatics(chain, [MotorTorque(0.1)])
    with pytest.raises(DynamicsError, match="quasi-static solver"):
        FingerDynamics(chain, motor=0.1)
    from finray_model.estimator.config import EstimatorConfig

    plane = PlaneContact(5, 0.005, (0.048, 0.0), (0.0, -1.0))
    for cfg in (EstimatorConfig(fidelity="first_order"), EstimatorConfig(mode="fused")):
        with pytest.raises(EstimatorError, match="coupled"):
            Estimator(chain, [plane], cfg)
