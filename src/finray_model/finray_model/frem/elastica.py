"""Continuum reference for the FREM chain: the planar elastica (Kirchhoff rod, large rotation).

The discrete FREM chain (paper section II.B, eqs. 16-19 and 23-27) lumps the bending compliance
of the finger into N torsional springs.  To judge how well it does that we need the model it
approximates, solved far more accurately than the chain can be: an inextensible, unshearable
Euler-Bernoulli rod of arc length s in [0, L] that may rotate by any amount,

    x'(s) = cos theta,   y'(s) = sin theta,   theta'(s) = m(s) / EI(s),
    m'(s) = -(cos theta * n_y - sin theta * n_x),                         (planar Kirchhoff rod)

where n(s) is the resultant of the external forces acting on the distal part (s, L] and m(s)
their moment about r(s) (the internal force and moment the distal part exerts on the proximal
one).  Point loads make n and m jump: crossing a force F at s_k, n -> n - F; crossing a couple
M, m -> m - M.  The free end has n(L+) = 0, m(L+) = 0.

The base at s = 0 sits on the motor shaft, a rigid rotary base of torsional stiffness k_b with
the motor torque tau_m acting on it (docs/conventions.md):
``k_b (theta(0) - angle) = tau_m + m(0)``; ``k_b = inf`` is a clamp at ``theta(0) = angle``
(the motor torque is then reacted by the clamp and has no effect).

The boundary-value problem is solved by shooting: the unknowns are the base moment m(0) and the
base force n(0) (plus one force per active contact and, for a sphere contact, the contact's arc
length); each shot integrates the rod from the base with DOP853 (``rtol`` 1e-11 by default)
together with its variational equations, so Newton's method gets the exact Jacobian of the end
conditions and converges quadratically.  Large loads are reached by continuation in a load
factor.  Unilateral contacts are handled by an active set: a material point against a plane
(``PlaneContact``) and the whole centre line against a disc (``SphereContact``, the in-plane
section of a sphere), both frictionless.

This module is deliberately independent of the discrete model (no import of chain, loads or
statics), so it can judge it.  Conventions: frame ``finray_base`` (x along the undeflected rod,
y in the finger plane), angles counter-clockwise positive, SI units, contact forces are the
forces the environment applies to the rod (docs/conventions.md).  docs/frem-accuracy.md
describes the EI(s) that corresponds to the paper's joint stiffness law (eq. 19).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, SupportsFloat, cast, overload

import numpy as np
import numpy.typing as npt
from scipy.integrate import OdeSolution, solve_ivp
from scipy.optimize import minimize_scalar

from .errors import ElasticaError

__all__ = [
    "Base",
    "ElasticaError",
    "FollowerForce",
    "PlaneContact",
    "PointForce",
    "PointMoment",
    "ReferenceProblem",
    "ReferenceResult",
    "Rod",
    "SphereContact",
    "problem_from_mapping",
    "solve_reference",
]

FloatArray = npt.NDArray[np.float64]


# ---------------------------------------------------------------------------------- the rod
class _Uniform:
    """EI(s) = ei (picklable, readable repr)."""

    def __init__(self, ei: float) -> None:
        self.ei = float(ei)

    def __call__(self, s: FloatArray) -> FloatArray:
        return np.full(np.shape(s), self.ei)

    def __repr__(self) -> str:
        return f"EI(s) = {self.ei:g}"


class _Parabolic:
    """EI(s) = ei0 * max(0, 1 - s/apex)**2: the continuum form of the parabolic law (eq. 19)."""

    def __init__(self, ei0: float, apex: float) -> None:
        self.ei0 = float(ei0)
        self.apex = float(apex)

    def __call__(self, s: FloatArray) -> FloatArray:
        return self.ei0 * np.maximum(0.0, 1.0 - np.asarray(s, dtype=float) / self.apex) ** 2

    def __repr__(self) -> str:
        return f"EI(s) = {self.ei0:g} (1 - s/{self.apex:g})^2"


@dataclass(frozen=True)
class Rod:
    """A straight planar rod of arc length ``length`` and bending stiffness ``EI(s)``.

    Attributes:
        length: L [m].
        bending_stiffness: vectorised callable s -> EI(s) [N m^2] on [0, L]; values must be
            finite and >= 0 (a zero is a hinge: the discrete chain can represent it, the
            continuum reference cannot and refuses to solve such a rod).
    """

    length: float
    bending_stiffness: Callable[[FloatArray], FloatArray]

    def __post_init__(self) -> None:
        if not (np.isfinite(self.length) and self.length > 0):
            raise ElasticaError(f"rod length must be finite and > 0, got {self.length}")
        if not callable(self.bending_stiffness):
            raise ElasticaError("bending_stiffness must be a callable s -> EI(s)")
        probe = self.ei(np.linspace(0.0, self.length, 257))
        if probe.shape != (257,) or not np.all(np.isfinite(probe)) or np.any(probe < 0):
            raise ElasticaError(
                f"EI(s) must be finite and >= 0 on [0, {self.length:g}] m, got e.g. {probe[::64]}"
            )
        object.__setattr__(self, "length", float(self.length))

    @classmethod
    def uniform(cls, length: float, ei: float) -> Rod:
        """Rod of constant bending stiffness ``ei`` [N m^2]."""
        if not (np.isfinite(ei) and ei > 0):
            raise ElasticaError(f"EI must be finite and > 0, got {ei}")
        return cls(length, _Uniform(ei))

    @classmethod
    def parabolic(cls, length: float, ei0: float, apex: float) -> Rod:
        """``EI(s) = ei0 (1 - s/apex)^2`` (clipped at 0 beyond ``apex``): eq. (19) made continuous.

        A Fin Ray finger whose two flanges are a distance d(s) apart, d tapering linearly, has
        EI proportional to d(s)^2, i.e. this law with ``apex`` where d would reach zero
        (base 32 mm, tip 16 mm over L: apex = 2 L).  The paper's own law, which reaches zero at
        joint N, has its apex inside the finger (docs/frem-accuracy.md).
        """
        if not (np.isfinite(ei0) and ei0 > 0):
            raise ElasticaError(f"ei0 must be finite and > 0, got {ei0}")
        if not (np.isfinite(apex) and apex > 0):
            raise ElasticaError(f"apex must be finite and > 0, got {apex}")
        return cls(length, _Parabolic(ei0, apex))

    def ei(self, s: npt.ArrayLike) -> FloatArray:
        """EI at arc length(s) ``s`` [N m^2] (array of the shape of ``s``)."""
        return np.asarray(self.bending_stiffness(np.asarray(s, dtype=float)), dtype=float)

    def min_stiffness(self, samples: int = 2049) -> float:
        """Smallest EI on a uniform grid of ``samples`` points over [0, L]."""
        return float(self.ei(np.linspace(0.0, self.length, samples)).min())


# ---------------------------------------------------------------------------------- loads
def _vec2(name: str, value: npt.ArrayLike) -> tuple[float, float]:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != 2 or not np.all(np.isfinite(arr)):
        raise ElasticaError(f"{name} must be two finite numbers, got {value!r}")
    return float(arr[0]), float(arr[1])


def _finite(name: str, value: SupportsFloat) -> float:
    v = float(value)
    if not np.isfinite(v):
        raise ElasticaError(f"{name} must be finite, got {value!r}")
    return v


@dataclass(frozen=True)
class PointForce:
    """Fixed-direction force ``force = (F_x, F_y)`` [N] (frame finray_base) at arc length ``s``
    [m]."""

    s: float
    force: tuple[float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "s", _finite("PointForce.s", self.s))
        object.__setattr__(self, "force", _vec2("PointForce.force", self.force))


@dataclass(frozen=True)
class FollowerForce:
    """Force of ``magnitude`` [N] normal to the centre line at ``s``: F = P (-sin theta, cos theta).

    Positive magnitude points along the rod's left normal (+y on the undeflected rod).
    """

    s: float
    magnitude: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "s", _finite("FollowerForce.s", self.s))
        object.__setattr__(self, "magnitude", _finite("FollowerForce.magnitude", self.magnitude))


@dataclass(frozen=True)
class PointMoment:
    """Couple ``moment`` [N m] (CCW positive) at arc length ``s``; at s = L it is a pure end
    moment."""

    s: float
    moment: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "s", _finite("PointMoment.s", self.s))
        object.__setattr__(self, "moment", _finite("PointMoment.moment", self.moment))


@dataclass(frozen=True)
class PlaneContact:
    """Frictionless unilateral contact of the material point at ``s`` with a fixed plane (a line).

    The gap ``g = normal . (r(s) - point) >= 0`` (normal is normalised; it points to the free
    side); the contact force ``lambda * normal`` with ``lambda >= 0`` acts only when g = 0.
    A fixed point obstacle touching the finger at s is the same with ``normal`` the direction
    in which it pushes.
    """

    s: float
    point: tuple[float, float]
    normal: tuple[float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "s", _finite("PlaneContact.s", self.s))
        object.__setattr__(self, "point", _vec2("PlaneContact.point", self.point))
        nx, ny = _vec2("PlaneContact.normal", self.normal)
        norm = math.hypot(nx, ny)
        if norm == 0:
            raise ElasticaError("PlaneContact.normal must be non-zero")
        object.__setattr__(self, "normal", (nx / norm, ny / norm))


@dataclass(frozen=True)
class SphereContact:
    """Frictionless unilateral contact of the centre line with a sphere (a disc in the plane).

    ``|r(s) - centre| >= radius`` for every s; at contact the force pushes the rod radially
    away from the centre, at the closest point (tangent to the rod there, or the tip).  To model
    the finger's thickness, add its half-thickness to ``radius``.
    """

    centre: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _vec2("SphereContact.centre", self.centre))
        r = _finite("SphereContact.radius", self.radius)
        if r <= 0:
            raise ElasticaError(f"SphereContact.radius must be > 0, got {r}")
        object.__setattr__(self, "radius", r)


Load = PointForce | FollowerForce | PointMoment | PlaneContact | SphereContact


@dataclass(frozen=True)
class Base:
    """The rotary base at s = 0: ``stiffness`` k_b [N m/rad] (inf = clamp), motor torque, rest
    angle."""

    stiffness: float = math.inf
    motor_torque: float = 0.0
    angle: float = 0.0

    def __post_init__(self) -> None:
        k = float(self.stiffness)
        if math.isnan(k) or k <= 0:
            raise ElasticaError(
                f"base stiffness must be > 0 (inf for a clamp), got {self.stiffness}"
            )
        object.__setattr__(self, "stiffness", k)
        object.__setattr__(self, "motor_torque", _finite("Base.motor_torque", self.motor_torque))
        object.__setattr__(self, "angle", _finite("Base.angle", self.angle))

    @property
    def clamped(self) -> bool:
        return math.isinf(self.stiffness)


@dataclass(frozen=True)
class ReferenceProblem:
    """A rod, its loads and contacts, and its base."""

    rod: Rod
    loads: tuple[Load, ...] = ()
    base: Base = field(default_factory=Base)

    def __post_init__(self) -> None:
        loads = tuple(self.loads)
        L = self.rod.length
        for ld in loads:
            if not isinstance(
                ld, (PointForce, FollowerForce, PointMoment, PlaneContact, SphereContact)
            ):
                raise ElasticaError(f"unknown load type {type(ld).__name__}")
            s = getattr(ld, "s", None)
            if s is not None and not (0.0 < s <= L * (1 + 1e-12)):
                raise ElasticaError(
                    f"{type(ld).__name__} at s = {s:g} m is outside the rod (0, {L:g}] m"
                )
        object.__setattr__(self, "loads", loads)


# ---------------------------------------------------------------------------------- result
@dataclass
class ReferenceResult:
    """Outcome of :func:`solve_reference` (SciPy ``OptimizeResult`` style).

    Attributes:
        success / converged: True only if the end conditions (and contact conditions) hold to
            ``tol`` and every unilateral contact condition is satisfied.
        status: 0 converged; 1 Newton iteration limit; 2 continuation step below minimum;
            3 active-set iteration limit; 4 ODE integration failed.
        message: human-readable status.
        nit: total Newton iterations over all load steps and active-set passes.
        residual: max-norm of the scaled end/contact conditions at the returned state.
        tip: fingertip position (x, y) [m]; tip_angle: theta(L) [rad].
        base_angle: theta(0) [rad]; base_moment: m(0), the moment of all loads about the base
            point [N m]; base_force: n(0), the resultant of all loads on the rod [N].
        contact_forces: normal force magnitude of each contact (PlaneContact, SphereContact, in
            their order in ``problem.loads``) [N], 0 if open; contact_arclength: where each acts
            [m], nan if open.
        load_steps: number of continuation steps used (1 = solved at full load directly).
    """

    success: bool
    status: int
    message: str
    nit: int
    residual: float
    tip: FloatArray
    tip_angle: float
    base_angle: float
    base_moment: float
    base_force: FloatArray
    contact_forces: FloatArray
    contact_arclength: FloatArray
    load_steps: int
    problem: ReferenceProblem
    _sol: _Shot | None = field(default=None, repr=False)

    @property
    def converged(self) -> bool:
        return self.success

    def _require(self) -> _Shot:
        if self._sol is None:
            raise ElasticaError("no solution trajectory stored")
        return self._sol

    def state(self, s: npt.ArrayLike) -> FloatArray:
        """(x, y, theta, m) at arc length(s) ``s`` [m, m, rad, N m], shape (..., 4).

        At a point load the value just proximal of it is returned.
        """
        return self._require().evaluate(np.asarray(s, dtype=float))

    def position(self, s: npt.ArrayLike) -> FloatArray:
        """Centre-line position r(s), shape (..., 2) [m]."""
        return self.state(s)[..., :2]

    def theta(self, s: npt.ArrayLike) -> FloatArray:
        """Tangent angle theta(s) [rad]."""
        return self.state(s)[..., 2]

    def moment(self, s: npt.ArrayLike) -> FloatArray:
        """Internal bending moment m(s) = EI(s) theta'(s) [N m]."""
        return self.state(s)[..., 3]


# ---------------------------------------------------------------------------------- shooting
class _Shot:
    """One integration of the rod from the base for given unknowns, with dense output."""

    def __init__(
        self, length: float, ei_ref: float, breaks: list[float], sols: list[OdeSolution]
    ) -> None:
        self.length = length
        self.ei_ref = ei_ref
        self.breaks = np.asarray(breaks)  # nondimensional segment boundaries, len = len(sols) + 1
        self.sols = sols

    def evaluate(self, s: FloatArray) -> FloatArray:
        L, E = self.length, self.ei_ref
        sig = np.clip(np.asarray(s, dtype=float) / L, 0.0, 1.0)
        flat = sig.reshape(-1)
        out = np.empty((flat.size, 4))
        seg = np.clip(np.searchsorted(self.breaks, flat, side="left") - 1, 0, len(self.sols) - 1)
        for k in np.unique(seg):
            idx = np.nonzero(seg == k)[0]
            out[idx] = self.sols[k](flat[idx])[:4].T
        scale = np.array([L, L, 1.0, E / L], dtype=np.float64)
        return (out * scale).reshape((*sig.shape, 4))


class _Compiled:
    """Nondimensional form of a problem: sigma = s/L, EI = E_r e(sigma), m = E_r/L mu, n = E_r/L^2
    nu."""

    def __init__(self, problem: ReferenceProblem) -> None:
        rod = problem.rod
        self.problem = problem
        self.L = rod.length
        self.E = float(rod.ei(0.0))
        if not self.E > 0:
            raise ElasticaError("EI(0) must be > 0 for the continuum reference")
        emin = rod.min_stiffness()
        if not emin > 0:
            raise ElasticaError(
                f"EI(s) vanishes inside the rod (min {emin:g} N m^2): a hinge has no continuum "
                "reference; use an apex beyond L (docs/frem-accuracy.md)"
            )
        L, E = self.L, self.E
        self.fscale = L * L / E
        self.mscale = L / E
        self.forces: list[tuple[float, FloatArray]] = []  # (sigma, nondim F)
        self.followers: list[tuple[float, float]] = []
        self.moments: list[tuple[float, float]] = []
        self.planes: list[
            tuple[int, float, FloatArray, FloatArray]
        ] = []  # (load idx, sigma, point, normal)
        self.spheres: list[tuple[int, FloatArray, float]] = []  # (load idx, centre, radius)
        for i, ld in enumerate(problem.loads):
            if isinstance(ld, PointForce):
                self.forces.append((min(ld.s / L, 1.0), np.array(ld.force) * self.fscale))
            elif isinstance(ld, FollowerForce):
                self.followers.append((min(ld.s / L, 1.0), ld.magnitude * self.fscale))
            elif isinstance(ld, PointMoment):
                self.moments.append((min(ld.s / L, 1.0), ld.moment * self.mscale))
            elif isinstance(ld, PlaneContact):
                self.planes.append(
                    (i, min(ld.s / L, 1.0), np.array(ld.point) / L, np.array(ld.normal))
                )
            else:
                self.spheres.append((i, np.array(ld.centre) / L, ld.radius / L))
        base = problem.base
        self.clamped = base.clamped
        self.kb = base.stiffness * L / E if not base.clamped else math.inf
        self.tau = base.motor_torque * self.mscale
        self.angle0 = base.angle

    def intensity(self) -> float:
        """Scaled size of the applied loads (contacts excluded): sets the continuation step."""
        return (
            sum(float(np.abs(F).sum()) for _, F in self.forces)
            + sum(abs(P) for _, P in self.followers)
            + sum(abs(M) for _, M in self.moments)
            + abs(self.tau)
        )

    def e(self, sig: float) -> float:
        return float(self.problem.rod.ei(sig * self.L)) / self.E


#: an active set's identity: (active planes, ((sphere, mode), ...))
_ActiveKey = tuple[tuple[int, ...], tuple[tuple[int, str], ...]]


class _ActiveSet:
    """Which contacts are active and how (planes: force; spheres: force + interior/tip point)."""

    def __init__(
        self, planes: Iterable[int] = (), spheres: Mapping[int, str] | None = None
    ) -> None:
        self.planes = tuple(sorted(planes))
        self.spheres = dict(sorted((spheres or {}).items()))

    def key(self) -> _ActiveKey:
        return (self.planes, tuple(self.spheres.items()))

    def n_unknowns(self) -> int:
        return (
            3 + len(self.planes) + sum(2 if m == "interior" else 1 for m in self.spheres.values())
        )


#: right-hand side of a shot: (sigma, state w, nu, dnu/dp) -> dw/dsigma
_Rhs = Callable[[float, FloatArray, FloatArray, FloatArray], FloatArray]


def _rhs_factory(c: _Compiled, npar: int) -> _Rhs:
    e = c.e

    def rhs(sig: float, w: FloatArray, nu: FloatArray, dnu: FloatArray) -> FloatArray:
        th, mu = w[2], w[3]
        ct, st = math.cos(th), math.sin(th)
        ei = e(sig)
        out = np.empty_like(w)
        out[0] = ct
        out[1] = st
        out[2] = mu / ei
        out[3] = -(ct * nu[1] - st * nu[0])
        S = w[4:].reshape(4, npar)
        dS = out[4:].reshape(4, npar)
        dS[0] = -st * S[2]
        dS[1] = ct * S[2]
        dS[2] = S[3] / ei
        dS[3] = (st * nu[1] + ct * nu[0]) * S[2] - ct * dnu[1] + st * dnu[0]
        return out

    return rhs


class _Integration(Exception):
    pass


#: what a shot gives: residual R, Jacobian dR/dp, trajectory (when dense), nu(L+), state w(L)
_ShotOutcome = tuple[FloatArray, FloatArray, _Shot | None, FloatArray, FloatArray]


@overload
def _shoot(
    c: _Compiled,
    act: _ActiveSet,
    p: FloatArray,
    load: float,
    rtol: float,
    atol: float,
    dense: Literal[False] = False,
) -> tuple[FloatArray, FloatArray, None, FloatArray, FloatArray]: ...


@overload
def _shoot(
    c: _Compiled,
    act: _ActiveSet,
    p: FloatArray,
    load: float,
    rtol: float,
    atol: float,
    dense: Literal[True],
) -> tuple[FloatArray, FloatArray, _Shot, FloatArray, FloatArray]: ...


def _shoot(
    c: _Compiled,
    act: _ActiveSet,
    p: FloatArray,
    load: float,
    rtol: float,
    atol: float,
    dense: bool = False,
) -> _ShotOutcome:
    """Integrate with unknowns ``p``; return residual R, Jacobian dR/dp and the trajectory."""
    npar = p.size
    # unknown layout: [mu0, nu0x, nu0y, plane lambdas..., sphere (lambda[, sigma*])...]
    col = 3
    plane_col: dict[int, int] = {}
    for i in act.planes:
        plane_col[i] = col
        col += 1
    sphere_col: dict[int, tuple[int, int | None]] = {}
    for i, mode in act.spheres.items():
        if mode == "interior":
            sphere_col[i] = (col, col + 1)
            col += 2
        else:
            sphere_col[i] = (col, None)
            col += 1
    assert col == npar
    # events: (sigma, kind, payload)
    events: list[tuple[float, str, Any]] = []
    for sig, F in c.forces:
        events.append((sig, "force", load * F))
    for sig, P in c.followers:
        events.append((sig, "follower", load * P))
    for sig, M in c.moments:
        events.append((sig, "moment", load * M))
    for i, sig, pt, nrm in c.planes:
        if i in plane_col:
            events.append((sig, "plane", (i, pt, nrm)))
    for i, ctr, rad in c.spheres:
        if i in sphere_col:
            lam_col, sig_col = sphere_col[i]
            sig = 1.0 if sig_col is None else float(np.clip(p[sig_col], 1e-9, 1.0))
            events.append((sig, "sphere", (i, ctr, rad, lam_col, sig_col)))
    events.sort(key=lambda ev: ev[0])

    nu = p[1:3].copy()
    dnu = np.zeros((2, npar))
    dnu[0, 1] = 1.0
    dnu[1, 2] = 1.0
    w = np.zeros(4 + 4 * npar)
    S = w[4:].reshape(4, npar)
    mu0 = p[0]
    w[3] = mu0
    S[3, 0] = 1.0
    if c.clamped:
        w[2] = c.angle0
    else:
        w[2] = c.angle0 + (load * c.tau + mu0) / c.kb
        S[2, 0] = 1.0 / c.kb
    residual_extra: list[tuple[int, float, FloatArray]] = []  # (row order key, value, gradient)
    rhs = _rhs_factory(c, npar)
    breaks = [0.0]
    sols = []
    sig0 = 0.0
    ev_idx = 0
    stops = sorted({ev[0] for ev in events if ev[0] > 0.0} | {1.0})
    for stop in stops:
        if stop > sig0:
            res = solve_ivp(
                rhs,
                (sig0, stop),
                w,
                method="DOP853",
                rtol=rtol,
                atol=atol,
                args=(nu.copy(), dnu.copy()),
                dense_output=dense,
            )
            if not res.success:
                raise _Integration(res.message)
            w = res.y[:, -1].copy()
            if dense:
                breaks.append(stop)
                sols.append(res.sol)
            sig0 = stop
        S = w[4:].reshape(4, npar)
        while ev_idx < len(events) and events[ev_idx][0] <= stop + 1e-15:
            _, kind, data = events[ev_idx]
            ev_idx += 1
            th = w[2]
            ct, st = math.cos(th), math.sin(th)
            if kind == "force":
                nu = nu - data
            elif kind == "follower":
                P = data
                nu = nu - P * np.array([-st, ct])
                dnu = dnu - P * np.outer([-ct, -st], S[2])
            elif kind == "moment":
                w[3] -= data
            elif kind == "plane":
                i, pt, nrm = data
                lam = p[plane_col[i]]
                nu = nu - lam * nrm
                dnu = dnu.copy()
                dnu[:, plane_col[i]] -= nrm
                g = float(nrm @ (w[:2] - pt))
                grad = nrm @ S[:2]
                residual_extra.append((i, g, grad))
            else:  # sphere
                i, ctr, rad, lam_col, sig_col = data
                lam = p[lam_col]
                d = w[:2] - ctr
                dist = math.hypot(d[0], d[1])
                u = d / dist
                t = np.array([ct, st])
                # du/dr = (I - u u^T) / dist
                du = (np.eye(2) - np.outer(u, u)) / dist
                # force lam * u; nu jumps by -lam u
                dnu = dnu - lam * du @ S[:2]
                dnu[:, lam_col] -= u
                g1 = dist - rad
                grad1 = u @ S[:2]
                if sig_col is not None:
                    kappa = w[3] / c.e(stop)
                    nvec = np.array([-st, ct])
                    g2 = float(d @ t)
                    grad2 = t @ S[:2] + (d @ nvec) * S[2]
                    # moving the contact point: d(state)/d sigma* just after the jump
                    nu_before = nu
                    nu_after = nu - lam * u
                    fmu_minus = -(ct * nu_before[1] - st * nu_before[0])
                    fmu_plus = -(ct * nu_after[1] - st * nu_after[0])
                    colS = np.zeros(4)
                    colS[3] = fmu_minus - fmu_plus
                    # the residual rows evaluated at the contact point move with it
                    grad1 = grad1.copy()
                    grad2 = grad2.copy()
                    grad1[sig_col] += u @ t
                    grad2[sig_col] += t @ t + (d @ nvec) * kappa
                    S[:, sig_col] += colS
                    dnu[:, sig_col] -= lam * du @ t
                    residual_extra.append((i, g2, grad2))
                nu = nu - lam * u
                residual_extra.append((i, g1, grad1))
    R = np.empty(npar)
    J = np.empty((npar, npar))
    R[0] = w[3]
    R[1:3] = nu
    J[0] = S[3]
    J[1:3] = dnu
    # contact rows in a fixed order (unknown order): planes then spheres
    rows: list[tuple[int, float, FloatArray]] = []
    for i in act.planes:
        rows.extend(r for r in residual_extra if r[0] == i)
    for i in act.spheres:
        rows.extend(r for r in residual_extra if r[0] == i)
    for k, (_, val, grad) in enumerate(rows):
        R[3 + k] = val
        J[3 + k] = grad
    shot = _Shot(c.L, c.E, breaks, sols) if dense else None
    return R, J, shot, nu, w


def _newton(
    c: _Compiled,
    act: _ActiveSet,
    p0: FloatArray,
    load: float,
    *,
    tol: float,
    rtol: float,
    atol: float,
    maxiter: int,
) -> tuple[FloatArray, bool, int, float, str]:
    p = p0.copy()
    try:
        R, J, *_ = _shoot(c, act, p, load, rtol, atol)
    except _Integration as err:
        return p, False, 0, math.inf, f"integration failed: {err}"
    fnorm = float(np.max(np.abs(R)))
    for it in range(1, maxiter + 1):
        if fnorm <= tol:
            return p, True, it - 1, fnorm, "converged"
        try:
            dp = np.linalg.solve(J, -R)
        except np.linalg.LinAlgError:
            return p, False, it, fnorm, "singular Jacobian"
        big = float(np.max(np.abs(dp)))
        cap = max(2.0, 0.5 * float(np.max(np.abs(p))))
        if big > cap:  # keep shots away from wildly curled trial shapes
            dp *= cap / big
        alpha = 1.0
        while True:
            trial = p + alpha * dp
            try:
                Rt, Jt, *_ = _shoot(c, act, trial, load, rtol, atol)
                tnorm = float(np.max(np.abs(Rt)))
            except _Integration:
                tnorm = math.inf
            if tnorm < (1 - 1e-4 * alpha) * fnorm or tnorm <= tol:
                p, R, J, fnorm = trial, Rt, Jt, tnorm
                break
            alpha *= 0.5
            if alpha < 1.0 / 64:
                return p, False, it, fnorm, "line search failed"
    if fnorm <= tol:
        return p, True, maxiter, fnorm, "converged"
    return p, False, maxiter, fnorm, "Newton iteration limit reached"


def _initial_guess(c: _Compiled, act: _ActiveSet, load: float) -> FloatArray:
    """Small-deflection guess: resultant and base moment of the loads on the straight rod."""
    p = np.zeros(act.n_unknowns())
    nu = np.zeros(2)
    mu = 0.0
    for sig, F in c.forces:
        nu += load * F
        mu += sig * load * F[1]
    for sig, P in c.followers:
        nu[1] += load * P
        mu += sig * load * P
    for _sig, M in c.moments:
        mu += load * M
    p[0], p[1:3] = mu, nu
    return p


def _gap_report(
    c: _Compiled, shot: _Shot, p: FloatArray, act: _ActiveSet
) -> tuple[dict[int, tuple[float, float]], dict[int, tuple[float, float, str]]]:
    """Gaps of inactive contacts (nondim) and forces of active ones, with where they act."""
    gaps: dict[int, tuple[float, float]] = {}
    col = 3
    forces: dict[int, tuple[float, float, str]] = {}
    for i in act.planes:
        forces[i] = (p[col], next(sig for j, sig, *_ in c.planes if j == i), "plane")
        col += 1
    for i, mode in act.spheres.items():
        if mode == "interior":
            forces[i] = (p[col], float(p[col + 1]), mode)
            col += 2
        else:
            forces[i] = (p[col], 1.0, mode)
            col += 1
    for i, sig, pt, nrm in c.planes:
        if i not in forces:
            r = shot.evaluate(np.array(sig * c.L))[:2] / c.L
            gaps[i] = (float(nrm @ (r - pt)), sig)
    for i, ctr, rad in c.spheres:
        if i not in forces:
            gaps[i] = _sphere_gap(c, shot, ctr, rad)
    return gaps, forces


def _sphere_gap(c: _Compiled, shot: _Shot, ctr: FloatArray, rad: float) -> tuple[float, float]:
    """Smallest nondim distance |r(sigma) - c| - R over the rod and where it occurs."""
    grid = np.linspace(0.0, 1.0, 1025)
    r = shot.evaluate(grid * c.L)[:, :2] / c.L
    dist = np.hypot(r[:, 0] - ctr[0], r[:, 1] - ctr[1])
    k = int(np.argmin(dist))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]

    def f(sig: float) -> float:
        q = shot.evaluate(np.array(sig * c.L))[:2] / c.L
        return float(math.hypot(q[0] - ctr[0], q[1] - ctr[1]))

    if hi > lo:
        opt = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
        if opt.fun < dist[k]:
            return float(opt.fun - rad), float(opt.x)
    return float(dist[k] - rad), float(grid[k])


def _sample(c: _Compiled, shot: _Shot, n: int = 65) -> FloatArray:
    """Scaled centre-line positions at ``n`` equally spaced arc lengths."""
    return shot.evaluate(np.linspace(0.0, c.L, n))[:, :2] / c.L


def _solve_at_load(
    c: _Compiled,
    act: _ActiveSet,
    p: FloatArray,
    load: float,
    *,
    tol: float,
    rtol: float,
    atol: float,
    maxiter: int,
    max_active_set_iter: int,
    gap_tol: float,
    max_penetration: float | None = None,
    reference: FloatArray | None = None,
) -> tuple[FloatArray, _ActiveSet, bool, int, float, str, int]:
    """Newton on the current active set, then fix the active set.

    Returns (p, act, ok, nit, fnorm, message, status).  With ``max_penetration`` set, a sphere
    that the rod would enter deeper than that fraction of its radius fails the step instead of
    being engaged: the closest-point normal of a deep overlap may point out of the wrong side,
    so continuation must approach contact in smaller steps.  ``reference`` (scaled centre-line
    samples of the previous step) bounds how far a step may move the rod when there are spheres.
    """
    nit_total = 0
    seen: set[_ActiveKey] = set()
    sig_seed: float | None = None
    for _ in range(max_active_set_iter):
        p, ok, nit, fnorm, msg = _newton(
            c, act, p, load, tol=tol, rtol=rtol, atol=atol, maxiter=maxiter
        )
        nit_total += nit
        if not ok:
            return p, act, False, nit_total, fnorm, msg, 1
        seen.add(act.key())
        _, _, shot, _, _ = _shoot(c, act, p, load, rtol, atol, dense=True)
        gaps, forces = _gap_report(c, shot, p, act)
        planes = set(act.planes)
        spheres = dict(act.spheres)
        changed = False
        # release contacts that pull
        for i, (lam, _sig, mode) in forces.items():
            if lam < -gap_tol:
                changed = True
                if mode == "plane":
                    planes.discard(i)
                else:
                    spheres.pop(i)
        # a sphere contact point pushed past the tip becomes a tip contact and vice versa
        for i, (_lam, sig, mode) in forces.items():
            if mode == "interior" and i in spheres and sig >= 1.0 - 1e-9:
                spheres[i] = "tip"
                changed = True
            elif mode == "tip" and i in spheres:
                ctr = next(cc for j, cc, _ in c.spheres if j == i)
                st = shot.evaluate(np.array([c.L]))[0]
                d = st[:2] / c.L - ctr
                # the tip is the closest point while the distance still falls towards it
                if d @ np.array([math.cos(st[2]), math.sin(st[2])]) > 1e-12:
                    spheres[i] = "interior"
                    changed = True
        # engage the most violated inactive contact
        if not changed and gaps:
            i_worst, (g_worst, sig_worst) = min(gaps.items(), key=lambda kv: kv[1][0])
            if g_worst < -gap_tol:
                changed = True
                rad = next((rr for j, _, rr in c.spheres if j == i_worst), None)
                if (
                    max_penetration is not None
                    and rad is not None
                    and g_worst < -max_penetration * rad
                ):
                    return p, act, False, nit_total, fnorm, "load step overshoots into a sphere", 5
                if any(j == i_worst for j, *_ in c.planes):
                    planes.add(i_worst)
                else:
                    spheres[i_worst] = "tip" if sig_worst >= 1.0 - 1e-6 else "interior"
                    sig_seed = sig_worst
        if not changed:
            if max_penetration is not None and c.spheres and reference is not None:
                # no tunnelling: within one step the rod may move only a fraction of a radius
                moved = float(np.max(np.hypot(*(_sample(c, shot) - reference).T)))
                if moved > max_penetration * min(rr for *_, rr in c.spheres):
                    return (
                        p,
                        act,
                        False,
                        nit_total,
                        fnorm,
                        "load step moves the rod too far near a sphere",
                        5,
                    )
            return p, act, True, nit_total, fnorm, "converged", 0
        new = _ActiveSet(planes, spheres)
        p = _remap(c, act, new, p, sig_seed)
        act = new
        if act.key() in seen:
            return p, act, False, nit_total, fnorm, "active set cycles", 3
    return p, act, False, nit_total, math.inf, "active-set iteration limit reached", 3


def _unloaded(c: _Compiled, n: int = 65) -> FloatArray:
    """Scaled centre-line samples of the straight rod at its base rest angle."""
    sig = np.linspace(0.0, 1.0, n)
    return np.stack((sig * math.cos(c.angle0), sig * math.sin(c.angle0)), axis=-1)


def _remap(
    c: _Compiled, old: _ActiveSet, new: _ActiveSet, p: FloatArray, sig_seed: float | None
) -> FloatArray:
    """Carry unknowns over from one active set to another (new contacts start at zero force)."""
    vals: dict[tuple[str, int], float] = {}
    col = 3
    for i in old.planes:
        vals[("pl", i)] = p[col]
        col += 1
    for i, mode in old.spheres.items():
        vals[("sl", i)] = p[col]
        col += 1
        if mode == "interior":
            vals[("ss", i)] = p[col]
            col += 1
    q = np.zeros(new.n_unknowns())
    q[:3] = p[:3]
    col = 3
    for i in new.planes:
        q[col] = max(vals.get(("pl", i), 0.0), 0.0)
        col += 1
    for i, mode in new.spheres.items():
        q[col] = max(vals.get(("sl", i), 0.0), 0.0)
        col += 1
        if mode == "interior":
            q[col] = min(vals.get(("ss", i), sig_seed if sig_seed is not None else 1.0), 1.0 - 1e-6)
            col += 1
    return q


def solve_reference(
    problem: ReferenceProblem | Rod | Mapping[str, Any],
    loads: Sequence[Load] = (),
    base: Base | None = None,
    *,
    tol: float = 1e-10,
    rtol: float = 1e-11,
    atol: float = 1e-13,
    maxiter: int = 30,
    load_step: float = 2.0,
    max_load_steps: int = 400,
    min_load_step: float = 1e-4,
    max_active_set_iter: int = 20,
    gap_tol: float = 1e-12,
    max_penetration: float = 0.25,
) -> ReferenceResult:
    """Solve the planar elastica for a rod, its loads and base, to tight tolerance.

    Args:
        problem: a :class:`ReferenceProblem`, or a :class:`Rod` (then ``loads`` and ``base``
            complete it), or a mapping as read from a scene file (see :func:`problem_from_mapping`).
        loads: loads and contacts (only when ``problem`` is a Rod).
        base: the base (only when ``problem`` is a Rod); default a clamp at angle 0.
        tol: max-norm tolerance on the end conditions m(L+) = 0, n(L+) = 0 and the contact
            conditions, scaled by EI(0)/L (moments), EI(0)/L^2 (forces) and L (gaps).
        rtol, atol: DOP853 tolerances of each shot (on the nondimensional state).
        maxiter: Newton iterations per load step.
        load_step: largest continuation step in scaled load (sum of |F| L^2/EI(0), |M| L/EI(0)
            and the scaled motor torque); problems within one step are first tried directly.
        max_load_steps, min_load_step: continuation limits (load factor 0 -> 1).
        max_active_set_iter: active-set passes per load step.
        gap_tol: a contact is engaged when its scaled gap is below ``-gap_tol`` and released when
            its scaled force is below ``-gap_tol``.
        max_penetration: a load step after which the rod would overlap a sphere by more than this
            fraction of its radius is retried smaller (approach contact from outside).

    Returns:
        A :class:`ReferenceResult`; ``success`` is False (never raised) if it did not converge.

    Raises:
        ElasticaError: invalid problem (e.g. EI vanishing inside the rod).
    """
    if not isinstance(problem, Rod) and (tuple(loads) or base is not None):
        raise ElasticaError("loads and base complete a Rod; a problem or mapping already has them")
    if isinstance(problem, Mapping):
        problem = problem_from_mapping(problem)
    elif isinstance(problem, Rod):
        problem = ReferenceProblem(problem, tuple(loads), base if base is not None else Base())
    elif not isinstance(problem, ReferenceProblem):
        raise ElasticaError(
            f"solve_reference needs a ReferenceProblem, Rod or mapping, got "
            f"{type(problem).__name__}"
        )
    c = _Compiled(problem)
    opts: dict[str, Any] = {
        "tol": tol,
        "rtol": rtol,
        "atol": atol,
        "maxiter": maxiter,
        "max_active_set_iter": max_active_set_iter,
        "gap_tol": gap_tol,
        "max_penetration": max_penetration,
    }
    act = _ActiveSet()
    nit = 0
    steps = 0
    t = 1.0
    # Moderate loads: solve at full load from the linear guess.  Larger ones: continuation in the
    # load factor with steps of at most ``load_step`` in scaled load, which keeps Newton on the
    # branch connected to the unloaded rod (at PL^2/EI ~ 20 a direct solve can land on a looped,
    # unstable equilibrium).
    dt_max = min(1.0, load_step / max(c.intensity(), 1e-300))
    ok = False
    if dt_max >= 1.0:
        p = _initial_guess(c, act, 1.0)
        direct = dict(opts, maxiter=min(maxiter, 12), reference=_unloaded(c))
        p1, act1, ok, n1, fnorm, msg, status = _solve_at_load(c, act, p, 1.0, **direct)
        nit += n1
        steps = 1
    if ok:
        p, act = p1, act1
    else:
        t, dt = 0.0, min(0.25, dt_max)
        act = _ActiveSet()
        # the unloaded rod: only contacts that already overlap it can be active
        p, act, ok0, n0, fnorm, msg, status = _solve_at_load(
            c, act, _initial_guess(c, act, 0.0), 0.0, **dict(opts, max_penetration=None)
        )
        nit += n0
        if not ok0:
            return _failed(problem, status, f"unloaded rod: {msg}", nit, steps)
        prev: tuple[float, FloatArray] | None = None
        ref_pts = (
            _sample(c, _shoot(c, act, p, 0.0, rtol, atol, dense=True)[2]) if c.spheres else None
        )
        while t < 1.0:
            if steps >= max_load_steps:
                ok, msg, status = (
                    False,
                    f"continuation exceeded {max_load_steps} load steps at load factor {t:.4g}",
                    2,
                )
                break
            t_new = min(1.0, t + dt)
            guess = p
            if t == 0.0 and act.n_unknowns() == 3:
                guess = _initial_guess(c, act, t_new)
            elif prev is not None and prev[1].size == p.size and t > prev[0]:
                guess = p + (p - prev[1]) * (t_new - t) / (t - prev[0])  # secant predictor
            step_opts = dict(opts, reference=ref_pts)
            q, act_new, ok_step, n1, fnorm, msg, status = _solve_at_load(
                c, act, guess, t_new, **step_opts
            )
            if not ok_step and guess is not p:
                q, act_new, ok_step, n2, fnorm, msg, status = _solve_at_load(
                    c, act, p, t_new, **step_opts
                )
                n1 += n2
            nit += n1
            steps += 1
            if ok_step:
                prev = (t, p) if act_new.key() == act.key() else None
                p, act, t = q, act_new, t_new
                dt = min(dt * 1.5, 0.5, dt_max)
                if c.spheres:
                    ref_pts = _sample(c, _shoot(c, act, p, t, rtol, atol, dense=True)[2])
            else:
                dt *= 0.5
                if dt < min_load_step:
                    ok = False
                    msg = (
                        f"continuation step fell below {min_load_step:g} "
                        f"at load factor {t:.4g} ({msg})"
                    )
                    status = 2
                    break
        else:
            ok, status, msg = True, 0, "converged"
    try:
        R, _, shot, _nu, _w = _shoot(c, act, p, 1.0 if ok else t, rtol, atol, dense=True)
    except _Integration as err:
        return _failed(problem, 4, f"integration failed: {err}", nit, steps)
    fnorm = float(np.max(np.abs(R)))
    if ok and fnorm > tol:
        ok, status, msg = False, 1, f"residual {fnorm:.3g} above tol {tol:g}"
    if not ok and t < 1.0:
        msg = f"{msg}; the returned state is the equilibrium at load factor {t:.4g}"
    return _make_result(c, problem, act, p, shot, ok, status, msg, nit, fnorm, steps)


def _failed(
    problem: ReferenceProblem, status: int, msg: str, nit: int, steps: int
) -> ReferenceResult:
    nan2 = np.full(2, np.nan)
    n = _n_contacts(problem)
    return ReferenceResult(
        False,
        status,
        msg,
        nit,
        math.inf,
        nan2,
        math.nan,
        math.nan,
        math.nan,
        nan2,
        np.zeros(n),
        np.full(n, np.nan),
        steps,
        problem,
        None,
    )


def _n_contacts(problem: ReferenceProblem) -> int:
    return sum(isinstance(ld, (PlaneContact, SphereContact)) for ld in problem.loads)


def _make_result(
    c: _Compiled,
    problem: ReferenceProblem,
    act: _ActiveSet,
    p: FloatArray,
    shot: _Shot,
    ok: bool,
    status: int,
    msg: str,
    nit: int,
    fnorm: float,
    steps: int,
) -> ReferenceResult:
    L, E = c.L, c.E
    base_state = shot.evaluate(np.array(0.0))
    tip_state = shot.evaluate(np.array(L))
    # contact number of each contact's load index
    order = {
        i: k
        for k, i in enumerate(
            j for j, ld in enumerate(problem.loads) if isinstance(ld, (PlaneContact, SphereContact))
        )
    }
    cf = np.zeros(len(order))
    cs = np.full(len(order), np.nan)
    col = 3
    for i in act.planes:
        cf[order[i]] = p[col] / c.fscale
        cs[order[i]] = cast(PlaneContact, problem.loads[i]).s  # act.planes index planes
        col += 1
    for i, mode in act.spheres.items():
        cf[order[i]] = p[col] / c.fscale
        col += 1
        if mode == "interior":
            cs[order[i]] = float(p[col]) * L
            col += 1
        else:
            cs[order[i]] = L
    return ReferenceResult(
        success=bool(ok),
        status=status,
        message=msg,
        nit=nit,
        residual=fnorm,
        tip=tip_state[:2].copy(),
        tip_angle=float(tip_state[2]),
        base_angle=float(base_state[2]),
        base_moment=float(p[0] * E / L),
        base_force=p[1:3] / c.fscale,
        contact_forces=cf,
        contact_arclength=cs,
        load_steps=steps,
        problem=problem,
        _sol=shot,
    )


# ---------------------------------------------------------------------------------- scene files
def problem_from_mapping(data: Mapping[str, Any]) -> ReferenceProblem:
    """Build a problem from a plain mapping (e.g. a YAML scene's ``reference`` section).

    Format::

        rod: {length: 0.102, ei: 0.0114}                 # uniform, or
        rod: {length: 0.102, ei0: 0.0114, apex: 0.204}   # parabolic EI0 (1 - s/apex)^2
        base: {stiffness: .inf, motor_torque: 0.0, angle: 0.0}
        loads:
          - {type: force, s: 0.102, force: [0.0, 1.0]}
          - {type: follower, s: 0.102, magnitude: 1.0}
          - {type: moment, s: 0.102, moment: 0.01}
          - {type: plane_contact, s: 0.06, point: [0.06, 0.01], normal: [0, -1]}
          - {type: sphere_contact, centre: [0.07, 0.04], radius: 0.03}
    """
    try:
        rd = data["rod"]
        if "ei" in rd:
            rod = Rod.uniform(rd["length"], rd["ei"])
        else:
            rod = Rod.parabolic(rd["length"], rd["ei0"], rd["apex"])
        base = Base(**dict(data.get("base", {}) or {}))
        loads: list[Load] = []
        for k, ld in enumerate(data.get("loads", []) or []):
            kind = ld.get("type")
            if kind == "force":
                loads.append(PointForce(ld["s"], ld["force"]))
            elif kind == "follower":
                loads.append(FollowerForce(ld["s"], ld["magnitude"]))
            elif kind == "moment":
                loads.append(PointMoment(ld["s"], ld["moment"]))
            elif kind == "plane_contact":
                loads.append(PlaneContact(ld["s"], ld["point"], ld["normal"]))
            elif kind == "sphere_contact":
                loads.append(SphereContact(ld["centre"], ld["radius"]))
            else:
                raise ElasticaError(
                    f"loads[{k}]: unknown type {kind!r} (force, follower, moment, "
                    "plane_contact, sphere_contact)"
                )
    except KeyError as err:
        raise ElasticaError(f"reference problem is missing the key {err}") from None
    except TypeError as err:
        raise ElasticaError(f"reference problem is malformed: {err}") from None
    return ReferenceProblem(rod, tuple(loads), base)
