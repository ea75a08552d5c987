"""Serial port handling for the DAQ board (pyserial): open with a DTR reset, read, write, reconnect.

``SerialLink`` is a context manager around one ``serial.Serial``.  Use it synchronously
(``open`` / ``read`` / ``write``, as the calibration CLI does) or run ``run()`` in a thread: it
opens the port, hands every chunk of received bytes with its receive time to a callback, and
when the port disappears (USB unplug, the simulated rig's pty closing) it closes it and tries
again every ``reconnect_period`` until the port comes back.

Opening resets an Arduino Uno/Nano: its auto-reset circuit turns the DTR edge into a reset pulse
and the bootloader runs for about a second before the sketch prints its banner.  ``open`` gives
the edge explicitly (DTR low for ``reset_pulse`` seconds, then high; ptys have no DTR, which is
ignored) and then discards the input buffer, so what follows is the board's fresh start.  The
simulated rig treats that input flush as its reset edge.  Waiting for the banner is the
protocol's business (``FrameParser.expect_reset``; the driver node's ``reset_timeout``).

See src/finray_driver/README.md, src/finray_driver/PROTOCOL.md.
"""

from __future__ import annotations

import contextlib
import errno
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from .errors import DriverError
from .protocol import DEFAULT_BAUD

__all__ = ["LinkStats", "SerialLink"]


@dataclass
class LinkStats:
    """Connection counters."""

    opens: int = 0
    open_failures: int = 0
    disconnects: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    write_errors: int = 0
    last_error: str = ""


class SerialLink:
    """One serial port to the board, with DTR reset on open and an optional reconnect loop.

    Args:
        port: device path (``/dev/ttyACM0``, ``/dev/ttyUSB0``, a pty or a symlink to one).
        baudrate: line speed (the protocol's 1 000 000 by default; ignored by ptys).
        read_timeout: longest a ``read`` waits for the first byte [s].
        reset_pulse: DTR low time of the reset edge [s] (0: no explicit edge).
        exclusive: lock the port against other processes (POSIX ``flock``).
        serial_factory: ``serial.Serial``-like constructor (tests).
    """

    def __init__(
        self,
        port: str,
        baudrate: int = DEFAULT_BAUD,
        *,
        read_timeout: float = 0.02,
        reset_pulse: float = 0.05,
        exclusive: bool = True,
        serial_factory: Callable[..., serial.Serial] | None = None,
    ) -> None:
        if not port:
            raise DriverError("serial port path is empty")
        if baudrate <= 0 or read_timeout <= 0 or reset_pulse < 0:
            raise DriverError(
                f"bad serial settings: baudrate={baudrate}, read_timeout={read_timeout}, "
                f"reset_pulse={reset_pulse}"
            )
        self.port = port
        self.baudrate = int(baudrate)
        self.read_timeout = float(read_timeout)
        self.reset_pulse = float(reset_pulse)
        self.exclusive = exclusive
        self._factory = serial_factory or serial.Serial
        self._ser: serial.Serial | None = None
        self._lock = threading.Lock()  # guards _ser against write/close races
        self.stats = LinkStats()

    # -- context manager
    def __enter__(self) -> SerialLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        """The port is open."""
        return self._ser is not None

    # -- synchronous API
    def open(self, timeout: float | None = None, retry_period: float = 0.2) -> None:
        """Open the port and reset the board; retry until ``timeout`` [s] (None: once).

        Raises:
            DriverError: the port could not be opened (the message says why).
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                self._open_once()
                return
            except DriverError:
                if deadline is None or time.monotonic() + retry_period > deadline:
                    raise
                time.sleep(retry_period)

    def _open_once(self) -> None:
        self.close()
        try:
            ser = self._factory(
                self.port,
                self.baudrate,
                timeout=self.read_timeout,
                write_timeout=0.5,
                exclusive=self.exclusive,
            )
        except (serial.SerialException, OSError, ValueError) as err:
            self.stats.open_failures += 1
            self.stats.last_error = str(err)
            raise DriverError(f"could not open serial port {self.port}: {err}") from None
        try:
            if self.reset_pulse > 0:
                self._set_dtr(ser, False)
                time.sleep(self.reset_pulse)
                self._set_dtr(ser, True)
            ser.reset_input_buffer()
        except (serial.SerialException, OSError) as err:
            ser.close()
            self.stats.open_failures += 1
            self.stats.last_error = str(err)
            raise DriverError(f"could not reset the board on {self.port}: {err}") from None
        with self._lock:
            self._ser = ser
        self.stats.opens += 1

    @staticmethod
    def _set_dtr(ser: serial.Serial, level: bool) -> None:
        try:
            ser.dtr = level
        except OSError as err:  # ptys and some adapters have no modem lines
            if err.errno not in (errno.EINVAL, errno.ENOTTY):
                raise

    def close(self) -> None:
        """Close the port (idempotent)."""
        with self._lock:
            ser, self._ser = self._ser, None
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def read(self) -> bytes:
        """Bytes available now, waiting up to ``read_timeout`` for the first; b'' on timeout.

        Raises:
            DriverError: the port is closed or disappeared (it is closed then).
        """
        ser = self._ser
        if ser is None:
            raise DriverError(f"serial port {self.port} is not open")
        try:
            data: bytes = ser.read(ser.in_waiting or 1)
        except (serial.SerialException, OSError, TypeError, AttributeError) as err:
            # TypeError/AttributeError: pyserial internals after a concurrent close()
            self._lost(err)
            raise DriverError(f"serial port {self.port} disconnected: {err}") from None
        self.stats.bytes_in += len(data)
        return data

    def write(self, data: bytes) -> None:
        """Write all of ``data`` (thread-safe).

        Raises:
            DriverError: the port is closed or the write failed.
        """
        with self._lock:
            ser = self._ser
            if ser is None:
                raise DriverError(f"serial port {self.port} is not open")
            try:
                ser.write(data)
            except (serial.SerialException, OSError) as err:
                self.stats.write_errors += 1
                self.stats.last_error = str(err)
                raise DriverError(f"could not write to {self.port}: {err}") from None
        self.stats.bytes_out += len(data)

    def flush(self) -> None:
        """Wait until written bytes have left (best effort)."""
        ser = self._ser
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.flush()

    def _lost(self, err: BaseException) -> None:
        self.stats.disconnects += 1
        self.stats.last_error = str(err)
        self.close()

    # -- reconnecting reader
    def run(
        self,
        on_data: Callable[[bytes, int, int], None],
        stop: threading.Event,
        *,
        on_connect: Callable[[], None] | None = None,
        on_disconnect: Callable[[str], None] | None = None,
        reconnect_period: float = 0.2,
    ) -> None:
        """Read until ``stop`` is set, reopening the port whenever it is lost.

        ``on_data(data, host_time_ns, perf_ns)`` gets every chunk with the wall-clock time
        (``time.time_ns``) and ``time.perf_counter_ns`` taken right after the read returned.
        ``on_connect()`` runs after each successful open (and reset), ``on_disconnect(reason)``
        after each loss.  Callback exceptions propagate (they are bugs, not link faults).
        """
        while not stop.is_set():
            if self._ser is None:
                try:
                    self._open_once()
                except DriverError:
                    stop.wait(reconnect_period)
                    continue
                if on_connect is not None:
                    on_connect()
            try:
                data = self.read()
            except DriverError as err:
                if on_disconnect is not None:
                    on_disconnect(str(err))
                continue
            if data:
                on_data(data, time.time_ns(), time.perf_counter_ns())
        self.close()
