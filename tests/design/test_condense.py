"""Coupled FREM stiffness from the structure (finray_design.condense, docs/frem_coupled.md):
condensation of a synthetic FREM "structure" gives back its K; the free-hub reduction against
the hub solved explicitly; the plate problem's torque balance; the fitted scene files (coarse
regeneration through the CLI's code path; the shipped files load and solve)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from finray_design.condense import (
    condensation_from_cases,
    free_hub,
    link_offset,
    moments_about_joints,
    plate_states,
    spd_projection,
)
from finray_design.errors import DesignError
from finray_design.geometry import load_design
from finray_design.material import Material

REPO = Path(__file__).resolve().parents[2]
SCENES = REPO / "src" / "finray_model" / "config" / "scenes"
DESIGN = REPO / "src" / "finray_design" / "config" / "designs" / "paper_optimum.yaml"
LENGTHS = np.array([13.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 29.0]) * 1e-3


def _k_true() -> np.ndarray:
    rng = np.random.default_rng(7)
    a = rng.normal(size=(8, 8))
    return 0.2 * (a @ a.T) / 8 + np.diag(np.linspace(1.0, 0.1, 8))


def test_condensation_of_a_frem_structure_gives_back_its_k() -> None:
    """The 'structure' is a FREM chain with a known coupled K, loaded like the real one (a force
    normal to the chain at each link middle): the condensation returns K (to the solver's
    tolerance, whatever the load size: K theta = J(theta)^T F holds at the deformed state)."""
    from finray_model.frem.chain import Chain
    from finray_model.frem.loads import FixedForce
    from finray_model.frem.statics import StaticProblem

    k_true = _k_true()
    chain = Chain(LENGTHS, stiffness_matrix=k_true)
    angles, moments = np.zeros((8, 8)), np.zeros((8, 8))
    for i in range(8):
        force = (0.0, -0.05)
        res = StaticProblem(chain, [FixedForce(i + 1, 0.5 * LENGTHS[i], force)]).solve()
        assert res.success
        p = chain.point_on_link(res.theta, i + 1, 0.5 * LENGTHS[i])
        angles[:, i] = res.theta
        moments[:, i] = moments_about_joints(
            res.joint_positions, p[None, :], np.array([force]), np.array([i])
        )
    cond = condensation_from_cases(angles, moments, LENGTHS)
    np.testing.assert_allclose(cond.raw, k_true, rtol=0, atol=1e-8 * np.abs(k_true).max())
    np.testing.assert_allclose(cond.stiffness, k_true, rtol=0, atol=1e-8 * np.abs(k_true).max())
    assert cond.asymmetry < 1e-9 and cond.residual < 1e-9 and not cond.projected


def test_condensation_needs_independent_cases() -> None:
    angles = np.ones((8, 8))
    with pytest.raises(DesignError, match="linearly dependent"):
        condensation_from_cases(angles, angles, LENGTHS)


def test_spd_projection_clips_only_what_it_must() -> None:
    spd = _k_true()
    same, projected = spd_projection(spd)
    assert not projected
    np.testing.assert_array_equal(same, 0.5 * (spd + spd.T))
    bad = spd - 2.0 * np.eye(8) * np.linalg.eigvalsh(spd)[0]
    fixed, projected = spd_projection(bad)
    assert projected and np.linalg.eigvalsh(fixed)[0] > 0.0
    # the nearest SPD matrix keeps the positive eigen-pairs
    w, v = np.linalg.eigh(bad)
    np.testing.assert_allclose(v[:, -1] @ fixed @ v[:, -1], w[-1], rtol=1e-12)


def test_free_hub_equals_the_hub_solved_explicitly() -> None:
    """K (theta - delta e_1) = M, tau = -M_1 with the hub angle delta unknown (N + 1 equations)
    against the reduced K_w theta = tau b + M (joint 1 free, motor vector b)."""
    k = _k_true()
    kw, b = free_hub(k)
    assert np.all(kw[0] == 0.0) and np.all(kw[:, 0] == 0.0) and b[0] == 1.0
    rng = np.random.default_rng(2)
    m_rest = rng.normal(size=7)  # moments on joints 2..N
    tau = 0.3
    moments = np.concatenate([[-tau], m_rest])
    theta_b = np.linalg.solve(k, moments)  # the structure's deformation
    theta_free = theta_b.copy()
    theta_free[0] += 0.123  # any hub angle: joint 1 of the reduced chain is free
    np.testing.assert_allclose(kw @ theta_free, tau * b + moments, atol=1e-12)


def test_link_offset() -> None:
    assert link_offset(LENGTHS, 0.048) == (5, pytest.approx(0.005))
    assert link_offset(LENGTHS, 0.005) == (1, pytest.approx(0.005))


def test_plate_torque_is_the_contact_moment() -> None:
    """Frictionless plate, normal (0, -1): the force is along -y and the motor torque is the
    moment of the contact force about the axis (the structure's own balance)."""
    design = load_design(DESIGN)
    (state,) = plate_states(design, Material(54.8e6), [0.2], element_size=2e-3)
    assert state.force[0] == pytest.approx(0.0, abs=1e-9) and state.force[1] < 0.0
    assert state.torque > 0.0
    assert state.theta.shape == (8,)
    assert np.hypot(*state.markers[0]) < 2e-3  # the mid-line starts at the base face, by the hub
    # the Fin Ray effect: the distal joints, which carry no moment in a chain, turn
    assert np.all(state.theta[5:] > 0.02)


def test_fitted_scenes_regenerate_on_a_coarse_mesh(tmp_path: Path) -> None:
    """The CLI's code path (write_fitted_scenes) on a coarse mesh and a short fit: both files
    load and solve in finray_model; the coupled one is refused by the dynamic estimator, clearly."""
    from finray_design.study_cli import write_fitted_scenes
    from finray_model.estimator.config import EstimatorConfig
    from finray_model.estimator.core import Estimator
    from finray_model.estimator.errors import EstimatorError
    from finray_model.frem.scene import load_scene

    diag, coupled = write_fitted_scenes(
        load_design(DESIGN),
        Material(54.8e6),
        tmp_path,
        report=tmp_path,
        element_size=2e-3,
        command="test",
        design_name="paper_optimum",
        plate_angles=(0.1, 0.2, 0.3),
        tomato_pushes=(0.005,),
        max_nfev=3,
    )
    for path in (diag, coupled):
        scene = load_scene(path)
        res = scene.solve()
        assert res.success and res.in_contact
    scene = load_scene(coupled)
    assert scene.chain.coupled and scene.chain.stiffness[0] == 0.0
    with pytest.raises(EstimatorError, match="coupled"):  # quasi-static only
        Estimator(scene.chain, [*scene.loads, *scene.contacts], EstimatorConfig("first_order"))
    assert (tmp_path / "frem_coupled.png").stat().st_size > 0
    text = (tmp_path / "frem_coupled.md").read_text()
    assert "FREM coupled fitted" in text and "FREM paper (Table V)" in text


def test_shipped_fitted_scenes_load_solve_and_match_their_header() -> None:
    """The shipped files: same plane contact, motor torque and experiment block as
    load_cell_test; they solve at the testbed torque; the coupled one's K is SPD but for the
    free hub (joint 1)."""
    from finray_model.frem.scene import load_scene

    base = yaml.safe_load((SCENES / "load_cell_test.yaml").read_text())
    for name in ("load_cell_test_fitted.yaml", "load_cell_test_fitted_coupled.yaml"):
        path = SCENES / name
        text = path.read_text()
        assert text.startswith("# Generated by `finray-design fit-frem")
        spec = yaml.safe_load(text)
        assert spec["motor_torque"] == base["motor_torque"]
        assert spec["experiment"] == base["experiment"]
        (contact,) = spec["contacts"]
        assert contact["point"] == [0.048, 0.0] and contact["normal"] == [0.0, -1.0]
        scene = load_scene(path)
        res = scene.solve()
        assert res.success and res.in_contact
        # free hub: the plate alone balances the motor torque
        p, f = res.contact_points[0].point, res.contact_forces[0]
        assert p[0] * f[1] - p[1] * f[0] == pytest.approx(-base["motor_torque"], rel=1e-8)
    coupled = load_scene(SCENES / "load_cell_test_fitted_coupled.yaml").chain
    assert np.linalg.eigvalsh(coupled.stiffness_dense[1:, 1:])[0] > 0.0


def _numbers(spec: dict) -> dict:
    chain = spec["chain"]
    out = {key: np.array(chain[key], dtype=float) for key in chain}
    out["contact"] = np.array(
        [spec["contacts"][0]["link"], spec["contacts"][0]["offset"]], dtype=float
    )
    return out


def test_regenerating_the_shipped_fitted_scenes_reproduces_their_numbers(tmp_path: Path) -> None:
    """The shipped files' numbers come from the command in their header (fast model, default
    mesh): regenerated here, they agree to 1e-4 relative (the files print 6 digits; the
    least squares stops at its tolerance) -- entries below 1e-6 of the largest, to 1e-9."""
    from finray_design.study_cli import write_fitted_scenes

    paths = write_fitted_scenes(
        load_design(DESIGN),
        Material(54.8e6),
        tmp_path,
        command="test",
        design_name="paper_optimum",
    )
    for path in paths:
        fresh = _numbers(yaml.safe_load(path.read_text()))
        shipped = _numbers(yaml.safe_load((SCENES / path.name).read_text()))
        assert fresh.keys() == shipped.keys()
        for key, value in shipped.items():
            np.testing.assert_allclose(
                fresh[key], value, rtol=1e-4, atol=1e-9 + 1e-6 * np.abs(value).max(), err_msg=key
            )
