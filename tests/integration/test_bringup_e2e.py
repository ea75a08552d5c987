"""End to end: bring-up on the simulated rig -> bag with every topic -> replay validates the model.

The simulated rig's load cell and the virtual camera are driven by the same FREM plant (the scene's
chain against the scene's load-cell plane), so the replay's comparison is against an independent
measurement path: serial protocol -> driver calibration -> DaqSample for the force, and rendered
pixels -> marker detection -> homography -> angles for the tracker.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from source_trees import SOURCE_PACKAGES

pytestmark = [pytest.mark.ros, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]

EVERY_TOPIC = {
    "/finray/daq",
    "/finray/motor/joint_states",
    "/finray/load_cell/wrench",
    "/finray/tracker/markers",
    "/finray/tracker/joint_states",
    "/finray/model/estimate",
    "/finray/model/joint_states",
    "/finray/model/contact_wrench",
    "/diagnostics",
}


@pytest.fixture(scope="module", params=["sqlite3", "mcap"])
def recorded(request, tmp_path_factory):
    """One bring-up run per storage plugin, then the replay on its bag."""
    storage = request.param
    tmp = tmp_path_factory.mktemp(f"bringup_{storage}")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(ROOT / "src" / p) for p in SOURCE_PACKAGES] + [env.get("PYTHONPATH", "")]
    )
    bag = tmp / "bag"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "finray_bringup.bringup",
            "--duration",
            "9",
            "--record",
            str(bag),
            "--storage",
            storage,
            "--run-dir",
            str(tmp / "run"),
            "--seed",
            "3",
            "--plant",
            "frem",  # the estimate is checked against the truth it shares the model with
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    logs = "\n".join(
        f"--- {p.name}\n{p.read_text()[-3000:]}"
        for p in sorted((tmp / "run" / "logs").glob("*.log"))
    )
    assert run.returncode == 0, run.stderr + logs
    replay = subprocess.run(
        [
            sys.executable,
            "-m",
            "finray_model.replay.cli",
            str(bag),
            "--scene",
            "load_cell_test",
            "--out",
            str(tmp / "report"),
            "--no-progress",
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
        check=False,
    )
    assert replay.returncode == 0, replay.stdout + replay.stderr
    return (
        storage,
        bag,
        json.loads((tmp / "report" / "summary.json").read_text()),
        run.stderr + logs,
    )


def test_bag_has_every_suite_topic(recorded):
    storage, _bag, summary, _ = recorded
    assert summary["bag"]["storage"] == storage
    counts = {t: v["count"] for t, v in summary["bag"]["topics"].items()}
    missing = EVERY_TOPIC - {t for t, n in counts.items() if n > 0}
    assert not missing, f"topics missing from the {storage} bag: {missing}; counts {counts}"
    # 1 kHz DAQ for several seconds, one estimate per DAQ sample (the model starts before and stops
    # after the board's stream, so every recorded sample has its estimate, up to DDS losses)
    assert counts["/finray/daq"] > 3000
    assert counts["/finray/model/estimate"] >= 0.97 * counts["/finray/daq"]


def test_sensorless_force_matches_the_simulated_load_cell_within_5_percent(recorded):
    _, _, summary, logs = recorded
    run = summary["runs"]["quasi_static/sensorless"]
    force = run["force"]
    assert force["samples"] > 50
    # the scripted experiment holds 0.4944 N m: the cell then reads ~4 N (docs/frem.md)
    assert force["peak_measured"] > 3.0, logs
    assert abs(force["peak_estimated"] - force["peak_measured"]) <= 0.05 * force["peak_measured"]
    assert force["rmse"] <= 0.05 * force["range"]


def test_predicted_angles_match_the_tracker_within_0_01_rad(recorded):
    _, _, summary, _ = recorded
    run = summary["runs"]["quasi_static/sensorless"]
    assert run["table_vi"]["frames"] > 10
    assert max(run["table_vi"]["abs_error"]) <= 0.01
    assert run["angles"]["rms"] <= 0.01
    # the tracker really measured a bent finger (the comparison is not between zeros)
    assert max(abs(x) for x in run["table_vi"]["measured"]) > 0.1
