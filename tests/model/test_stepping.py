"""Per-sample stepping (frem/stepping.py) = offline integration of the same input, per fidelity.

References: the offline integrators of frem/integrate.py and frem/jit_dynamics.py fed the same
samples as a piecewise-linear signal, the static solver at every sample, and the closed form of
the unloaded distal joints.
"""

from __future__ import annotations

import numpy as np
import pytest

from finray_model.frem import jit_dynamics as jd
from finray_model.frem import loads as L
from finray_model.frem import stepping as S
from finray_model.frem.chain import Chain
from finray_model.frem.dynamics import FingerDynamics
from finray_model.frem.errors import FremError
from finray_model.frem.integrate import trbdf2
from finray_model.frem.signals import Samples
from finray_model.frem.statics import StaticProblem

TIMES = np.arange(0.0, 0.1 + 1e-12, 1e-3)
TORQUE = 0.3 * np.sin(2 * np.pi * 8 * TIMES) + 0.1 * (
    TIMES > 0.05
)  # a sine and a step between samples


def _run(stepper: S.Stepper, theta0=None) -> np.ndarray:
    state = stepper.start(0.0, TORQUE[0], theta0)
    assert state.success, state.message
    out = [state.theta]
    for i in range(1, TIMES.size):
        state = stepper.step(state, TIMES[i - 1], TIMES[i] - TIMES[i - 1], TORQUE[i])
        assert state.success and state.t == pytest.approx(TIMES[i]), state.message
        out.append(state.theta)
    return np.array(out)


@pytest.fixture(scope="module")
def scene() -> FingerDynamics:
    return FingerDynamics(Chain.paper(), loads=[L.FixedForce(5, 0.005, (0.0, -2.0))])


def _offline(scene: FingerDynamics) -> FingerDynamics:
    return FingerDynamics(scene.chain, scene.inertia, scene.loads, motor=Samples(TIMES, TORQUE))


def test_first_order_stepping_is_the_offline_integration(scene):
    stepper = S.make_stepper(scene, "first_order", rtol=1e-9, atol=1e-13)
    got = _run(stepper, np.zeros(8))
    loaded = _offline(scene).truncated(5)  # the Python integrator restarted at every sample's kink
    ref = trbdf2(
        lambda t, y: loaded.applied_force(t, y)[0],
        loaded.applied_force,
        (0.0, TIMES[-1]),
        np.zeros(5),
        mass=loaded.chain.damping,
        rtol=1e-11,
        atol=1e-15,
        t_eval=TIMES,
        breakpoints=TIMES,
    )
    assert ref.success and stepper.ns == 5
    np.testing.assert_allclose(got[:, :5], ref.y, atol=5e-8)  # global error ~ 10 rtol
    np.testing.assert_array_equal(got[:, 5:], 0.0)  # unloaded, from rest
    assert np.abs(got).max() > 0.02  # it moved


def test_full_dynamics_stepping_is_the_offline_integration(scene):
    stepper = S.make_stepper(scene, "full_dynamics", rtol=1e-7, atol=1e-11, rate_atol=1e-9)
    got = _run(stepper, np.zeros(8))
    off = _offline(scene)
    fs = jd.compile_full(off)
    assert fs is not None
    ref = jd.integrate_full(
        fs, (0.0, TIMES[-1]), np.zeros(8), np.zeros(8), TIMES, TIMES, rtol=1e-9, atol=1e-13
    )
    assert ref.success
    np.testing.assert_allclose(got, ref.y[:, :8], atol=1e-7)
    np.testing.assert_array_equal(got[:, 7], 0.0)  # the free tip hinge is held


def test_quasi_static_stepping_is_the_static_solution_at_every_sample():
    plane = L.PlaneContact(5, 0.005, (0.047, 0.004), (0.0, -1.0))  # a load cell on the closing side
    scene = FingerDynamics(Chain.paper(), loads=[L.PenaltyContact(plane, 1e5)])
    stepper = S.make_stepper(scene, "quasi_static")
    problem = StaticProblem(scene.chain, [plane])
    state = stepper.start(0.0, TORQUE[0])
    forces = []
    for i in range(1, TIMES.size):
        state = stepper.step(state, TIMES[i - 1], TIMES[i] - TIMES[i - 1], TORQUE[i])
        ref = problem.solve(TORQUE[i])
        assert state.success and ref.success
        np.testing.assert_allclose(state.theta, ref.theta, atol=1e-10)
        np.testing.assert_allclose(stepper.contact_forces(state), ref.multipliers, atol=1e-8)
        forces.append(ref.multipliers[0])
    assert max(forces) > 0.5 and min(forces) == 0.0  # the contact closes and opens


def test_dynamic_start_is_the_quasi_static_equilibrium(scene):
    for fidelity in ("first_order", "full_dynamics"):
        state = S.make_stepper(scene, fidelity).start(0.0, 0.2)
        ref = StaticProblem(scene.chain, scene.loads).solve(0.2)
        np.testing.assert_allclose(state.theta, ref.theta, atol=1e-10)
        assert np.all(state.dtheta == 0.0)


def test_unloaded_distal_joints_follow_their_closed_form(scene):
    stepper = S.make_stepper(scene, "first_order")
    theta0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.05, -0.04, 0.03])
    state = stepper.start(0.0, 0.0, theta0)
    for i in range(100):
        state = stepper.step(state, i * 1e-3, 1e-3, 0.0)
        assert state.success
    k, c = scene.chain.stiffness[5:], scene.chain.damping[5:]
    expected = theta0[5:] * np.where(
        c > 0, np.exp(-np.divide(k, c, where=c > 0, out=np.zeros(3)) * 0.1), 1.0
    )
    np.testing.assert_allclose(state.theta[5:], expected, rtol=1e-12)
    assert state.theta[7] == 0.03  # the free hinge (k = c = 0) keeps its angle


def test_bad_input_is_rejected(scene):
    with pytest.raises(FremError):
        S.make_stepper(scene, "second_order")
    with pytest.raises(FremError):
        S.make_stepper(scene, "quasi_static", rtol=1e-3)
    stepper = S.make_stepper(scene, "full_dynamics")
    state = stepper.start(0.0, 0.0, np.zeros(8))
    with pytest.raises(FremError):
        stepper.step(state, 0.0, 0.0, 0.1)
    with pytest.raises(FremError):
        stepper.start(0.0, 0.0, np.zeros(3))


def test_quasi_static_stepping_on_a_long_chain_uses_the_structured_solver():
    chain = Chain.uniform(0.102, 64, 0.897 * 8, 0.0)
    scene = FingerDynamics(chain, loads=[L.FixedForce(64, chain.lengths[-1], (0.0, -2.0))])
    stepper = S.make_stepper(scene, "quasi_static")
    assert stepper._structured is not None
    problem = StaticProblem(chain, scene.loads)
    state = stepper.start(0.0, TORQUE[0])
    for i in range(1, 30):
        state = stepper.step(state, TIMES[i - 1], 1e-3, TORQUE[i])
        ref = problem.solve(TORQUE[i])
        assert state.success and ref.success
        np.testing.assert_allclose(state.theta, ref.theta, atol=1e-10)


def test_penalty_read_out_is_the_scenes():
    plane = L.PlaneContact(5, 0.005, (0.047, 0.004), (0.0, -1.0))
    scene = FingerDynamics(Chain.paper(), loads=[L.PenaltyContact(plane, 1e5)])
    for fidelity in ("first_order", "full_dynamics"):
        stepper = S.make_stepper(scene, fidelity)
        forces = []
        for tau in (0.0, 0.3, 0.5):
            state = stepper.start(0.0, tau)  # the rigid-contact equilibrium (touching from 0.3 on)
            state.theta = state.theta + 0.01  # pressed further in
            forces.append(stepper.contact_forces(state)[0])
            expected = scene.contact_forces(state.theta)
            np.testing.assert_allclose(stepper.contact_forces(state), expected, rtol=1e-12)
        assert forces[0] == 0.0 and forces[2] > 10.0


@pytest.mark.parametrize("fidelity", ["first_order", "full_dynamics"])
def test_compiled_read_out_is_the_stepped_state_read_independently(fidelity):
    """Stepper.run (one compiled call: step + read-out) gives the states of Stepper.step, and its
    read-out is the chain's own fingertip (eq. 3), the scene's penalty forces and the balance
    max |tau e_1 + Q - K theta| of FingerDynamics.applied_force."""
    plane = L.PlaneContact(5, 0.005, (0.047, 0.002), (0.0, -1.0))
    scene = FingerDynamics(Chain.paper(), loads=[L.PenaltyContact(plane, 1e5)])
    torque = 0.25 + 0.25 * np.sin(2 * np.pi * 4 * TIMES - np.pi / 2)  # closes the contact
    stepper = S.make_stepper(scene, fidelity)
    assert isinstance(stepper, (S.FirstOrderStepper, S.FullDynamicsStepper))
    state = stepper.start(0.0, torque[0])
    stepper.load(state)
    rows = np.full((TIMES.size - 1, stepper.row_width), np.nan)
    assert stepper.run(np.diff(TIMES), torque[1:], rows) == TIMES.size - 1
    n = scene.n
    touched = 0
    for i in range(1, TIMES.size):
        # run() integrates each interval over [0, dt] (the estimator's local times): so here
        state = stepper.step(state, 0.0, TIMES[i] - TIMES[i - 1], torque[i])
        row = rows[i - 1]
        np.testing.assert_array_equal(row[:n], state.theta)  # the same kernel, the same numbers
        tip = scene.chain.fingertip(state.theta)[0]
        np.testing.assert_allclose(row[n + jd.ROW_TIP_X : n + jd.ROW_TIP_Y + 1], tip, atol=1e-15)
        lam = scene.contact_forces(state.theta)[0]
        assert row[n + jd.ROW_MAGNITUDE] == pytest.approx(lam, rel=1e-12, abs=1e-12)
        force = row[n + jd.ROW_FORCE_X : n + jd.ROW_FORCE_Y + 1]
        np.testing.assert_allclose(force, [0.0, -lam], atol=1e-12)  # along the plane's normal
        if lam > 0:
            touched += 1
            assert row[n + jd.ROW_LINK] == 5 and row[n + jd.ROW_OFFSET] == pytest.approx(0.005)
            point = scene.chain.point_on_link(state.theta, 5, 0.005)
            np.testing.assert_allclose(row[n + jd.ROW_POINT_X : n + jd.ROW_POINT_Y + 1], point)
        else:
            assert row[n + jd.ROW_LINK] == 0 and np.isnan(row[n + jd.ROW_POINT_X])
        balance = FingerDynamics(
            scene.chain, loads=[L.MotorTorque(float(torque[i])), *scene.loads]
        ).applied_force(0.0, state.theta)[0]
        assert row[n + jd.ROW_RESIDUAL] == pytest.approx(np.abs(balance).max(), rel=1e-9)
        assert row[n + jd.ROW_STATUS] == jd.OK and row[n + jd.ROW_NSTEPS] == state.nsteps
    assert 0 < touched < TIMES.size - 1  # open, then closed


def test_read_out_of_a_restart_uses_its_own_torque():
    """The residual of a state made by ``start`` (a restart) is that of its own motor torque, not
    of the last interval's: at the equilibrium of a free finger it vanishes."""
    scene = FingerDynamics(Chain.paper(), loads=[L.FixedForce(3, 0.004, (0.0, 0.5))])
    for fidelity in ("first_order", "full_dynamics"):
        stepper = S.make_stepper(scene, fidelity)
        assert isinstance(stepper, (S.FirstOrderStepper, S.FullDynamicsStepper))
        state = stepper.start(0.0, 0.1)
        for _ in range(3):  # intervals ending at 0.1 N m
            state = stepper.step(state, 0.0, 1e-3, 0.1)
        restart = stepper.start(0.0, 0.4)  # the equilibrium at 0.4 N m
        assert stepper.readout(restart)[2] < 1e-9
        row = np.zeros(stepper.row_width)
        stepper.read(restart, row)
        assert row[scene.n + jd.ROW_RESIDUAL] < 1e-9
