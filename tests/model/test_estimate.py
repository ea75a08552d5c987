"""Inverse contact-force estimate: exact recovery, sensorless round trip, noise and coverage."""
from __future__ import annotations

import numpy as np
import pytest

from finray_model.frem import Chain, FixedForce, FremError, MotorTorque, PlaneContact, StaticProblem
from finray_model.frem.estimate import estimate_contact_force, locate_contact

PAPER = Chain.paper()
TAU = 0.4944


@pytest.fixture(scope="module")
def load_cell():
    res = StaticProblem(PAPER, [MotorTorque(TAU), PlaneContact(5, 0.005, (0.048, 0.0))]).solve()
    assert res.success
    return res


def test_sensorless_round_trip(load_cell):
    """Forward: the motor torque alone gives theta and the load-cell force; inverse: theta and the
    torque give back the same force, in every estimation mode."""
    f_true = load_cell.contact_forces[0]
    for direction in ("free", (0.0, -1.0)):
        est = estimate_contact_force(PAPER, load_cell.theta, TAU, 5, 0.005, direction=direction)
        assert est.success
        assert np.allclose(est.force, f_true, atol=1e-9)
        assert est.residual_norm < 1e-10
    # "normal" assumes the wrong direction here (the load cell's force is not normal to the bent
    # link 5): the fit must show it in its residual
    est = estimate_contact_force(PAPER, load_cell.theta, TAU, 5, 0.005, direction="normal")
    assert est.residual_norm > 1e-3


def test_recovers_a_known_force_in_another_configuration():
    f = np.array([1.2, -2.5])
    res = StaticProblem(PAPER, [MotorTorque(0.2), FixedForce(4, 0.007, f)]).solve()
    est = estimate_contact_force(PAPER, res.theta, 0.2, 4, 0.007)
    assert est.direction == "free" and est.observable
    assert np.allclose(est.force, f, atol=1e-9)
    assert est.magnitude == pytest.approx(np.hypot(*f))


def test_straight_finger_along_component_is_unobservable():
    """theta = 0: a force along the finger has no lever arm; "auto" falls back to the normal."""
    ch = Chain.uniform(0.1, 5, 1.0)
    est = estimate_contact_force(ch, np.zeros(5), 0.0, 5, 0.01, direction="auto")
    assert est.direction == "normal"
    free = estimate_contact_force(ch, np.zeros(5), 0.0, 5, 0.01, direction="free")
    assert not free.observable and not free.success and "not observable" in free.message


def test_noisy_angles_give_a_covering_uncertainty(load_cell):
    rng = np.random.default_rng(42)
    sigma = 0.005
    f_true = load_cell.contact_forces[0]
    inside_ellipse = inside_mag = 0
    trials = 200
    for _ in range(trials):
        th = load_cell.theta + rng.normal(0.0, sigma, 8)
        est = estimate_contact_force(PAPER, th, TAU, 5, 0.005, direction="free", theta_sigma=sigma)
        err = est.force - f_true
        inside_ellipse += err @ np.linalg.solve(est.covariance, err) <= 5.991  # chi2(2) 95 %
        fixed = estimate_contact_force(PAPER, th, TAU, 5, 0.005, direction=(0.0, -1.0), theta_sigma=sigma)
        inside_mag += abs(fixed.magnitude - np.hypot(*f_true)) <= 1.96 * fixed.magnitude_sigma
    # nominal 95 %: binomial sd for 200 trials is 1.5 %, allow 4 sd below
    assert inside_ellipse / trials > 0.89
    assert inside_mag / trials > 0.89
    # and the uncertainty is not absurdly wide either (no covering by inflation)
    assert fixed.magnitude_sigma < 0.2


def test_torque_noise_enters_the_uncertainty(load_cell):
    a = estimate_contact_force(PAPER, load_cell.theta, TAU, 5, 0.005, direction=(0.0, -1.0), theta_sigma=1e-3)
    b = estimate_contact_force(PAPER, load_cell.theta, TAU, 5, 0.005, direction=(0.0, -1.0), theta_sigma=1e-3,
                               torque_sigma=0.01)
    assert b.magnitude_sigma > a.magnitude_sigma


def test_locate_contact_finds_the_loaded_link():
    res = StaticProblem(PAPER, [MotorTorque(0.2), PlaneContact(4, 0.005, (0.038, 0.0))]).solve()
    est = locate_contact(PAPER, res.theta, 0.2, direction=(0.0, -1.0), offsets_per_link=3)
    assert (est.link, est.offset) == (4, pytest.approx(0.005))
    assert np.allclose(est.force, res.contact_forces[0], atol=1e-8)


@pytest.mark.parametrize("kwargs, match", [
    (dict(theta=np.zeros(7)), "shape"),
    (dict(motor_torque=np.nan), "finite"),
    (dict(link=9), "does not exist"),
    (dict(offset=0.5), "within"),
    (dict(direction="sideways"), "direction"),
    (dict(direction=(0.0, 0.0)), "non-zero"),
    (dict(theta_sigma=-1.0), ">= 0"),
    (dict(theta_sigma=np.ones((3, 3))), "covariance"),
    (dict(joints=[0]), "1-based"),
])
def test_bad_input_raises(kwargs, match):
    args = dict(chain=PAPER, theta=np.zeros(8), motor_torque=0.1, link=5, offset=0.005)
    args.update(kwargs)
    with pytest.raises(FremError, match=match):
        estimate_contact_force(**args)
