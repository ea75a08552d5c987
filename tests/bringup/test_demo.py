"""The demo's pieces that need no running suite: which bring-up options it uses, and that the
sections it prints are the replay report's (a replay of a synthetic bag)."""

from __future__ import annotations

import pytest

from finray_bringup import demo
from finray_model.frem.scene import load_scene
from finray_model.replay import cli as replay_cli
from finray_model.replay.report import MODEL_FORM_HEADING, SPEED_HEADING
from finray_model.replay.synthetic import write_synthetic_bag


def test_the_demo_asks_the_bring_up_only_for_options_it_has():
    assert demo._bringup_offers("--frem-source") and demo._bringup_offers("--scene")
    assert not demo._bringup_offers("--no-such-option")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("demo")
    write_synthetic_bag(d / "bag", load_scene("load_cell_test"), duration=0.5)
    out = d / "rep"
    assert replay_cli.main([str(d / "bag"), "--out", str(out), "--no-progress", "--no-plots"]) == 0
    return (out / "report.md").read_text()


@pytest.mark.parametrize(
    "heading", [MODEL_FORM_HEADING, "Contact force vs load cell", SPEED_HEADING]
)
def test_the_sections_the_demo_prints_are_in_the_report(report, heading):
    body = demo._section(report, heading)
    assert body.startswith(("Truth", "|")) and "\n## " not in body


def test_the_model_form_section_has_a_row_per_shipped_frem_source(report):
    body = demo._section(report, MODEL_FORM_HEADING)
    for label in (
        "FREM (parabolic law)",
        "FREM (fitted from the structure)",
        "FREM (coupled, fitted from the structure)",
    ):
        assert f"**{label}**" in body or label in body
