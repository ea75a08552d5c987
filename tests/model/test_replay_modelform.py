"""Model-form error (finray_model.replay.modelform) on synthetic bags whose truth one chain made.

The truth of a synthetic bag is the load-cell scene solved with the paper's chain (stiffness K).
Replayed with that chain, the model-form error is ~0.  Replayed with the chain stiffened by
s = 1.5 (a deliberately mis-parameterised "fitted" FREM), the expected prediction follows from a
scaling law, not from the estimator: the statics sK theta = tau e_1 + J(theta)^T lambda equal
K theta = (tau/s) e_1 + J^T (lambda/s), so the stiff chain at torque tau takes the true chain's
angles at tau/s, with s times its contact force there.  Those are solved here directly with
StaticProblem on the TRUE chain at tau/s and compared with the table's FREM row.  The truth rows
are recomputed from the bag's written streams (tracker frames, load-cell readings).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from finray_bag.reader import open_bag
from finray_model.frem.errors import SceneError
from finray_model.frem.scene import SCENE_DIR, load_scene
from finray_model.frem.statics import StaticProblem
from finray_model.frem_source import FremSourceError, available_sources, load_frem_source
from finray_model.replay import analysis as A
from finray_model.replay.modelform import ModelFormRow, merge_results, model_form
from finray_model.replay.report import MODEL_FORM_HEADING, summary_dict, write_report
from finray_model.replay.synthetic import write_synthetic_bag

SCALE = 1.5  # stiffness of the mis-parameterised FREM / the truth's
FRACTION = 0.98  # the hold: |torque| >= 98 % of the peak (model_form's default)


def _write_scenes(d: Path, *, truth_extra: list | None = None) -> tuple[Path, Path]:
    """base.yaml (the shipped load-cell scene + ``fitted: stiff.yaml``) and stiff.yaml (its
    stiffness x SCALE); ``truth_extra`` loads go into truth.yaml (the bag's finger)."""
    spec = yaml.safe_load((SCENE_DIR / "load_cell_test.yaml").read_text())
    base = dict(spec, fitted="stiff.yaml", structure={"design": "paper_optimum"})
    base.pop("fitted_coupled")  # the shipped coupled file is not beside these scenes
    (d / "base.yaml").write_text(yaml.safe_dump(base))
    stiff = dict(spec, name="stiff")
    stiff["chain"] = dict(spec["chain"], stiffness={"law": "parabolic", "k1": 0.897 * SCALE})
    (d / "stiff.yaml").write_text(yaml.safe_dump(stiff))
    truth = dict(spec, name="truth", loads=truth_extra or [])
    (d / "truth.yaml").write_text(yaml.safe_dump(truth))
    return d / "base.yaml", d / "truth.yaml"


def _replay_both(bag_path: Path, base: Path) -> A.ReplayResult:
    results = []
    streams = None
    with open_bag(bag_path) as bag:
        for source in available_sources(load_scene(base)):
            frem = load_frem_source(base, source)
            res = A.replay(bag, frem.scene, streams=streams, frem_source=source, fused=False)
            streams = res.streams
            results.append(res)
    return merge_results(results)


@pytest.fixture(scope="module")
def exact(tmp_path_factory):
    """A noise-free bag of the paper's chain, replayed with it ("scene") and stiffened
    ("fitted")."""
    d = tmp_path_factory.mktemp("modelform")
    base, _ = _write_scenes(d)
    truth = write_synthetic_bag(d / "bag", load_scene(base), duration=1.2, daq_rate=500.0)
    return d, base, truth, _replay_both(d / "bag", base)


def _hold(t_ns: np.ndarray, truth) -> tuple[np.ndarray, np.ndarray]:
    tau = np.interp(t_ns.astype(float), truth.daq_t_ns.astype(float), truth.torque)
    return tau, np.abs(tau) >= FRACTION * np.abs(tau).max()


def test_truth_rows_are_the_recorded_streams(exact):
    _, _, truth, res = exact
    mf = model_form(res)
    _, frames = _hold(truth.frame_t_ns, truth)
    _, readings = _hold(truth.load_t_ns, truth)
    assert mf.truth_frames == int(frames.sum()) > 5 and mf.truth_readings == int(readings.sum())
    np.testing.assert_allclose(mf.truth_angles, truth.frame_measured[frames].mean(axis=0))
    assert mf.truth_force == pytest.approx(truth.load_force[readings].mean(), rel=1e-12)
    assert [r.source for r in mf.rows] == ["scene", "fitted"]
    assert [r.run_key for r in mf.rows] == [
        "quasi_static/sensorless",
        "fitted:quasi_static/sensorless",
    ]


def test_the_chain_that_made_the_truth_has_no_model_form_error(exact):
    _, _, _, res = exact
    row = model_form(res).rows[0]
    assert row.label == "FREM (parabolic law)"
    assert np.nanmax(row.abs_error) < 1e-6  # rad: the same chain, no noise
    assert row.force_error_pct < 1e-4
    assert "follows the truth" in model_form(res).findings[0]


def test_a_stiffer_frem_errs_by_the_scaling_law(exact):
    """The stiff FREM's row = the true chain solved directly at tau/s (angles) and s x its force
    there, over the same frames and readings."""
    _, base, truth, res = exact
    mf = model_form(res)
    row = mf.rows[1]
    assert row.label == "FREM (fitted from the structure)" and row.source == "fitted"
    scene = load_scene(base)
    problem = StaticProblem(scene.chain, list(scene.contacts), rtol=1e-12, atol=1e-14)

    def solve(tau: float):
        res_ = problem.solve(tau / SCALE)
        assert res_.success, res_.message
        return res_

    tau_f, frames = _hold(truth.frame_t_ns, truth)
    expected_angles = np.mean([solve(t).theta for t in tau_f[frames]], axis=0)
    tau_r, readings = _hold(truth.load_t_ns, truth)
    expected_force = np.mean([SCALE * solve(t).multipliers.sum() for t in tau_r[readings]])
    np.testing.assert_allclose(row.angles, expected_angles, atol=2e-6)
    assert row.force == pytest.approx(expected_force, rel=1e-5)
    # so its error is larger by the expected amount (theta(tau/s) against theta(tau))
    loaded = np.abs(mf.truth_angles) >= 1e-3
    expected_pct = (
        100 * np.abs(expected_angles - mf.truth_angles)[loaded] / np.abs(mf.truth_angles[loaded])
    )
    np.testing.assert_allclose(row.error_pct[loaded], expected_pct, rtol=1e-4)
    assert row.error_pct[0] > 20 > 1e-3 > mf.rows[0].error_pct[0]
    fitted_finding = mf.findings[1]
    assert fitted_finding.startswith("FREM (fitted from the structure) cannot follow the truth")
    assert "links 1, 2, 3, 4 and 5" in fitted_finding and "more than 5 %" in fitted_finding


def test_report_shows_the_table_and_the_findings(exact, tmp_path):
    _, _, _, res = exact
    write_report(res, tmp_path)
    md = (tmp_path / "report.md").read_text()
    assert f"## {MODEL_FORM_HEADING}" in md
    section = md.split(f"## {MODEL_FORM_HEADING}")[1].split("\n## ")[0]
    rows = [line for line in section.splitlines() if line.startswith("| **")]
    assert [r.split("**")[1] for r in rows[:3]] == [
        "truth (structure)",
        "FREM (parabolic law)",
        "FREM (fitted from the structure)",
    ]
    mf = model_form(res)
    for finding in mf.findings:
        assert finding in section
    assert (tmp_path / "model_form.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    js = summary_dict(res)["model_form"]
    assert js["rows"]["fitted"]["run"] == "fitted:quasi_static/sensorless"
    np.testing.assert_allclose(js["truth"]["angles"], mf.truth_angles)
    assert js["rows"]["fitted"]["scene"] == "stiff"
    # the speed table lists both sources' runs
    speed = md.split("## Speed against error")[1].split("\n## ")[0]
    assert "fitted:quasi_static/sensorless" in speed and "FREM (parabolic law)" in speed


def test_distal_links_the_chain_cannot_bend_are_said_in_words(tmp_path):
    """Truth with a torque on joint 7 (the distal links bend without any load the FREM knows
    of): the FREM keeps them at rest and the report says so."""
    base, truth_scene = _write_scenes(
        tmp_path, truth_extra=[{"type": "joint_torque", "joint": 7, "torque": -0.002}]
    )
    truth = write_synthetic_bag(tmp_path / "bag", load_scene(truth_scene), duration=0.8)
    k7 = load_scene(truth_scene).chain.stiffness[6]
    with open_bag(tmp_path / "bag") as bag:
        res = A.replay(bag, load_scene(base), fused=False)
    mf = model_form(res)
    (row,) = mf.rows
    assert mf.truth_angles[6] == pytest.approx(-0.002 / k7, rel=1e-6)  # a free link: theta = T/k
    assert row.angles[6] == 0.0
    (finding,) = mf.findings
    assert "cannot follow the truth: at link 7" in finding
    assert "the structure bends link 7" in finding and "keeps them (nearly) at rest" in finding
    assert truth.frame_theta.shape[1] == 8


def test_fitted_source_needs_a_fitted_file(tmp_path):
    base, _ = _write_scenes(tmp_path)
    spec = yaml.safe_load(base.read_text())
    spec.pop("fitted")
    (tmp_path / "plain.yaml").write_text(yaml.safe_dump(spec))
    with pytest.raises(FremSourceError, match="names no fitted FREM \\(no 'fitted:' key\\)"):
        load_frem_source(tmp_path / "plain.yaml", "fitted")
    assert available_sources(load_scene(tmp_path / "plain.yaml")) == ("scene",)
    (tmp_path / "stiff.yaml").unlink()
    with pytest.raises(FremSourceError, match=r"stiff\.yaml does not exist"):
        load_frem_source(base, "fitted")
    with pytest.raises(FremSourceError, match="unknown FREM source 'both'"):
        load_frem_source(base, "both")
    scene = load_scene(base)
    assert scene.fitted == "stiff.yaml"
    assert scene.structure == {"design": "paper_optimum"}


def test_fitted_source_loads_the_fitted_chain(tmp_path):
    base, _ = _write_scenes(tmp_path)
    frem = load_frem_source(base, "fitted")
    assert frem.path == tmp_path / "stiff.yaml" and frem.base.name == "load_cell_test"
    np.testing.assert_allclose(
        frem.scene.chain.stiffness, SCALE * load_scene("load_cell_test").chain.stiffness
    )
    assert f"k = [{0.897 * SCALE:.4g}," in frem.summary() and "stiff.yaml" in frem.summary()
    plain = load_frem_source(base, "scene")
    assert plain.scene.chain.stiffness[0] == pytest.approx(0.897) and plain.path == base


@pytest.mark.parametrize(
    "key, value, why",
    [("fitted", 3, "fitted must be a file name"), ("structure", "x", "must be a mapping")],
)
def test_bad_structure_and_fitted_keys(tmp_path, key, value, why):
    from finray_model.frem.errors import SceneError

    spec = yaml.safe_load((SCENE_DIR / "load_cell_test.yaml").read_text())
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(dict(spec, **{key: value})))
    with pytest.raises(SceneError, match=why):
        load_scene(tmp_path / "s.yaml")


def test_no_truth_stream_is_a_clear_error(tmp_path):
    from finray_model.replay.errors import ReplayError

    scene = load_scene("load_cell_test")
    write_synthetic_bag(tmp_path / "b", scene, duration=0.3, topics=("/finray/motor/joint_states",))
    with open_bag(tmp_path / "b") as bag:
        res = A.replay(bag, scene)
    with pytest.raises(ReplayError, match="neither tracker nor load cell"):
        model_form(res)


def test_a_scene_source_off_the_parabolic_law_is_named_by_its_scene(tmp_path):
    from finray_model.frem_source import source_label

    spec = yaml.safe_load((SCENE_DIR / "load_cell_test.yaml").read_text())
    spec["name"] = "uniform"
    spec["chain"] = dict(spec["chain"], stiffness={"law": "uniform", "value": 0.3})
    (tmp_path / "u.yaml").write_text(yaml.safe_dump(spec))
    assert source_label("scene", load_scene(tmp_path / "u.yaml")) == "FREM (scene uniform)"
    assert source_label("scene", load_scene("load_cell_test")) == "FREM (parabolic law)"
    base, _ = _write_scenes(tmp_path)
    assert load_frem_source(base, "fitted").label == "FREM (fitted from the structure)"
    truth = write_synthetic_bag(tmp_path / "bag", load_scene("load_cell_test"), duration=0.5)
    with open_bag(tmp_path / "bag") as bag:
        res = A.replay(bag, load_scene(tmp_path / "u.yaml"), fused=False)
    (row,) = model_form(res).rows
    assert row.label == "FREM (scene uniform)" and truth.theta.shape[1] == 8


def _row(angles, force: float, truth, truth_force: float) -> ModelFormRow:
    angles, truth = np.asarray(angles, dtype=float), np.asarray(truth, dtype=float)
    err = np.abs(angles - truth)
    return ModelFormRow(
        "scene",
        "FREM (parabolic law)",
        "quasi_static/sensorless",
        angles,
        err,
        100 * err / np.abs(truth),
        100 * err / np.abs(truth).max(),
        force,
        100 * abs(force - truth_force) / truth_force,
        10,
        10,
    )


def test_findings_name_the_links_the_way_they_bend_and_the_force():
    """The sentences from hand-made rows: a curled distal tail, links bent the other way, the
    force; and a FREM within the limits."""
    from finray_model.replay.modelform import _findings

    truth = np.array([0.45, -0.49, -0.06, 0.10, 0.43, 0.42, 0.17, 0.13])
    frem = np.array([0.34, -0.21, -0.22, -0.20, -0.11, 0.0, 0.0, 0.0])
    (bad,) = _findings(truth, 14.5, 0.49, [_row(frem, 4.08, truth, 14.5)], 0.05)
    assert bad.startswith("FREM (parabolic law) cannot follow the truth: at links 1, 2, 3, 4,")
    assert "the structure bends links 6, 7 and 8 (+0.42, +0.17, +0.13 rad)" in bad
    assert "the distal links curl (the Fin Ray effect)" in bad
    assert "at links 4 and 5 it bends the other way (link 4: truth +0.1, FREM -0.2 rad;" in bad
    assert "its contact force 4.08 N is 71.9 % off the load cell's 14.5 N" in bad
    close = truth * 1.01  # the largest error: 1 % of the largest truth angle (link 2)
    (good,) = _findings(truth, 14.5, 0.49, [_row(close, 14.6, truth, 14.5)], 0.05)
    assert good == (
        "FREM (parabolic law) follows the truth: every link angle within 1 % of the largest "
        "truth angle (limit 5 %) and its contact force within 0.69 %."
    )


def test_the_shipped_load_cell_scene_offers_its_fitted_frem():
    """load_cell_test names load_cell_test_fitted.yaml (finray-design fit-frem), which loads
    with the same number of joints and the same plate contact."""
    scene = load_scene("load_cell_test")
    assert available_sources(scene) == ("scene", "fitted", "coupled")
    coupled = load_frem_source("load_cell_test", "coupled")
    assert coupled.path == SCENE_DIR / "load_cell_test_fitted_coupled.yaml"
    assert coupled.scene.chain.coupled and coupled.label.startswith("FREM (coupled")
    frem = load_frem_source("load_cell_test", "fitted")
    assert frem.path == SCENE_DIR / "load_cell_test_fitted.yaml"
    assert frem.scene.chain.n == scene.chain.n == 8
    assert [type(c).__name__ for c in frem.scene.contacts] == ["PlaneContact"]
    assert not np.allclose(frem.scene.chain.stiffness, scene.chain.stiffness)


def test_a_batch_pass_that_disagrees_with_the_estimator_is_not_reported(exact):
    """A sensorless batch that is not Estimator.update's answer (here: its angles zeroed) is
    caught at the check samples, said in the warnings, and the pass is solved sample by
    sample, cold: the run equals cold updates."""
    from finray_model.estimator import Estimator, EstimatorConfig, Sample

    _, base, truth, res = exact
    scene = load_scene(base)

    def make(**kw):
        est = Estimator.from_scene(scene, EstimatorConfig(**kw))
        real = est.sensorless_batch

        def broken(*args, **kwargs):
            out = real(*args, **kwargs)
            out.theta[:] = 0.0
            return out

        est.sensorless_batch = broken
        return est

    run = A.run_estimator(res.streams, make, fidelity="quasi_static", every=50)
    (note,) = run.notes
    assert "disagrees with a cold Estimator.update" in note and "solved cold" in note
    probe = Estimator.from_scene(scene, EstimatorConfig(mode="sensorless"))
    for k in (0, run.size // 2, run.size - 1):
        i = int(run.daq_index[k])
        probe.reset()
        e = probe.update(Sample(int(res.streams.daq.t_ns[i]), i, float(res.streams.daq.torque[i])))
        np.testing.assert_allclose(run.theta[k], e.joint_angles, atol=1e-9)
    assert np.abs(run.theta).max() > 0.1
    good = A.run_estimator(
        res.streams,
        lambda **kw: Estimator.from_scene(scene, EstimatorConfig(**kw)),
        fidelity="quasi_static",
        every=50,
    )
    assert good.notes == []
    np.testing.assert_allclose(good.theta[-1], truth.theta[good.daq_index[-1]], atol=1e-9)


def test_the_shipped_fitted_frem_row_is_its_own_statics(tmp_path):
    """On a bag of the paper's chain, the fitted FREM's row is the fitted scene solved directly
    (StaticProblem, cold) at the hold's torques, whatever path the replay took."""
    scene = load_scene("load_cell_test")
    truth = write_synthetic_bag(tmp_path / "bag", scene, duration=1.0, daq_rate=250.0)
    with open_bag(tmp_path / "bag") as bag:
        res = A.replay(
            bag, load_frem_source(scene, "fitted").scene, fused=False, frem_source="fitted"
        )
    (row,) = model_form(res).rows
    _assert_row_is_the_statics(row, "load_cell_test_fitted", truth)


def _assert_row_is_the_statics(row: ModelFormRow, scene_name: str, truth) -> np.ndarray:
    """The row's angles are the mean of the scene solved cold at the hold's frame torques (and
    the free hub turns); returns those torques."""
    fitted = load_scene(scene_name)
    problem = StaticProblem(fitted.chain, list(fitted.contacts), rtol=1e-12, atol=1e-14)
    tau_f, frames = _hold(truth.frame_t_ns, truth)
    solved = [problem.solve(t) for t in tau_f[frames]]
    assert all(r.success for r in solved)
    np.testing.assert_allclose(row.angles, np.mean([r.theta for r in solved], axis=0), atol=2e-5)
    assert row.angles[0] > 0.1  # the free hub turns: not the rest state
    return tau_f[frames]


def test_the_fitted_chain_leaves_the_rest_state_when_warm_started():
    """The shipped free-hub fitted chain (k_1 = 0) warm-started from rest follows the torque,
    per sample and in the replay's batch pass (a hinge held at rest by a zero tangent row once
    counted as converged: finray_model.frem.statics' convergence test)."""
    from finray_model.estimator import Estimator, EstimatorConfig, Sample

    fitted = load_scene("load_cell_test_fitted")
    cold = fitted.solve(0.4944)
    est = Estimator.from_scene(fitted, EstimatorConfig(mode="sensorless"))
    est.update(Sample(0, 0, 0.0))
    warm = est.update(Sample(1, 1, 0.4944))
    np.testing.assert_allclose(warm.joint_angles, cold.theta, atol=1e-6)
    batch = Estimator.from_scene(fitted, EstimatorConfig(mode="sensorless")).sensorless_batch(
        [0, 1_000_000, 2_000_000], [0, 1, 2], [0.0, 0.2, 0.4944]
    )
    assert batch.converged.all()
    np.testing.assert_allclose(batch.theta[-1], cold.theta, atol=1e-6)


def test_the_shipped_coupled_frem_row_is_its_own_statics(tmp_path):
    """The coupled source's model-form row is the coupled scene solved directly (StaticProblem,
    cold) at the hold's torques; its dynamic and fused passes are skipped with a warning."""
    scene = load_scene("load_cell_test")
    truth = write_synthetic_bag(tmp_path / "bag", scene, duration=1.0, daq_rate=250.0)
    frem = load_frem_source(scene, "coupled")
    with open_bag(tmp_path / "bag") as bag:
        res = A.replay(
            bag, frem.scene, fidelities=("quasi_static", "first_order"), frem_source="coupled"
        )
    assert [r.key for r in res.runs] == ["coupled:quasi_static/sensorless"]
    assert any("coupled:first_order/sensorless: skipped" in w for w in res.warnings)
    assert any("coupled:quasi_static/fused: skipped" in w for w in res.warnings)
    (row,) = model_form(res).rows
    assert row.label == "FREM (coupled, fitted from the structure)"
    hold = _assert_row_is_the_statics(row, "load_cell_test_fitted_coupled", truth)
    diagonal = load_scene("load_cell_test_fitted").solve(float(np.mean(hold)))
    assert np.max(np.abs(row.angles - diagonal.theta)) > 0.05  # not the diagonal chain's answer


def test_a_coupled_source_without_a_quasi_static_pass_is_refused(tmp_path):
    scene = load_scene("load_cell_test")
    write_synthetic_bag(tmp_path / "bag", scene, duration=0.2, daq_rate=250.0)
    frem = load_frem_source(scene, "coupled")
    with open_bag(tmp_path / "bag") as bag, pytest.raises(A.ReplayError, match="quasi_static"):
        A.replay(bag, frem.scene, fidelities=("first_order",), frem_source="coupled")


def test_fitted_coupled_key_is_type_checked(tmp_path):
    spec = yaml.safe_load((SCENE_DIR / "load_cell_test.yaml").read_text())
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(dict(spec, fitted_coupled=3)))
    with pytest.raises(SceneError, match="fitted_coupled must be a file name"):
        load_scene(tmp_path / "bad.yaml")
    (tmp_path / "gone.yaml").write_text(yaml.safe_dump(dict(spec, fitted_coupled="nope.yaml")))
    with pytest.raises(FremSourceError, match=r"nope\.yaml"):
        load_frem_source(tmp_path / "gone.yaml", "coupled")
    del spec["fitted_coupled"]
    (tmp_path / "none.yaml").write_text(yaml.safe_dump(spec))
    assert available_sources(load_scene(tmp_path / "none.yaml")) == ("scene", "fitted")
    with pytest.raises(FremSourceError, match="fitted_coupled:"):
        load_frem_source(tmp_path / "none.yaml", "coupled")
