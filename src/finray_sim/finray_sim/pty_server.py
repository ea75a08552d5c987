"""The simulated rig served on a pseudo-terminal: ``SimRig`` (plant + board + pty, one thread).

``SimRig`` serves a ``SimBoard`` on a pty from one thread at the configured rate, behind a stable
symlink that it removes and recreates for unplug/replug; the input flush pyserial does on opening
a port is taken as the DTR reset edge (the pty's packet mode reports it), so the host sees a reset
and a banner exactly as with the board. ``state()`` gives the true joint angles, forces and torque
(thread-safe) for a virtual camera and for tests, ``pose()`` the finger's pose as the camera draws
it. In the *calibration fixture* the finger is
replaced by Fig. 9's lever: the motor holds a known mass on a lever arm, and known masses sit on
the load cell.

See src/finray_sim/README.md.
"""

from __future__ import annotations

import contextlib
import fcntl
import math
import os
import select
import struct
import tempfile
import termios
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from finray_driver import protocol as P

from .board import ExperimentProfile, SimBoard, SimStats
from .config import G, SimConfig
from .errors import SimError
from .plants import PhysicalState, Plant, make_plant
from .pose import FingerPose

__all__ = ["RigState", "SimRig"]


@dataclass(frozen=True)
class RigState:
    """A snapshot of the simulated rig (true values, for a virtual camera and tests).

    Attributes:
        t: seconds since the rig started.
        theta: relative joint angles theta_1..theta_N [rad] (zeros in the calibration fixture).
        load_force: force on the load cell [N]; motor_torque [N m]; current: true current [A].
        duty: duty in force; seq: next sequence number; connected: the pty exists;
        booting: the board is in its bootloader; experiment_active; fixture: "finger" or
        "calibration"; plant: the plant's name; shaft_angle: the motor shaft's angle, what the
        encoder reads [rad] (the FREM plant: theta_1; the structure: the base angle delta).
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
    shaft_angle: float = 0.0


class SimRig:
    """The simulated rig on a pseudo-terminal, served from a thread.  Context manager.

    Args:
        config: rig parameters (SimConfig defaults if None).
        link: stable path of a symlink to the pty (created/replaced; removed on unplug).  None:
            a fresh temporary directory's ``tty``.
        plant: a plant instance (default: ``make_plant(config)``).
    """

    def __init__(
        self,
        config: SimConfig | None = None,
        *,
        link: str | os.PathLike[str] | None = None,
        plant: Plant | None = None,
    ) -> None:
        self.config = config or SimConfig()
        if link is None:
            self._tmpdir: str | None = tempfile.mkdtemp(prefix="finray-simrig-")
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
        self._relax = self.plant.relaxation_time if relax is None else relax
        self.board = SimBoard(self.config, self._physics)
        self._next_unplug: float | None = None
        self._replug_at: float | None = None
        #: set to a dict to record {seq: time.time_ns()} when each frame was handed to the pty
        #: (benchmarks)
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
        return PhysicalState(
            self._tau_motor,
            self._tau_motor / cfg.torque_constant,
            self._force,
            float(self.plant.shaft_angle),
        )

    # -- public API
    @property
    def port(self) -> str:
        """The path the host opens (the stable symlink)."""
        return str(self.link)

    def now(self) -> float:
        """Rig time [s]."""
        return time.perf_counter() - self._t0

    def pose(self) -> FingerPose:
        """Thread-safe: the finger's pose at the last physics step (the plant's ``pose()``)."""
        with self._lock:
            return self.plant.pose()

    def state(self) -> RigState:
        """Thread-safe snapshot of the true rig state."""
        with self._lock:
            b = self.board
            calib = self._fixture == "calibration"
            torque = self._lever_mass * G * self._lever_arm if calib else self._tau_motor
            return RigState(
                self.now(),
                np.zeros(self.plant.n) if calib else self._theta.copy(),
                self._cell_mass * G if calib else self._force,
                torque,
                torque / self.config.torque_constant,
                b.duty,
                b.seq,
                self._master is not None,
                b.powered and not b.booted,
                b.experiment_active,
                self._fixture,
                self.plant.name,
                0.0 if calib else float(self.plant.shaft_angle),
            )

    @property
    def stats(self) -> SimStats:
        return self.board.stats

    def command_log(self) -> list[tuple[float, P.Command]]:
        """(rig time, command) of every valid host command so far."""
        with self._lock:
            return list(self.board.command_log)

    def set_fixture(
        self,
        fixture: str,
        *,
        lever_mass: float = 0.0,
        lever_arm: float = 0.1,
        cell_mass: float = 0.0,
    ) -> None:
        """ "finger" (FREM plant) or "calibration" (Fig. 9 lever with ``lever_mass`` [kg] at
        ``lever_arm`` [m], held by the motor; ``cell_mass`` [kg] on the load cell)."""
        if fixture not in ("finger", "calibration"):
            raise SimError(f"fixture must be 'finger' or 'calibration', got {fixture!r}")
        if lever_mass < 0 or lever_arm <= 0 or cell_mass < 0:
            raise SimError("masses must be >= 0 and the lever arm > 0")
        with self._lock:
            self._fixture, self._lever_mass, self._lever_arm, self._cell_mass = (
                fixture,
                lever_mass,
                lever_arm,
                cell_mass,
            )

    def start_experiment(self, profile: ExperimentProfile | None = None) -> None:
        """Run the scripted torque programme (default: the paper's 0.4944 N m test) now."""
        with self._lock:
            self.board.start_experiment(
                self.now(),
                profile or ExperimentProfile.paper(peak=min(0.4944, self.config.stall_torque)),
            )

    def start(self) -> SimRig:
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
            with contextlib.suppress(OSError):
                os.rmdir(self._tmpdir)

    def __enter__(self) -> SimRig:
        return self.start()

    def __exit__(self, *exc: object) -> None:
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
                if fd is not None:
                    with contextlib.suppress(OSError):
                        os.close(fd)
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
            try:  # noqa: SIM105 - the loop body continues below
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
        elif (
            self._next_unplug is not None and now >= self._next_unplug and self._master is not None
        ):
            self.unplug()
            self._next_unplug = None
            self._replug_at = now + f.disconnect_duration
