"""``finray-replay`` end to end on synthetic bags: report, --force, --write-bag, bad bags."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from finray_bag.reader import open_bag
from finray_model.frem.scene import load_scene
from finray_model.replay.cli import main
from finray_model.replay.synthetic import write_synthetic_bag
from finray_model.replay.writebag import MODEL_TOPICS


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "run1"
    truth = write_synthetic_bag(
        path,
        load_scene("load_cell_test"),
        storage="mcap",
        duration=1.0,
        angle_noise=0.001,
        load_noise=0.01,
        seed=5,
    )
    return path, truth


def test_report_and_no_overwrite_without_force(bag, tmp_path, capsys):
    path, truth = bag
    out = tmp_path / "rep"
    assert main([str(path), "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "x real time" in printed and "quasi_static/sensorless" in printed
    for name in ("report.md", "summary.json", "angles.png", "force.png", "errors.png"):
        assert (out / name).is_file()
    before = (out / "report.md").stat().st_mtime_ns
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scene"] == "load_cell_test"
    assert summary["streams"]["daq"]["samples"] == truth.daq_t_ns.size
    assert summary["runs"]["quasi_static/sensorless"]["force"]["peak_error_pct"] < 5
    # a second run refuses, names the files and leaves them untouched
    assert main([str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "not overwriting without --force" in err and "report.md" in err
    assert (out / "report.md").stat().st_mtime_ns == before
    opts = ["--no-progress", "--no-plots", "--force", "--no-fused", "--frem-source", "scene"]
    assert main([str(path), "--out", str(out), *opts]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["runs"]) == ["quasi_static/sensorless"]


def test_default_out_dir_is_beside_the_bag(bag, capsys):
    path, _ = bag
    out = path.parent / f"{path.name}_replay"
    assert main([str(path), "--no-progress", "--no-plots", "--no-fused"]) == 0
    assert (out / "report.md").is_file()


def test_write_bag_with_model_topics(bag, tmp_path, capsys):
    path, truth = bag
    new = tmp_path / "with_model"
    args = [
        str(path),
        "--out",
        str(tmp_path / "r"),
        "--no-progress",
        "--no-plots",
        "--write-bag",
        str(new),
        "--storage",
        "sqlite3",
    ]
    assert main(args) == 0
    n = truth.daq_t_ns.size
    with open_bag(path) as src, open_bag(new) as out:
        assert out.storage == "sqlite3"
        for topic, summary in src.topics.items():
            assert out.count(topic) == summary.count, topic
        for topic, typ in MODEL_TOPICS.items():
            assert out.topics[topic].msgtype == typ and out.count(topic) == n
        ests = [m.msg for m in out.messages(["/finray/model/estimate"])]
        js = [m.msg for m in out.messages(["/finray/model/joint_states"])]
    assert [e.input_seq for e in ests] == list(range(n))
    sources = {e.source for e in ests}
    assert sources == {"sensorless", "fused"}
    assert sum(e.source == "fused" for e in ests) == truth.frame_t_ns.size
    assert all(e.converged and e.valid and e.scene == "load_cell_test" for e in ests)
    loaded = truth.force > 0.5
    mag = np.hypot([e.contact_force.x for e in ests], [e.contact_force.y for e in ests])
    assert np.abs(mag[loaded] / truth.force[loaded] - 1).max() < 0.05
    assert list(js[0].name) == [f"joint_{i}" for i in range(1, 9)]
    np.testing.assert_allclose(js[-1].position, ests[-1].joint_angles)
    # existing output bag: refused without --force, replaced with it
    assert main([*args[:-2], "--out", str(tmp_path / "r2")]) == 2
    assert "exists" in capsys.readouterr().err
    assert main([*args[:-2], "--out", str(tmp_path / "r3"), "--force"]) == 0


def test_force_never_deletes_a_non_bag(bag, tmp_path, capsys):
    path, _ = bag
    keep = tmp_path / "precious"
    keep.mkdir()
    (keep / "thesis.tex").write_text("do not delete")
    rc = main(
        [
            str(path),
            "--out",
            str(tmp_path / "r"),
            "--no-progress",
            "--no-plots",
            "--write-bag",
            str(keep),
            "--force",
        ]
    )
    assert rc == 2 and "not a bag" in capsys.readouterr().err
    assert (keep / "thesis.tex").read_text() == "do not delete"


def test_bad_bags_and_options(tmp_path, capsys):
    assert main([str(tmp_path / "nothing"), "--no-progress"]) == 2
    assert "does not exist" in capsys.readouterr().err
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert main([str(junk), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "cannot open bag" in capsys.readouterr().err
    assert not (tmp_path / "o" / "report.md").exists()


def test_unknown_fidelity_and_scene(bag, tmp_path, capsys):
    path, _ = bag
    assert (
        main([str(path), "--out", str(tmp_path / "a"), "--fidelity", "exact", "--no-progress"]) == 2
    )
    assert "unknown fidelity 'exact'" in capsys.readouterr().err
    assert (
        main(
            [
                str(path),
                "--out",
                str(tmp_path / "b"),
                "--scene",
                str(tmp_path / "nope.yaml"),
                "--no-progress",
            ]
        )
        == 2
    )
    assert "nope.yaml" in capsys.readouterr().err


def test_help_lists_every_option(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for opt in ("--scene", "--out", "--fidelity", "--write-bag", "--force", "--every", "--storage"):
        assert opt in text


def test_console_script_registered():
    src = Path(__file__).resolve().parents[2] / "src"
    assert (
        "finray-replay = finray_model.replay.cli:main"
        in (src / "finray_model/setup.py").read_text()
    )
    assert "finray-record = finray_bag.recorder:main" in (src / "finray_bag/setup.py").read_text()


def _fitted_scene(d: Path) -> Path:
    """A copy of load_cell_test naming ``fitted: stiff.yaml``, its stiffness x 1.5."""
    import yaml

    from finray_model.frem.scene import SCENE_DIR

    spec = yaml.safe_load((SCENE_DIR / "load_cell_test.yaml").read_text())
    spec.pop("fitted_coupled", None)  # not beside this copy
    (d / "base.yaml").write_text(yaml.safe_dump(dict(spec, fitted="stiff.yaml")))
    stiff = dict(spec, name="stiff")
    stiff["chain"] = dict(spec["chain"], stiffness={"law": "parabolic", "k1": 0.897 * 1.5})
    (d / "stiff.yaml").write_text(yaml.safe_dump(stiff))
    return d / "base.yaml"


def test_both_frem_sources_by_default_when_the_scene_has_a_fitted_file(bag, tmp_path, capsys):
    path, _ = bag
    base = _fitted_scene(tmp_path)
    out = tmp_path / "rep"
    assert main([str(path), "--scene", str(base), "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "fitted:quasi_static/sensorless" in printed
    assert "model form: FREM (fitted from the structure) cannot follow the truth" in printed
    assert "model form: FREM (parabolic law) follows the truth" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["model_form"]["rows"]) == ["scene", "fitted"]
    assert {"quasi_static/sensorless", "fitted:quasi_static/sensorless"} <= set(summary["runs"])
    assert (out / "model_form.png").is_file()
    # one source only, when asked
    assert (
        main(
            [
                str(path),
                "--scene",
                str(base),
                "--out",
                str(out),
                "--force",
                "--no-progress",
                "--no-plots",
                "--frem-source",
                "fitted",
                "--truth",
                "experiment",
            ]
        )
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["model_form"]["rows"]) == ["fitted"]
    assert summary["model_form"]["truth_label"] == "truth (experiment)"
    assert "| **truth (experiment)** [rad]" in (out / "report.md").read_text()


def test_fitted_source_without_a_fitted_file_is_one_line(bag, tmp_path, capsys):
    path, _ = bag
    plain = _scene_without_fitted(tmp_path)
    rc = main(
        [str(path), "--scene", str(plain), "--out", str(tmp_path / "r"), "--frem-source", "fitted"]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert "names no fitted FREM (no 'fitted:' key)" in err
    assert not (tmp_path / "r").exists() or not any((tmp_path / "r").iterdir())


def _scene_without_fitted(d: Path) -> Path:
    """The shipped load-cell scene without a ``fitted:`` key (whether or not it has one)."""
    import yaml

    from finray_model.frem.scene import SCENE_DIR

    spec = yaml.safe_load((SCENE_DIR / "load_cell_test.yaml").read_text())
    spec.pop("fitted", None)
    spec.pop("fitted_coupled", None)
    (d / "plain.yaml").write_text(yaml.safe_dump(spec))
    return d / "plain.yaml"


def test_every_shipped_frem_source_by_default_with_the_coupled_row(bag, tmp_path, capsys):
    """load_cell_test names its diagonal and its coupled fitted FREM: the default replay runs
    all three sources; the coupled one quasi-static only (its first-order pass is skipped with
    a warning, not an error), and alone without a quasi-static fidelity it is one line, exit 2."""
    path, _ = bag
    out = tmp_path / "rep"
    args = [str(path), "--out", str(out), "--no-progress", "--no-plots", "--no-fused"]
    assert main([*args, "--fidelity", "quasi_static", "first_order", "--every", "10"]) == 0
    printed = capsys.readouterr().out
    assert "coupled:quasi_static/sensorless" in printed
    assert "coupled:first_order/sensorless: skipped" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["model_form"]["rows"]) == ["scene", "fitted", "coupled"]
    assert "coupled:first_order/sensorless" not in summary["runs"]
    assert "fitted:first_order/sensorless" in summary["runs"]
    report = (out / "report.md").read_text()
    assert "FREM (coupled, fitted from the structure)" in report
    rc = main([*args, "--force", "--fidelity", "first_order", "--frem-source", "coupled"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "quasi_static only" in err
