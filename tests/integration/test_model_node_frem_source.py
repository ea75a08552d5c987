"""The model node's ``frem_source`` parameter: the FREM fitted from the structure, or the scene.

The node runs in a subprocess on a scene that names a fitted FREM (``fitted: stiff.yaml``: the
load-cell scene with its stiffness x 1.5).  With ``frem_source:=fitted`` its estimates must be
those of the stiff chain (an independent StaticProblem solve of stiff.yaml) and it must say so:
in the start-up log (source, file, stiffness) and in /diagnostics.  A scene without a fitted file
is refused with one line and exit code 2.  No simulated rig: the test publishes the DAQ samples.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.ros

rclpy = pytest.importorskip("rclpy")

from test_model_node import NS, Harness  # noqa: E402  (tests/integration/test_model_node.py)

from finray_bringup.supervisor import stop_process  # noqa: E402
from finray_model.frem.loads import MotorTorque  # noqa: E402
from finray_model.frem.scene import SCENE_DIR, load_scene  # noqa: E402
from finray_model.frem.statics import StaticProblem  # noqa: E402

SCALE = 1.5


def _node(*params: str) -> list[str]:
    """The model node's command line with ``-p NAME:=VALUE`` for each of ``params``."""
    return [
        sys.executable,
        "-m",
        "finray_model.model_node",
        "--ros-args",
        *(arg for param in params for arg in ("-p", param)),
    ]


def _scenes(d):
    spec = yaml.safe_load((SCENE_DIR / "load_cell_test.yaml").read_text())
    spec.pop("fitted_coupled", None)  # not beside this copy
    (d / "base.yaml").write_text(yaml.safe_dump(dict(spec, fitted="stiff.yaml")))
    stiff = dict(spec, name="stiff")
    stiff["chain"] = dict(spec["chain"], stiffness={"law": "parabolic", "k1": 0.897 * SCALE})
    (d / "stiff.yaml").write_text(yaml.safe_dump(stiff))
    plain = dict(spec)
    plain.pop("fitted", None)
    (d / "plain.yaml").write_text(yaml.safe_dump(plain))
    return d / "base.yaml", d / "stiff.yaml", d / "plain.yaml"


def _wait_until_up(h, proc, log_path) -> None:
    """Until the node subscribes to the DAQ and publishes estimates (or fails: its log)."""
    up = h.spin_until(
        lambda: (
            proc.poll() is not None
            or (
                h.pub_daq.get_subscription_count() > 0
                and h.node.count_publishers("/finray/model/estimate") > 0
            )
        ),
        120.0,
    )
    assert up and proc.poll() is None, log_path.read_text()


def test_fitted_source_estimates_with_the_fitted_chain_and_says_so(ros_env, tmp_path):
    base, stiff, _ = _scenes(tmp_path)
    log_path = tmp_path / "node.log"
    rclpy.init()
    h = Harness()
    proc = None
    try:
        with log_path.open("w") as log:
            proc = subprocess.Popen(
                _node(f"scene:={base}", "frem_source:=fitted", "diagnostics_period:=0.5"),
                env=ros_env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        _wait_until_up(h, proc, log_path)
        tau = 0.4944
        est, _js, _wr = h.exchange(h.daq(1, 5 * NS, tau))
        scene = load_scene(stiff)
        ref = StaticProblem(
            scene.chain, [MotorTorque(tau), *scene.contacts], rtol=1e-12, atol=1e-14
        ).solve()
        assert ref.success, ref.message
        assert est.valid and est.scene == "stiff"
        np.testing.assert_allclose(est.joint_angles, ref.theta, atol=1e-9)
        assert est.contact_force.y == pytest.approx(ref.contact_forces[0][1], rel=1e-8)
        # the paper's chain at the same torque bends 1.5x as much at joint 1: not what we got
        plain = load_scene("load_cell_test")
        soft = StaticProblem(plain.chain, [MotorTorque(tau), *plain.contacts]).solve()
        assert abs(est.joint_angles[0] - soft.theta[0]) > 0.05
        start = len(h.diagnostics)
        assert h.spin_until(lambda: len(h.diagnostics) > start, 10.0), "no /diagnostics"
        (status,) = h.diagnostics[-1].status
        values = {kv.key: kv.value for kv in status.values}
        assert values["frem_source"] == "fitted"
        assert values["frem_scene_file"] == str(stiff)
        assert f"k = [{0.897 * SCALE:.4g}," in values["frem_stiffness"]
        text = log_path.read_text()
        assert "FREM source fitted (FREM (fitted from the structure)): stiff.yaml" in text, text
        assert f"stiffness k = [{0.897 * SCALE:.4g}," in text
    finally:
        h.close()
        rclpy.try_shutdown()
        if proc is not None:
            stop_process(proc)


def test_fitted_source_without_a_fitted_file_exits_with_one_line(ros_env, tmp_path):
    _, _, plain = _scenes(tmp_path)
    _assert_one_line_exit_2(
        ros_env,
        "names no fitted FREM (no 'fitted:' key)",
        f"scene:={plain}",
        "frem_source:=fitted",
    )


def _assert_one_line_exit_2(ros_env, message: str, *params: str) -> None:
    """The node started with ``params`` exits with status 2 and ``message`` as its one line."""
    out = subprocess.run(
        _node(*params), env=ros_env, capture_output=True, text=True, timeout=120, check=False
    )
    assert out.returncode == 2, out
    assert message in out.stderr
    assert "Traceback" not in out.stderr and out.stderr.strip().count("\n") == 0, out.stderr


def test_coupled_source_estimates_with_the_coupled_chain_and_says_so(ros_env, tmp_path):
    """frem_source:=coupled on the shipped load-cell scene: the node estimates with the coupled
    fitted chain (an independent cold StaticProblem solve of that file), quasi-static and
    sensorless, and its log says so."""
    log_path = tmp_path / "node.log"
    rclpy.init()
    h = Harness()
    proc = None
    try:
        with log_path.open("w") as log:
            proc = subprocess.Popen(
                _node("scene:=load_cell_test", "frem_source:=coupled"),
                env=ros_env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        _wait_until_up(h, proc, log_path)
        tau = 0.4944
        est, _js, _wr = h.exchange(h.daq(1, 5 * NS, tau))
        coupled = load_scene(SCENE_DIR / "load_cell_test_fitted_coupled.yaml")
        ref = StaticProblem(
            coupled.chain, [MotorTorque(tau), *coupled.contacts], rtol=1e-12, atol=1e-14
        ).solve()
        assert ref.success, ref.message
        assert est.valid and est.scene == coupled.name
        assert est.fidelity == "quasi_static" and est.source == "sensorless"
        np.testing.assert_allclose(est.joint_angles, ref.theta, atol=1e-9)
        assert est.contact_force.y == pytest.approx(ref.contact_forces[0][1], rel=1e-8)
        # the diagonal fitted chain at the same torque takes another shape
        diag = load_scene("load_cell_test_fitted").solve(tau)
        assert np.max(np.abs(np.asarray(est.joint_angles) - diag.theta)) > 0.05
        text = log_path.read_text()
        assert "FREM source coupled (FREM (coupled, fitted from the structure))" in text, text
        assert "coupled stiffness K" in text and "StaticProblem.solve per sample" in text
    finally:
        h.close()
        rclpy.try_shutdown()
        if proc is not None:
            stop_process(proc)


def test_coupled_source_with_a_dynamic_fidelity_exits_with_one_line(ros_env):
    _assert_one_line_exit_2(
        ros_env,
        "takes the quasi_static fidelity only, not first_order",
        "scene:=load_cell_test",
        "frem_source:=coupled",
        "fidelity:=first_order",
    )
