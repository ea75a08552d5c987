"""Configuration of the simulated rig: the board, its sensors and motor, the faults it injects.

SI units; the defaults match finray_driver's config/calibration.yaml. docs/architecture.md and
the finray_sim README say how the pieces fit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from finray_driver import protocol as P

from .errors import SimError

__all__ = ["FaultConfig", "G", "SimConfig"]

#: Standard gravity [m/s^2] (calibration fixture weights).
G = 9.80665


@dataclass
class FaultConfig:
    """Faults the simulated board injects (all off by default); each is counted in SimStats.

    Attributes:
        garbage_prob: per frame, probability of a burst of random bytes (never '$') before it.
        garbage_max: longest burst [bytes].
        drop_prob: per frame, probability that it is not sent (its sequence number is used up).
        bad_checksum_prob: per frame, probability of a wrong checksum.
        reset_rate: spontaneous board resets per second (Poisson); each sends a banner.
        disconnect_period: unplug the pty every this many seconds (0: never) ...
        disconnect_duration: ... for this long, then plug it back in.
    """

    garbage_prob: float = 0.0
    garbage_max: int = 16
    drop_prob: float = 0.0
    bad_checksum_prob: float = 0.0
    reset_rate: float = 0.0
    disconnect_period: float = 0.0
    disconnect_duration: float = 0.5

    def __post_init__(self) -> None:
        for name in ("garbage_prob", "drop_prob", "bad_checksum_prob"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise SimError(f"fault {name} must be a probability in [0, 1], got {v}")
        if (
            self.garbage_max < 1
            or self.reset_rate < 0
            or self.disconnect_period < 0
            or self.disconnect_duration < 0
        ):
            raise SimError(f"bad fault settings: {self}")


@dataclass
class SimConfig:
    """Parameters of the simulated rig (SI units; defaults match config/calibration.yaml).

    Motor: ``torque_constant`` K_t [N m/A], ``stall_torque`` at duty 1 [N m],
    ``motor_time_constant`` [s], ``current_bias`` INA219 offset [A] (so the fitted torque offset
    is -K_t * bias), ``current_noise`` RMS [A].  INA219: ``shunt_ohms``, ``supply_voltage`` [V],
    ``supply_resistance`` [ohm], ``bus_noise`` [V].  Load cell: ``load_cell_scale`` [N/count],
    ``load_cell_offset`` [counts], ``load_cell_noise`` [counts RMS], ``hx711_rate`` [Hz] (10 or
    80).  Encoder: ``counts_per_rev``.  Board: ``rate_hz`` at boot, ``boot_delay`` (bootloader
    time after a reset) [s], ``watchdog_ms``, ``clock_skew_ppm`` (resonator error),
    ``reset_on_open`` (treat the host's open/flush as a DTR reset).  Finger: ``plant``
    ("structure", the default "auto": the structural finger ``scene``'s ``structure:`` block
    names, its table cached under ``cache_dir`` (None: the default, finray_sim.structure_cache);
    "frem": the FREM equilibrium with ``contact_link``/``contact_offset`` (where the load cell
    touches) and ``cell_gap`` [m]), ``relaxation_time`` (None: the plant's, c1/k1).
    ``tx_buffer``: bytes the "USB bridge" holds while the host does not read (beyond: frames
    lost, counted).
    """

    rate_hz: int = 1000
    torque_constant: float = 0.35
    stall_torque: float = 0.6
    motor_time_constant: float = 0.002
    current_bias: float = 0.0
    current_noise: float = 0.003
    shunt_ohms: float = 0.1
    supply_voltage: float = 12.0
    supply_resistance: float = 0.5
    bus_noise: float = 0.005
    load_cell_scale: float = 4.5e-5
    load_cell_offset: int = 8421
    load_cell_noise: float = 40.0
    hx711_rate: float = 80.0
    counts_per_rev: int = 4480
    boot_delay: float = 0.3
    watchdog_ms: int = 250
    clock_skew_ppm: float = 150.0
    reset_on_open: bool = True
    plant: str = "auto"
    scene: str = "load_cell_test"
    cache_dir: str | None = None
    contact_link: int = 5
    contact_offset: float = 0.005
    cell_gap: float = 0.0
    relaxation_time: float | None = None
    tx_buffer: int = 4096
    firmware: str = "0.1.0-sim"
    seed: int | None = None
    faults: FaultConfig = field(default_factory=FaultConfig)

    def __post_init__(self) -> None:
        if not P.MIN_RATE_HZ <= self.rate_hz <= P.MAX_RATE_HZ:
            raise SimError(
                f"rate_hz must be in {P.MIN_RATE_HZ}..{P.MAX_RATE_HZ}, got {self.rate_hz}"
            )
        for name in (
            "torque_constant",
            "stall_torque",
            "shunt_ohms",
            "load_cell_scale",
            "hx711_rate",
            "counts_per_rev",
        ):
            if not getattr(self, name) > 0:
                raise SimError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in (
            "motor_time_constant",
            "current_noise",
            "bus_noise",
            "load_cell_noise",
            "boot_delay",
            "cell_gap",
        ):
            if not getattr(self, name) >= 0:
                raise SimError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.plant not in ("auto", "frem", "structure"):
            raise SimError(f"plant must be 'frem', 'structure' or 'auto', got {self.plant!r}")

    @property
    def torque_offset(self) -> float:
        """The torque offset a correct calibration finds: -K_t * current_bias [N m]."""
        return -self.torque_constant * self.current_bias
