"""The per-sample estimator (finray_model.estimator): sensorless, fused, dynamic fidelities.

Expectations are independent of the solver under test: equilibrium checked with the chain's
own point Jacobian (K theta = tau e_1 + J^T f, eq. 24), closed forms for the free finger,
finite differences for the force uncertainty, the forward problem for the fused estimate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from finray_model.estimator import (
    DynamicsConfig,
    Estimate,
    Estimator,
    EstimatorConfig,
    Sample,
    StaticSolverConfig,
    TrackedAngles,
    fuse,
)
from finray_model.frem.chain import Chain
from finray_model.frem.loads import FixedForce, FremError, MotorTorque, PlaneContact
from finray_model.frem.scene import load_scene
from finray_model.frem.statics import StaticProblem

PLANE_Y = 0.0


@pytest.fixture(scope="module")
def scene():
    return load_scene("load_cell_test")


@pytest.fixture(scope="module")
def est(scene):
    return Estimator.from_scene(scene)


def _equilibrium_residual(chain: Chain, theta, tau, link, offset, force) -> np.ndarray:
    """K theta - tau e_1 - J^T f with J from Chain.point_jacobian (independent of the kernels)."""
    jac = chain.point_jacobian(theta, link, offset)[:2]
    rhs = np.zeros(chain.n)
    rhs[0] = tau
    return chain.stiffness * theta - rhs - jac.T @ np.asarray(force)


@pytest.mark.parametrize("tau", [0.1, 0.3, 0.4944])
def test_sensorless_estimate_is_an_equilibrium_against_the_plane(scene, tau):
    e = Estimator.from_scene(scene).update(Sample(1, 7, tau))
    assert e.converged and e.valid and e.source == "sensorless" and e.fidelity == "quasi_static"
    assert e.in_contact and e.contact_link == 5 and e.contact_offset == pytest.approx(0.005)
    # the plane pushes along -y (its normal) on the finger
    assert e.contact_force[0] == pytest.approx(0.0, abs=1e-12) and e.contact_force[1] < 0
    res = _equilibrium_residual(scene.chain, e.joint_angles, tau, 5, 0.005, e.contact_force)
    assert np.abs(res).max() < 1e-9
    # the contact point lies on the load cell's face (y = 0 plane), computed by the chain
    p = scene.chain.point_on_link(e.joint_angles, 5, 0.005)
    assert p[1] == pytest.approx(PLANE_Y, abs=1e-10)
    np.testing.assert_allclose(e.contact_point, p, atol=1e-10)
    tip = scene.chain.joint_positions(e.joint_angles)[-1]
    np.testing.assert_allclose(e.fingertip, tip, atol=1e-12)
    assert e.input_seq == 7 and e.stamp_ns == 1 and e.motor_torque == tau
    assert e.num_elements == 8 and e.scene == "load_cell_test"


def test_force_sigma_is_the_torque_sensitivity(scene):
    est = Estimator.from_scene(scene, EstimatorConfig(torque_sigma=0.004))
    e = est.update(Sample(0, 0, 0.4))
    problem = StaticProblem(scene.chain, scene.contacts)
    h = 1e-6
    d = (problem.solve(0.4 + h).multipliers[0] - problem.solve(0.4 - h).multipliers[0]) / (2 * h)
    assert e.contact_force_sigma == pytest.approx(abs(d) * 0.004, rel=1e-5)


def test_free_finger_is_the_closed_form():
    chain = Chain.paper()
    # the plane far away on the other side: never touched by a positive torque
    est = Estimator(
        chain,
        [PlaneContact(5, 0.005, (0.048, -0.05), (0.0, 1.0))],
        EstimatorConfig(),
        scene_name="free",
    )
    e = est.update(Sample(0, 0, 0.2))
    assert e.converged and not e.in_contact
    assert (
        e.contact_link == 0 and np.all(e.contact_force == 0) and np.all(np.isnan(e.contact_point))
    )
    expected = np.zeros(8)
    expected[0] = 0.2 / chain.stiffness[0]  # pure base torque: theta = [tau / k1, 0, ...]
    np.testing.assert_allclose(e.joint_angles, expected, atol=1e-12)


def test_warm_start_follows_a_torque_ramp(scene):
    est = Estimator.from_scene(scene, EstimatorConfig(uncertainty=False))
    problem = StaticProblem(scene.chain, scene.contacts)
    for i, tau in enumerate(np.linspace(0.0, 0.5, 26)):
        e = est.update(Sample(i, i, float(tau)))
        cold = problem.solve(float(tau))
        assert e.converged
        np.testing.assert_allclose(e.joint_angles, cold.theta, atol=1e-9)
        assert e.contact_force_magnitude == pytest.approx(float(cold.multipliers[0]), abs=1e-9)
        assert math.isnan(e.contact_force_sigma)  # uncertainty off


def test_load_cell_and_tracker_residuals(est, scene):
    truth = StaticProblem(scene.chain, scene.contacts).solve(0.45)
    off = np.full(8, 0.01)
    tr = TrackedAngles(0, truth.theta + off)
    e = Estimator.from_scene(scene, EstimatorConfig(mode="sensorless")).update(
        Sample(0, 0, 0.45, tracked=tr, load_cell_force=3.0)
    )
    assert e.source == "sensorless"
    assert e.load_cell_residual == pytest.approx(float(truth.multipliers[0]) - 3.0, abs=1e-9)
    assert e.tracker_residual_rms == pytest.approx(0.01, abs=1e-9)
    e2 = est.update(Sample(0, 0, 0.45))
    assert math.isnan(e2.load_cell_residual) and math.isnan(e2.tracker_residual_rms)


def test_fused_with_exact_inputs_recovers_the_truth(scene):
    tau = 0.4
    truth = StaticProblem(scene.chain, scene.contacts).solve(tau)
    est = Estimator.from_scene(scene)
    e = est.update(
        Sample(10, 1, tau, tracked=TrackedAngles(10, truth.theta.copy(), np.full(8, 1e-3)))
    )
    assert e.source == "fused" and e.fidelity == "quasi_static" and e.converged and e.valid
    np.testing.assert_allclose(e.joint_angles, truth.theta, atol=1e-8)
    assert e.contact_force_magnitude == pytest.approx(float(truth.multipliers[0]), rel=1e-7)
    assert 0 < e.contact_force_sigma < 1.0


def test_fused_corrects_a_biased_torque(scene):
    """Angles measured on the real finger pull a wrong torque's force estimate back."""
    tau_true, bias = 0.4, 0.04
    truth = StaticProblem(scene.chain, scene.contacts).solve(tau_true)
    f_true = float(truth.multipliers[0])
    tracked = TrackedAngles(0, truth.theta.copy(), np.full(8, 5e-4))
    sensorless = Estimator.from_scene(scene, EstimatorConfig(mode="sensorless")).update(
        Sample(0, 0, tau_true + bias, tracked=tracked)
    )
    est = Estimator.from_scene(scene, EstimatorConfig(torque_sigma=0.02))
    fused = est.update(Sample(0, 0, tau_true + bias, tracked=tracked))
    err_s = abs(sensorless.contact_force_magnitude - f_true)
    err_f = abs(fused.contact_force_magnitude - f_true)
    assert err_s > 0.1  # the bias matters
    assert err_f < 0.25 * err_s
    assert fused.tracker_residual_rms < sensorless.tracker_residual_rms


def test_fused_uncertainty_shrinks_with_better_angles(scene):
    truth = StaticProblem(scene.chain, scene.contacts).solve(0.4)
    sig = []
    for s in (1e-2, 1e-3, 1e-4):
        e = Estimator.from_scene(scene).update(
            Sample(0, 0, 0.4, tracked=TrackedAngles(0, truth.theta, np.full(8, s)))
        )
        sig.append(e.contact_force_sigma)
    assert sig[0] > sig[1] > sig[2] > 0


def test_fuse_only_measured_angles_count(scene):
    problem = StaticProblem(scene.chain, scene.contacts)
    truth = problem.solve(0.3)
    tracked = truth.theta.copy()
    tracked[[2, 6]] = np.nan
    wrong = tracked.copy()
    wrong[[2, 6]] = 5.0  # would wreck the fit if the mask were ignored
    a = fuse(
        problem,
        0.3,
        tracked,
        np.full(8, 1e-3),
        truth.theta,
        truth.multipliers,
        truth.active,
        torque_sigma=0.005,
        gap_sigma=1e-3,
    )
    assert a.success and a.status == 0 and a.nit >= 1
    np.testing.assert_allclose(a.theta, truth.theta, atol=1e-8)
    b = fuse(
        problem,
        0.3,
        wrong,
        np.full(8, 1e-3),
        truth.theta,
        truth.multipliers,
        truth.active,
        torque_sigma=0.005,
        gap_sigma=1e-3,
    )
    assert np.abs(b.theta - truth.theta).max() > 0.01


def test_stale_or_missing_tracker(scene):
    truth = StaticProblem(scene.chain, scene.contacts).solve(0.3)
    old = TrackedAngles(0, truth.theta)
    now = int(0.2e9)  # 200 ms later, max_tracker_age 50 ms
    auto = Estimator.from_scene(scene).update(Sample(now, 0, 0.3, tracked=old))
    assert auto.source == "sensorless" and auto.valid
    forced = Estimator.from_scene(scene, EstimatorConfig(mode="fused")).update(
        Sample(now, 0, 0.3, tracked=old)
    )
    assert forced.converged and not forced.valid and "no fresh tracked angles" in forced.message


def test_bad_inputs_are_never_valid(scene):
    est = Estimator.from_scene(scene)
    e = est.update(Sample(0, 0, math.nan))
    assert not e.converged and not e.valid and "not finite" in e.message
    e = est.update(Sample(0, 0, 0.3, status=1))  # INA219 fault
    assert e.converged and not e.valid and "status" in e.message
    e = est.update(Sample(0, 0, 0.3, status=2))  # load cell stale only: the torque is fine
    assert e.valid


def test_not_converged_is_reported_as_such(scene):
    est = Estimator.from_scene(scene, EstimatorConfig(solver=StaticSolverConfig(max_iter=1)))
    e = est.update(Sample(0, 0, 0.4944))
    assert not e.converged and not e.valid and e.message != "converged"


def test_bad_options(scene):
    with pytest.raises(FremError, match="fidelity"):
        Estimator.from_scene(scene, EstimatorConfig(fidelity="exact"))
    with pytest.raises(FremError, match="mode"):
        Estimator.from_scene(scene, EstimatorConfig(mode="magic"))
    with pytest.raises(FremError, match="torque_sigma"):
        Estimator.from_scene(scene, EstimatorConfig(torque_sigma=0.0))


def test_motor_torque_loads_are_replaced_and_applied_loads_kept():
    chain = Chain.paper()
    f = FixedForce(8, 0.01, (0.0, -0.5))
    est = Estimator(chain, [MotorTorque(1.0), f, PlaneContact(5, 0.005, (0.048, 0.05))])
    e = est.update(Sample(0, 0, 0.05))
    direct = StaticProblem(chain, [MotorTorque(0.05), f]).solve()
    assert not e.in_contact
    np.testing.assert_allclose(e.joint_angles, direct.theta, atol=1e-10)


def test_first_order_settles_on_the_quasi_static_state(scene):
    """Long-time limit of the first-order model = the quasi-static solution (penalty contact)."""
    est = Estimator.from_scene(
        scene,
        EstimatorConfig(
            fidelity="first_order",
            uncertainty=False,
            dynamics=DynamicsConfig(penalty_stiffness=1e6),
        ),
    )
    qs = Estimator.from_scene(scene).update(Sample(0, 0, 0.3))
    e = None
    for i in range(40):  # 0.05 s steps over 2 s >> c/k ~ 0.1 s
        e = est.update(Sample(i * 50_000_000, i, 0.3 if i else 0.0))
    assert e.converged and e.fidelity == "first_order" and e.source == "sensorless"
    np.testing.assert_allclose(e.joint_angles, qs.joint_angles, atol=2e-3)
    assert e.contact_force_magnitude == pytest.approx(qs.contact_force_magnitude, rel=0.01)


def test_estimate_has_every_model_estimate_field():
    from pathlib import Path

    msg = Path(__file__).resolve().parents[2] / "src/finray_interfaces/msg/ModelEstimate.msg"
    names = []
    for raw in msg.read_text().splitlines():
        line = raw.split("#")[0].strip()
        if line and "=" not in line:
            names.append(line.split()[1])
    fields = set(Estimate.__dataclass_fields__)
    for name in names:
        if name == "header":
            assert {"stamp_ns", "frame_id"} <= fields
        else:
            assert name in fields, name


def test_first_order_refuses_an_ill_posed_scene():
    """The tomato may touch link 8, whose joint has k = c = 0 (eq. 19): no first-order model."""
    with pytest.raises(FremError, match=r"ill-posed.*joint\(s\) \[8\]"):
        Estimator.from_scene(load_scene("tomato"), EstimatorConfig(fidelity="first_order"))


def test_dynamic_start_reports_the_rigid_contact_force(scene):
    est = Estimator.from_scene(scene, EstimatorConfig(fidelity="full_dynamics", uncertainty=False))
    e = est.update(Sample(0, 0, 0.4))
    static = StaticProblem(scene.chain, scene.contacts).solve(0.4)
    assert e.converged and "started" in e.message
    assert e.contact_force_magnitude == pytest.approx(float(static.multipliers[0]), rel=1e-9)


def test_a_held_frame_is_fused_once_in_auto_mode(scene):
    """The live node hands the latest 60 fps frame to every 1 kHz sample: fuse it once."""
    truth = StaticProblem(scene.chain, scene.contacts).solve(0.3)
    f1, f2 = TrackedAngles(0, truth.theta), TrackedAngles(16_000_000, truth.theta)
    auto = Estimator.from_scene(scene)
    got = [
        auto.update(Sample(t, k, 0.3, tracked=f)).source
        for k, (t, f) in enumerate([(0, f1), (1_000_000, f1), (2_000_000, f1), (16_500_000, f2)])
    ]
    assert got == ["fused", "sensorless", "sensorless", "fused"]
    held = auto.update(Sample(17_000_000, 9, 0.3, tracked=f2))
    assert held.source == "sensorless" and held.tracker_residual_rms < 1e-8  # still compared
    forced = Estimator.from_scene(scene, EstimatorConfig(mode="fused"))
    assert [forced.update(Sample(t, 0, 0.3, tracked=f1)).source for t in (0, 1_000_000)] == [
        "fused",
        "fused",
    ]


def _torque_run(n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """A noisy ramp up to the hold and back, a jump, a NaN and flagged samples (torque, status)."""
    rng = np.random.default_rng(3)
    tq = np.concatenate([np.linspace(0.0, 0.4944, n // 2), np.linspace(0.4944, 0.05, n // 2)])
    tq += rng.normal(0.0, 0.002, tq.size)
    tq[n // 4] = math.nan
    tq[n // 3 : n // 3 + 3] = 0.0  # a jump down and back up: warm starts across a contact switch
    status = np.zeros(tq.size, dtype=np.int64)
    status[::97] = 1  # INA219 fault: solved, not valid
    status[5] = 2  # load cell stale only: valid
    return tq, status


def _config(max_iter: int | None = None, **kw) -> EstimatorConfig:
    """EstimatorConfig with ``max_iter`` for the static solver (the scene's tolerances
    otherwise)."""
    return EstimatorConfig(
        solver=None if max_iter is None else StaticSolverConfig(max_iter=max_iter), **kw
    )


@pytest.mark.parametrize("kwargs", [{}, {"uncertainty": True}, {"max_iter": 2}, {"max_iter": 1}])
def test_sensorless_batch_equals_update_one_by_one(scene, kwargs):
    """The replay's compiled batch gives what Estimator.update gives, sample by sample (max_iter 2:
    some warm solves fail and continue from rest; 1: hardly any converges)."""
    tq, status = _torque_run()
    t = 1_000_000 * np.arange(tq.size, dtype=np.int64)
    seq = np.arange(tq.size, dtype=np.int64) + 10
    one = Estimator.from_scene(
        scene, _config(mode="sensorless", **{"uncertainty": False, **kwargs})
    )
    ests = [
        one.update(Sample(int(t[i]), int(seq[i]), float(tq[i]), status=int(status[i])))
        for i in range(tq.size)
    ]
    many = Estimator.from_scene(
        scene, _config(mode="sensorless", **{"uncertainty": False, **kwargs})
    )
    b = many.sensorless_batch(t, seq, tq, status, timing_samples=50)
    assert b.size == tq.size
    np.testing.assert_array_equal(b.theta, np.array([e.joint_angles for e in ests]))
    np.testing.assert_array_equal(b.contact_force, np.array([e.contact_force for e in ests]))
    np.testing.assert_array_equal(b.contact_force_sigma, [e.contact_force_sigma for e in ests])
    for name, attr in (
        ("in_contact", "in_contact"),
        ("converged", "converged"),
        ("valid", "valid"),
        ("iterations", "iterations"),
        ("residual_norm", "residual_norm"),
    ):
        np.testing.assert_array_equal(
            getattr(b, name), [getattr(e, attr) for e in ests], err_msg=name
        )
    np.testing.assert_array_equal(b.contact_index + 1, [e.contact_link and 1 for e in ests])
    assert (
        not b.converged[tq.size // 4] and not b.valid[0]
    )  # the NaN torque; status bit 1 at sample 0
    if not kwargs:
        assert (
            b.converged.sum() == tq.size - 1
            and b.in_contact.any()
            and (~b.in_contact[b.converged]).any()
        )
    # update's own cost, measured on 50 samples spread over the run (each after a converged one)
    timed = np.isfinite(b.solve_time)
    assert timed.sum() == min(50, int((b.converged[1:] & b.converged[:-1]).sum()))
    assert np.all(b.solve_time[timed] > 0) and np.all(b.converged[timed])
    # both estimators carry on from the same warm start
    e1, e2 = one.update(Sample(0, 0, 0.2)), many.update(Sample(0, 0, 0.2))
    np.testing.assert_array_equal(e1.joint_angles, e2.joint_angles)
    assert e1.iterations == e2.iterations


def test_sensorless_batch_refuses_dynamic_fidelities_and_ragged_input(scene):
    python_readout = DynamicsConfig(compiled_readout=False)
    with pytest.raises(FremError, match="compiled read-out"):
        Estimator.from_scene(
            scene, EstimatorConfig(fidelity="first_order", dynamics=python_readout)
        ).sensorless_batch([0], [0], [0.1])
    with pytest.raises(FremError, match="one entry per sample"):
        Estimator.from_scene(scene).sensorless_batch([0, 1], [0], [0.1, 0.2])


@pytest.mark.parametrize("kwargs", [{}, {"uncertainty": False}, {"max_iter": 2}, {"mode": "auto"}])
def test_compiled_update_equals_the_python_path(scene, kwargs, monkeypatch):
    """update()'s compiled single-sample path (warm solve and read-out in one kernel) gives every
    field the Python path through StaticProblem.solve gives (the path taken when a StaticProblem
    lacks the packed tables), sample by sample; max_iter 2: warm solves fail and continue from
    rest; auto: tracked frames every 17 samples are fused from the compiled path's warm start."""
    import finray_model.estimator.kernels as K

    tq, status = _torque_run()
    t = 1_000_000 * np.arange(tq.size, dtype=np.int64)
    kw = {"mode": "sensorless", **kwargs}

    def run(est):
        out, frame = [], None
        for i in range(tq.size):
            if kw["mode"] == "auto" and i % 17 == 5 and out and out[-1].converged:
                frame = TrackedAngles(int(t[i]), out[-1].joint_angles + 0.002)
            out.append(
                est.update(Sample(int(t[i]), i, float(tq[i]), frame, 1.5, status=int(status[i])))
            )
        return out

    fast = Estimator.from_scene(scene, _config(**kw))
    assert fast._one is not None
    a = run(fast)
    monkeypatch.setattr(K, "packed_tables", lambda _problem: None)
    slow = Estimator.from_scene(scene, _config(**kw))
    assert slow._one is None
    b = run(slow)
    arrays = ("joint_angles", "contact_force", "contact_point", "fingertip")
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        for name in arrays:
            np.testing.assert_array_equal(
                getattr(x, name), getattr(y, name), err_msg=f"{name} at {i}"
            )
        for name in Estimate.__dataclass_fields__:
            if name not in arrays and name != "solve_time":
                u, v = getattr(x, name), getattr(y, name)
                assert u == v or (u != u and v != v), f"{name} at {i}: {u!r} != {v!r}"
    assert (
        sum(e.in_contact for e in a) > 50 and sum(not e.in_contact and e.converged for e in a) >= 3
    )
    assert fast._warm is not None  # the last estimate came from the compiled path
    if kw["mode"] == "auto":
        assert sum(e.source == "fused" for e in a) > 10
    if "uncertainty" not in kwargs:
        assert all(e.contact_force_sigma > 0 for e in a if e.in_contact)


@pytest.mark.parametrize("case", ["exact", "biased", "partial", "lift_off"])
def test_compiled_fuse_equals_the_python_path(scene, case, monkeypatch):
    """fuse()'s compiled Gauss-Newton loop takes the same steps as the loop through the public
    StaticProblem.residual (the path taken when a StaticProblem lacks the packed tables)."""
    import finray_model.estimator.kernels as K

    problem = StaticProblem(scene.chain, scene.contacts)
    truth = problem.solve(0.3)
    start = problem.solve(0.25)
    tracked = truth.theta.copy()
    if case == "biased":
        tracked = tracked + 0.01
    elif case == "partial":
        tracked[[1, 4, 6]] = np.nan
    tau = 0.3
    if case == "lift_off":
        # a low torque and angles short of the cell: the multiplier turns negative
        tau, tracked = 0.05, 0.2 * np.abs(truth.theta)
    sigma = np.full(8, 2e-3)
    args = (problem, tau, tracked, sigma, start.theta, start.multipliers, start.active)
    kw = {"torque_sigma": 0.005, "gap_sigma": 1e-3, "model_sigma": 0.002}
    a = fuse(*args, **kw)
    monkeypatch.setattr(K, "packed_tables", lambda _problem: None)
    b = fuse(*args, **kw)
    assert (
        a.success == b.success
        and a.status == b.status
        and a.message == b.message
        and a.nit == b.nit
    )
    for f in ("theta", "multipliers", "active", "multiplier_sigma"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.cost == b.cost and a.residual_norm == b.residual_norm
    assert a.success and a.active.all() == (case != "lift_off") and a.multipliers.min() >= 0


def test_fuse_rejects_bad_inputs_on_either_path(scene):
    problem = StaticProblem(scene.chain, scene.contacts)
    s = problem.solve(0.3)
    kw = {"torque_sigma": 0.005, "gap_sigma": 1e-3}
    with pytest.raises(FremError, match="motor torque"):
        fuse(problem, math.nan, s.theta, np.full(8, 1e-3), s.theta, s.multipliers, s.active, **kw)
    with pytest.raises(FremError, match="8 values"):
        fuse(problem, 0.3, s.theta, np.full(8, 1e-3), s.theta[:7], s.multipliers, s.active, **kw)
    with pytest.raises(FremError, match="one per contact"):
        fuse(problem, 0.3, s.theta, np.full(8, 1e-3), s.theta, np.zeros(2), np.zeros(2, bool), **kw)


def test_config_solver_comes_from_the_scene_unless_given(scene):
    """from_scene: the scene's solver: section gives the static tolerances when config.solver is
    None; an explicit StaticSolverConfig wins; unknown solver keys are refused."""
    from dataclasses import FrozenInstanceError, replace

    spec = {"chain": scene.chain, "loads": scene.contacts, "solver": {"max_iter": 1}}
    from_scene = Estimator.from_scene(spec)
    assert from_scene.problem.max_iter == 1
    given = Estimator.from_scene(spec, EstimatorConfig(solver=StaticSolverConfig(max_iter=50)))
    assert given.problem.max_iter == 50
    with pytest.raises(FremError, match="unknown static solver options"):
        Estimator.from_scene({**spec, "solver": {"tolerance": 1.0}})
    with pytest.raises(FremError, match="penalty_stiffness"):
        DynamicsConfig(penalty_stiffness=0.0)
    config = EstimatorConfig()
    with pytest.raises(FrozenInstanceError):
        config.mode = "fused"
    assert replace(config, mode="fused").mode == "fused" and config.mode == "auto"


def _dynamic_inputs() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """1 kHz stamps with a gap (a restart), a torque closing and opening the load cell's contact,
    a non-finite torque and a DAQ fault."""
    count = 1200
    t = np.arange(count) / 1000.0
    tau = 0.25 + 0.25 * np.sin(2 * np.pi * 1.5 * t - np.pi / 2)
    stamps = np.round(t * 1e9).astype(np.int64)
    stamps[700:] += 300_000_000  # > max_gap: restart from the quasi-static equilibrium
    tau[400] = np.nan
    status = np.zeros(count, dtype=np.int64)
    status[500] = 16
    return stamps, tau, status


def _fields(e: Estimate) -> dict:
    return {k: v for k, v in vars(e).items() if k != "solve_time"}


@pytest.mark.parametrize("fidelity", ["first_order", "full_dynamics"])
def test_compiled_dynamic_read_out_equals_the_python_read_out(scene, fidelity):
    """update()'s compiled step + read-out (one kernel per sample) gives every field of the
    Python read-out of the same compiled step (SolveState, Chain.fingertip, contact points)."""
    stamps, tau, status = _dynamic_inputs()
    runs = []
    for readout in (False, True):
        cfg = EstimatorConfig(
            fidelity=fidelity,
            uncertainty=False,
            dynamics=DynamicsConfig(compiled_readout=readout),
        )
        est = Estimator.from_scene(scene, cfg)
        runs.append(
            [
                est.update(Sample(int(s), i, float(q), None, 1.0 + 0.001 * i, int(st)))
                for i, (s, q, st) in enumerate(zip(stamps, tau, status, strict=True))
            ]
        )
    contact = 0
    for old, new in zip(*runs, strict=True):
        a, b = _fields(old), _fields(new)
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)
        contact += new.in_contact
    assert 0 < contact < len(runs[1])  # the contact closed and opened
    assert not runs[1][400].converged and not runs[1][500].valid and runs[1][501].valid
    assert "started" in runs[1][700].message and runs[1][701].converged


@pytest.mark.parametrize("fidelity", ["first_order", "full_dynamics"])
def test_dynamic_sensorless_batch_equals_update_one_by_one(scene, fidelity):
    stamps, tau, status = _dynamic_inputs()
    cfg = EstimatorConfig(fidelity=fidelity, uncertainty=False)
    one = Estimator.from_scene(scene, cfg)
    ests = [
        one.update(Sample(int(s), i, float(q), status=int(st)))
        for i, (s, q, st) in enumerate(zip(stamps, tau, status, strict=True))
    ]
    batch = Estimator.from_scene(scene, cfg).sensorless_batch(
        stamps, np.arange(stamps.size), tau, status, timing_samples=17
    )
    np.testing.assert_array_equal(batch.theta, [e.joint_angles for e in ests])
    np.testing.assert_array_equal(batch.contact_force, [e.contact_force for e in ests])
    np.testing.assert_array_equal(batch.converged, [e.converged for e in ests])
    np.testing.assert_array_equal(batch.valid, [e.valid for e in ests])
    np.testing.assert_array_equal(batch.in_contact, [e.in_contact for e in ests])
    np.testing.assert_array_equal(batch.iterations, [e.iterations for e in ests])
    np.testing.assert_array_equal(batch.residual_norm, [e.residual_norm for e in ests])
    np.testing.assert_array_equal(
        np.isnan(batch.contact_force_sigma), np.isnan([e.contact_force_sigma for e in ests])
    )
    links = np.array([e.contact_link for e in ests])
    np.testing.assert_array_equal(batch.contact_index >= 0, links > 0)
    assert int(np.isfinite(batch.solve_time).sum()) == 17
