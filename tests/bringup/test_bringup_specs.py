"""The bring-up's process plan: who starts, in which order, wired to which port and scene."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from finray_bringup.bringup import SUITE_TOPICS, SuiteOptions, config_file, main, suite_specs


def _arg_after(argv: list[str], flag: str) -> str:
    return argv[argv.index(flag) + 1]


def test_simulated_suite_starts_recorder_first_and_wires_the_pty_to_the_driver(
    tmp_path, monkeypatch
):
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    specs = suite_specs(
        SuiteOptions(record=tmp_path / "bag", storage="mcap", scene="tomato"), tmp_path
    )
    names = [s.name for s in specs]
    # consumers start first and stop last; the board's stream starts last and stops first
    assert names == ["recorder", "model", "tracker", "driver", "sim_world"]
    recorder, model, tracker, driver, world = specs
    assert driver.settle > 0  # discovery before the first sample
    assert recorder.stop_last and not any(s.stop_last for s in specs[1:])
    assert _arg_after(recorder.argv, "-s") == "mcap"
    assert set(SUITE_TOPICS) <= set(recorder.argv)
    port = _arg_after(world.argv, "--link")
    assert f"port:={port}" in driver.argv
    assert _arg_after(world.argv, "--scene") == "tomato" and "scene:=tomato" in model.argv
    assert "--experiment" in world.argv and "--no-camera" not in world.argv
    assert "source:=topic" in tracker.argv
    for spec in specs:  # every node gets the shared-memory DDS profile for camera frames
        assert Path(spec.env["FASTRTPS_DEFAULT_PROFILES_FILE"]).is_file()


def test_real_rig_with_a_camera_device_and_no_recorder(tmp_path):
    specs = suite_specs(
        SuiteOptions(rig="serial", port="/dev/ttyUSB3", camera="/dev/video2", experiment=False),
        tmp_path,
    )
    assert [s.name for s in specs] == ["model", "tracker", "driver"]
    assert "port:=/dev/ttyUSB3" in specs[2].argv
    assert "source:=device" in specs[1].argv and "device:=/dev/video2" in specs[1].argv


def test_realtime_settings_reach_the_model_node_only_when_asked(tmp_path):
    plain = suite_specs(SuiteOptions(camera="none"), tmp_path)[0]
    assert plain.name == "model" and not any(
        "cpu_dma_latency" in a or "realtime_priority" in a for a in plain.argv
    )
    rt = suite_specs(
        SuiteOptions(camera="none", cpu_dma_latency=0, realtime_priority=50), tmp_path
    )[0]
    assert rt.argv[-4:] == ["-p", "cpu_dma_latency:=0", "-p", "realtime_priority:=50"]


def test_user_dds_profile_is_respected(tmp_path, monkeypatch):
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "/etc/my_profile.xml")
    specs = suite_specs(SuiteOptions(camera="none", model=False), tmp_path)
    assert [s.name for s in specs] == ["driver", "sim_world"]
    assert "--no-camera" in specs[1].argv
    assert all("FASTRTPS_DEFAULT_PROFILES_FILE" not in s.env for s in specs)


def test_dds_profile_gives_shared_memory_a_segment_larger_than_a_camera_frame():
    root = ET.parse(config_file("fastdds.xml")).getroot()
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    shm = [
        t
        for t in root.iterfind(".//f:transport_descriptor", ns)
        if t.findtext("f:type", namespaces=ns) == "SHM"
    ]
    assert shm and int(shm[0].findtext("f:segment_size", namespaces=ns)) > 640 * 480 * 3


def test_existing_bag_is_not_overwritten_without_force(tmp_path, capsys):
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "keep.txt").write_text("precious")
    assert main(["--record", str(bag), "--duration", "1"]) == 2
    assert "use --force" in capsys.readouterr().err
    assert (bag / "keep.txt").read_text() == "precious"
    with pytest.raises(SystemExit):
        main(["--rig", "bogus"])


def test_launch_file_declares_every_argument_it_reads():
    """No `launch` package here: check the lab-PC launch file statically (it parses, and every
    LaunchConfiguration it reads through get("...") has a DeclareLaunchArgument)."""
    import ast

    path = (
        Path(__file__).resolve().parents[2]
        / "src"
        / "finray_bringup"
        / "launch"
        / "finray.launch.py"
    )
    tree = ast.parse(path.read_text())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)]
    read = {
        c.args[0].value
        for c in calls
        if c.func.id == "get" and c.args and isinstance(c.args[0], ast.Constant)
    }
    declared = {c.args[0].value for c in calls if c.func.id == "DeclareLaunchArgument"}
    assert {"rig", "scene", "frem_source", "cpu_dma_latency", "realtime_priority"} <= read
    assert read <= declared, read - declared


def test_flush_period_reaches_the_recorder_and_a_bad_one_is_refused(tmp_path, capsys):
    specs = suite_specs(SuiteOptions(record=tmp_path / "bag", flush_period=0.25), tmp_path)
    assert _arg_after(specs[0].argv, "--flush-period") == "0.25"
    assert main(["--record", str(tmp_path / "b2"), "--flush-period", "0"]) == 2
    assert "--flush-period" in capsys.readouterr().err and not (tmp_path / "b2").exists()


def test_run_directories_are_unique_and_under_the_runtime_directory(tmp_path, monkeypatch):
    from finray_common.run_dir import make_run_dir

    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    first, second = make_run_dir(), make_run_dir()
    assert first != second and first.parent == second.parent == tmp_path
    assert first.is_dir() and first.name.startswith("finray-run-")
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "absent"))
    assert make_run_dir().parent != tmp_path / "absent"


def test_frem_source_reaches_the_model_node_and_a_missing_fitted_file_is_refused(tmp_path, capsys):
    model = suite_specs(SuiteOptions(camera="none", frem_source="fitted"), tmp_path)[0]
    assert model.name == "model" and _arg_after(model.argv, "scene:=load_cell_test") == "-p"
    assert "frem_source:=fitted" in model.argv
    assert "frem_source:=scene" in suite_specs(SuiteOptions(camera="none"), tmp_path)[0].argv
    # a scene without a fitted file: refused before anything starts
    plain = _scene_without_fitted(tmp_path)
    run_dir = tmp_path / "run"
    rc = main(
        [
            "--scene",
            str(plain),
            "--frem-source",
            "fitted",
            "--duration",
            "1",
            "--run-dir",
            str(run_dir),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "names no fitted FREM" in err
    assert not run_dir.exists()


def _scene_without_fitted(d: Path) -> Path:
    """The shipped load-cell scene without a ``fitted:`` key (whether or not it has one)."""
    import yaml

    from finray_model.frem.scene import SCENE_DIR

    spec = yaml.safe_load((SCENE_DIR / "load_cell_test.yaml").read_text())
    spec.pop("fitted", None)
    spec.pop("fitted_coupled", None)
    (d / "plain.yaml").write_text(yaml.safe_dump(spec))
    return d / "plain.yaml"


def test_plant_choice_reaches_the_simulated_rigs(tmp_path):
    from finray_bringup.bringup import build_parser

    assert build_parser().parse_args([]).plant == "structure"  # the independent finger
    assert build_parser().parse_args(["--plant", "frem"]).plant == "frem"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--plant", "rigid"])
    for plant in ("structure", "frem"):
        world = suite_specs(SuiteOptions(camera="none", plant=plant), tmp_path)[-1]
        assert world.name == "sim_world" and _arg_after(world.argv, "--plant") == plant
        avr = suite_specs(SuiteOptions(rig="avr", camera="none", plant=plant), tmp_path)[-1]
        assert avr.name == "avr_rig" and _arg_after(avr.argv, "--plant") == plant
