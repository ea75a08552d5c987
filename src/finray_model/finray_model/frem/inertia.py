"""Inertial parameters of the rigid elements: mass, centre of mass and rotational inertia per link.

The Newton-Euler recursion of the paper (eqs. 10-11) needs, for every link i, its mass m_i, the
position of its centre of mass in the link frame (``^iP_ci``) and its inertia about the centre of
mass (``^ciI_i``; only I_zz matters in the plane).  The paper gives none of them, so they are
derived here from the finger's geometry (section II.A) and the density of TPU 95A.

Geometry assumed (:class:`FinRayGeometry`, every value a keyword argument):

- In-plane profile: a symmetric trapezoid about the chain's centre line, base width 32 mm tapering
  linearly to 16 mm at the tip over 100 mm (Fig. 3b).
- Out-of-plane depth 30 mm: the paper's optimised "finger width" (section III.A).
- Walls: front beam 1 mm (the contact side, +y, where eq. 26 pushes along -y), back beam 2 mm
  (-y side), bottom beam 2 mm across the base (Fig. 3a); ribs 1 mm thick every 10 mm at -15 deg.
- Density 1220 kg/m^3 (TPU 95A).

The finger is hollow, so the effective cross-section is the wall material only.  Per unit length
of centre line, the material area is ``t_f + t_b`` (the two walls, corrected for their slope)
plus the ribs smeared uniformly over their spacing: ``t_r * w(s) / (S cos beta)``.  That is an
effective fill of about 20 % of the solid trapezoid at the base and 29 % at the tip, a total of
about 22 g.  Transversely, the walls sit at y = +-w/2 and the ribs spread over the width, which
gives the in-plane rotational inertia; the thicker back wall moves each link's centre of mass
towards -y (``com_lateral``).  The bottom beam belongs to link 1 (it is clamped on the motor
shaft).  The profile is stretched over the chain's length (102 mm for Table III) with the total
mass kept.

Every value can be overridden (:class:`LinkInertia` from explicit arrays, ``uniform_rods``,
``scaled``), e.g. to study the tiny-mass limit.
See docs/frem-dynamics.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from .chain import Chain
from .errors import DynamicsError

__all__ = ["TPU95A_DENSITY", "FinRayGeometry", "LinkInertia"]

FloatArray = npt.NDArray[np.float64]

#: Density of TPU 95A [kg/m^3] (printed, solid material).
TPU95A_DENSITY = 1220.0

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(4)  # exact for the cubic integrands below


@dataclass(frozen=True)
class FinRayGeometry:
    """Fin Ray finger geometry of section II.A (SI units; defaults from the paper).

    Attributes:
        length: finger length along the centre line [m] (100 mm).
        base_width: in-plane width of the trapezoid at the base [m] (32 mm).
        tip_width: in-plane width at the tip [m] (16 mm).
        depth: out-of-plane thickness [m] (30 mm, the optimised finger width of section III.A).
        front_wall: front (contact side, +y) beam thickness [m] (1 mm).
        back_wall: back (-y side) beam thickness [m] (2 mm).
        bottom_wall: bottom beam thickness [m] (2 mm), part of link 1.
        rib_thickness: rib thickness [m] (1 mm).
        rib_spacing: rib spacing along the finger [m] (10 mm).
        rib_angle: rib angle to the transverse direction [rad] (-15 deg).
        density: material density [kg/m^3] (TPU 95A).
    """

    length: float = 0.100
    base_width: float = 0.032
    tip_width: float = 0.016
    depth: float = 0.030
    front_wall: float = 0.001
    back_wall: float = 0.002
    bottom_wall: float = 0.002
    rib_thickness: float = 0.001
    rib_spacing: float = 0.010
    rib_angle: float = float(np.deg2rad(-15.0))
    density: float = TPU95A_DENSITY

    def __post_init__(self) -> None:
        for name in ("length", "base_width", "depth", "rib_spacing", "density"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise DynamicsError(f"geometry {name} must be finite and > 0, got {value}")
        for name in ("tip_width", "front_wall", "back_wall", "bottom_wall", "rib_thickness"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise DynamicsError(f"geometry {name} must be finite and >= 0, got {value}")
        if not (np.isfinite(self.rib_angle) and abs(self.rib_angle) < np.pi / 2 - 1e-6):
            raise DynamicsError(
                f"rib_angle must be within (-90, 90) deg, got {np.rad2deg(self.rib_angle)} deg"
            )

    def width(self, x: npt.ArrayLike) -> FloatArray:
        """In-plane width w(x) at distance x from the base [m]."""
        x = np.asarray(x, dtype=float)
        return self.base_width + (self.tip_width - self.base_width) * x / self.length

    def _wall_factor(self) -> float:
        # each wall is inclined by half the taper: its length per unit centre line
        slope = 0.5 * (self.tip_width - self.base_width) / self.length
        return float(np.hypot(1.0, slope))

    def _rib_fill(self) -> float:
        return float(self.rib_thickness / (self.rib_spacing * np.cos(self.rib_angle)))

    def linear_density(self, x: npt.ArrayLike) -> FloatArray:
        """Mass per unit centre-line length lambda(x) [kg/m]: walls plus smeared ribs."""
        w = self.width(x)
        walls = (self.front_wall + self.back_wall) * self._wall_factor()
        return self.density * self.depth * (walls + self._rib_fill() * w)

    def lateral_moment_density(self, x: npt.ArrayLike) -> FloatArray:
        """First moment of mass about the centre line per unit length, int y dm / dx [kg]."""
        w = self.width(x)
        walls = (
            self.front_wall - self.back_wall
        ) * self._wall_factor()  # front at +w/2, back at -w/2
        return self.density * self.depth * walls * 0.5 * w

    def transverse_inertia_density(self, x: npt.ArrayLike) -> FloatArray:
        """Second moment of mass about the centre line per unit length, int y^2 dm / dx [kg m]."""
        w = self.width(x)
        walls = (self.front_wall + self.back_wall) * self._wall_factor()
        return self.density * self.depth * (walls * 0.25 * w**2 + self._rib_fill() * w**3 / 12.0)

    def fill_fraction(self, x: npt.ArrayLike) -> FloatArray:
        """Effective fill: wall-and-rib material over the solid trapezoid section at x."""
        return self.linear_density(x) / (self.density * self.depth * self.width(x))

    @property
    def bottom_mass(self) -> float:
        """Mass of the bottom beam [kg] (clamped on the motor shaft, part of link 1)."""
        return self.density * self.depth * self.base_width * self.bottom_wall

    @property
    def mass(self) -> float:
        """Total finger mass [kg] (walls + ribs + bottom beam)."""
        x = 0.5 * self.length * (_GAUSS_X + 1.0)
        return float(0.5 * self.length * _GAUSS_W @ self.linear_density(x)) + self.bottom_mass


def _as_array(name: str, values: npt.ArrayLike, n: int, *, positive: bool) -> FloatArray:
    arr = np.array(np.broadcast_to(np.asarray(values, dtype=float), (n,)), dtype=float)
    if not np.all(np.isfinite(arr)):
        raise DynamicsError(f"{name} must be finite, got {arr}")
    if positive and np.any(arr <= 0):
        raise DynamicsError(f"{name} must be > 0 for every link, got {arr}")
    if not positive and name == "inertia" and np.any(arr < 0):
        raise DynamicsError(f"{name} must be >= 0 for every link, got {arr}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class LinkInertia:
    """Inertial parameters of links 1..N (arrays of length N, SI units).

    Attributes:
        mass: link masses m_i [kg] (> 0).
        com: centre of mass along the link's x axis, measured from joint i [m] (``^iP_ci`` x).
        com_lateral: centre of mass along the link's y axis [m] (``^iP_ci`` y; 0 on the centre
        line). inertia: rotational inertia about the centre of mass, z axis [kg m^2] (``^ciI_i`` zz,
        >= 0).
    """

    mass: FloatArray
    com: FloatArray
    inertia: FloatArray
    com_lateral: FloatArray = field(default=None)  # type: ignore[arg-type]  # set in __post_init__

    def __post_init__(self) -> None:
        mass = np.asarray(self.mass, dtype=float).reshape(-1)
        n = mass.size
        if n == 0:
            raise DynamicsError("LinkInertia needs at least one link")
        object.__setattr__(self, "mass", _as_array("mass", mass, n, positive=True))
        object.__setattr__(self, "com", _as_array("com", self.com, n, positive=False))
        object.__setattr__(self, "inertia", _as_array("inertia", self.inertia, n, positive=False))
        lateral = 0.0 if self.com_lateral is None else self.com_lateral
        object.__setattr__(
            self, "com_lateral", _as_array("com_lateral", lateral, n, positive=False)
        )

    @property
    def n(self) -> int:
        """Number of links."""
        return self.mass.size

    @property
    def total_mass(self) -> float:
        """Sum of the link masses [kg]."""
        return float(self.mass.sum())

    def check(self, chain: Chain) -> None:
        """Raise :class:`~.errors.DynamicsError` if these parameters do not fit ``chain``."""
        if self.n != chain.n:
            raise DynamicsError(f"inertia has {self.n} links, chain has {chain.n}")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_geometry(
        cls, chain: Chain, geometry: FinRayGeometry | None = None, *, lateral_offset: bool = True
    ) -> LinkInertia:
        """Integrate the finger's mass distribution over each link of ``chain``.

        The finger profile is stretched over the chain (from joint 1 at arc length a_0 to the
        tip), keeping the finger's total mass.  Args:
            chain: the rigid-element chain (any N).
            geometry: finger geometry; defaults to the paper's (:class:`FinRayGeometry`).
            lateral_offset: keep the lateral centre-of-mass shift from the unequal walls
                (False puts every centre of mass on the centre line).
        """
        geo = FinRayGeometry() if geometry is None else geometry
        span = chain.total_length - chain.base_offset
        scale = geo.length / span  # x_finger = scale * (s - a_0)
        start = chain.joint_arclength - chain.base_offset  # (N,)
        a = chain.lengths
        # Gauss points on every link: (N, q)
        u = 0.5 * (_GAUSS_X + 1.0)
        local = a[:, None] * u[None, :]  # distance from joint i
        x = scale * (start[:, None] + local)
        wq = 0.5 * a[:, None] * _GAUSS_W[None, :]
        lam = geo.linear_density(x) * scale  # per unit chain length, total mass kept
        mom_y = geo.lateral_moment_density(x) * scale
        mu = geo.transverse_inertia_density(x) * scale
        mass = np.sum(wq * lam, axis=1)
        first_x = np.sum(wq * lam * local, axis=1)
        first_y = np.sum(wq * mom_y, axis=1)
        second_x = np.sum(wq * lam * local**2, axis=1)
        second_y = np.sum(wq * mu, axis=1)
        # bottom beam: a bar across the base, centred at bottom_wall/2 along link 1
        mb = geo.bottom_mass
        xb = 0.5 * geo.bottom_wall / scale
        mass[0] += mb
        first_x[0] += mb * xb
        second_x[0] += mb * (xb**2 + (geo.bottom_wall / scale) ** 2 / 12.0)
        second_y[0] += mb * geo.base_width**2 / 12.0
        com = first_x / mass
        lateral = first_y / mass if lateral_offset else np.zeros_like(mass)
        inertia = (second_x - mass * com**2) + (second_y - mass * (first_y / mass) ** 2)
        if lateral_offset is False:
            inertia = inertia + mass * (first_y / mass) ** 2  # moment about the centre line point
        return cls(mass=mass, com=com, inertia=inertia, com_lateral=lateral)

    @classmethod
    def uniform_rods(cls, chain: Chain, total_mass: float) -> LinkInertia:
        """Slender uniform rods of one linear density, ``total_mass`` over the chain's links.

        m_i = lambda a_i, centre of mass at a_i/2, I_i = m_i a_i^2 / 12.
        """
        if not (np.isfinite(total_mass) and total_mass > 0):
            raise DynamicsError(f"total_mass must be finite and > 0, got {total_mass}")
        a = chain.lengths
        mass = total_mass * a / a.sum()
        return cls(mass=mass, com=0.5 * a, inertia=mass * a**2 / 12.0)

    @classmethod
    def paper(cls, chain: Chain | None = None) -> LinkInertia:
        """Geometry-derived inertia of the paper's finger on ``chain`` (default Table III)."""
        return cls.from_geometry(Chain.paper() if chain is None else chain)

    def scaled(self, factor: float) -> LinkInertia:
        """Same mass distribution with every mass and inertia multiplied by ``factor`` (> 0)."""
        if not (np.isfinite(factor) and factor > 0):
            raise DynamicsError(f"scale factor must be finite and > 0, got {factor}")
        return replace(self, mass=self.mass * factor, inertia=self.inertia * factor)

    def with_total_mass(self, total_mass: float) -> LinkInertia:
        """Scaled so that the links weigh ``total_mass`` [kg] together."""
        return self.scaled(total_mass / self.total_mass)

    def truncated(self, n: int) -> LinkInertia:
        """The first ``n`` links only."""
        if not 1 <= n <= self.n:
            raise DynamicsError(f"cannot keep {n} of {self.n} links")
        return LinkInertia(self.mass[:n], self.com[:n], self.inertia[:n], self.com_lateral[:n])
