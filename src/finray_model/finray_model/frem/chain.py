"""Planar serial chain of rigid elements: geometry, forward kinematics, Jacobians.

This is the kinematic half of the Finite Rigid Elements Method (paper section II.B, eqs. 1-3
and 23), specialised to the planar case the paper uses (all alpha = 0, d = 0 in Table III), so
each homogeneous transform (eq. 1) reduces to a rotation by theta_i about z and a translation
a_{i-1} along the previous link's x axis.

Conventions (docs/conventions.md):
- Frame ``finray_base``: origin on the axis of joint 1, x along the undeflected finger from base
  to tip, y in the finger plane, z = x cross y out of the plane (REP 103, right-handed).
- Modified DH (Craig), as Table III: joint 1 sits at ``base_offset`` (a_0, 0 for the paper's
  finger) along x; link i runs from joint i to joint i+1 and has length ``lengths[i-1]`` (a_i);
  the last link ends at the fingertip.  Table III: a = 13, 10 x 6, 29 mm.
- Generalised coordinates theta_1..theta_N are *relative* joint angles, counter-clockwise
  positive about +z.  The absolute orientation of link i is phi_i = theta_1 + ... + theta_i.
- Links and joints are numbered from 1 in the API (as in the paper); arrays are 0-based.
- SI units throughout: metres, radians, newtons, N m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from .errors import ChainError

__all__ = ["PAPER_LENGTHS", "Chain", "ChainError", "parabolic_law"]

#: Link lengths a_1..a_8 of Table III [m].
PAPER_LENGTHS = np.array([13.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 29.0]) * 1e-3
#: First-joint stiffness and damping of Table V [N m/rad], [N m s/rad].
PAPER_K1 = 0.897
PAPER_C1 = 0.090


def parabolic_law(first: float, n: int) -> np.ndarray:
    """Parabolic distribution of eq. (19): ``x_i = first * (1 - (i-1)/(N-1))**2``, i = 1..N.

    The value reaches exactly 0 at the last joint (i = N).  For N = 1 the single joint gets
    ``first``.  Used for both stiffness (k_1) and damping (c_1), as the paper does.
    """
    if n < 1:
        raise ChainError(f"number of joints must be >= 1, got {n}")
    if not np.isfinite(first) or first < 0:
        raise ChainError(f"first-joint value must be finite and >= 0, got {first}")
    if n == 1:
        return np.array([float(first)])
    i = np.arange(1, n + 1)
    return first * (1.0 - (i - 1) / (n - 1)) ** 2


def _as_positive_array(
    name: str, values: ArrayLike, n: int | None = None, allow_zero: bool = False
) -> np.ndarray:
    arr = np.array(values, dtype=float).reshape(-1)
    if n is not None and arr.size != n:
        raise ChainError(f"{name} must have {n} entries, got {arr.size}")
    if arr.size == 0:
        raise ChainError(f"{name} must not be empty")
    if not np.all(np.isfinite(arr)):
        raise ChainError(f"{name} must be finite, got {arr}")
    bad = arr < 0 if allow_zero else arr <= 0
    if np.any(bad):
        kind = "non-negative" if allow_zero else "positive"
        raise ChainError(f"{name} must be {kind}, got {arr}")
    arr.setflags(write=False)
    return arr


def _check_stiffness_matrix(matrix: ArrayLike, n: int) -> np.ndarray:
    """A coupled joint stiffness: (N, N), finite, symmetric (to 1e-9 of its largest entry; then
    made exactly symmetric), positive semi-definite with the null space of its free hinges only:
    the joints whose row (and column) is zero are free hinges (as k_j = 0 of a diagonal chain),
    the others' block must be positive definite (Cholesky)."""
    k: np.ndarray = np.array(matrix, dtype=float)
    if k.shape != (n, n):
        raise ChainError(f"stiffness_matrix must be {n} x {n} (one row per joint), got {k.shape}")
    if not np.all(np.isfinite(k)):
        raise ChainError("stiffness_matrix must be finite")
    scale = float(np.max(np.abs(k)))
    if scale == 0.0:
        raise ChainError("stiffness_matrix must not be zero")
    asym = float(np.max(np.abs(k - k.T)))
    if asym > 1e-9 * scale:
        raise ChainError(
            f"stiffness_matrix must be symmetric (a conservative spring), largest |K - K^T| "
            f"{asym:.3g} N m/rad"
        )
    k = 0.5 * (k + k.T)
    free = np.all(k == 0.0, axis=1)
    kept = k[np.ix_(~free, ~free)]
    try:
        np.linalg.cholesky(kept)
    except np.linalg.LinAlgError:
        low = float(np.linalg.eigvalsh(kept)[0])
        raise ChainError(
            f"stiffness_matrix must be positive definite (a stable spring; zero rows and columns "
            f"are free hinges), its smallest eigenvalue is {low:.3g} N m/rad"
        ) from None
    k.setflags(write=False)
    return k


@dataclass(frozen=True)
class Chain:
    """A planar chain of N rigid links joined by N torsional spring-damper joints.

    Attributes:
        lengths: link lengths a_1..a_N [m] (link i from joint i to joint i+1 / the tip).
        stiffness: joint stiffnesses k_1..k_N [N m/rad]; zero is allowed (a free hinge).  For a
            coupled chain the diagonal of ``stiffness_matrix`` (None: taken from it).
        damping: joint damping c_1..c_N [N m s/rad]; zero is allowed.
        base_offset: a_0, distance from the frame origin to joint 1 along x [m].
        stiffness_matrix: None (the paper's diag(k)), or a coupled joint stiffness K (N, N),
            symmetric positive definite except for free-hinge rows: the spring moments are
            K theta (docs/frem_coupled.md).
        motor_vector: None (e_1: the motor torque acts on joint 1 only, as in the paper) or b
            (N,) with b_1 = 1: the generalised force of a unit motor torque, tau b (a structure
            condensed onto a free hub, docs/frem_coupled.md).
    """

    lengths: np.ndarray
    stiffness: np.ndarray = field(default=None)  # type: ignore[arg-type]  # None: diag(K)
    damping: np.ndarray = field(default=None)  # type: ignore[arg-type]  # None: zeros, set below
    base_offset: float = 0.0
    stiffness_matrix: np.ndarray | None = None
    motor_vector: np.ndarray | None = None

    def __post_init__(self) -> None:
        lengths = _as_positive_array("lengths", self.lengths)
        n = lengths.size
        matrix = None
        if self.stiffness_matrix is not None:
            matrix = _check_stiffness_matrix(self.stiffness_matrix, n)
            if self.stiffness is None:
                object.__setattr__(self, "stiffness", np.diag(matrix).copy())
            elif not np.array_equal(np.asarray(self.stiffness, dtype=float), np.diag(matrix)):
                raise ChainError("stiffness must be the diagonal of stiffness_matrix (or None)")
        elif self.stiffness is None:
            raise ChainError("a chain needs stiffness (or stiffness_matrix)")
        stiffness = _as_positive_array("stiffness", self.stiffness, n, allow_zero=True)
        motor = None
        if self.motor_vector is not None:
            motor = np.array(self.motor_vector, dtype=float).reshape(-1)
            if motor.size != n or not np.all(np.isfinite(motor)) or motor[0] != 1.0:
                raise ChainError(
                    f"motor_vector must be {n} finite entries with b_1 = 1, got {self.motor_vector}"
                )
            if np.all(motor[1:] == 0.0):
                motor = None
            else:
                motor.setflags(write=False)
        object.__setattr__(self, "stiffness_matrix", matrix)
        object.__setattr__(self, "motor_vector", motor)
        damping = np.zeros(n) if self.damping is None else self.damping
        damping = _as_positive_array("damping", damping, n, allow_zero=True)
        if not np.isfinite(self.base_offset) or self.base_offset < 0:
            raise ChainError(f"base_offset must be finite and >= 0, got {self.base_offset}")
        object.__setattr__(self, "lengths", lengths)
        object.__setattr__(self, "stiffness", stiffness)
        object.__setattr__(self, "damping", damping)
        object.__setattr__(self, "base_offset", float(self.base_offset))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def paper(cls, k1: float = PAPER_K1, c1: float = PAPER_C1) -> Chain:
        """The finger of Table III with the parabolic stiffness/damping of eq. (19), Table V."""
        n = PAPER_LENGTHS.size
        return cls(PAPER_LENGTHS, parabolic_law(k1, n), parabolic_law(c1, n))

    @classmethod
    def uniform(
        cls,
        total_length: float,
        n: int,
        stiffness: ArrayLike,
        damping: ArrayLike = 0.0,
        base_offset: float = 0.0,
    ) -> Chain:
        """N equal links of ``total_length / n``; scalar or per-joint stiffness and damping."""
        if n < 1:
            raise ChainError(f"n must be >= 1, got {n}")
        lengths = np.full(n, total_length / n)
        return cls(
            lengths, np.broadcast_to(stiffness, (n,)), np.broadcast_to(damping, (n,)), base_offset
        )

    # ------------------------------------------------------------------ properties
    @property
    def coupled(self) -> bool:
        """True for a chain with a coupled stiffness matrix or a motor vector (not the paper's
        diagonal springs with the motor on joint 1)."""
        return self.stiffness_matrix is not None or self.motor_vector is not None

    @property
    def stiffness_dense(self) -> np.ndarray:
        """K (N, N): ``stiffness_matrix`` or diag(``stiffness``)."""
        if self.stiffness_matrix is not None:
            return self.stiffness_matrix
        return np.diag(self.stiffness)

    @property
    def motor_generalised_force(self) -> np.ndarray:
        """b (N,): the generalised force of a unit motor torque (e_1 unless ``motor_vector``)."""
        if self.motor_vector is not None:
            return self.motor_vector
        b = np.zeros(self.n)
        b[0] = 1.0
        return b

    @property
    def n(self) -> int:
        """Number of joints (= number of links)."""
        return self.lengths.size

    @property
    def total_length(self) -> float:
        """Length from the frame origin to the fingertip along the chain [m]."""
        return self.base_offset + float(self.lengths.sum())

    @property
    def joint_arclength(self) -> np.ndarray:
        """Arc-length position s_i of joints 1..N along the undeformed chain [m]."""
        return self.base_offset + np.concatenate(([0.0], np.cumsum(self.lengths)[:-1]))

    # ------------------------------------------------------------------ kinematics
    def _check_theta(self, theta: ArrayLike) -> np.ndarray:
        arr: np.ndarray = np.asarray(theta, dtype=float)
        if arr.shape[-1:] != (self.n,):
            raise ChainError(f"theta must have last dimension {self.n}, got shape {arr.shape}")
        return arr

    def link_orientations(self, theta: ArrayLike) -> np.ndarray:
        """Absolute orientations phi_i = theta_1 + ... + theta_i (eq. 3, rotation part) [rad]."""
        return np.cumsum(self._check_theta(theta), axis=-1)

    def joint_positions(self, theta: ArrayLike) -> np.ndarray:
        """Positions of joints 1..N and the fingertip, shape (..., N+1, 2) [m] (eq. 3)."""
        phi = self.link_orientations(theta)
        steps = self.lengths * np.stack((np.cos(phi), np.sin(phi)), axis=-1).swapaxes(-1, -2)
        # steps: (..., 2, N) -> cumulative positions
        pos = np.cumsum(steps, axis=-1).swapaxes(-1, -2)
        origin = np.zeros((*pos.shape[:-2], 1, 2))
        origin[..., 0, 0] = self.base_offset
        return np.concatenate((origin, origin + pos), axis=-2)

    def fingertip(self, theta: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Fingertip position (..., 2) [m] and orientation (...) [rad]."""
        th = self._check_theta(theta)
        if th.ndim == 1:  # one configuration (the estimator's per-sample read-out): scalar sums,
            x = y = phi = 0.0  # in the order of joint_positions' cumulative sums (same rounding)
            for a, t in zip(self.lengths.tolist(), th.tolist(), strict=True):
                phi += t
                x += a * math.cos(phi)
                y += a * math.sin(phi)
            return np.array([self.base_offset + x, y]), np.asarray(phi)
        return self.joint_positions(th)[..., -1, :], self.link_orientations(th)[..., -1]

    def point_on_link(self, theta: ArrayLike, link: int, offset: float) -> np.ndarray:
        """Position (..., 2) of the point ``offset`` metres along link ``link`` (1-based) from its
        joint."""
        self._check_link(link, offset)
        joints = self.joint_positions(theta)
        phi = self.link_orientations(theta)[..., link - 1]
        return joints[..., link - 1, :] + offset * np.stack((np.cos(phi), np.sin(phi)), axis=-1)

    def point_jacobian(self, theta: ArrayLike, link: int, offset: float) -> np.ndarray:
        """Planar Jacobian (3, N) of a point on ``link`` (eq. 23, planar rows x, y, rotation z).

        Column j is z_j x (p - o_j) stacked over the z rotation for joints j <= link, and zero
        for the joints beyond the link (they do not move the point).
        """
        theta = self._check_theta(theta)
        if theta.ndim != 1:
            raise ChainError("point_jacobian takes a single configuration (1-D theta)")
        p = self.point_on_link(theta, link, offset)
        o = self.joint_positions(theta)[:-1]
        jac = np.zeros((3, self.n))
        d = p - o[:link]
        jac[0, :link] = -d[:, 1]  # z x d = (-d_y, d_x)
        jac[1, :link] = d[:, 0]
        jac[2, :link] = 1.0
        return jac

    def _check_link(self, link: int, offset: float) -> None:
        if not 1 <= link <= self.n:
            raise ChainError(f"link must be in 1..{self.n}, got {link}")
        a = self.lengths[link - 1]
        if not (np.isfinite(offset) and -1e-12 <= offset <= a + 1e-12):
            raise ChainError(f"offset on link {link} must be within [0, {a:g}] m, got {offset}")
