"""DAQ calibration: raw -> SI conversion, the Fig. 9 motor-constant fit, the load-cell fit, YAML, CLI.

Paper section II.C: the motor current (INA219) is turned into the motor input torque through a
current-to-torque relation calibrated with known weights on a lever arm (Fig. 9), and the
strain-gauge load cell's output is turned into force.  Here both are straight lines:

    motor_torque    = torque_constant * current + torque_offset          [N m]
    load_cell_force = (load_raw - tare) * scale                          [N]

fitted by least squares from recorded pairs.  The known quantity (torque m g L, force m g) is
the exact one and the sensor reading the noisy one, so the fits regress the *reading on the
known value* (current = a tau + c, raw = alpha F + beta; the classical calibration line) and
invert it, with the parameter covariance carried through by first-order error propagation.

``finray-calibrate`` (``main``) fits CSV files of recorded pairs, records new pairs from the
board (or the simulated rig), and checks a calibration file; the driver node loads the YAML file
it writes with ``load_calibration``.
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import yaml

from .errors import DriverError

__all__ = [
    "G_STANDARD", "SCHEMA", "SCHEMA_VERSION", "Calibration", "Measurement", "LinearFit", "MotorFit",
    "LoadCellFit", "fit_line", "fit_motor", "fit_load_cell", "load_calibration", "save_calibration",
    "default_calibration_path", "calibration_to_dict", "read_pairs", "record_means", "main",
]

#: Standard gravity [m/s^2] (use the local value with --g for better than 0.3 %).
G_STANDARD = 9.80665
SCHEMA = "finray_driver/calibration"
SCHEMA_VERSION = 1


# ------------------------------------------------------------------------ the calibration
@dataclass(frozen=True)
class Measurement:
    """One sample in SI units (works element-wise on NumPy arrays of raw values, too)."""

    current: Any            # [A]
    bus_voltage: Any        # [V]
    motor_torque: Any       # [N m]
    load_cell_force: Any    # [N], positive = the finger pushes on the cell
    encoder_angle: Any      # [rad], CCW positive
    duty: Any               # [-1, 1]
    out_of_range: Any       # a value beyond the plausible limits


@dataclass(frozen=True)
class Calibration:
    """Everything needed to turn raw DaqSample fields into SI values.

    Attributes:
        shunt_ohms: INA219 shunt resistance [ohm] (0.1 on the Adafruit breakout).
        shunt_lsb: INA219 shunt-voltage LSB [V] (10 uV).
        bus_lsb: volts per unit of the bus field (the firmware sends mV).
        torque_constant: motor current-to-torque constant K_t [N m/A] (Fig. 9 fit).
        torque_offset: torque at zero measured current [N m].
        load_cell_tare: load-cell reading at zero force [counts].
        load_cell_scale: load-cell force per count [N/count].
        counts_per_rev: encoder counts per revolution of the finger shaft (quadrature x4).
        encoder_direction: +1 or -1 so that the angle is CCW positive about +z.
        current_limit, torque_limit, force_limit: plausible magnitudes; beyond them a sample is
            flagged STATUS_OUT_OF_RANGE (never dropped).
        fits: fit reports stored with the file (information only).
        source: where it was loaded from.
    """

    torque_constant: float = 0.35
    torque_offset: float = 0.0
    load_cell_tare: float = 0.0
    load_cell_scale: float = 4.5e-5
    shunt_ohms: float = 0.1
    shunt_lsb: float = 1.0e-5
    bus_lsb: float = 1.0e-3
    counts_per_rev: float = 4480.0
    encoder_direction: int = 1
    current_limit: float = 3.2
    torque_limit: float = 1.5
    force_limit: float = 50.0
    fits: dict = field(default_factory=dict, compare=False)
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        for name in ("torque_constant", "torque_offset", "load_cell_tare", "load_cell_scale", "shunt_ohms",
                     "shunt_lsb", "bus_lsb", "counts_per_rev", "current_limit", "torque_limit", "force_limit"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise DriverError(f"calibration{self._where}: {name} must be a finite number, got {value!r}")
        for name in ("torque_constant", "shunt_ohms", "shunt_lsb", "bus_lsb", "counts_per_rev",
                     "current_limit", "torque_limit", "force_limit"):
            if getattr(self, name) <= 0:
                raise DriverError(f"calibration{self._where}: {name} must be > 0, got {getattr(self, name)}")
        if self.load_cell_scale == 0:
            raise DriverError(f"calibration{self._where}: load_cell scale must not be 0")
        if self.encoder_direction not in (1, -1):
            raise DriverError(f"calibration{self._where}: encoder direction must be 1 or -1, "
                              f"got {self.encoder_direction!r}")

    @property
    def _where(self) -> str:
        return f" {self.source}" if self.source else ""

    @property
    def amps_per_lsb(self) -> float:
        """Motor current per INA219 shunt LSB [A]."""
        return self.shunt_lsb / self.shunt_ohms

    def convert(self, shunt_raw, bus_mv, load_raw, encoder_counts, command_raw) -> Measurement:
        """Raw fields (scalars or arrays) -> SI values with the out-of-range flag."""
        current = shunt_raw * self.amps_per_lsb
        torque = self.torque_constant * current + self.torque_offset
        force = (load_raw - self.load_cell_tare) * self.load_cell_scale
        angle = encoder_counts * (self.encoder_direction * 2.0 * math.pi / self.counts_per_rev)
        oor = ((abs(current) > self.current_limit) | (abs(torque) > self.torque_limit)
               | (abs(force) > self.force_limit))
        return Measurement(current, bus_mv * self.bus_lsb, torque, force, angle, command_raw / 10000.0, oor)

    def convert_sample(self, sample) -> Measurement:
        """Convert a ``protocol.Sample``."""
        return self.convert(sample.shunt_raw, sample.bus_mv, sample.load_raw, sample.encoder_counts,
                            sample.command_raw)


_SECTIONS: dict[str, dict[str, str]] = {
    # yaml section -> {yaml key: Calibration attribute}
    "ina219": {"shunt_ohms": "shunt_ohms", "shunt_lsb_volts": "shunt_lsb", "bus_lsb_volts": "bus_lsb"},
    "motor": {"torque_constant": "torque_constant", "torque_offset": "torque_offset"},
    "load_cell": {"tare_counts": "load_cell_tare", "scale_newton_per_count": "load_cell_scale"},
    "encoder": {"counts_per_rev": "counts_per_rev", "direction": "encoder_direction"},
    "limits": {"current_abs_max": "current_limit", "torque_abs_max": "torque_limit",
               "force_abs_max": "force_limit"},
}
_REQUIRED = {("motor", "torque_constant"), ("load_cell", "scale_newton_per_count"),
             ("load_cell", "tare_counts"), ("encoder", "counts_per_rev")}


def default_calibration_path() -> Path:
    """The package's default calibration file (install space if built, else the source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        path = Path(get_package_share_directory("finray_driver")) / "config" / "calibration.yaml"
        if path.is_file():
            return path
    except Exception:  # not installed / no ament index: use the source tree
        pass
    return Path(__file__).resolve().parents[1] / "config" / "calibration.yaml"


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a calibration YAML file.

    Raises:
        DriverError: the file is missing, not YAML, of another schema, lacks a required value,
            has an unknown key or an invalid value; the message names the file and the key.
    """
    path = Path(path)
    if not path.is_file():
        raise DriverError(f"calibration file {path} does not exist (run finray-calibrate, or use the "
                          f"package default {default_calibration_path()})")
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise DriverError(f"could not read calibration file {path}: {err}") from None
    if not isinstance(doc, dict):
        raise DriverError(f"calibration file {path} must hold a mapping, got {type(doc).__name__}")
    if doc.get("schema") != SCHEMA or doc.get("version") != SCHEMA_VERSION:
        raise DriverError(f"calibration file {path}: expected schema {SCHEMA!r} version {SCHEMA_VERSION}, "
                          f"got schema {doc.get('schema')!r} version {doc.get('version')!r}")
    values: dict[str, Any] = {}
    fits: dict[str, Any] = {}
    for section, body in doc.items():
        if section in ("schema", "version", "comment"):
            continue
        if section not in _SECTIONS:
            raise DriverError(f"calibration file {path}: unknown section {section!r} "
                              f"(known: {', '.join(_SECTIONS)})")
        if not isinstance(body, dict):
            raise DriverError(f"calibration file {path}: section {section!r} must be a mapping")
        for key, value in body.items():
            if key == "fit":
                fits[section] = value
                continue
            if key not in _SECTIONS[section]:
                raise DriverError(f"calibration file {path}: unknown key {section}.{key} "
                                  f"(known: {', '.join(_SECTIONS[section])}, fit)")
            if isinstance(value, str):  # YAML 1.1 reads 1e-5 (no dot) as a string
                try:
                    value = float(value)
                except ValueError:
                    pass
            values[_SECTIONS[section][key]] = value
    for section, key in sorted(_REQUIRED):
        if not isinstance(doc.get(section), dict) or key not in doc[section]:
            raise DriverError(f"calibration file {path}: missing required value {section}.{key}")
    try:
        return Calibration(**values, fits=fits, source=str(path))
    except TypeError as err:
        raise DriverError(f"calibration file {path}: {err}") from None


def calibration_to_dict(cal: Calibration) -> dict[str, Any]:
    """The YAML document of ``cal``."""
    doc: dict[str, Any] = {"schema": SCHEMA, "version": SCHEMA_VERSION}
    for section, keys in _SECTIONS.items():
        doc[section] = {key: _plain(getattr(cal, attr)) for key, attr in keys.items()}
        if section in cal.fits:
            doc[section]["fit"] = _plain(cal.fits[section])
    return doc


def save_calibration(cal: Calibration, path: str | Path, comment: str = "") -> Path:
    """Write ``cal`` as YAML (``load_calibration`` reads it back unchanged)."""
    path = Path(path)
    head = "# finray_driver calibration (finray-calibrate). Units: SI; counts for the load cell.\n"
    if comment:
        head += "".join(f"# {line}\n" for line in comment.splitlines())
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(head + yaml.safe_dump(calibration_to_dict(cal), sort_keys=False))
    except OSError as err:
        raise DriverError(f"could not write calibration file {path}: {err}") from None
    return path


def _plain(value: Any) -> Any:
    """NumPy scalars/arrays -> plain Python for YAML."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in np.asarray(value).tolist()] if isinstance(value, np.ndarray) else [
            _plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


# ------------------------------------------------------------------------------- the fits
@dataclass(frozen=True)
class LinearFit:
    """Weighted least-squares line ``y = intercept + slope * x`` (SciPy-style result).

    Attributes:
        intercept, slope: the parameters.
        covariance: 2x2 covariance of (intercept, slope); scaled by the reduced chi-square
            unless ``absolute_sigma``, as ``scipy.optimize.curve_fit`` does.
        residuals: y - fit.
        r_squared: coefficient of determination (weighted).
        rmse: root-mean-square residual [units of y].
        n, dof: number of points, degrees of freedom (n - 2).
        success, status, message: whether the fit is usable and why not.
    """

    intercept: float
    slope: float
    covariance: np.ndarray
    residuals: np.ndarray
    r_squared: float
    rmse: float
    n: int
    dof: int
    success: bool
    status: str
    message: str


def fit_line(x, y, *, sigma=None, absolute_sigma: bool = False, min_points: int = 3) -> LinearFit:
    """Fit a straight line by (weighted) least squares; never raises for bad data.

    Args:
        x: exact abscissae.
        y: measured ordinates.
        sigma: optional 1-sigma uncertainties of y (weights 1/sigma^2).
        absolute_sigma: take ``sigma`` as absolute (else only relative weights).
        min_points: fewest points accepted (3: one degree of freedom for the uncertainty).
    """
    x = np.asarray(x, dtype=float).reshape(-1)
    y = np.asarray(y, dtype=float).reshape(-1)
    nan2 = np.full((2, 2), np.nan)

    def fail(status: str, message: str) -> LinearFit:
        return LinearFit(np.nan, np.nan, nan2, np.full(y.shape, np.nan), np.nan, np.nan, x.size,
                         max(x.size - 2, 0), False, status, message)

    if x.shape != y.shape:
        return fail("bad_input", f"x and y differ in length ({x.size} vs {y.size})")
    w = np.ones_like(y)
    if sigma is not None:
        s = np.broadcast_to(np.asarray(sigma, dtype=float), y.shape)
        if not np.all(np.isfinite(s)) or np.any(s <= 0):
            return fail("bad_input", "sigma must be finite and > 0")
        w = 1.0 / s ** 2
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return fail("non_finite", "data contain NaN or infinity")
    if x.size < min_points:
        return fail("too_few_points", f"need at least {min_points} points, got {x.size}")
    if np.ptp(x) == 0:
        return fail("degenerate", "all known values are equal: the slope is undetermined")
    a = np.column_stack((np.ones_like(x), x))
    aw = a * w[:, None]
    normal = a.T @ aw
    beta = np.linalg.solve(normal, aw.T @ y)
    resid = y - a @ beta
    dof = x.size - 2
    chi2 = float(np.sum(w * resid ** 2))
    cov = np.linalg.inv(normal)
    if not absolute_sigma:
        cov = cov * (chi2 / dof)
    ybar = np.sum(w * y) / np.sum(w)
    ss_tot = float(np.sum(w * (y - ybar) ** 2))
    r2 = 1.0 - chi2 / ss_tot if ss_tot > 0 else np.nan
    return LinearFit(float(beta[0]), float(beta[1]), cov, resid, float(r2),
                     float(np.sqrt(np.mean(resid ** 2))), x.size, dof, True, "ok", "fit converged")


@dataclass(frozen=True)
class MotorFit:
    """Motor calibration of Fig. 9: ``torque = torque_constant * current + torque_offset``.

    Attributes:
        torque_constant, torque_offset: K_t [N m/A] and offset [N m].
        torque_constant_sigma, torque_offset_sigma: 1-sigma uncertainties.
        covariance: 2x2 covariance of (K_t, offset).
        r_squared: of the current-vs-torque line.
        rmse_current: RMS current residual [A]; rmse_torque: the same as torque [N m].
        n, dof, success, status, message: as LinearFit.
        line: the underlying fit of current on torque.
    """

    torque_constant: float
    torque_offset: float
    torque_constant_sigma: float
    torque_offset_sigma: float
    covariance: np.ndarray
    r_squared: float
    rmse_current: float
    rmse_torque: float
    n: int
    dof: int
    success: bool
    status: str
    message: str
    line: LinearFit

    def report(self) -> dict[str, Any]:
        """Plain-type summary for YAML and printing."""
        return {"n": self.n, "dof": self.dof, "torque_constant_sigma": self.torque_constant_sigma,
                "torque_offset_sigma": self.torque_offset_sigma,
                "covariance": self.covariance.tolist(), "r_squared": self.r_squared,
                "rmse_current_a": self.rmse_current, "rmse_torque_nm": self.rmse_torque,
                "status": self.status}


@dataclass(frozen=True)
class LoadCellFit:
    """Load-cell calibration: ``force = (raw - tare) * scale``.

    Attributes:
        tare: reading at zero force [counts]; scale: [N/count]; *_sigma: 1-sigma uncertainties.
        covariance: 2x2 covariance of (tare, scale).
        r_squared, rmse_counts, rmse_force: fit quality ([counts], [N]).
        n, dof, success, status, message, line: as MotorFit.
    """

    tare: float
    scale: float
    tare_sigma: float
    scale_sigma: float
    covariance: np.ndarray
    r_squared: float
    rmse_counts: float
    rmse_force: float
    n: int
    dof: int
    success: bool
    status: str
    message: str
    line: LinearFit

    def report(self) -> dict[str, Any]:
        """Plain-type summary for YAML and printing."""
        return {"n": self.n, "dof": self.dof, "tare_sigma": self.tare_sigma, "scale_sigma": self.scale_sigma,
                "covariance": self.covariance.tolist(), "r_squared": self.r_squared,
                "rmse_counts": self.rmse_counts, "rmse_force_n": self.rmse_force, "status": self.status}


def _invert_line(line: LinearFit) -> tuple[float, float, np.ndarray]:
    """y = c + a x  ->  x = (y - c) / a = p1 * y + p0 with p1 = 1/a, p0 = -c/a, and its covariance."""
    c, a = line.intercept, line.slope
    jac = np.array([[-1.0 / a, c / a ** 2],   # d(-c/a)/d(c, a)
                    [0.0, -1.0 / a ** 2]])    # d(1/a)/d(c, a)
    cov = jac @ line.covariance @ jac.T        # of (p0, p1)
    return -c / a, 1.0 / a, cov


def fit_motor(torque, current, *, current_sigma=None) -> MotorFit:
    """Fit the motor torque constant and offset from (known torque, measured current) pairs.

    Args:
        torque: known load torques m g L [N m] (Fig. 9: weights on a lever arm).
        current: motor current holding each load [A].
        current_sigma: optional 1-sigma of each current (relative weights).
    """
    line = fit_line(torque, current, sigma=current_sigma)
    nan2 = np.full((2, 2), np.nan)
    if not line.success:
        return MotorFit(np.nan, np.nan, np.nan, np.nan, nan2, np.nan, np.nan, np.nan, line.n, line.dof,
                        False, line.status, line.message, line)
    if not line.slope > 0:
        return MotorFit(np.nan, np.nan, np.nan, np.nan, nan2, line.r_squared, line.rmse, np.nan, line.n,
                        line.dof, False, "non_positive_constant",
                        f"current falls as torque rises (slope {line.slope:.4g} A/(N m)): the current "
                        "sign is reversed (INA219 VIN+/VIN- swapped?) or the data are wrong", line)
    p0, p1, cov_inv = _invert_line(line)   # torque = p1 * current + p0
    cov = cov_inv[::-1, ::-1]              # order (K_t, offset)
    return MotorFit(p1, p0, float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1])), cov, line.r_squared,
                    line.rmse, line.rmse * p1, line.n, line.dof, True, "ok", line.message, line)


def fit_load_cell(force, raw, *, raw_sigma=None) -> LoadCellFit:
    """Fit the load-cell tare and scale from (known force, raw reading) pairs.

    Args:
        force: known forces m g [N] (include the unloaded cell: force 0).
        raw: mean HX711 reading for each [counts].
        raw_sigma: optional 1-sigma of each reading (relative weights).
    """
    line = fit_line(force, raw, sigma=raw_sigma)
    nan2 = np.full((2, 2), np.nan)
    if not line.success:
        return LoadCellFit(np.nan, np.nan, np.nan, np.nan, nan2, np.nan, np.nan, np.nan, line.n, line.dof,
                           False, line.status, line.message, line)
    if line.slope == 0:
        return LoadCellFit(np.nan, np.nan, np.nan, np.nan, nan2, line.r_squared, line.rmse, np.nan, line.n,
                           line.dof, False, "degenerate", "the reading does not change with force", line)
    # raw = beta + alpha F: tare = beta, scale = 1 / alpha
    c, a = line.intercept, line.slope
    jac = np.array([[1.0, 0.0], [0.0, -1.0 / a ** 2]])
    cov = jac @ line.covariance @ jac.T
    return LoadCellFit(c, 1.0 / a, float(np.sqrt(cov[0, 0])), float(np.sqrt(cov[1, 1])), cov,
                       line.r_squared, line.rmse, line.rmse / abs(a), line.n, line.dof, True, "ok",
                       line.message, line)


# ------------------------------------------------------------------------------- CSV data
def read_pairs(path: str | Path, kind: str, *, lever_arm: float | None = None,
               g: float = G_STANDARD) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Read recorded calibration pairs from a CSV file with a header row ('#' lines are comments).

    ``kind == "motor"``: columns ``torque_nm`` or ``mass_kg`` (+ ``lever_arm_m`` or the
    ``lever_arm`` argument), ``current_a``, optional ``current_sigma_a``.
    ``kind == "load_cell"``: ``force_n`` or ``mass_kg``, ``raw_counts``, optional ``raw_sigma``.

    Returns:
        (known, measured, sigma or None).

    Raises:
        DriverError: missing file or columns, non-numeric cells.
    """
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(line for line in fh if line.strip() and not line.lstrip().startswith("#")))
    except OSError as err:
        raise DriverError(f"could not read calibration data {path}: {err}") from None
    if not rows:
        raise DriverError(f"calibration data {path} has no rows")
    cols = set(rows[0])

    def col(name: str) -> np.ndarray:
        try:
            return np.array([float(r[name]) for r in rows])
        except (TypeError, ValueError) as err:
            raise DriverError(f"calibration data {path}: column {name!r} is not numeric: {err}") from None

    if kind == "motor":
        measured_col, sigma_col = "current_a", "current_sigma_a"
        if "torque_nm" in cols:
            known = col("torque_nm")
        elif "mass_kg" in cols:
            if "lever_arm_m" in cols:
                arm = col("lever_arm_m")
            elif lever_arm is not None:
                arm = np.full(len(rows), float(lever_arm))
            else:
                raise DriverError(f"calibration data {path}: mass_kg needs a lever_arm_m column or --lever-arm")
            known = col("mass_kg") * g * arm
        else:
            raise DriverError(f"calibration data {path}: need a torque_nm or mass_kg column, have {sorted(cols)}")
    elif kind == "load_cell":
        measured_col, sigma_col = "raw_counts", "raw_sigma"
        if "force_n" in cols:
            known = col("force_n")
        elif "mass_kg" in cols:
            known = col("mass_kg") * g
        else:
            raise DriverError(f"calibration data {path}: need a force_n or mass_kg column, have {sorted(cols)}")
    else:
        raise DriverError(f"unknown calibration kind {kind!r} (motor or load_cell)")
    if measured_col not in cols:
        raise DriverError(f"calibration data {path}: missing column {measured_col!r}, have {sorted(cols)}")
    sigma = col(sigma_col) if sigma_col in cols else None
    return known, col(measured_col), sigma


# ---------------------------------------------------------------------------- recording
@dataclass(frozen=True)
class RecordedMeans:
    """Means of one recording window (see ``record_means``)."""

    current: float
    current_sigma: float
    raw_counts: float
    raw_sigma: float
    samples: int
    load_conversions: int


def record_means(port: str, *, duration: float = 2.0, settle: float = 0.5, baudrate: int = 1_000_000,
                 calibration: Calibration | None = None, timeout: float = 10.0) -> RecordedMeans:
    """Open the board (or simulated rig) at ``port`` and average current and load-cell counts.

    Waits for the board's reset after opening, discards ``settle`` seconds, then averages
    ``duration`` seconds.  The sigmas are standard errors of the means.

    Raises:
        DriverError: the port cannot be opened or no data arrive within ``timeout``.
    """
    from .protocol import FrameParser, Sample
    from .serial_link import SerialLink

    cal = calibration or Calibration()
    parser = FrameParser()
    shunt: list[int] = []
    load: list[int] = []
    t_start: list[float] = []
    with SerialLink(port, baudrate) as link:
        link.open(timeout=timeout)
        parser.expect_reset()
        deadline = time.monotonic() + timeout
        while True:
            now = time.monotonic()
            if now > deadline:
                raise DriverError(f"no samples from {port} within {timeout} s")
            for ev in parser.feed(link.read()):
                if isinstance(ev, Sample):
                    if not t_start:
                        t_start.append(now)
                    elif now - t_start[0] >= settle:
                        shunt.append(ev.shunt_raw)
                        if ev.load_cell_fresh:
                            load.append(ev.load_raw)
            if t_start and now - t_start[0] >= settle + duration:
                break
    if len(shunt) < 2 or len(load) < 2:
        raise DriverError(f"too few samples from {port}: {len(shunt)} current, {len(load)} load-cell")
    cur = np.asarray(shunt, dtype=float) * cal.amps_per_lsb
    raw = np.asarray(load, dtype=float)
    return RecordedMeans(float(cur.mean()), float(cur.std(ddof=1) / np.sqrt(cur.size)), float(raw.mean()),
                         float(raw.std(ddof=1) / np.sqrt(raw.size)), cur.size, raw.size)


# ------------------------------------------------------------------------------------ CLI
def _print_table(rows: Sequence[tuple[str, str]]) -> None:
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")


def _base(args) -> Calibration:
    return load_calibration(args.base) if args.base else load_calibration(default_calibration_path())


def _report_and_save(args, fit, title: str, key: str, comment: str,
                     table: Callable[[], tuple[list[tuple[str, str]], str]], **fields: float) -> int:
    """The fit -> print -> save flow of ``motor`` and ``load-cell``: print ``fit``'s status; if it
    succeeded, print its parameters (``table()`` gives the parameter rows and the RMSE text), store
    its report under ``fits[key]`` and ``fields`` in the base calibration, and save it.  Returns the
    exit code (3 = the fit failed)."""
    print(f"{title} ({args.data}): {fit.status}: {fit.message}")
    if not fit.success:
        return 3
    params, rmse = table()
    _print_table([*params,
                  ("r_squared", f"{fit.r_squared:.6f}"),
                  ("rmse", rmse),
                  ("points", f"{fit.n} (dof {fit.dof})")])
    base = _base(args)
    fits = dict(base.fits)
    fits[key] = fit.report() | {"data": str(args.data)}
    cal = replace(base, fits=fits, **fields)
    out = save_calibration(cal, args.output, comment=f"{comment} from {args.data}")
    print(f"wrote {out}")
    return 0


def _cmd_motor(args) -> int:
    known, measured, sigma = read_pairs(args.data, "motor", lever_arm=args.lever_arm, g=args.g)
    fit = fit_motor(known, measured, current_sigma=sigma)
    return _report_and_save(
        args, fit, "motor torque constant fit", "motor", "motor fit",
        lambda: ([("torque_constant", f"{fit.torque_constant:.6g} +- {fit.torque_constant_sigma:.2g} N m/A"),
                  ("torque_offset", f"{fit.torque_offset:.6g} +- {fit.torque_offset_sigma:.2g} N m")],
                 f"{fit.rmse_current:.3g} A = {fit.rmse_torque:.3g} N m"),
        torque_constant=fit.torque_constant, torque_offset=fit.torque_offset)


def _cmd_load_cell(args) -> int:
    known, measured, sigma = read_pairs(args.data, "load_cell", g=args.g)
    fit = fit_load_cell(known, measured, raw_sigma=sigma)
    return _report_and_save(
        args, fit, "load cell fit", "load_cell", "load-cell fit",
        lambda: ([("tare", f"{fit.tare:.6g} +- {fit.tare_sigma:.2g} counts"),
                  ("scale", f"{fit.scale:.6g} +- {fit.scale_sigma:.2g} N/count")],
                 f"{fit.rmse_counts:.3g} counts = {fit.rmse_force:.3g} N"),
        load_cell_tare=fit.tare, load_cell_scale=fit.scale)


def _cmd_record(args) -> int:
    cal = _base(args)
    means = record_means(args.port, duration=args.duration, settle=args.settle, baudrate=args.baud,
                         calibration=cal)
    path = Path(args.csv)
    new = not path.exists() or path.stat().st_size == 0
    if args.kind == "motor":
        if args.torque is not None:
            header, known = "torque_nm", [args.torque]
        elif args.mass is not None and args.lever_arm is not None:
            header, known = "mass_kg,lever_arm_m", [args.mass, args.lever_arm]
        else:
            raise DriverError("record motor needs --torque, or --mass and --lever-arm")
        header += ",current_a,current_sigma_a"
        row = known + [means.current, means.current_sigma]
    else:
        if args.force is not None:
            header, known = "force_n", [args.force]
        elif args.mass is not None:
            header, known = "mass_kg", [args.mass]
        else:
            raise DriverError("record load_cell needs --force or --mass")
        header += ",raw_counts,raw_sigma"
        row = known + [means.raw_counts, means.raw_sigma]
    if not new:
        first = next((ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")), "")
        if first.strip() != header:
            raise DriverError(f"{path} has header {first!r}, this recording needs {header!r}: use another file")
    with path.open("a") as fh:
        if new:
            fh.write(header + "\n")
        fh.write(",".join(f"{v:.9g}" for v in row) + "\n")
    print(f"{args.kind}: current {means.current:.6g} A (+- {means.current_sigma:.2g}), load cell "
          f"{means.raw_counts:.1f} counts (+- {means.raw_sigma:.2g}) over {means.samples} samples -> {path}")
    return 0


def _cmd_check(args) -> int:
    cal = load_calibration(args.calibration)
    print(f"{args.calibration}: valid")
    _print_table([
        ("torque_constant", f"{cal.torque_constant:.6g} N m/A"), ("torque_offset", f"{cal.torque_offset:.6g} N m"),
        ("load_cell tare", f"{cal.load_cell_tare:.6g} counts"), ("load_cell scale", f"{cal.load_cell_scale:.6g} N/count"),
        ("shunt", f"{cal.shunt_ohms:g} ohm"), ("encoder", f"{cal.counts_per_rev:g} counts/rev, direction {cal.encoder_direction:+d}"),
    ])
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``finray-calibrate`` argument parser."""
    p = argparse.ArgumentParser(prog="finray-calibrate", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    def common_fit(sp):
        sp.add_argument("data", help="CSV of recorded pairs (see README)")
        sp.add_argument("-o", "--output", required=True, help="calibration YAML to write")
        sp.add_argument("--base", help="calibration to start from (default: the package default)")
        sp.add_argument("--g", type=float, default=G_STANDARD, help="local gravity [m/s^2]")

    m = sub.add_parser("motor", help="fit torque constant and offset from (torque, current) pairs (Fig. 9)")
    common_fit(m)
    m.add_argument("--lever-arm", type=float, help="lever arm [m] when the CSV gives mass_kg only")
    m.set_defaults(func=_cmd_motor)
    lc = sub.add_parser("load-cell", help="fit tare and scale from (force or mass, raw counts) pairs")
    common_fit(lc)
    lc.set_defaults(func=_cmd_load_cell)
    r = sub.add_parser("record", help="average one loading state from the board and append it to a CSV")
    r.add_argument("kind", choices=["motor", "load_cell"])
    r.add_argument("--port", required=True)
    r.add_argument("--baud", type=int, default=1_000_000)
    r.add_argument("--csv", required=True, help="CSV to append to (created with a header)")
    r.add_argument("--torque", type=float, help="known torque [N m]")
    r.add_argument("--mass", type=float, help="known mass [kg]")
    r.add_argument("--lever-arm", type=float, help="lever arm [m] (motor, with --mass)")
    r.add_argument("--force", type=float, help="known force [N] (load_cell)")
    r.add_argument("--duration", type=float, default=2.0, help="averaging window [s]")
    r.add_argument("--settle", type=float, default=0.5, help="seconds discarded first")
    r.add_argument("--base", help="calibration for the INA219 conversion (default: package default)")
    r.set_defaults(func=_cmd_record)
    c = sub.add_parser("check", help="validate a calibration file and print it")
    c.add_argument("calibration")
    c.set_defaults(func=_cmd_check)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``finray-calibrate``: exit 0 on success, 2 on bad input, 3 when a fit fails."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except DriverError as err:
        print(f"finray-calibrate: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
