"""``finray-bringup --rig avr``: the harness replaces the Python rig behind the same pty path."""

from __future__ import annotations

from finray_bringup.bringup import SuiteOptions, build_parser, suite_specs


def test_avr_rig_serves_the_drivers_port(tmp_path):
    specs = {s.name: s for s in suite_specs(SuiteOptions(rig="avr", camera="none"), tmp_path)}
    assert "sim_world" not in specs
    port = str(tmp_path / "tty")
    assert specs["avr_rig"].argv[-5:] == ["finray_sim.avr", "--pty", port, "--plant", "structure"]
    assert f"port:={port}" in specs["driver"].argv
    assert build_parser().parse_args(["--rig", "avr"]).rig == "avr"
