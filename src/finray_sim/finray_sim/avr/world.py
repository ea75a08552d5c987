"""The finger around the simulated MCU: motor PWM in, current, load and encoder out.

``AvrWorld`` closes the loop between the firmware's motor output and its sensors, in device
time: it reads the PWM duty back from the harness, drives the motor torque (first-order lag,
``motor_time_constant``) and the finger (lag c1/k1, as the Python rig does) through a plant's
quasi-static equilibrium, and writes the INA219 shunt and bus registers, the HX711 result and
the encoder position the sensors would show.  Constants come from the Python rig's ``SimConfig``
(the defaults match config/calibration.yaml), so the driver's default calibration fits both.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from .harness import F_CPU, AvrHarness

__all__ = ["AvrWorld", "WorldState"]


@dataclass(frozen=True)
class WorldState:
    """True values at device time ``t`` [s]: joint angles [rad], load force [N], torque [N m]."""

    t: float
    theta: np.ndarray
    load_force: float
    motor_torque: float
    duty: float


class AvrWorld:
    """Steps ``plant`` from the harness's PWM and writes its sensor values; a thread.

    Args:
        harness: the running harness.
        config: a ``SimConfig`` (motor, INA219, load cell, encoder constants).
        plant: a :class:`finray_sim.plants.Plant` (``solve``, ``n``, ``shaft_angle``,
            ``relaxation_time``).
        period: wall-clock period of the update loop [s].
    """

    def __init__(
        self, harness: AvrHarness, config: Any, plant: Any, *, period: float = 0.005
    ) -> None:
        self.harness = harness
        self.config = config
        self.plant = plant
        self.period = period
        relax = config.relaxation_time
        self._relax = float(plant.relaxation_time if relax is None else relax)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._tau_motor = 0.0
        self._tau_finger = 0.0
        self._t_cycles: int | None = None
        self._state = WorldState(0.0, np.zeros(plant.n), 0.0, 0.0, 0.0)
        self.failures = 0

    def start(self) -> AvrWorld:
        self._thread = threading.Thread(target=self._run, name="finray-avr-world", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)

    def state(self) -> WorldState:
        with self._lock:
            return self._state

    def step(self) -> WorldState:
        """One update: read the duty and the device clock, advance, write the sensors."""
        cfg = self.config
        now = self.harness.device_time().total_cycles
        duty = self.harness.pwm().duty / 10_000
        dt = 0.0 if self._t_cycles is None else (now - self._t_cycles) / F_CPU
        self._t_cycles = now
        target = duty * cfg.stall_torque
        a_m = -math.expm1(-dt / cfg.motor_time_constant) if cfg.motor_time_constant > 0 else 1.0
        self._tau_motor += (target - self._tau_motor) * a_m
        a_f = -math.expm1(-dt / self._relax) if self._relax > 0 else 1.0
        self._tau_finger += (self._tau_motor - self._tau_finger) * a_f
        theta, force = self.plant.solve(self._tau_finger)
        current = self._tau_motor / cfg.torque_constant + cfg.current_bias
        h = self.harness
        h.set_shunt(current * cfg.shunt_ohms / 1e-5)
        h.set_bus_mv(1000 * (cfg.supply_voltage - cfg.supply_resistance * abs(current)))
        raw = cfg.load_cell_offset + force / cfg.load_cell_scale
        h.set_load(min(max(round(raw), -(1 << 23)), (1 << 23) - 1))
        h.set_encoder(round(float(self.plant.shaft_angle) * cfg.counts_per_rev / (2 * math.pi)))
        state = WorldState(
            now / F_CPU, np.asarray(theta, dtype=float), float(force), self._tau_motor, duty
        )
        with self._lock:
            self._state = state
        return state

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            if not self.harness.running:
                return
            try:
                self.step()
            except Exception:  # noqa: BLE001 - the harness went away: the CLI reports its exit
                self.failures += 1
                if not self.harness.running:
                    return
