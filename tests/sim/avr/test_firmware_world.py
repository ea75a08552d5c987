"""The finger plant around the real firmware: the duty the host commands reaches the simulated
motor through the PWM pin, and the current, load and angle come back through the firmware."""

from __future__ import annotations

import math

import pytest

from finray_driver import protocol as P
from finray_driver.calibration import default_calibration_path, load_calibration
from finray_sim.avr.world import AvrWorld
from finray_sim.config import SimConfig
from finray_sim.plants import make_plant

pytestmark = pytest.mark.slow


def test_commanded_duty_comes_back_as_current_force_and_angle(board, harness):
    config = SimConfig()
    plant = make_plant(config)
    world = AvrWorld(harness, config, plant).start()
    try:
        cal = load_calibration(default_calibration_path())
        board.command("M", 5000)
        last_keep = board.samples(1)[0].device_time_us
        settled = None
        while settled is None:  # keepalive every 100 ms of device time
            s = board.samples(1)[0]
            if s.device_time_us - last_keep >= 100_000:
                last_keep = s.device_time_us
                board.link.write(P.encode_command("M", 1, 5000))
            if s.device_time_us > 1_500_000 and s.load_cell_fresh:
                settled = s  # > 10 relaxation times after the command
        m = cal.convert_sample(settled)
        torque = 0.5 * config.stall_torque
        _, force = plant.solve(torque)
        assert not settled.flags & (P.FLAG_WATCHDOG_STOP | P.FLAG_INA219_FAULT)
        assert m.current == pytest.approx(torque / config.torque_constant, abs=2e-4)
        assert m.load_cell_force == pytest.approx(force, rel=0.01, abs=1e-3)
        assert m.encoder_angle == pytest.approx(
            plant.shaft_angle, abs=2 * math.pi / cal.counts_per_rev
        )
        assert world.failures == 0
    finally:
        world.stop()
