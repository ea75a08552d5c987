"""FREM dynamics: rigid-body terms (eqs. 4-15) and the governing equation (eqs. 21-27).

Two formulations of the rigid-body torque tau_RB = M(theta) theta'' + b(theta, theta') (eq. 15):

- :func:`newton_euler` is the recursion of the paper, written out as eqs. 4-14 with 3-vectors and
  rotation matrices (outward velocity/acceleration propagation, inward force/torque propagation).
  It is the readable reference; it is slow (Python loops) and used by the tests.
- :class:`RigidBody` is the same physics in closed form for the planar chain, vectorised and with
  analytic derivatives, used by the integrators.  In absolute link angles phi = L theta (L lower
  triangular ones) the kinetic energy is T = 1/2 phi'^T W(phi) phi' with
  W_kl = G_kl cos(phi_k - phi_l) + S_kl sin(phi_k - phi_l) (G symmetric, S skew, both constant),
  so Lagrange's equations give E = W phi'' - W' phi'^2 (W' = dW/d(phi_k - phi_l)) and
  tau_RB = L^T E.  The tests check both against each other and against textbook closed forms.

Paper index typos corrected here (against Craig's iterative Newton-Euler formulation,
*Introduction to Robotics*, which the paper follows):
- eq. 6: the cross term is ``R (omega_i x theta'_{i+1} z_{i+1})``, not ``... x theta'_{i+1}
  p_{i+1}`` (it vanishes in the plane anyway);
- eq. 9: ``omega'_{i+1} x ^{i+1}p_{c,i+1}`` (the paper writes omega'_i and ^ip_{c,i+1});
- eq. 13: the moment of the link's own inertial force is ``p_{c,i} x F_i`` (the paper writes
  ``p_{c,i+1} x f_i``).

The governing equation (eq. 27), with the conventions of docs/conventions.md:

    M(theta) theta'' + b(theta, theta') + K theta + C theta' = tau_m(t) e_1 + sum_j s_j(t)
    Q_j(theta)

K, C diagonal (eqs. 21-22), tau_m the motor torque on joint 1 only, Q_j = J_j^T f_j the generalised
forces of the loads (eq. 24: the paper's tau_f with its sign, -tau_f = J^T f for f the force on the
finger), s_j(t) optional time profiles of the loads.  The loads are those of :mod:`.loads`
(evaluated by the compiled kernels of :mod:`.kernels`, the one place the load equations are
written); unilateral contacts enter through :class:`.loads.PenaltyContact`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, cast

import numpy as np
import numpy.typing as npt

from . import kernels as _k
from . import loads as _loads
from .chain import Chain
from .errors import DynamicsError
from .inertia import LinkInertia
from .signals import Constant, Signal, as_signal
from .statics import StaticProblem

__all__ = [
    "FingerDynamics",
    "LoadLike",
    "RigidBody",
    "newton_euler",
]

FloatArray = npt.NDArray[np.float64]


def _suffix(x: FloatArray, axis: int) -> FloatArray:
    """Suffix sums along ``axis`` (0, -1 or -2): out[j] = sum_{k >= j} x[k] (multiplication by
    L^T)."""
    if axis == -2:
        return np.cumsum(x[..., ::-1, :], axis=-2)[..., ::-1, :]
    if axis == 0 and x.ndim > 1:
        return np.cumsum(x[::-1], axis=0)[::-1]
    return np.cumsum(x[..., ::-1], axis=-1)[..., ::-1]


def _lt_x_l(x: FloatArray) -> FloatArray:
    """L^T X L for L the lower-triangular matrix of ones (absolute -> relative angles)."""
    return _suffix(_suffix(x, -2), -1)


# ====================================================================== rigid body (eq. 15)
class RigidBody:
    """Closed-form planar rigid-body dynamics of the chain: M(theta), b(theta, theta'), derivatives.

    Args:
        chain: the kinematic chain (lengths a_1..a_N; base_offset does not enter: the base is
        fixed). inertia: link masses, centres of mass and inertias (:class:`~.inertia.LinkInertia`).
    """

    def __init__(self, chain: Chain, inertia: LinkInertia) -> None:
        inertia.check(chain)
        self.chain = chain
        self.inertia = inertia
        n = chain.n
        a = chain.lengths
        m, c, e, izz = inertia.mass, inertia.com, inertia.com_lateral, inertia.inertia
        m_beyond = _suffix(m, 0) - m  # mass of the links distal to link k
        upper = np.triu(np.ones((n, n)), 1)
        g = a[:, None] * (m * c + a * m_beyond)[None, :] * upper
        self._G = g + g.T + np.diag(izz + m * (c**2 + e**2) + a**2 * m_beyond)
        s = a[:, None] * (m * e)[None, :] * upper
        self._S = s - s.T
        self.n = n

    # -- internals ------------------------------------------------------------------------
    def _w(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        phi = np.cumsum(theta, axis=-1)
        d = phi[..., :, None] - phi[..., None, :]
        cs, sn = np.cos(d), np.sin(d)
        w = self._G * cs + self._S * sn
        wp = self._S * cs - self._G * sn  # dW/d(phi_k - phi_l)
        return w, wp

    def _check(self, x: npt.ArrayLike, name: str) -> FloatArray:
        x = np.asarray(x, dtype=float)
        if x.shape[-1:] != (self.n,):
            raise DynamicsError(f"{name} must have last dimension {self.n}, got shape {x.shape}")
        return x

    # -- public API -----------------------------------------------------------------------
    def mass_matrix(self, theta: npt.ArrayLike) -> FloatArray:
        """Joint-space mass matrix M(theta), shape (..., N, N) (eq. 15); symmetric positive
        definite."""
        w, _ = self._w(self._check(theta, "theta"))
        return _lt_x_l(w)

    def bias(self, theta: npt.ArrayLike, dtheta: npt.ArrayLike) -> FloatArray:
        """Coriolis/centripetal torques b(theta, theta'), shape (..., N) (eq. 15; no gravity)."""
        theta, dtheta = self._check(theta, "theta"), self._check(dtheta, "dtheta")
        _, wp = self._w(theta)
        om = np.cumsum(dtheta, axis=-1)
        return _suffix(-np.einsum("...kl,...l->...k", wp, om**2), -1)

    def coriolis_matrix(self, theta: npt.ArrayLike, dtheta: npt.ArrayLike) -> FloatArray:
        """C(theta, theta') with b = C theta' and M' - 2C skew-symmetric, shape (..., N, N)."""
        theta, dtheta = self._check(theta, "theta"), self._check(dtheta, "dtheta")
        _, wp = self._w(theta)
        om = np.cumsum(dtheta, axis=-1)
        cphi = -wp * om[..., None, :]
        # b_theta = L^T Cphi omega = L^T Cphi L theta'
        return _lt_x_l(cphi)

    def inverse_dynamics(
        self, theta: npt.ArrayLike, dtheta: npt.ArrayLike, ddtheta: npt.ArrayLike
    ) -> FloatArray:
        """tau_RB = M(theta) theta'' + b(theta, theta') (eq. 15), shape (..., N)."""
        theta = self._check(theta, "theta")
        w, wp = self._w(theta)
        om = np.cumsum(self._check(dtheta, "dtheta"), axis=-1)
        al = np.cumsum(self._check(ddtheta, "ddtheta"), axis=-1)
        e = np.einsum("...kl,...l->...k", w, al) - np.einsum("...kl,...l->...k", wp, om**2)
        return _suffix(e, -1)

    def inverse_dynamics_derivatives(
        self, theta: npt.ArrayLike, dtheta: npt.ArrayLike, ddtheta: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """tau_RB and its partial derivatives (d tau/d theta, d tau/d theta'), single configuration.

        d tau/d theta'' is M(theta).  Returns ``(tau, dtau_dtheta, dtau_ddtheta)``, shapes (N,),
        (N, N), (N, N).
        """
        theta = self._check(theta, "theta")
        if theta.ndim != 1:
            raise DynamicsError("inverse_dynamics_derivatives takes a single configuration")
        w, wp = self._w(theta)
        om = np.cumsum(self._check(dtheta, "dtheta"))
        al = np.cumsum(self._check(ddtheta, "ddtheta"))
        e = w @ al - wp @ om**2
        # dE_k/dphi_m = delta_km sum_l P_kl - P_km, P_kl = W'_kl alpha_l + W_kl omega_l^2 (W'' = -W)
        p = wp * al[None, :] + w * (om**2)[None, :]
        de_dphi = np.diag(p.sum(axis=1)) - p
        de_dom = -2.0 * wp * om[None, :]
        return _suffix(e, 0), _lt_x_l(de_dphi), _lt_x_l(de_dom)

    def mass_matrix_and_bias(
        self, theta: npt.ArrayLike, dtheta: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """M(theta) and b(theta, theta') together (one evaluation of the trigonometric terms)."""
        w, wp = self._w(self._check(theta, "theta"))
        om = np.cumsum(self._check(dtheta, "dtheta"), axis=-1)
        return _lt_x_l(w), _suffix(-np.einsum("...kl,...l->...k", wp, om**2), -1)

    def kinetic_energy(
        self, theta: npt.ArrayLike, dtheta: npt.ArrayLike
    ) -> FloatArray | np.float64:
        """T = 1/2 theta'^T M theta' [J], shape (...) (a scalar for one configuration)."""
        w, _ = self._w(self._check(theta, "theta"))
        om = np.cumsum(self._check(dtheta, "dtheta"), axis=-1)
        energy: FloatArray | np.float64 = 0.5 * np.einsum("...k,...kl,...l->...", om, w, om)
        return energy

    def com_positions(self, theta: npt.ArrayLike) -> FloatArray:
        """Centres of mass of links 1..N in ``finray_base``, shape (..., N, 2) [m]."""
        theta = self._check(theta, "theta")
        joints = self.chain.joint_positions(theta)[..., :-1, :]
        phi = np.cumsum(theta, axis=-1)
        cs, sn = np.cos(phi), np.sin(phi)
        c, e = self.inertia.com, self.inertia.com_lateral
        return joints + np.stack((c * cs - e * sn, c * sn + e * cs), axis=-1)


# ====================================================================== Newton-Euler (eqs. 4-14)
def _rot_z(angle: float) -> FloatArray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def newton_euler(
    chain: Chain,
    inertia: LinkInertia,
    theta: npt.ArrayLike,
    dtheta: npt.ArrayLike,
    ddtheta: npt.ArrayLike,
    *,
    external: Sequence[tuple[int, float, npt.ArrayLike]] = (),
) -> FloatArray:
    """Joint torques from the Newton-Euler recursion of the paper (eqs. 4-14), one configuration.

    Returns tau = M theta'' + b - sum J_p^T f_ext, i.e. the joint torques the actuators/springs must
    supply to produce the given motion when the external forces act.  The base is fixed and
    unaccelerated, no gravity (the paper's assumption: motion in the horizontal plane).

    Args:
        chain, inertia: the model.
        theta, dtheta, ddtheta: joint angles, rates, accelerations (N,).
        external: ``(link, offset, force)`` triples: a force (2,) in ``finray_base`` [N] applied
            by the environment at ``offset`` metres along link ``link`` (1-based).
    """
    inertia.check(chain)
    n = chain.n
    theta = np.asarray(theta, dtype=float).reshape(n)
    dtheta = np.asarray(dtheta, dtype=float).reshape(n)
    ddtheta = np.asarray(ddtheta, dtype=float).reshape(n)
    z = np.array([0.0, 0.0, 1.0])
    # ^{i-1}P_i: joint i in frame i-1 (a_{i-1} along x), i = 1..N+1 (N+1: the tip)
    p_next = [np.array([a, 0.0, 0.0]) for a in np.concatenate(([chain.base_offset], chain.lengths))]
    p_c = [np.array([c, e, 0.0]) for c, e in zip(inertia.com, inertia.com_lateral, strict=False)]
    izz = [np.diag([0.0, 0.0, i]) for i in inertia.inertia]  # only I_zz acts in the plane
    rot = [_rot_z(t) for t in theta]  # ^{i-1}R_i
    w, wd, vd = np.zeros(3), np.zeros(3), np.zeros(3)  # base frame 0: fixed
    force, moment = [], []
    for i in range(n):  # outward: link i+1 (0-based i), frame i+1
        r_back = rot[i].T  # ^{i+1}R_i, eq. 5
        p = p_next[i]  # ^iP_{i+1}
        w_new = r_back @ w + dtheta[i] * z  # eq. 4
        wd_new = r_back @ wd + np.cross(r_back @ w, dtheta[i] * z) + ddtheta[i] * z  # eq. 6
        vd_new = r_back @ (np.cross(wd, p) + np.cross(w, np.cross(w, p)) + vd)  # eq. 8
        vcd = np.cross(wd_new, p_c[i]) + np.cross(w_new, np.cross(w_new, p_c[i])) + vd_new  # eq. 9
        force.append(inertia.mass[i] * vcd)  # eq. 10
        moment.append(izz[i] @ wd_new + np.cross(w_new, izz[i] @ w_new))  # eq. 11
        w, wd, vd = w_new, wd_new, vd_new
    # external forces, in each link's frame
    ext_f = [np.zeros(3) for _ in range(n)]
    ext_n = [np.zeros(3) for _ in range(n)]
    phi = np.cumsum(theta)
    for link, offset, f in external:
        if not 1 <= link <= n:
            raise DynamicsError(f"external force link must be in 1..{n}, got {link}")
        f_world = np.zeros(3)
        f_world[:2] = np.asarray(f, dtype=float).reshape(2)
        f_local = _rot_z(phi[link - 1]).T @ f_world
        ext_f[link - 1] += f_local
        ext_n[link - 1] += np.cross(np.array([offset, 0.0, 0.0]), f_local)
    tau = np.zeros(n)
    f_in, n_in = (
        np.zeros(3),
        np.zeros(3),
    )  # force/moment exerted on link i+1 by link i+1's successor
    for i in range(n - 1, -1, -1):  # inward
        r_fwd = rot[i + 1] if i + 1 < n else np.eye(3)  # ^iR_{i+1}
        rf = r_fwd @ f_in
        f_i = rf + force[i] - ext_f[i]  # eq. 12 (+ external)
        n_i = (
            moment[i]
            + r_fwd @ n_in
            + np.cross(p_c[i], force[i])
            + np.cross(p_next[i + 1], rf)
            - ext_n[i]
        )  # eq. 13
        tau[i] = n_i @ z  # eq. 14
        f_in, n_in = f_i, n_i
    return tau


# ====================================================================== loads (eq. 24)
class LoadLike(Protocol):
    """What the dynamics needs from a load object (frem/loads.py): Q(theta) and dQ/dtheta."""

    def generalized_force(self, chain: Chain, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Generalised joint torques Q (N,) and dQ/dtheta (N, N)."""


_NO_LOADS = np.zeros((0, _k.LOAD_COLS))
_NO_CONTACTS = np.zeros((0, _k.CONTACT_COLS))
_NO_LAM = np.zeros(0)


def _value(sig: Any, t: float) -> float:
    """s(t) as a float; constants without a call (the integrators evaluate this thousands of
    times)."""
    return sig.value if type(sig) is Constant else float(sig(t))


def _load_link(load: object) -> int | None:
    """The highest link a load acts on, or None when it can act on any link (a sphere)."""
    if isinstance(load, _loads.PenaltyContact):
        return _load_link(load.contact)
    if isinstance(load, _loads.JointTorque):
        return load.joint
    link = getattr(load, "link", None)
    return int(link) if link is not None else None


# ====================================================================== governing equation (eq. 27)
@dataclass
class FingerDynamics:
    """The finger's governing equation (eq. 27) and its reduced forms, for the integrators.

    Args:
        chain: kinematics, stiffness K and damping C (eqs. 19, 21, 22).
        inertia: link inertial parameters; default :meth:`LinkInertia.from_geometry`.
        loads: load objects (generalised forces Q_j(theta), dQ_j/dtheta; eq. 24) - fixed-direction
            or follower forces, joint torques from frem/loads.py, and loads.PenaltyContact for the
            unilateral contacts (any other object with ``generalized_force(chain, theta)`` works,
            evaluated in Python).  The scene is compiled at construction: build a new one to change
            it.
        motor: motor torque on joint 1 as a time signal (N m), or a constant.
        load_signals: optional multiplier s_j(t) per load (e.g. a step switching a force on);
            default 1 for every load.
    """

    chain: Chain
    inertia: LinkInertia | None = None
    loads: Sequence[Any] = ()
    motor: Signal | float = 0.0
    load_signals: Sequence[Signal | float | None] | None = None
    rigid: RigidBody = field(init=False, repr=False)
    # objects derived from this (immutable once built) scene, built on first use
    _truncated: dict[int, FingerDynamics] = field(
        init=False, repr=False, compare=False, default_factory=dict
    )
    _static_problems: dict[tuple[float, ...], StaticProblem] = field(
        init=False, repr=False, compare=False, default_factory=dict
    )
    derived: dict[str, Any] = field(init=False, repr=False, compare=False, default_factory=dict)
    """Cache of objects other modules derive from this scene (e.g. its compiled form), by name."""

    def __post_init__(self) -> None:
        if self.chain.coupled:
            raise DynamicsError(
                "the dynamic fidelities (rigid, jit, first-order, stepping) take the paper's "
                "diagonal joint stiffness with the motor on joint 1; this chain has a coupled "
                "stiffness_matrix or motor_vector, which only the quasi-static solver "
                "(frem.statics) supports (docs/frem_coupled.md)"
            )
        if self.inertia is None:
            self.inertia = LinkInertia.from_geometry(self.chain)
        self.inertia.check(self.chain)
        self.loads = tuple(self.loads)
        for load in self.loads:
            if isinstance(load, _loads.Contact):
                raise DynamicsError(
                    f"{type(load).__name__} is a unilateral contact: wrap it in "
                    "loads.PenaltyContact(contact, stiffness) for the dynamics"
                )
            if not callable(getattr(load, "generalized_force", None)):
                raise DynamicsError(f"load {load!r} has no generalized_force(chain, theta)")
        self.motor = as_signal(self.motor)
        if self.load_signals is None:
            self.load_signals = tuple(Constant(1.0) for _ in self.loads)
        else:
            if len(self.load_signals) != len(self.loads):
                raise DynamicsError(
                    f"{len(self.load_signals)} load signals for {len(self.loads)} loads"
                )
            self.load_signals = tuple(
                Constant(1.0) if s is None else as_signal(s) for s in self.load_signals
            )
        self.rigid = RigidBody(self.chain, self.inertia)
        self._k = np.asarray(self.chain.stiffness, dtype=np.float64)
        self._c = np.asarray(self.chain.damping, dtype=np.float64)
        self._lengths = np.ascontiguousarray(self.chain.lengths, dtype=np.float64)
        self._minus_k = -np.diag(self._k)
        self._compile_loads()
        _k.warmup()  # compile (or load from numba's cache) the load kernels outside any hot path

    def _compile_loads(self) -> None:
        """Pack the loads into kernel tables, one per distinct time signal (loads are linear in
        their magnitude, so s(t) scales Q and dQ); penalty contacts as kernel contact rows."""
        groups: dict[int, tuple[Any, list[FloatArray]]] = {}
        self._penalty: list[tuple[Any, FloatArray, float]] = []
        self._generic: list[tuple[Any, Any]] = []
        for load, sig in zip(self.loads, self.load_signals, strict=False):  # type: ignore[arg-type]
            if isinstance(load, _loads.PenaltyContact):
                self._penalty.append((sig, load.contact.row(self.chain)[None, :], load.stiffness))
            elif isinstance(load, (_loads.JointTorque, _loads.FixedForce, _loads.FollowerForce)):
                groups.setdefault(id(sig), (sig, []))[1].append(load.row(self.chain))
            else:
                self._generic.append((sig, load))
        self._groups = [
            (sig, np.ascontiguousarray(np.vstack(rows))) for sig, rows in groups.values()
        ]

    # -- structure ------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of joints N."""
        return self.chain.n

    @property
    def signals(self) -> tuple[Signal, ...]:
        """Every time signal of the scene (motor first, then the load profiles)."""
        # __post_init__ made every input a Signal
        return (cast(Signal, self.motor), *cast("tuple[Signal, ...]", self.load_signals))

    def breakpoints(self, t0: float, t1: float) -> FloatArray:
        """Times in (t0, t1) where an input is not smooth (steps, ramp corners)."""
        pts = [b for s in self.signals for b in s.breakpoints if t0 < b < t1]
        return np.unique(np.asarray(pts, dtype=float))

    def last_loaded_link(self) -> int:
        """Highest link any load (or the motor, link 1) acts on; N if a load may act on any link."""
        last = 1
        for load in self.loads:
            link = _load_link(load)
            if link is None:
                return self.n
            last = max(last, link)
        return last

    def truncated(self, n: int) -> FingerDynamics:
        """The same scene on the first ``n`` links (valid when no load acts beyond link ``n``)."""
        if not 1 <= n <= self.n:
            raise DynamicsError(f"cannot keep {n} of {self.n} joints")
        if n == self.n:
            return self
        if self.last_loaded_link() > n:
            raise DynamicsError(
                f"a load acts on link {self.last_loaded_link()} > {n}: cannot truncate"
            )
        cache = self._truncated
        if n not in cache:  # the scene is immutable once built: build each truncation once
            ch = self.chain
            sub = Chain(ch.lengths[:n], ch.stiffness[:n], ch.damping[:n], ch.base_offset)
            cache[n] = FingerDynamics(
                sub,
                cast(LinkInertia, self.inertia).truncated(n),
                self.loads,
                self.motor,
                self.load_signals,
            )
        return cache[n]

    def static_problem_at(self, t: float) -> tuple[StaticProblem, float]:
        """The quasi-static problem for the inputs at time ``t``: (StaticProblem, motor torque).

        Each load is scaled by its signal s_j(t) (loads are linear in their magnitude); a penalty
        contact becomes its exact unilateral contact (present while s_j(t) != 0).  Problems are
        cached per set of load scales, so constant load profiles pack once.
        """
        motor, *signals = self.signals
        scales = tuple(float(sig(t)) for sig in signals)
        problem = self._static_problems.get(scales)
        if problem is None:
            items: list[Any] = []
            for load, s in zip(self.loads, scales, strict=False):
                if s == 0.0:
                    continue
                if isinstance(load, _loads.PenaltyContact):
                    items.append(load.contact)
                elif isinstance(load, _loads.Load):
                    items.append(load if s == 1.0 else load.scaled(s))
                else:
                    raise DynamicsError(
                        "the quasi-static model needs loads.Load objects, got "
                        f"{type(load).__name__}"
                    )
            problem = StaticProblem(self.chain, items)
            if len(self._static_problems) > 64:
                self._static_problems.clear()
            self._static_problems[scales] = problem
        return problem, float(motor(t))

    # -- right-hand side of eq. 27 --------------------------------------------------------
    def applied_force(self, t: float, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """tau_m(t) e_1 + sum_j s_j(t) Q_j(theta) - K theta, and its theta-derivative (N,), (N, N).

        This is everything in eq. 27 except inertia and damping; its zero is the quasi-static
        equilibrium (eqs. 16-18 with the motor on joint 1).
        """
        theta = np.ascontiguousarray(theta, dtype=float)
        q = -self._k * theta
        dq = self._minus_k.copy()
        q[0] += _value(self.motor, t)
        for sig, table in self._groups:
            s = _value(sig, t)
            if s != 0.0:
                ql, dql, _, _ = _k.generalized_force(
                    self._lengths, self.chain.base_offset, table, _NO_CONTACTS, theta, _NO_LAM
                )
                q += s * ql
                dq += s * dql
        for sig, row, stiffness in self._penalty:
            s = _value(sig, t)
            if s == 0.0:
                continue
            _, _, grad, info = _k.generalized_force(
                self._lengths, self.chain.base_offset, _NO_LOADS, row, theta, np.zeros(1)
            )
            gap = info[0, 0]
            if gap < 0.0:
                # penetrating: lam = k (-g), Q = lam grad g, dQ = lam hess g - k grad grad^T
                lam = np.array([-stiffness * gap])
                ql, dql, _, _ = _k.generalized_force(
                    self._lengths, self.chain.base_offset, _NO_LOADS, row, theta, lam
                )
                q += s * ql
                dq += s * (dql - stiffness * np.outer(grad[0], grad[0]))
        for sig, load in self._generic:
            s = float(sig(t))
            if s != 0.0:
                ql, dql = load.generalized_force(self.chain, theta)
                q += s * np.asarray(ql, dtype=float)
                dq += s * np.asarray(dql, dtype=float)
        return q, dq

    def contact_forces(self, theta: npt.ArrayLike) -> list[float]:
        """Penalty contact force magnitudes lambda >= 0 [N] at ``theta``, one per penalty
        contact."""
        theta = np.ascontiguousarray(theta, dtype=float)
        out = []
        for _, row, stiffness in self._penalty:
            _, _, _, info = _k.generalized_force(
                self._lengths, self.chain.base_offset, _NO_LOADS, row, theta, np.zeros(1)
            )
            out.append(stiffness * max(0.0, -float(info[0, 0])))
        return out

    def residual(
        self, t: float, theta: npt.ArrayLike, dtheta: npt.ArrayLike, ddtheta: npt.ArrayLike
    ) -> FloatArray:
        """Eq. 27 as ``tau_RB + tau_k + tau_c - (tau_motor - tau_f)``: zero on a true motion."""
        theta = np.asarray(theta, dtype=float)
        q, _ = self.applied_force(t, theta)
        return (
            self.rigid.inverse_dynamics(theta, dtheta, ddtheta)
            + self._c * np.asarray(dtheta, dtype=np.float64)
            - q
        )

    def acceleration(self, t: float, theta: npt.ArrayLike, dtheta: npt.ArrayLike) -> FloatArray:
        """theta'' from eq. 27: M^-1 (Q - K theta - C theta' - b)."""
        theta = np.asarray(theta, dtype=float)
        dtheta = np.asarray(dtheta, dtype=float)
        q, _ = self.applied_force(t, theta)
        mm, b = self.rigid.mass_matrix_and_bias(theta, dtheta)
        return np.linalg.solve(mm, q - self._c * dtheta - b)

    # full model: y = [theta, theta'], y' = f(t, y)
    def full_rhs(self, t: float, y: npt.ArrayLike) -> FloatArray:
        """State derivative of the full model (eq. 27), y = [theta, theta'] (2N,)."""
        y = np.asarray(y, dtype=float)
        n = self.n
        return np.concatenate((y[n:], self.acceleration(t, y[:n], y[n:])))

    def full_rhs_jacobian(self, t: float, y: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """f(t, y) and the analytic Jacobian df/dy (2N, 2N) of the full model.

        d theta''/d theta = M^-1 (dQ/dtheta - d tau_RB/dtheta |_{theta''}),
        d theta''/d theta' = -M^-1 (C + d b/d theta').
        """
        y = np.asarray(y, dtype=float)
        n = self.n
        th, om = y[:n], y[n:]
        q, dq = self.applied_force(t, th)
        mm, b = self.rigid.mass_matrix_and_bias(th, om)
        acc = np.linalg.solve(mm, q - self._c * om - b)
        _, dtau_dth, dtau_dom = self.rigid.inverse_dynamics_derivatives(th, om, acc)
        rhs_j = np.hstack((dq - dtau_dth, -np.diag(self._c) - dtau_dom))
        jac = np.zeros((2 * n, 2 * n))
        jac[:n, n:] = np.eye(n)
        jac[n:, :] = np.linalg.solve(mm, rhs_j)
        return np.concatenate((om, acc)), jac

    # first-order model: C theta' = applied_force(t, theta)
    @property
    def damping_matrix(self) -> FloatArray:
        """C = diag(c_i) (eq. 22): the mass matrix of the first-order (inertia-free) model."""
        return np.diag(self._c)

    def energy(self, theta: npt.ArrayLike, dtheta: npt.ArrayLike) -> FloatArray | np.float64:
        """Kinetic plus spring energy T + 1/2 theta^T K theta [J] (loads' potentials not
        included); shape (...), a scalar for one configuration."""
        theta = np.asarray(theta, dtype=float)
        energy: FloatArray | np.float64 = self.rigid.kinetic_energy(theta, dtheta) + 0.5 * np.sum(
            self._k * theta**2, axis=-1
        )
        return energy

    def dissipation_rate(self, dtheta: npt.ArrayLike) -> FloatArray | np.float64:
        """Power dissipated by the joint dampers, theta'^T C theta' [W]; shape (...), a scalar
        for one configuration."""
        dtheta = np.asarray(dtheta, dtype=float)
        power: FloatArray | np.float64 = np.sum(self._c * dtheta**2, axis=-1)
        return power

    def linearization(
        self, t: float, theta: npt.ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(M, C, K_eff) about ``theta`` at rest: M x'' + C x' + K_eff x = 0, K_eff = -d(applied)/d
        theta."""
        theta = np.asarray(theta, dtype=float)
        _, dq = self.applied_force(t, theta)
        return self.rigid.mass_matrix(theta), np.diag(self._c), -dq
