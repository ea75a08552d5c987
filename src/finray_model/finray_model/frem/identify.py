"""Identification of k_1 (and c_1) from measured (M, F, theta, theta_dot): eq. 20 generalised.

With the stiffness and damping laws k_i = k_1 w_i, c_i = c_1 w_i (w_i = (1 - (i-1)/(N-1))^2 for
the parabolic law of eq. 19, or any given shape), every joint equation of every sample

    k_1 w_i theta_i + c_1 w_i theta_dot_i = M [i = 1] + Q_i(theta; F u)        (eqs. 17, 18, 24)

is linear in (k_1, c_1), so they are estimated by least squares over all joints and samples,
with covariance s^2 (A^T A)^-1, s^2 = RSS / (m - p).  c_1 needs non-zero velocities; a static
data set (Table IV) identifies k_1 only.

``motor_model="joint1"`` (default, docs/conventions.md) puts M on joint 1 only;
``motor_model="paper"`` reproduces eqs. 18/20 as printed, with M on every joint's equation.
:func:`paper_table_iv` applies it to the paper's Table IV and :func:`format_table_v_comparison`
prints the resulting stiffness distribution beside Table V.  The numbers are what the model gives:
nothing is tuned to match the paper.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from . import kernels as _k
from .chain import PAPER_C1, PAPER_K1, PAPER_LENGTHS, Chain
from .errors import IdentificationError

__all__ = [
    "PAPER_TABLE_IV",
    "PAPER_TABLE_V",
    "IdentificationData",
    "IdentificationResult",
    "format_table_v_comparison",
    "identify",
    "paper_table_iv",
    "read_csv",
    "table_iv_variants",
]

FloatArray = npt.NDArray[np.float64]

#: Table IV: moment [N m], contact force [N], theta_1..theta_8 [rad] (as printed).
PAPER_TABLE_IV: dict[str, Any] = {
    "moment": 0.49,
    "force": 5.6,
    "theta": np.array([-0.203, -0.106, -0.041, 0.079, 0.207, 0.302, 0.111, -0.026]),
}
#: Table V: stiffness k_1..k_7 [N m/rad] and damping c_1..c_7 [N m s/rad] (as printed).
PAPER_TABLE_V = {
    "stiffness": np.array([0.897, 0.659, 0.458, 0.293, 0.165, 0.073, 0.018]),
    "damping": np.array([0.090, 0.066, 0.046, 0.029, 0.017, 0.007, 0.002]),
}


@dataclass(frozen=True)
class IdentificationData:
    """Samples for identification.

    Attributes:
        moment: motor torques M (S,) [N m].
        force: contact-force magnitudes F (S,) [N] (along ``direction``).
        theta: link angles (S, N) [rad]; theta_dot: their rates (S, N) [rad/s] or None.
        link, offset: where the contact force acts (1-based link, metres).
        direction: unit direction u of the force the load cell applies to the finger, or
            "normal" (F along the link's left normal).
    """

    moment: FloatArray
    force: FloatArray
    theta: FloatArray
    theta_dot: FloatArray | None
    link: int
    offset: float
    direction: tuple[float, float] | str = (0.0, -1.0)

    def __post_init__(self) -> None:
        m = np.atleast_1d(np.asarray(self.moment, dtype=float))
        f = np.atleast_1d(np.asarray(self.force, dtype=float))
        th = np.atleast_2d(np.asarray(self.theta, dtype=float))
        if m.ndim != 1 or f.shape != m.shape or th.shape[0] != m.size:
            raise IdentificationError(
                f"moment ({m.shape}), force ({f.shape}) and theta ({th.shape}) must have one row "
                f"per sample"
            )
        td = None
        if self.theta_dot is not None:
            td = np.atleast_2d(np.asarray(self.theta_dot, dtype=float))
            if td.shape != th.shape:
                raise IdentificationError(
                    f"theta_dot must have the shape of theta {th.shape}, got {td.shape}"
                )
        for name, arr in (("moment", m), ("force", f), ("theta", th), ("theta_dot", td)):
            if arr is not None and not np.all(np.isfinite(arr)):
                raise IdentificationError(f"{name} must be finite")
        d: str | tuple[float, float]
        if isinstance(self.direction, str):
            if self.direction != "normal":
                raise IdentificationError(
                    f"direction must be a 2-vector or 'normal', got {self.direction!r}"
                )
            d = self.direction
        else:
            u = np.asarray(self.direction, dtype=float).reshape(-1)
            if u.size != 2 or not np.all(np.isfinite(u)) or np.hypot(*u) < 1e-12:
                raise IdentificationError(
                    f"direction must be a non-zero 2-vector, got {self.direction!r}"
                )
            d = (float(u[0] / np.hypot(*u)), float(u[1] / np.hypot(*u)))
        object.__setattr__(self, "moment", m)
        object.__setattr__(self, "force", f)
        object.__setattr__(self, "theta", th)
        object.__setattr__(self, "theta_dot", td)
        object.__setattr__(self, "direction", d)
        object.__setattr__(self, "link", int(self.link))
        object.__setattr__(self, "offset", float(self.offset))


@dataclass(frozen=True)
class IdentificationResult:
    """k_1, c_1 (c_1 NaN when not identifiable), their 1-sigma, covariance and the fit."""

    k1: float
    c1: float
    k1_sigma: float
    c1_sigma: float
    covariance: FloatArray
    stiffness: FloatArray
    damping: FloatArray
    residual: FloatArray
    rss: float
    dof: int
    joints: tuple[int, ...]
    motor_model: str
    success: bool
    message: str


def _shape(law: str | npt.ArrayLike, n: int) -> FloatArray:
    if isinstance(law, str):
        if law != "parabolic":
            raise IdentificationError(
                f"law must be 'parabolic' or a per-joint shape array, got {law!r}"
            )
        return np.array([1.0]) if n == 1 else (1.0 - np.arange(n) / (n - 1)) ** 2
    w = np.asarray(law, dtype=float).reshape(-1)
    if w.size != n or not np.all(np.isfinite(w)) or np.any(w < 0) or w[0] <= 0:
        raise IdentificationError(
            f"stiffness shape must be {n} finite values >= 0 with w_1 > 0, got {law!r}"
        )
    return w / float(w[0])


def identify(
    lengths: npt.ArrayLike,
    data: IdentificationData,
    *,
    law: str | npt.ArrayLike = "parabolic",
    joints: Sequence[int] | None = None,
    motor_model: str = "joint1",
    base_offset: float = 0.0,
    with_damping: bool | None = None,
) -> IdentificationResult:
    """Least-squares k_1 (and c_1) over the chosen joint equations of all samples.

    Args:
        lengths: link lengths (N,) [m].
        data: the samples.
        law: "parabolic" (eq. 19) or a per-joint shape w (k_i = k_1 w_i / w_1).
        joints: 1-based joint equations used (default all N).
        motor_model: "joint1" (motor torque on joint 1 only) or "paper" (M on every equation).
        with_damping: fit c_1 too (default: when velocities are given and not all zero).
    """
    lengths = np.asarray(lengths, dtype=float)
    n = lengths.size
    chain = Chain(lengths, np.ones(n), base_offset=base_offset)  # geometry only
    if data.theta.shape[1] != n:
        raise IdentificationError(
            f"theta has {data.theta.shape[1]} angles per sample, the chain {n} joints"
        )
    if not 1 <= data.link <= n:
        raise IdentificationError(f"contact link must be within 1..{n}, got {data.link}")
    if not 0 <= data.offset <= lengths[data.link - 1] + 1e-12:
        raise IdentificationError(
            f"contact offset must be within [0, {lengths[data.link - 1]:g}] m, got {data.offset}"
        )
    if motor_model not in ("joint1", "paper"):
        raise IdentificationError(f"motor_model must be 'joint1' or 'paper', got {motor_model!r}")
    w = _shape(law, n)
    rows = np.arange(n) if joints is None else np.asarray(sorted({int(j) - 1 for j in joints}))
    if rows.size == 0 or rows.min() < 0 or rows.max() >= n:
        raise IdentificationError(f"joints must be within 1..{n}, got {joints!r}")
    if with_damping is None:
        with_damping = data.theta_dot is not None and bool(np.any(data.theta_dot != 0))
    if with_damping and data.theta_dot is None:
        raise IdentificationError("c_1 needs joint velocities (theta_dot)")
    A_rows, b_rows = [], []
    nocon = np.zeros((0, _k.CONTACT_COLS))
    for s in range(data.moment.size):
        th = np.ascontiguousarray(data.theta[s])
        if data.direction == "normal":
            row = np.array(
                [[_k.LOAD_FOLLOWER, data.link - 1, data.offset, data.force[s], 0.0, 0.0]]
            )
        else:
            u = data.direction
            row = np.array(
                [
                    [
                        _k.LOAD_FIXED_FORCE,
                        data.link - 1,
                        data.offset,
                        data.force[s] * u[0],
                        data.force[s] * u[1],
                        0.0,
                    ]
                ]
            )
        Q, _, _, _ = _k.generalized_force(
            chain.lengths, chain.base_offset, row, nocon, th, np.zeros(0)
        )
        b = Q.copy()
        if motor_model == "joint1":
            b[0] += data.moment[s]
        else:
            b += data.moment[s]
        cols = [w * th]
        if with_damping and data.theta_dot is not None:  # checked above: velocities given
            cols.append(w * data.theta_dot[s])
        A_rows.append(np.column_stack(cols)[rows])
        b_rows.append(b[rows])
    A = np.vstack(A_rows)
    b = np.concatenate(b_rows)
    p, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = b - A @ p
    m, q = A.shape
    dof = m - q
    rss = float(r @ r)
    rank = np.linalg.matrix_rank(A)
    ok = rank == q
    s2 = rss / dof if dof > 0 else np.nan
    cov = s2 * np.linalg.pinv(A.T @ A) if ok else np.full((q, q), np.nan)
    k1 = float(p[0])
    c1 = float(p[1]) if with_damping else np.nan
    sig = np.sqrt(np.maximum(np.diag(cov), 0.0)) if ok else np.full(q, np.nan)
    msg = "ok"
    if not ok:
        msg = "design matrix rank-deficient: parameters not identifiable from these samples"
    elif k1 <= 0:
        ok = False
        msg = (
            f"fitted k_1 = {k1:.4g} <= 0: the data contradict the model "
            "(signs, contact point or motor model)"
        )
    if not with_damping:
        msg += "; c_1 not identified (no velocities)"
    return IdentificationResult(
        k1,
        c1,
        float(sig[0]),
        float(sig[1]) if with_damping else np.nan,
        cov,
        k1 * w,
        (c1 * w) if with_damping else np.full(n, np.nan),
        r,
        rss,
        int(dof),
        tuple(int(j) + 1 for j in rows),
        motor_model,
        bool(ok),
        msg,
    )


def read_csv(
    path: str | Path,
    *,
    link: int,
    offset: float,
    direction: tuple[float, float] | str = (0.0, -1.0),
) -> IdentificationData:
    """Samples from a CSV with a header: ``moment, force, theta_1..theta_N[,
    theta_dot_1..theta_dot_N]``.

    Units SI (N m, N, rad, rad/s); a ``time`` column, if any, is ignored.
    """
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as err:
        raise IdentificationError(f"Could not read identification CSV {path}: {err}") from None
    if not rows:
        raise IdentificationError(f"{path}: no samples")
    cols = rows[0].keys()
    nth = sum(1 for c in cols if c.startswith("theta_") and not c.startswith("theta_dot_"))
    need = ["moment", "force"] + [f"theta_{i}" for i in range(1, nth + 1)]
    missing = [c for c in need if c not in cols]
    if nth == 0 or missing:
        raise IdentificationError(
            f"{path}: missing columns {missing or ['theta_1..theta_N']}; have {list(cols)}"
        )
    has_dot = all(f"theta_dot_{i}" in cols for i in range(1, nth + 1))
    try:
        M = np.array([float(r["moment"]) for r in rows])
        F = np.array([float(r["force"]) for r in rows])
        th = np.array([[float(r[f"theta_{i}"]) for i in range(1, nth + 1)] for r in rows])
        td = (
            np.array([[float(r[f"theta_dot_{i}"]) for i in range(1, nth + 1)] for r in rows])
            if has_dot
            else None
        )
    except (TypeError, ValueError) as err:
        raise IdentificationError(f"{path}: non-numeric value: {err}") from None
    return IdentificationData(M, F, th, td, link, offset, direction)


def paper_table_iv(
    *,
    theta_sign: float = 1.0,
    link: int = 5,
    offset: float = 0.0,
    direction: tuple[float, float] | str = (0.0, -1.0),
) -> IdentificationData:
    """Table IV as one static sample (contact on link 5; eq. 20 puts it at joint 5, offset 0)."""
    t = PAPER_TABLE_IV
    return IdentificationData(
        np.array([t["moment"]]),
        np.array([t["force"]]),
        theta_sign * t["theta"][None, :],
        None,
        link,
        offset,
        direction,
    )


def table_iv_variants() -> list[tuple[str, IdentificationResult]]:
    """k_1 from Table IV under the readings the paper leaves open (see docs/frem.md)."""
    out = []
    L = PAPER_LENGTHS
    cases: list[tuple[str, dict[str, Any], dict[str, Any]]] = [
        (
            "paper eqs. 18/20 as printed: M on every joint, joints 1-4, F at joint 5, angles as "
            "printed",
            {"theta_sign": 1.0},
            {"joints": range(1, 5), "motor_model": "paper"},
        ),
        (
            "paper eqs. 18/20, angles sign-flipped (CW-positive table)",
            {"theta_sign": -1.0},
            {"joints": range(1, 5), "motor_model": "paper"},
        ),
        (
            "eq. 20 first row only (joint 1), F at joint 5, angles sign-flipped",
            {"theta_sign": -1.0},
            {"joints": [1], "motor_model": "paper"},
        ),
        (
            "joint 1 equation only, F at mid link 5, angles sign-flipped",
            {"theta_sign": -1.0, "offset": L[4] / 2},
            {"joints": [1], "motor_model": "joint1"},
        ),
        (
            "consistent model: M on joint 1, all 8 joints, F at mid link 5, angles as printed",
            {"theta_sign": 1.0, "offset": L[4] / 2},
            {"motor_model": "joint1"},
        ),
        (
            "consistent model, angles sign-flipped",
            {"theta_sign": -1.0, "offset": L[4] / 2},
            {"motor_model": "joint1"},
        ),
        (
            "consistent model, loaded joints 1-5 only, angles sign-flipped",
            {"theta_sign": -1.0, "offset": L[4] / 2},
            {"motor_model": "joint1", "joints": range(1, 6)},
        ),
    ]
    for label, dkw, ikw in cases:
        out.append((label, identify(L, paper_table_iv(**dkw), **ikw)))
    return out


def format_table_v_comparison(result: IdentificationResult | None = None) -> str:
    """Markdown: every Table IV reading's k_1 and, for ``result`` (default: the consistent model
    with all joints and flipped angles), the stiffness distribution beside Table V."""
    variants = table_iv_variants()
    lines = ["| Table IV reading | k_1 [N m/rad] | 1-sigma | fit |", "|---|---|---|---|"]
    for label, res in variants:
        lines.append(
            f"| {label} | {res.k1:.4f} | {res.k1_sigma:.4f} | "
            f"{'ok' if res.success else res.message} |"
        )
    chosen = result if result is not None else variants[5][1]
    lines += [
        "",
        "| joint i | " + " | ".join(str(i) for i in range(1, 8)) + " |",
        "|---|" + "---|" * 7,
        "| Table V k_i | " + " | ".join(f"{v:.3f}" for v in PAPER_TABLE_V["stiffness"]) + " |",
        "| this model k_i | " + " | ".join(f"{v:.3f}" for v in chosen.stiffness[:7]) + " |",
        "| Table V c_i | " + " | ".join(f"{v:.3f}" for v in PAPER_TABLE_V["damping"]) + " |",
        "",
        f"'this model': {variants[5][0]} (k_1 = {chosen.k1:.4f} +- {chosen.k1_sigma:.4f}). "
        f"Table V is eq. 19 applied to k_1 = {PAPER_K1}, c_1 = {PAPER_C1}; c_1 cannot come from "
        "Table IV (a static sample has no velocities).",
    ]
    return "\n".join(lines)
