"""The driver's functional core: one board session from bytes to calibrated, stamped records.

``DriverSession`` owns the protocol parser, the clock-offset filter and the calibration, and runs
the connection state machine the driver node reports:

- DISCONNECTED: no port.
- WAITING_FOR_RESET: the port was just opened, which resets the board (DTR).  Frames in the
  first ``reset_grace`` seconds are leftovers of the previous session and are discarded; the
  banner ends the wait.  A board that does not reset on open (no banner, frames keep coming
  after ``reset_grace``) is accepted too, with a warning.
- STREAMING: samples are converted and handed out; the configuration (rate, optional tare,
  motor command) is sent after every banner, since a reset forgets it.
- INCOMPATIBLE: the banner announced another protocol version; nothing is published.

It also numbers host commands, matches acknowledgements, applies the motor-command timeout, and
builds the diagnostics.  No ROS here: the node (``driver_node``) only turns records into
messages.  Thread-safe (the node feeds from its reader thread and commands from the executor).

See src/finray_driver/README.md, src/finray_driver/PROTOCOL.md.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from . import protocol as P
from .calibration import Calibration, Measurement
from .clock import ClockOffsetFilter
from .errors import DriverError

if TYPE_CHECKING:  # the session takes the link's counters, not the link
    from .serial_link import LinkStats

__all__ = ["STATUS_NAMES", "Diagnostics", "DriverSession", "LatencyStats", "LinkState", "Record"]

#: DaqSample status bits and their names.
STATUS_NAMES = {
    1: "INA219_FAULT",
    2: "LOAD_CELL_STALE",
    4: "WATCHDOG_STOP",
    8: "MOTOR_SATURATED",
    16: "OUT_OF_RANGE",
}
STATUS_OUT_OF_RANGE = 16


class LinkState(StrEnum):
    DISCONNECTED = "disconnected"
    WAITING_FOR_RESET = "waiting_for_reset"
    STREAMING = "streaming"
    INCOMPATIBLE = "incompatible"


@dataclass(frozen=True, slots=True)
class Record:
    """One published sample: raw frame, SI values, stamps.

    Attributes:
        sample: the decoded frame.
        m: SI values (calibration applied).
        status: DaqSample status bits (board flags | OUT_OF_RANGE).
        stamp_ns: estimated host time the sample was taken (clock filter) [ns].
        recv_ns: host time the bytes were read [ns].
        recv_perf_ns: ``perf_counter_ns`` at the read (for receive-to-publish latency).
    """

    sample: P.Sample
    m: Measurement
    status: int
    stamp_ns: int
    recv_ns: int
    recv_perf_ns: int


@dataclass(frozen=True)
class Diagnostics:
    """Level (0 OK, 1 WARN, 2 ERROR), one-line message and key/value pairs."""

    level: int
    message: str
    values: list[tuple[str, str]]


class LatencyStats:
    """Ring buffer of latencies [ns] with percentiles."""

    def __init__(self, size: int = 8192) -> None:
        self._buf = np.zeros(size, dtype=np.int64)
        self._n = 0
        self._i = 0

    def add(self, ns: int) -> None:
        self._buf[self._i] = ns
        self._i = (self._i + 1) % self._buf.size
        self._n = min(self._n + 1, self._buf.size)

    def clear(self) -> None:
        self._n = self._i = 0

    @property
    def count(self) -> int:
        return self._n

    def percentiles(self, q: tuple[float, ...] = (50, 99, 100)) -> np.ndarray:
        """Percentiles [ns] of the buffered values (NaN when empty)."""
        if self._n == 0:
            return np.full(len(q), np.nan)
        return np.asarray(np.percentile(self._buf[: self._n], q), dtype=np.float64)

    def values(self) -> np.ndarray:
        return self._buf[: self._n].copy()


class DriverSession:
    """State machine and conversions for one board (see module docstring).

    Args:
        calibration: raw -> SI conversion.
        sample_rate: rate to command after each banner [Hz].
        reset_grace: frames this soon after opening are pre-reset leftovers [s].
        command_timeout: stop the motor when no motor command came for this long [s] (0: hold).
        tare_on_start: send a board tare after every banner.
        clock: the clock-offset filter (default ``ClockOffsetFilter()``).
    """

    def __init__(
        self,
        calibration: Calibration,
        *,
        sample_rate: int = 1000,
        reset_grace: float = 0.25,
        command_timeout: float = 0.5,
        tare_on_start: bool = False,
        clock: ClockOffsetFilter | None = None,
    ) -> None:
        if not P.MIN_RATE_HZ <= sample_rate <= P.MAX_RATE_HZ:
            raise DriverError(
                f"sample_rate must be in {P.MIN_RATE_HZ}..{P.MAX_RATE_HZ} Hz, got {sample_rate}"
            )
        if reset_grace < 0 or command_timeout < 0:
            raise DriverError(
                f"reset_grace and command_timeout must be >= 0, got {reset_grace}, "
                f"{command_timeout}"
            )
        self.cal = calibration
        self.sample_rate = int(sample_rate)
        self.reset_grace = float(reset_grace)
        self.command_timeout = float(command_timeout)
        self.tare_on_start = bool(tare_on_start)
        self.clock = clock or ClockOffsetFilter()
        self.parser = P.FrameParser()
        self.state = LinkState.DISCONNECTED
        self.banner: P.Banner | None = None
        self.banner_seen = False
        self._lock = threading.RLock()
        self._t_connect = 0.0
        self._next_id = 1
        self._pending: dict[int, tuple[str, float]] = {}
        self.outbox: deque[bytes] = deque()
        self.acks: dict[int, P.Ack | P.Nak] = {}
        self._duty = 0.0
        self._duty_t = -np.inf
        self._duty_timed_out = False
        # counters
        self.connects = 0
        self.disconnects = 0
        self.pre_reset_frames = 0
        self.published = 0
        self.out_of_range = 0
        self.naks = 0
        self.command_timeouts = 0
        self.stops_for_silence = 0
        self.last_error = ""
        self.last_status = 0
        self.last_record_t = -np.inf
        self.latency = LatencyStats()
        self.ack_rtt = LatencyStats(256)
        self._resets_seen = 0
        self._diag_prev: dict[str, int] = {}
        self._diag_t: float | None = None
        self._diag_published = 0

    # ------------------------------------------------------------------ connection
    def on_connect(self, now: float) -> None:
        """The port was (re)opened and the board reset (``now``: monotonic seconds)."""
        with self._lock:
            self.state = LinkState.WAITING_FOR_RESET
            self._t_connect = now
            self.parser.expect_reset()
            self.clock.reset()
            self.banner_seen = False
            self._pending.clear()
            self.outbox.clear()
            self.connects += 1

    def on_disconnect(self, reason: str) -> None:
        with self._lock:
            self.state = LinkState.DISCONNECTED
            self.last_error = reason
            self.disconnects += 1
            self.parser.reset_tracking()
            self.outbox.clear()

    # ------------------------------------------------------------------ commands
    def command(self, kind: str, arg: int | None = None, now: float = 0.0) -> tuple[int, bytes]:
        """Encode a command with a fresh id; it is tracked until acknowledged."""
        with self._lock:
            cmd_id = self._next_id
            self._next_id = self._next_id % 0xFFFF + 1
            data = P.encode_command(kind, cmd_id, arg)
            self._pending[cmd_id] = (kind, now)
            if len(self._pending) > 256:  # forget the oldest unanswered ones
                for k in list(self._pending)[:-256]:
                    del self._pending[k]
                    self.command_timeouts += 1
            return cmd_id, data

    def set_motor_command(self, duty: float, now: float) -> bytes | None:
        """A new motor command (normalised duty, clipped to [-1, 1]); bytes to send now, if
        streaming.

        Raises:
            DriverError: duty is not finite.
        """
        if not np.isfinite(duty):
            raise DriverError(f"motor command must be finite, got {duty}")
        with self._lock:
            self._duty = float(min(1.0, max(-1.0, duty)))
            self._duty_t = now
            self._duty_timed_out = False
            if self.state != LinkState.STREAMING:
                return None
            return self.command("M", P.duty_to_raw(self._duty), now)[1]

    def current_duty(self, now: float) -> float:
        """The duty to hold now (0 after the command timeout)."""
        with self._lock:
            if (
                self.command_timeout > 0
                and self._duty != 0
                and now - self._duty_t > self.command_timeout
            ):
                if not self._duty_timed_out:
                    self.stops_for_silence += 1
                    self._duty_timed_out = True
                return 0.0
            return self._duty

    def keepalive(self, now: float) -> bytes | None:
        """The periodic motor command that also feeds the board's watchdog (None unless
        streaming)."""
        with self._lock:
            if self.state != LinkState.STREAMING:
                return None
            return self.command("M", P.duty_to_raw(self.current_duty(now)), now)[1]

    def _configure(self, now: float) -> None:
        """Queue the configuration a freshly reset board needs."""
        self.outbox.append(self.command("R", self.sample_rate, now)[1])
        if self.tare_on_start:
            self.outbox.append(self.command("T", 16, now)[1])
        self.outbox.append(self.command("M", P.duty_to_raw(self.current_duty(now)), now)[1])

    def drain_outbox(self) -> list[bytes]:
        with self._lock:
            out = list(self.outbox)
            self.outbox.clear()
            return out

    # ------------------------------------------------------------------ data
    def feed(self, data: bytes, recv_ns: int, recv_perf_ns: int, now: float) -> list[Record]:
        """Parse received bytes; return the records to publish."""
        records: list[Record] = []
        with self._lock:
            if self.state == LinkState.DISCONNECTED:
                return records  # no port: nothing can arrive (stale bytes of a closed one)
            events = self.parser.feed(data)
            if self.parser.stats.resets != self._resets_seen:
                self._resets_seen = self.parser.stats.resets
                self.clock.reset()  # the board restarted without a banner we saw
            cal = self.cal
            for ev in events:
                if isinstance(ev, P.Sample):
                    if self.state == LinkState.WAITING_FOR_RESET:
                        if now - self._t_connect < self.reset_grace:
                            self.pre_reset_frames += 1
                            continue
                        self.state = LinkState.STREAMING  # no banner: the board did not reset
                        self._configure(now)
                    elif self.state != LinkState.STREAMING:
                        continue
                    m = cal.convert_sample(ev)
                    status = ev.status
                    if m.out_of_range:
                        status |= STATUS_OUT_OF_RANGE
                        self.out_of_range += 1
                    stamp = self.clock.update(ev.device_time_us, recv_ns)
                    records.append(Record(ev, m, status, stamp, recv_ns, recv_perf_ns))
                    self.last_status = status
                elif isinstance(ev, P.Banner):
                    self.banner = ev
                    self.clock.reset()
                    if ev.compatible:
                        self.banner_seen = True
                        self.state = LinkState.STREAMING
                        self._configure(now)
                    else:
                        self.state = LinkState.INCOMPATIBLE
                else:  # Ack / Nak
                    pend = self._pending.pop(ev.cmd_id, None)
                    if pend is not None:
                        self.ack_rtt.add(int((now - pend[1]) * 1e9))
                    if isinstance(ev, P.Nak):
                        self.naks += 1
                    self.acks[ev.cmd_id] = ev
                    if len(self.acks) > 64:
                        self.acks.pop(next(iter(self.acks)))
            if records:
                self.published += len(records)
                self.last_record_t = now
        return records

    def expire(self, now: float, timeout: float = 1.0) -> None:
        """Count commands unanswered for ``timeout`` seconds as timed out."""
        with self._lock:
            for cmd_id, (_, t) in list(self._pending.items()):
                if now - t > timeout:
                    del self._pending[cmd_id]
                    self.command_timeouts += 1

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(
        self, now: float, port: str = "", link_stats: LinkStats | None = None
    ) -> Diagnostics:
        """Level, message and key values (rates over the time since the previous call)."""
        with self._lock:
            st = self.parser.stats.as_dict()
            dt = None if self._diag_t is None else now - self._diag_t
            rate = (self.published - self._diag_published) / dt if dt and dt > 0 else float("nan")
            new = {k: st[k] - self._diag_prev.get(k, 0) for k in st}
            self._diag_prev, self._diag_t, self._diag_published = st, now, self.published
            p50, p99, pmax = self.latency.percentiles()
            self.latency.clear()
            est = self.clock.estimate
            flags = [name for bit, name in STATUS_NAMES.items() if self.last_status & bit]
            stale = self.state == LinkState.STREAMING and now - self.last_record_t > 0.5
            level, msg = 0, "streaming"
            if self.state == LinkState.DISCONNECTED:
                level, msg = 2, f"disconnected: {self.last_error or 'port not available'}"
            elif self.state == LinkState.INCOMPATIBLE:
                level, msg = (
                    2,
                    (
                        f"board speaks protocol {self.banner.protocol if self.banner else '?'}, "
                        f"driver reads {', '.join(map(str, P.SUPPORTED_VERSIONS))}: "
                        "flash the matching firmware"
                    ),
                )
            elif self.state == LinkState.WAITING_FOR_RESET:
                level, msg = 1, "port open, waiting for the board's reset banner"
            elif stale:
                level, msg = 2, "no samples for more than 0.5 s"
            else:
                problems = []
                bad = new["bad_lines"] + new["dropped_frames"]
                if bad:
                    problems.append(
                        f"{new['dropped_frames']} dropped, {new['bad_lines']} bad lines"
                    )
                if new["resets"]:
                    problems.append(f"{new['resets']} board reset(s)")
                if not self.banner_seen:
                    problems.append("no banner (board did not reset on open)")
                if flags:
                    problems.append("board flags " + "|".join(flags))
                if np.isfinite(rate) and rate < 0.9 * self.sample_rate:
                    problems.append(f"rate {rate:.0f} Hz < {self.sample_rate} Hz")
                if problems:
                    level, msg = 1, "; ".join(problems)
            values = [
                ("connection", self.state.value),
                ("port", port),
                ("protocol", str(self.banner.protocol) if self.banner else "unknown"),
                ("firmware", self.banner.firmware if self.banner else "unknown"),
                ("banner_seen", str(self.banner_seen).lower()),
                ("configured_rate_hz", str(self.sample_rate)),
                ("measured_rate_hz", f"{rate:.1f}"),
                ("published_count", str(self.published)),
                ("dropped_frames_count", str(st["dropped_frames"])),
                ("sequence_gaps_count", str(st["gaps"])),
                ("checksum_errors_count", str(st["checksum_errors"])),
                ("malformed_lines_count", str(st["malformed"])),
                ("truncated_lines_count", str(st["truncated"])),
                ("overlong_lines_count", str(st["overlong"])),
                ("garbage_bytes_count", str(st["garbage_bytes"])),
                ("version_errors_count", str(st["version_errors"])),
                ("out_of_range_frames_count", str(st["out_of_range"])),
                ("sequence_errors_count", str(st["sequence_errors"])),
                ("board_resets_count", str(st["resets"])),
                ("bad_lines_count", str(st["bad_lines"])),
                ("connects_count", str(self.connects)),
                ("disconnects_count", str(self.disconnects)),
                ("pre_reset_frames_discarded_count", str(self.pre_reset_frames)),
                ("out_of_range_samples_count", str(self.out_of_range)),
                ("board_flags", "|".join(flags) or "OK"),
                ("clock_status", est.status),
                ("clock_offset_s", f"{est.offset:.6f}"),
                ("clock_skew_ppm", f"{est.skew * 1e6:.1f}"),
                ("rx_to_publish_p50_us", f"{p50 / 1e3:.1f}"),
                ("rx_to_publish_p99_us", f"{p99 / 1e3:.1f}"),
                ("rx_to_publish_max_us", f"{pmax / 1e3:.1f}"),
                ("command_naks_count", str(self.naks)),
                ("command_timeouts_count", str(self.command_timeouts)),
                ("motor_stops_for_silence_count", str(self.stops_for_silence)),
                ("last_error", self.last_error),
            ]
            if link_stats is not None:
                values.append(("serial_in_bytes", str(link_stats.bytes_in)))
                values.append(("serial_out_bytes", str(link_stats.bytes_out)))
            return Diagnostics(level, msg, values)
