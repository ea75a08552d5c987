"""Simulated rig: a pseudo-terminal that speaks exactly the DAQ firmware's protocol.

The embedded default when no hardware is attached (``finray-simrig``), and the rig the tests,
the benchmark and the bring-up use.  Pure Python, no rclpy; pieces (PyElastica style):

- a *plant*: commanded motor torque -> finger state -> load-cell force.  ``FremPlant`` is the
  FREM quasi-static equilibrium of ``finray_model.frem`` (the finger of Table III/V against a
  plane load cell at link 5, Fig. 8), driven by the motor torque through a first-order lag of
  time constant c1/k1 (the viscous joint relaxation of eq. 17, lumped); ``LinearChainPlant`` is a
  small-angle fallback built from ``frem.chain.Chain`` alone.  In the *calibration fixture* the
  finger is replaced by Fig. 9's lever: the motor holds a known mass on a lever arm, and known
  masses sit on the load cell.
- ``SimBoard``: the firmware, time-driven and deterministic (seeded): sample scheduling at the
  commanded rate, INA219/HX711/encoder models with noise, quantisation and the HX711's own
  conversion rate, device clock skew, banner on reset, command decoding with acks, the
  host-silence watchdog, tare, and fault injection (garbage, dropped frames, bad checksums,
  spontaneous resets).
- ``SimRig``: serves ``SimBoard`` on a pty from one thread at the configured rate, behind a
  stable symlink that it removes and recreates for unplug/replug; the input flush pyserial does
  on opening a port is taken as the DTR reset edge (the pty's packet mode reports it), so the
  host sees a reset and a banner exactly as with the board.  ``state()`` gives the true joint
  angles, forces and torque (thread-safe) for a virtual camera and for tests.

The simulated motor is open-loop like the real board: duty d in [-1, 1] gives the torque
d * stall_torque (a locked DC motor's current, hence torque, follows the PWM-averaged voltage),
reached with the motor's electrical/mechanical time constant; the current the INA219 measures is
torque / torque_constant + bias + noise.
"""
from __future__ import annotations

import argparse
import fcntl
import math
import os
import select
import signal
import struct
import sys
import tempfile
import termios
import threading
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from . import protocol as P
from .errors import DriverError

__all__ = [
    "FaultConfig", "SimConfig", "PhysicalState", "RigState", "SimStats", "Plant", "FremPlant",
    "LinearChainPlant", "make_plant", "ExperimentProfile", "SimBoard", "SimRig", "main",
]

G = 9.80665


# ------------------------------------------------------------------------------ config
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
                raise DriverError(f"fault {name} must be a probability in [0, 1], got {v}")
        if self.garbage_max < 1 or self.reset_rate < 0 or self.disconnect_period < 0 or self.disconnect_duration < 0:
            raise DriverError(f"bad fault settings: {self}")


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
    ``reset_on_open`` (treat the host's open/flush as a DTR reset).  Finger: ``plant`` ("frem",
    "linear" or "auto"), ``contact_link``/``contact_offset`` (where the load cell touches) and
    ``cell_gap`` [m], ``relaxation_time`` (None: c1/k1).  ``tx_buffer``: bytes the "USB bridge"
    holds while the host does not read (beyond: frames lost, counted).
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
            raise DriverError(f"rate_hz must be in {P.MIN_RATE_HZ}..{P.MAX_RATE_HZ}, got {self.rate_hz}")
        for name in ("torque_constant", "stall_torque", "shunt_ohms", "load_cell_scale", "hx711_rate",
                     "counts_per_rev"):
            if not getattr(self, name) > 0:
                raise DriverError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("motor_time_constant", "current_noise", "bus_noise", "load_cell_noise", "boot_delay",
                     "cell_gap"):
            if not getattr(self, name) >= 0:
                raise DriverError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.plant not in ("auto", "frem", "linear"):
            raise DriverError(f"plant must be 'auto', 'frem' or 'linear', got {self.plant!r}")

    @property
    def torque_offset(self) -> float:
        """The torque offset a correct calibration finds: -K_t * current_bias [N m]."""
        return -self.torque_constant * self.current_bias


# ------------------------------------------------------------------------------ plants
@dataclass(frozen=True)
class PhysicalState:
    """What the sensors see at one instant (true values)."""

    motor_torque: float        # [N m]
    current: float             # true motor current [A]
    load_force: float          # force on the load cell [N], >= 0 (compression)
    shaft_angle: float         # encoder shaft = theta_1 [rad]


class Plant(Protocol):
    """Finger model: equilibrium state for a motor torque."""

    name: str
    n: int

    def solve(self, torque: float) -> tuple[np.ndarray, float]:
        """Joint angles theta (N,) [rad] and load-cell force [N] for the motor torque [N m]."""


class FremPlant:
    """FREM quasi-static equilibrium (finray_model.frem.statics) against a plane load cell.

    The cell's face is the plane through the contact point of the straight finger (plus
    ``gap`` in +y), normal (0, -1): a positive motor torque presses link ``link`` onto it
    (paper section II.C, eq. 26: the cell pushes the finger in -y).
    """

    name = "frem"

    def __init__(self, chain=None, *, link: int = 5, offset: float = 0.005, gap: float = 0.0) -> None:
        from finray_model.frem import Chain, MotorTorque, PlaneContact, StaticProblem

        self.chain = chain if chain is not None else Chain.paper()
        self.n = self.chain.n
        x0 = self.chain.point_on_link(np.zeros(self.n), link, offset)
        self.problem = StaticProblem(self.chain, [MotorTorque(0.0),
                                                  PlaneContact(link, offset, (x0[0], x0[1] + gap), (0.0, -1.0))])
        self._last = self.problem.solve(0.0)
        self.failures = 0

    def solve(self, torque: float) -> tuple[np.ndarray, float]:
        res = self.problem.solve(float(torque), warm_start=self._last)
        if not res.success:
            res = self.problem.solve(float(torque))
        if res.success:
            self._last = res
        else:
            self.failures += 1
        return self._last.theta.copy(), float(self._last.multipliers[0])


class LinearChainPlant:
    """Small-angle fallback plant from ``Chain`` only: linearised statics, rigid load cell.

    K theta = tau e_1 - J_y^T F with J_y the y row of the point Jacobian (eq. 23) at theta = 0;
    F = max(0, (J_y K^-1 e_1 tau - gap) / (J_y K^-1 J_y^T)) (the cell is rigid).  Joints beyond
    the contact link carry no load and stay at rest.
    """

    name = "linear"

    def __init__(self, chain=None, *, link: int = 5, offset: float = 0.005, gap: float = 0.0) -> None:
        from finray_model.frem.chain import Chain

        self.chain = chain if chain is not None else Chain.paper()
        self.n = self.chain.n
        jy = self.chain.point_jacobian(np.zeros(self.n), link, offset)[1]
        k = self.chain.stiffness
        loaded = np.arange(self.n) < link
        if np.any(k[loaded] <= 0):
            raise DriverError("linear plant needs positive stiffness on every joint up to the contact link")
        self._kinv = np.where(loaded, 1.0 / np.where(k > 0, k, 1.0), 0.0)
        self._jy = jy
        self._free = jy[0] * self._kinv[0]        # contact y per unit torque, free finger
        self._compliance = float(np.sum(jy ** 2 * self._kinv))
        self.gap = gap

    def solve(self, torque: float) -> tuple[np.ndarray, float]:
        theta = np.zeros(self.n)
        theta[0] = torque * self._kinv[0]
        force = max(0.0, (self._free * torque - self.gap) / self._compliance)
        theta -= self._kinv * self._jy * force
        return theta, force


def make_plant(config: SimConfig) -> Plant:
    """The plant ``config.plant`` names ("auto": FREM if finray_model.frem.statics imports)."""
    kw = dict(link=config.contact_link, offset=config.contact_offset, gap=config.cell_gap)
    if config.plant in ("auto", "frem"):
        try:
            return FremPlant(**kw)
        except ImportError:
            if config.plant == "frem":
                raise DriverError("plant 'frem' needs finray_model.frem.statics (not importable)") from None
    return LinearChainPlant(**kw)


# ------------------------------------------------------------------------- experiment
@dataclass(frozen=True)
class ExperimentProfile:
    """Piecewise-linear motor torque programme: (time [s], torque [N m]) knots, held after the end.

    ``paper()`` is the paper's test (section III.B): rest, ramp to 0.4944 N m, hold, ramp back.
    """

    times: tuple[float, ...]
    torques: tuple[float, ...]

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        if t.size < 2 or t.size != len(self.torques) or t[0] != 0 or np.any(np.diff(t) < 0):
            raise DriverError("experiment profile needs >= 2 knots, matching lengths, times from 0, non-decreasing")
        if not np.all(np.isfinite(self.torques)):
            raise DriverError("experiment torques must be finite")

    @classmethod
    def paper(cls, peak: float = 0.4944, rest: float = 1.0, ramp: float = 2.0, hold: float = 3.0) -> "ExperimentProfile":
        """Rest, ramp up to ``peak``, hold, ramp down, rest (the paper's 0.4944 N m test)."""
        t = np.cumsum([0.0, rest, ramp, hold, ramp, rest])
        return cls(tuple(t), (0.0, 0.0, peak, peak, 0.0, 0.0))

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def torque(self, t: float) -> float:
        """Torque at ``t`` seconds from the start [N m]."""
        return float(np.interp(t, self.times, self.torques))

    def duty(self, t: float, stall_torque: float) -> float:
        """Open-loop duty in [-1, 1] giving ``torque(t)`` on a motor of ``stall_torque``."""
        return max(-1.0, min(1.0, self.torque(t) / stall_torque))


# ------------------------------------------------------------------------------ board
@dataclass
class SimStats:
    """What the simulated board did and injected (compare with the host parser's counters)."""

    frames_generated: int = 0
    frames_sent: int = 0
    banners_sent: int = 0
    acks_sent: int = 0
    naks_sent: int = 0
    dropped_injected: int = 0
    bad_checksums_injected: int = 0
    garbage_bytes_injected: int = 0
    garbage_bursts: int = 0
    resets_injected: int = 0
    host_resets: int = 0
    overflow_frames: int = 0
    overruns: int = 0
    watchdog_stops: int = 0
    unplugs: int = 0
    plant_failures: int = 0
    commands: dict = field(default_factory=dict)


class SimBoard:
    """The firmware, simulated: deterministic given the seed and the times it is called with.

    Args:
        config: rig parameters.
        physics: ``physics(t, duty) -> PhysicalState`` at sample time ``t`` [s] for the duty in
            force (the rig steps its plant there).
    """

    def __init__(self, config: SimConfig, physics: Callable[[float, float], PhysicalState]) -> None:
        self.config = config
        self.physics = physics
        self.rng = np.random.default_rng(config.seed)
        self.decoder = P.CommandDecoder()
        self.stats = SimStats()
        self.powered = False
        self.experiment: ExperimentProfile | None = None
        self._exp_t0 = 0.0
        self.command_log: list[tuple[float, P.Command]] = []
        self.reset(0.0, P.RESET_POWER_ON, count=False)
        self.powered = False

    # -- lifecycle
    def power_on(self, t: float) -> None:
        """Plug in: a power-on reset."""
        self.reset(t, P.RESET_POWER_ON, count=False)

    def power_off(self) -> None:
        self.powered = False

    def reset(self, t: float, cause: int, *, count: bool = True) -> None:
        """Reset the board at time ``t`` (bootloader, then banner after ``boot_delay``)."""
        self.powered = True
        self.cause = cause
        self.boot_until = t + self.config.boot_delay
        self.booted = False
        self.seq = 0
        self.rate = self.config.rate_hz
        self.duty_raw = 0
        self.saturated = False
        self.watchdog_tripped = False
        self.tare_offset = 0
        self.tare_pending: tuple[int, int, list[int]] | None = None
        self.encoder_zero = 0
        self.last_command_t = t
        self.t_boot = self.boot_until
        self.next_due = self.boot_until
        self.next_conv = self.boot_until + self.rng.uniform(0.0, 1.0 / self.config.hx711_rate)
        self.load_raw = 0
        self.last_conv_t = self.boot_until
        self.decoder = P.CommandDecoder()
        self.experiment = None
        self._pending_reply: bytes | None = None
        self._last_tick: float | None = None
        if count:
            self.stats.resets_injected += cause in (P.RESET_WATCHDOG, P.RESET_BROWN_OUT)
            self.stats.host_resets += cause == P.RESET_EXTERNAL

    @property
    def duty(self) -> float:
        """Duty in force [-1, 1]."""
        return self.duty_raw / P.DUTY_FULL_SCALE

    def start_experiment(self, t: float, profile: ExperimentProfile) -> None:
        """Follow ``profile`` from ``t`` (host motor commands ignored, watchdog off, until it ends)."""
        self.experiment = profile
        self._exp_t0 = t

    @property
    def experiment_active(self) -> bool:
        return self.experiment is not None

    def device_time_us(self, t: float) -> int:
        """micros() at sim time ``t`` (skewed clock, 32-bit)."""
        return int((t - self.t_boot) * (1.0 + self.config.clock_skew_ppm * 1e-6) * 1e6) % (1 << 32)

    # -- host -> board
    def receive(self, data: bytes, t: float) -> bytes:
        """Bytes from the host; returns the replies to send."""
        if not self.powered or not self.booted:
            return b""  # the bootloader swallows them
        out = bytearray()
        for cmd in self.decoder.feed(data):
            if isinstance(cmd, P.CommandError):
                out += P.encode_nak(cmd.cmd_id, cmd.kind, cmd.code)
                self.stats.naks_sent += 1
                continue
            self.command_log.append((t, cmd))
            self.stats.commands[cmd.kind] = self.stats.commands.get(cmd.kind, 0) + 1
            self.last_command_t = t
            self.watchdog_tripped = False
            reply = self._execute(cmd, t)
            if reply is not None:
                out += reply
        return bytes(out)

    def _execute(self, cmd: P.Command, t: float) -> bytes | None:
        k = cmd.kind
        ack = self.stats
        if k == "P":
            value = P.PROTOCOL_VERSION
        elif k == "R":
            self.rate = int(cmd.arg)
            self.next_due = t
            value = self.rate
        elif k == "T":
            if self.tare_pending is not None:
                self.stats.naks_sent += 1
                return P.encode_nak(cmd.cmd_id, k, P.NAK_BUSY)
            self.tare_pending = (cmd.cmd_id, int(cmd.arg), [])
            return None  # acknowledged when the conversions are in
        elif k == "E":
            self.encoder_zero += self._encoder_raw(t)
            value = 0
        elif k == "M":
            raw = int(cmd.arg)
            clipped = max(-P.DUTY_FULL_SCALE, min(P.DUTY_FULL_SCALE, raw))
            self.saturated = clipped != raw
            if self.experiment is None:
                self.duty_raw = clipped
            value = self.duty_raw
        elif k == "X":
            if self.experiment is None:
                self.duty_raw = 0
            self.saturated = False
            value = 0
        else:  # pragma: no cover - CommandDecoder only passes known commands
            return None
        ack.acks_sent += 1
        return P.encode_ack(cmd.cmd_id, k, value)

    def _encoder_raw(self, t: float) -> int:
        phys = self.physics(t, self.duty)
        return int(round(phys.shaft_angle * self.config.counts_per_rev / (2 * math.pi)))

    # -- board -> host
    def tick(self, t: float) -> bytes:
        """Advance to sim time ``t``; return the bytes the board sent meanwhile."""
        if not self.powered:
            return b""
        cfg = self.config
        out = bytearray()
        if cfg.faults.reset_rate > 0 and self.booted:
            dt = 0.0 if self._last_tick is None else max(0.0, t - self._last_tick)
            if self.rng.random() < -math.expm1(-cfg.faults.reset_rate * dt):
                self.reset(t, P.RESET_WATCHDOG)
        self._last_tick = t
        if not self.booted:
            if t < self.boot_until:
                return b""
            self.booted = True
            out += P.encode_banner(P.Banner(P.PROTOCOL_VERSION, cfg.firmware, self.rate, cfg.watchdog_ms, self.cause))
            self.stats.banners_sent += 1
        if t - self.next_due > 0.05:  # the loop stalled: skip, as the firmware does
            self.stats.overruns += 1
            self.next_due = t
        while self.next_due <= t:
            out += self._sample(self.next_due)
            self.next_due += 1.0 / self.rate
        return bytes(out)

    def _sample(self, ts: float) -> bytes:
        cfg, rng, st = self.config, self.rng, self.stats
        # experiment programme / watchdog
        if self.experiment is not None:
            te = ts - self._exp_t0
            self.duty_raw = P.duty_to_raw(self.experiment.duty(te, cfg.stall_torque))
            self.last_command_t = ts
            if te > self.experiment.duration:
                self.experiment = None
                self.duty_raw = 0
        elif ts - self.last_command_t > cfg.watchdog_ms * 1e-3 and not self.watchdog_tripped:
            self.watchdog_tripped = True
            if self.duty_raw != 0:
                st.watchdog_stops += 1
            self.duty_raw = 0
        phys = self.physics(ts, self.duty)
        # HX711: a new conversion at its own rate
        fresh = False
        if ts >= self.next_conv:
            raw = cfg.load_cell_offset + phys.load_force / cfg.load_cell_scale + rng.normal(0.0, cfg.load_cell_noise)
            raw = int(min(max(round(raw), -(1 << 23)), (1 << 23) - 1))
            self.next_conv += 1.0 / cfg.hx711_rate
            if self.next_conv < ts:
                self.next_conv = ts + 1.0 / cfg.hx711_rate
            self.last_conv_t = ts
            fresh = True
            if self.tare_pending is not None:
                cid, n, vals = self.tare_pending
                vals.append(raw)
                if len(vals) >= n:
                    self.tare_offset = int(round(sum(vals) / len(vals)))
                    self.tare_pending = None
                    self._pending_reply = P.encode_ack(cid, "T", self.tare_offset)
                    st.acks_sent += 1
            self.load_raw = raw
        stale = ts - self.last_conv_t > 0.2
        current = phys.current + cfg.current_bias + rng.normal(0.0, cfg.current_noise)
        shunt = int(min(max(round(current * cfg.shunt_ohms / 1e-5), -P.SHUNT_RAW_MAX), P.SHUNT_RAW_MAX))
        vbus = cfg.supply_voltage - cfg.supply_resistance * abs(phys.current) + rng.normal(0.0, cfg.bus_noise)
        bus = int(min(max(round(vbus / 0.004) * 4, 0), P.BUS_MV_MAX))
        enc = int(round(phys.shaft_angle * cfg.counts_per_rev / (2 * math.pi))) - self.encoder_zero
        flags = ((P.FLAG_LOAD_CELL_FRESH if fresh else 0) | (P.FLAG_LOAD_CELL_STALE if stale else 0)
                 | (P.FLAG_WATCHDOG_STOP if self.watchdog_tripped else 0)
                 | (P.FLAG_MOTOR_SATURATED if self.saturated else 0))
        sample = P.Sample(self.seq, self.device_time_us(ts), shunt, bus, self.load_raw - self.tare_offset,
                          enc, self.duty_raw, flags)
        self.seq = (self.seq + 1) % (1 << 32)
        st.frames_generated += 1
        out = bytearray()
        reply = self._pending_reply
        if reply:
            out += reply
            self._pending_reply = None
        f = cfg.faults
        if f.garbage_prob and rng.random() < f.garbage_prob:
            n = int(rng.integers(1, f.garbage_max + 1))
            junk = rng.integers(0, 255, n, dtype=np.uint8)
            junk[junk >= 0x24] += 1          # any byte but '$' (0x24)
            out += junk.tobytes()
            st.garbage_bytes_injected += n
            st.garbage_bursts += 1
        if f.drop_prob and rng.random() < f.drop_prob:
            st.dropped_injected += 1
            return bytes(out)
        bad = bool(f.bad_checksum_prob and rng.random() < f.bad_checksum_prob)
        st.bad_checksums_injected += bad
        out += P.encode_sample(sample, bad_checksum=bad)
        st.frames_sent += 1
        return bytes(out)


# ------------------------------------------------------------------------------ the rig
@dataclass(frozen=True)
class RigState:
    """A snapshot of the simulated rig (true values, for a virtual camera and tests).

    Attributes:
        t: seconds since the rig started.
        theta: relative joint angles theta_1..theta_N [rad] (zeros in the calibration fixture).
        load_force: force on the load cell [N]; motor_torque [N m]; current: true current [A].
        duty: duty in force; seq: next sequence number; connected: the pty exists;
        booting: the board is in its bootloader; experiment_active; fixture: "finger" or
        "calibration"; plant: the plant's name.
    """

    t: float
    theta: np.ndarray
    load_force: float
    motor_torque: float
    current: float
    duty: float
    seq: int
    connected: bool
    booting: bool
    experiment_active: bool
    fixture: str
    plant: str


class SimRig:
    """The simulated rig on a pseudo-terminal, served from a thread.  Context manager.

    Args:
        config: rig parameters (SimConfig defaults if None).
        link: stable path of a symlink to the pty (created/replaced; removed on unplug).  None:
            a fresh temporary directory's ``tty``.
        plant: a plant instance (default: ``make_plant(config)``).
    """

    def __init__(self, config: SimConfig | None = None, *, link: str | os.PathLike | None = None,
                 plant: Plant | None = None) -> None:
        self.config = config or SimConfig()
        if link is None:
            self._tmpdir = tempfile.mkdtemp(prefix="finray-simrig-")
            link = os.path.join(self._tmpdir, "tty")
        else:
            self._tmpdir = None
        self.link = Path(link)
        self.plant = plant or make_plant(self.config)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master: int | None = None
        self._slave: int | None = None
        self._pending = bytearray()
        self._t0 = time.perf_counter()
        self._fixture = "finger"
        self._lever_mass = 0.0
        self._lever_arm = 0.1
        self._cell_mass = 0.0
        self._tau_motor = 0.0
        self._tau_finger = 0.0
        self._t_phys = 0.0
        self._theta = np.zeros(self.plant.n)
        self._force = 0.0
        relax = self.config.relaxation_time
        if relax is None:
            chain = getattr(self.plant, "chain", None)
            relax = float(chain.damping[0] / chain.stiffness[0]) if chain is not None and chain.stiffness[0] > 0 else 0.0
        self._relax = relax
        self.board = SimBoard(self.config, self._physics)
        self._next_unplug = None
        self._replug_at = None
        #: set to a dict to record {seq: time.time_ns()} when each frame was handed to the pty (benchmarks)
        self.write_times: dict[int, int] | None = None

    # -- physics (called by the board under the lock)
    def _physics(self, t: float, duty: float) -> PhysicalState:
        cfg = self.config
        if self._fixture == "calibration":
            torque = self._lever_mass * G * self._lever_arm
            return PhysicalState(torque, torque / cfg.torque_constant, self._cell_mass * G, 0.0)
        dt = t - self._t_phys
        if dt > 0:
            target = duty * cfg.stall_torque
            a_m = -math.expm1(-dt / cfg.motor_time_constant) if cfg.motor_time_constant > 0 else 1.0
            self._tau_motor += (target - self._tau_motor) * a_m
            a_f = -math.expm1(-dt / self._relax) if self._relax > 0 else 1.0
            self._tau_finger += (self._tau_motor - self._tau_finger) * a_f
            self._theta, self._force = self.plant.solve(self._tau_finger)
            self._t_phys = t
        return PhysicalState(self._tau_motor, self._tau_motor / cfg.torque_constant, self._force,
                             float(self._theta[0]))

    # -- public API
    @property
    def port(self) -> str:
        """The path the host opens (the stable symlink)."""
        return str(self.link)

    def now(self) -> float:
        """Rig time [s]."""
        return time.perf_counter() - self._t0

    def state(self) -> RigState:
        """Thread-safe snapshot of the true rig state."""
        with self._lock:
            b = self.board
            calib = self._fixture == "calibration"
            torque = self._lever_mass * G * self._lever_arm if calib else self._tau_motor
            return RigState(self.now(), np.zeros(self.plant.n) if calib else self._theta.copy(),
                            self._cell_mass * G if calib else self._force, torque,
                            torque / self.config.torque_constant, b.duty, b.seq, self._master is not None,
                            b.powered and not b.booted, b.experiment_active, self._fixture, self.plant.name)

    @property
    def stats(self) -> SimStats:
        return self.board.stats

    def command_log(self) -> list[tuple[float, P.Command]]:
        """(rig time, command) of every valid host command so far."""
        with self._lock:
            return list(self.board.command_log)

    def set_fixture(self, fixture: str, *, lever_mass: float = 0.0, lever_arm: float = 0.1,
                    cell_mass: float = 0.0) -> None:
        """"finger" (FREM plant) or "calibration" (Fig. 9 lever with ``lever_mass`` [kg] at
        ``lever_arm`` [m], held by the motor; ``cell_mass`` [kg] on the load cell)."""
        if fixture not in ("finger", "calibration"):
            raise DriverError(f"fixture must be 'finger' or 'calibration', got {fixture!r}")
        if lever_mass < 0 or lever_arm <= 0 or cell_mass < 0:
            raise DriverError("masses must be >= 0 and the lever arm > 0")
        with self._lock:
            self._fixture, self._lever_mass, self._lever_arm, self._cell_mass = fixture, lever_mass, lever_arm, cell_mass

    def start_experiment(self, profile: ExperimentProfile | None = None) -> None:
        """Run the scripted torque programme (default: the paper's 0.4944 N m test) now."""
        with self._lock:
            self.board.start_experiment(self.now(), profile or ExperimentProfile.paper(
                peak=min(0.4944, self.config.stall_torque)))

    def start(self) -> "SimRig":
        """Plug in and serve from a thread."""
        if self._thread is not None:
            return self
        self._stop.clear()
        self.plug()
        f = self.config.faults
        if f.disconnect_period > 0:
            self._next_unplug = self.now() + f.disconnect_period
        self._thread = threading.Thread(target=self._serve, name="finray-simrig", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and unplug."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.unplug(count=False)
        if self._tmpdir is not None:
            try:
                os.rmdir(self._tmpdir)
            except OSError:
                pass

    def __enter__(self) -> "SimRig":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def plug(self) -> None:
        """Create the pty, point the symlink at it, power the board on."""
        with self._lock:
            if self._master is not None:
                return
            master, slave = os.openpty()
            tty.setraw(slave)
            fcntl.ioctl(master, termios.TIOCPKT, struct.pack("i", 1))
            os.set_blocking(master, False)
            self.link.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.link.with_name(self.link.name + f".{os.getpid()}.tmp")
            if tmp.is_symlink() or tmp.exists():
                tmp.unlink()
            os.symlink(os.ttyname(slave), tmp)
            os.replace(tmp, self.link)
            self._master, self._slave = master, slave
            self._pending.clear()
            self.board.power_on(self.now())

    def unplug(self, count: bool = True) -> None:
        """Remove the symlink and close the pty (the host sees the device vanish)."""
        with self._lock:
            if self._master is None:
                return
            try:
                if self.link.is_symlink():
                    self.link.unlink()
            except OSError:
                pass
            for fd in (self._master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass
            self._master = self._slave = None
            self.board.power_off()
            self._pending.clear()
            if count:
                self.board.stats.unplugs += 1

    # -- the serving thread
    def _serve(self) -> None:
        cfg = self.config
        while not self._stop.is_set():
            now = self.now()
            with self._lock:
                self._fault_schedule(now)
                master = self._master
                if master is not None:
                    self._read_host(master, now)
                    seq_before = self.board.seq
                    out = self.board.tick(now)
                    if self.write_times is not None and self.board.seq != seq_before:
                        t_ns = time.time_ns()
                        for q in range(seq_before, self.board.seq):
                            self.write_times[q] = t_ns
                    if out:
                        if len(self._pending) + len(out) > cfg.tx_buffer:
                            self.board.stats.overflow_frames += out.count(b"\n")
                        else:
                            self._pending += out
                    if self._pending:
                        try:
                            n = os.write(master, self._pending)
                            del self._pending[:n]
                        except (BlockingIOError, InterruptedError):
                            pass
                        except OSError:
                            self._pending.clear()
                    wait = max(0.0, min(self.board.next_due - self.now(), 0.005))
                else:
                    wait = 0.01
            if master is None:
                self._stop.wait(wait)
                continue
            try:
                select.select([master], [master] if self._pending else [], [], wait)
            except (OSError, ValueError):
                pass  # closed by unplug() meanwhile

    def _read_host(self, master: int, now: float) -> None:
        while True:
            try:
                pkt = os.read(master, 4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if not pkt:
                return
            if pkt[0] == termios.TIOCPKT_DATA:
                reply = self.board.receive(pkt[1:], now)
                if reply:
                    self._pending += reply
            elif pkt[0] & termios.TIOCPKT_FLUSHREAD and self.config.reset_on_open:
                # the host flushed its input: pyserial does so on open, after the DTR edge
                self.board.reset(now, P.RESET_EXTERNAL)
                self._pending.clear()

    def _fault_schedule(self, now: float) -> None:
        f = self.config.faults
        if self._replug_at is not None and now >= self._replug_at:
            self._replug_at = None
            self.plug()
            self._next_unplug = now + f.disconnect_period if f.disconnect_period > 0 else None
        elif self._next_unplug is not None and now >= self._next_unplug and self._master is not None:
            self.unplug()
            self._next_unplug = None
            self._replug_at = now + f.disconnect_duration


# ------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="finray-simrig", description="Simulated finray DAQ board on a pty "
                                "(speaks the firmware protocol; open the printed path with the driver node).")
    p.add_argument("--link", default="/tmp/finray-sim/tty", help="stable symlink to the pty")
    p.add_argument("--rate", type=int, default=1000, help="sample rate at boot [Hz]")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--plant", choices=["auto", "frem", "linear"], default="auto")
    p.add_argument("--torque-constant", type=float, default=0.35, help="true K_t [N m/A]")
    p.add_argument("--current-bias", type=float, default=0.0, help="INA219 offset [A]")
    p.add_argument("--boot-delay", type=float, default=0.3, help="bootloader time after reset [s]")
    p.add_argument("--experiment", action="store_true", help="run the paper's torque programme, repeating")
    p.add_argument("--fixture", choices=["finger", "calibration"], default="finger")
    p.add_argument("--lever-mass", type=float, default=0.0, help="calibration fixture: mass on the lever [kg]")
    p.add_argument("--lever-arm", type=float, default=0.1, help="calibration fixture: lever arm [m]")
    p.add_argument("--cell-mass", type=float, default=0.0, help="calibration fixture: mass on the cell [kg]")
    p.add_argument("--garbage", type=float, default=0.0, help="fault: garbage probability per frame")
    p.add_argument("--drop", type=float, default=0.0, help="fault: drop probability per frame")
    p.add_argument("--bad-checksum", type=float, default=0.0, help="fault: bad-checksum probability per frame")
    p.add_argument("--reset-rate", type=float, default=0.0, help="fault: spontaneous resets per second")
    p.add_argument("--disconnect-period", type=float, default=0.0, help="fault: unplug every ... s")
    p.add_argument("--disconnect-duration", type=float, default=0.5, help="fault: ... for this long [s]")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: run until Ctrl-C)")
    return p


def main(argv: list[str] | None = None) -> int:
    """``finray-simrig``: serve the simulated rig until Ctrl-C / SIGTERM."""
    args = build_parser().parse_args(argv)
    try:
        faults = FaultConfig(args.garbage, 16, args.drop, args.bad_checksum, args.reset_rate,
                             args.disconnect_period, args.disconnect_duration)
        cfg = SimConfig(rate_hz=args.rate, seed=args.seed, plant=args.plant, torque_constant=args.torque_constant,
                        current_bias=args.current_bias, boot_delay=args.boot_delay, faults=faults)
        rig = SimRig(cfg, link=args.link)
    except DriverError as err:
        print(f"finray-simrig: error: {err}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    rig.set_fixture(args.fixture, lever_mass=args.lever_mass, lever_arm=args.lever_arm, cell_mass=args.cell_mass)
    with rig:
        print(f"finray-simrig: serving {rig.port} -> {os.readlink(rig.port)} "
              f"({cfg.rate_hz} Hz, plant {rig.plant.name})", flush=True)
        t_end = time.monotonic() + args.duration if args.duration > 0 else math.inf
        try:
            while not stop.is_set() and time.monotonic() < t_end:
                if args.experiment and not rig.state().experiment_active and not rig.state().booting:
                    rig.start_experiment()
                stop.wait(0.2)
        except KeyboardInterrupt:
            pass
    s = rig.stats
    print(f"finray-simrig: sent {s.frames_sent} frames, {s.banners_sent} banners, {s.acks_sent} acks; "
          f"commands {s.commands}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
