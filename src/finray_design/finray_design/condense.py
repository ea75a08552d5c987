"""The structure seen by a FREM chain: load-cell plate states, tomato states and the coupled joint
stiffness obtained by linear condensation (issue 12, item 4).

- :func:`plate_states`: the fast beam model pressed on the load cell's flat, frictionless plate
  (:mod:`.load_path`) by turning its base (angle control); per base angle delta the motor torque
  tau = the moment of the contact force about the motor axis, the contact force (world) and the
  chain's markers (the mid-line between the wall centre lines at the FREM joint stations,
  fit_frem.chain_stations).
- :func:`tomato_states`: the clamped finger and the 60 mm tomato (CircleScene) pushed in.
- :func:`condense_stiffness`: N small independent load cases on the clamped structure (a force
  normal to the front face at the middle of each chain link) give the mid-line joint angles
  Theta (N, N) and the generalised joint moments M_j = sum (p - o_j) x F over the loads distal to
  joint j; K Theta = M is solved for the coupled stiffness K (least squares), whose asymmetry
  is reported before it is symmetrised (Maxwell-Betti holds only approximately: the markers are
  not the work-conjugate of the moments).

docs/frem_coupled.md has the derivation and the numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from .beam import BeamControls, BeamProblem, problem_from_design, solve_problem
from .beam_mesh import MeshControls, mesh_frame
from .errors import DesignError
from .fit_frem import PAPER_LINKS, chain_stations, midline, relative_angles
from .geometry import Design
from .load_path import PlateContact, solve_plate_path
from .material import Material
from .scene import CircleScene

__all__ = [
    "Condensation",
    "StructureState",
    "condense_stiffness",
    "plate_states",
    "spd_projection",
    "tomato_states",
]

FloatArray = npt.NDArray[np.float64]

#: The load cell plate's point of contact on the front face (middle of FREM link 5) [m].
PLATE_X = 0.048
#: Upper bound of a fitted diagonal joint stiffness [N m/rad]: ~20 x the structure's stiffest
#: condensed joint, effectively rigid (its angle < 1e-3 of the others' under the same moment).
RIGID_K = 100.0


@dataclass(frozen=True)
class StructureState:
    """One converged state of the structure, world frame (finray_base).

    Attributes:
        load: the load parameter (base angle [rad] or tomato push [m]).
        base_angle: base rotation delta [rad] (0 for the clamped tomato scene).
        torque: motor torque, the moment of the contact force about the motor axis [N m].
        force: (2,) contact force on the finger [N].
        markers: (N+1, 2) mid-line points at the chain stations, base to tip [m].
        theta: (N,) relative link angles of the markers (theta_1 from finray_base x) [rad].
        contact: (2,) the object's reference point: the plate's contact point or the tomato's
            centre [m].
    """

    load: float
    base_angle: float
    torque: float
    force: FloatArray
    markers: FloatArray
    theta: FloatArray
    contact: FloatArray


def _controls(element_size: float | None) -> BeamControls:
    if element_size is None:
        return BeamControls()
    return BeamControls(
        mesh=MeshControls(element_size=element_size, frame_element_size=2.0 * element_size)
    )


def _markers(front: FloatArray, back: FloatArray, links: FloatArray) -> FloatArray:
    return midline(front, back, chain_stations(links))


def plate_states(
    design: Design,
    material: Material,
    base_angles: Sequence[float],
    *,
    contact_x: float = PLATE_X,
    links: FloatArray = PAPER_LINKS,
    element_size: float | None = None,
) -> list[StructureState]:
    """The structure on the load cell's plate (:func:`.load_path.solve_plate_path`, ISSUE12.md
    decision 1) at the base angles (positive, increasing; one continuation).

    Raises:
        DesignError: a load step that does not converge.
    """
    path = solve_plate_path(
        design, material, PlateContact(contact_x), np.asarray(base_angles), _controls(element_size)
    )
    point = np.asarray(design.front_surface_point(contact_x), dtype=np.float64)
    out = []
    for delta, res in zip(path.deltas, path.results, strict=True):
        if res.metrics is None or res.front_wall is None or res.back_wall is None:
            raise DesignError(f"plate scene: base angle {delta} rad: no state")
        markers = _markers(res.front_wall, res.back_wall, links)
        out.append(
            StructureState(
                float(delta),
                float(delta),
                -float(res.base_moment),
                np.array(res.metrics.contact_force, dtype=np.float64),
                markers,
                relative_angles(markers),
                point,
            )
        )
    return out


def tomato_states(
    design: Design,
    material: Material,
    pushes: Sequence[float],
    *,
    scene: CircleScene | None = None,
    links: FloatArray = PAPER_LINKS,
    element_size: float | None = None,
) -> list[StructureState]:
    """The clamped structure and the tomato (CircleScene) pushed ``push`` metres along the
    front face's inward normal.

    Raises:
        DesignError: a solve that does not converge.
    """
    base = scene or CircleScene()
    out = []
    for push in pushes:
        sc = CircleScene(base.radius, base.contact_x, float(push), base.clearance)
        ctl = _controls(element_size)
        res = solve_problem(problem_from_design(design, material, sc, ctl.mesh), ctl)
        if not res.converged or res.metrics is None:
            raise DesignError(f"tomato scene: push {push} m: {res.message}")
        assert res.front_wall is not None and res.back_wall is not None
        markers = _markers(res.front_wall, res.back_wall, links)
        out.append(
            StructureState(
                float(push),
                0.0,
                0.0,
                np.array(res.metrics.contact_force, dtype=np.float64),
                markers,
                relative_angles(markers),
                np.asarray(sc.centre(design, 1.0), dtype=np.float64),
            )
        )
    return out


@dataclass(frozen=True)
class Condensation:
    """The structure's joint stiffness condensed onto the chain's joint angles.

    Attributes:
        stiffness: (N, N) symmetric positive definite K = C^-1 [N m/rad], C the symmetric
            compliance closest to the load cases' joint angles (:func:`compliance_fit`).
        raw: (N, N) the exact, unsymmetric K of the load cases (K Theta = M).
        asymmetry: ||raw - raw^T||_F / ||raw + raw^T||_F.
        projected: True if C was not positive definite and was projected (:func:`spd_projection`).
        angles: (N, cases) joint angles of the load cases [rad].
        moments: (N, cases) generalised joint moments of the load cases [N m].
        lengths: (N,) the chain's link lengths, Table III scaled to the mid-line [m].
        residual: ||C M - Theta||_F / ||Theta||_F, the joint-angle misfit of the symmetric K.
    """

    stiffness: FloatArray
    raw: FloatArray
    asymmetry: float
    projected: bool
    angles: FloatArray
    moments: FloatArray
    lengths: FloatArray
    residual: float


def spd_projection(matrix: FloatArray, floor: float = 1e-9) -> tuple[FloatArray, bool]:
    """The symmetric part of ``matrix`` and, if that is not positive definite, its nearest
    symmetric positive definite matrix in the Frobenius norm (eigenvalues clipped to ``floor``
    times the largest); returns (matrix, projected)."""
    sym = 0.5 * (matrix + matrix.T)
    w, v = np.linalg.eigh(sym)
    lo = floor * float(np.max(np.abs(w)))
    if np.all(w > lo):
        return np.asarray(sym, dtype=np.float64), False
    clipped = (v * np.maximum(w, lo)) @ v.T
    return np.asarray(0.5 * (clipped + clipped.T), dtype=np.float64), True


def moments_about_joints(
    joints: FloatArray, points: FloatArray, forces: FloatArray, links: npt.NDArray[np.int64]
) -> FloatArray:
    """Generalised joint moments M_j = sum_loads (p - o_j) x F over the loads on links >= j
    (eqs. 16, 23: a load moves only the joints proximal to it).

    Args:
        joints: (N+1, 2) joint (and tip) positions; points, forces: (L, 2); links: (L,) 0-based.
    """
    n = joints.shape[0] - 1
    out = np.zeros(n)
    for p, f, link in zip(points, forces, links, strict=True):
        arm = p[None, :] - joints[: link + 1]
        out[: link + 1] += arm[:, 0] * f[1] - arm[:, 1] * f[0]
    return out


def condense_stiffness(
    design: Design,
    material: Material,
    *,
    force: float = 0.02,
    links: FloatArray = PAPER_LINKS,
    element_size: float | None = None,
) -> Condensation:
    """K from N small load cases on the clamped structure (module docstring).

    Load case i: a force of ``force`` newtons along the inward front-face normal at the front
    wall node nearest to the middle of chain link i (x along the mid-line).

    Raises:
        DesignError: a solve that does not converge, or a singular set of load cases.
    """
    n = links.size
    ctl = _controls(element_size)
    # the reference (unloaded) mid-line: its stations fix the chain's lengths and the x of the
    # link middles
    mesh = mesh_frame(design, material, ctl.mesh)
    ref = _markers(mesh.nodes[mesh.front_chain], mesh.nodes[mesh.back_chain], links)
    lengths = np.linalg.norm(np.diff(ref, axis=0), axis=1)
    middles = 0.5 * (ref[:-1, 0] + ref[1:, 0])
    mesh = mesh_frame(design, material, ctl.mesh, front_outer_x=tuple(float(x) for x in middles))
    normals = mesh.front_normals()
    front = mesh.nodes[mesh.front_chain]
    outer = front + 0.5 * design.front_wall * normals
    theta0 = relative_angles(ref)
    angles = np.zeros((n, n))
    moments = np.zeros((n, n))
    for i, x in enumerate(middles):
        k = int(np.argmin(np.abs(outer[:, 0] - x)))
        node = int(mesh.front_chain[k])
        f = -force * normals[k]
        loads = np.zeros(3 * mesh.n_nodes)
        loads[3 * node : 3 * node + 2] = f
        res = solve_problem(BeamProblem(mesh, nodal_loads=loads), ctl)
        if not res.converged or res.front_wall is None or res.back_wall is None:
            raise DesignError(f"condensation: load case {i + 1}: {res.message}")
        markers = _markers(res.front_wall, res.back_wall, links)
        assert res.displacements is not None
        p = mesh.nodes[node] + res.displacements[node, :2]
        angles[:, i] = relative_angles(markers) - theta0
        moments[:, i] = moments_about_joints(
            markers, p[None, :], f[None, :], np.array([i], dtype=np.int64)
        )
    return condensation_from_cases(angles, moments, lengths)


def condensation_from_cases(
    angles: FloatArray, moments: FloatArray, lengths: FloatArray
) -> Condensation:
    """K from load cases: joint angles Theta (N, cases) and generalised moments M (N, cases).

    The exact K of K Theta = M (least squares) gives the asymmetry; the shipped K is C^-1 with C
    the symmetric compliance closest in the joint angles (:func:`compliance_fit`), projected to
    SPD only if needed.

    Raises:
        DesignError: fewer independent load cases than joints.
    """
    if angles.shape[1] < angles.shape[0] or np.linalg.matrix_rank(angles) < angles.shape[0]:
        raise DesignError("condensation: the load cases' joint angles are linearly dependent")
    # K Theta = M  <=>  Theta^T K^T = M^T (least squares; square here, so exact)
    raw_t, *_ = np.linalg.lstsq(angles.T, moments.T, rcond=None)
    raw = np.asarray(raw_t.T, dtype=np.float64)
    asym = float(np.linalg.norm(raw - raw.T) / np.linalg.norm(raw + raw.T))
    # the symmetric K closest in the joint angles (what the markers see): K = C^-1 with C the
    # symmetric least-squares compliance; projected to SPD only if C is not positive definite
    compliance, residual = compliance_fit(angles, moments)
    compliance, projected = spd_projection(compliance)
    inverse = np.asarray(np.linalg.inv(compliance), dtype=np.float64)
    stiffness = np.asarray(0.5 * (inverse + inverse.T), dtype=np.float64)
    return Condensation(stiffness, raw, asym, projected, angles, moments, lengths, residual)


def compliance_fit(angles: FloatArray, moments: FloatArray) -> tuple[FloatArray, float]:
    """The symmetric compliance C minimising ||C M - Theta||_F (the joint-angle error of the load
    cases: what the markers see) and its relative residual; K = C^-1."""
    n = angles.shape[0]
    pairs = [(i, j) for i in range(n) for j in range(i, n)]
    columns = []
    for i, j in pairs:
        e = np.zeros((n, n))
        e[i, j] = e[j, i] = 1.0
        columns.append((e @ moments).ravel())
    x, *_ = np.linalg.lstsq(np.array(columns).T, angles.ravel(), rcond=None)
    c = np.zeros((n, n))
    for v, (i, j) in zip(x, pairs, strict=True):
        c[i, j] = c[j, i] = v
    residual = float(np.linalg.norm(c @ moments - angles) / np.linalg.norm(angles))
    return c, residual


def free_hub(stiffness: FloatArray) -> tuple[FloatArray, FloatArray]:
    """A clamped-base stiffness K seen from a torque-driven free hub (the load-cell rig): the
    hub angle delta is eliminated (stationarity in delta), leaving joint 1 a free hinge, the
    Schur complement S = K_rr - K_r1 K_11^-1 K_1r on joints 2..N and the motor vector
    b = K e_1 / K_11 (the hub torque bends the base, which turns the coupled joints).

    Returns (K_w (N, N) with zero first row and column, b (N,))."""
    k = np.asarray(stiffness, dtype=np.float64)
    k11 = float(k[0, 0])
    out = np.zeros_like(k)
    out[1:, 1:] = k[1:, 1:] - np.outer(k[1:, 0], k[0, 1:]) / k11
    out = 0.5 * (out + out.T)
    return out, np.asarray(k[:, 0] / k11, dtype=np.float64)


def link_offset(lengths: FloatArray, x: float) -> tuple[int, float]:
    """1-based link and offset of the straight chain's point at arc length ``x`` [m]."""
    ends = np.cumsum(lengths)
    link = int(np.searchsorted(ends, x)) + 1
    start = float(ends[link - 2]) if link > 1 else 0.0
    return link, float(x - start)


@dataclass(frozen=True)
class FremRun:
    """A FREM along a structure's states: theta (P, N) [rad], contact force magnitude (P,) [N],
    which solves converged (P,)."""

    theta: FloatArray
    force: FloatArray
    converged_each: npt.NDArray[np.bool_]

    @property
    def converged(self) -> bool:
        """Every solve converged."""
        return bool(np.all(self.converged_each))


def frem_plate(
    lengths: FloatArray,
    stiffness: FloatArray,
    torques: Sequence[float],
    *,
    motor_vector: FloatArray | None = None,
    contact_x: float = PLATE_X,
) -> FremRun:
    """The torque-driven FREM (world frame) on the plate: a PlaneContact at the chain point at
    arc length ``contact_x``, normal (0, -1), motor torques ``torques`` (warm-started path)."""
    from finray_model.frem.chain import Chain
    from finray_model.frem.loads import MotorTorque, PlaneContact
    from finray_model.frem.statics import StaticProblem

    k = np.asarray(stiffness, dtype=np.float64)
    chain = (
        Chain(lengths, stiffness_matrix=k, motor_vector=motor_vector)
        if k.ndim == 2
        else Chain(lengths, k, motor_vector=motor_vector)
    )
    link, off = link_offset(lengths, contact_x)
    plane = PlaneContact(link, off, (contact_x, 0.0), (0.0, -1.0))
    problem = StaticProblem(chain, [MotorTorque(0.0), plane])
    thetas, forces, oks, prev = [], [], [], None
    for tau in torques:
        res = problem.solve(float(tau)) if prev is None else problem.solve(tau, warm_start=prev)
        oks.append(res.success)
        prev = res if res.success else None
        thetas.append(res.theta.copy())
        forces.append(float(np.linalg.norm(res.contact_forces[0])))
    return FremRun(np.array(thetas), np.array(forces), np.array(oks, dtype=bool))


def fit_diagonal_plate(
    lengths: FloatArray,
    states: Sequence[StructureState],
    start: FloatArray,
    *,
    free: slice = slice(None),
    max_nfev: int = 300,
) -> FloatArray:
    """The best diagonal clamped-base stiffness k (N,) for the plate states: scipy least squares
    (on log k) of the free-hub FREM's joint-angle and force errors (relative to the largest
    angle / force), from ``start``."""
    from scipy.optimize import least_squares

    torques = [s.torque for s in states]
    theta = np.array([s.theta for s in states])
    force = np.array([float(np.linalg.norm(s.force)) for s in states])
    a_scale, f_scale = float(np.max(np.abs(theta))), float(np.max(force))
    base = np.asarray(start, dtype=np.float64).copy()

    def residual(log_k: FloatArray) -> FloatArray:
        k = base.copy()
        k[free] = np.exp(log_k)
        kw, b = free_hub(np.diag(k))
        run = frem_plate(lengths, np.diag(kw), torques, motor_vector=b)
        if not run.converged:
            return np.full(theta.size + force.size, 10.0)
        return np.concatenate(
            [((run.theta - theta) / a_scale).ravel(), (run.force - force) / f_scale]
        )

    # a joint the structure turns against its moment has no positive spring: the least squares
    # drives it rigid; the bound keeps the chain's stiffness (and the dynamics' time scales)
    # finite at RIGID_K, where its angle is already negligible
    sol = least_squares(
        residual,
        np.log(base[free]),
        bounds=(-np.inf, np.log(RIGID_K)),
        diff_step=1e-3,
        max_nfev=max_nfev,
    )
    out = base.copy()
    out[free] = np.exp(sol.x)
    return out


def _rounded(values: Any, digits: int = 6) -> Any:
    """Floats rounded to ``digits`` significant digits (nested lists), for a readable YAML."""
    arr = np.asarray(values, dtype=np.float64)
    return (
        [float(f"{v:.{digits}g}") for v in arr]
        if arr.ndim == 1
        else [_rounded(row, digits) for row in arr]
    )


@dataclass(frozen=True)
class FittedScenes:
    """The load-cell scene with the chain fitted from the structure, both ways.

    Attributes:
        coupled, diagonal: finray_model scene mappings (``load_cell_test`` with the fitted chain).
        condensation: the structure's condensed stiffness.
        diagonal_stiffness: (N,) the best diagonal clamped-base k.
        states: the plate states the diagonal was fitted on.
    """

    coupled: dict[str, Any]
    diagonal: dict[str, Any]
    condensation: Condensation
    diagonal_stiffness: FloatArray
    states: tuple[StructureState, ...]


def fitted_scenes(
    design: Design,
    material: Material,
    base_scene: dict[str, Any],
    states: Sequence[StructureState],
    *,
    element_size: float | None = None,
    max_nfev: int = 300,
) -> FittedScenes:
    """``base_scene`` (the load_cell_test mapping) with the chain fitted from the structure.

    coupled: K by condensation (:func:`condense_stiffness`) seen from the free hub
    (:func:`free_hub`: joint 1 a free hinge, motor vector b); diagonal: the best diagonal k on
    the plate ``states`` (:func:`fit_diagonal_plate`; under the free hub k_1 drops out and is
    0).  Link lengths: Table III proportions scaled to the structure's mid-line (the markers'
    spacing); the plane contact at arc length 0.048 m; damping: the base scene's (statics
    cannot identify it).
    """
    from finray_model.frem.scene import chain_from_mapping

    cond = condense_stiffness(design, material, element_size=element_size)
    diag = fit_diagonal_plate(
        cond.lengths, states, np.diag(cond.stiffness), free=slice(1, None), max_nfev=max_nfev
    )
    kw, b = free_hub(cond.stiffness)
    damping = chain_from_mapping(base_scene.get("chain") or {}).damping
    link, off = link_offset(cond.lengths, PLATE_X)
    contact = {
        "type": "plane",
        "link": link,
        "offset": float(f"{off:.6g}"),
        "point": [PLATE_X, 0.0],
        "normal": [0.0, -1.0],
    }

    def scene(chain: dict[str, Any], kind: str, suffix: str) -> dict[str, Any]:
        dropped = ("chain", "contacts", "fitted", "fitted_coupled")
        out = {k: v for k, v in base_scene.items() if k not in dropped}
        out["name"] = f"{base_scene.get('name', 'load_cell_test')}{suffix}"
        out["description"] = (
            f"{base_scene.get('description', '')}; chain fitted from the structure ({kind})"
        )
        out["chain"] = chain
        out["contacts"] = [contact]
        return out

    lengths = _rounded(cond.lengths)
    coupled = scene(
        {
            "lengths": lengths,
            "stiffness_matrix": _rounded(kw),
            "motor_vector": [1.0, *_rounded(b[1:])],
            "damping": _rounded(damping),
        },
        "coupled K by linear condensation, free hub",
        "_fitted_coupled",
    )
    k_diag = diag.copy()
    k_diag[0] = 0.0
    diagonal = scene(
        {"lengths": lengths, "stiffness": _rounded(k_diag), "damping": _rounded(damping)},
        "diagonal k, least squares on the plate, free hub",
        "_fitted",
    )
    return FittedScenes(coupled, diagonal, cond, diag, tuple(states))


@dataclass(frozen=True)
class ModelError:
    """A FREM against the structure over a scene's states.

    Attributes:
        model: which FREM.
        theta: (P, N) its joint angles [rad]; force: (P,) its contact force magnitudes [N];
        converged: (P,) which solves converged (errors are over these only).
        angle_rms: (N,) per-joint RMS error / the structure's largest |theta| in the scene.
        angle_total, force_rms: over all joints; force RMS / the largest force.
    """

    model: str
    theta: FloatArray
    force: FloatArray
    converged: npt.NDArray[np.bool_]
    angle_rms: FloatArray
    angle_total: float
    force_rms: float


def model_error(
    model: str, theta: FloatArray, force: FloatArray, ok: Any, states: Sequence[StructureState]
) -> ModelError:
    """:class:`ModelError` of a FREM's (theta, force) against ``states``."""
    truth = np.array([s.theta for s in states])
    f_truth = np.array([float(np.linalg.norm(s.force)) for s in states])
    good = np.asarray(ok, dtype=bool)
    a_scale, f_scale = float(np.max(np.abs(truth))), float(np.max(f_truth))
    d = (theta[good] - truth[good]) / a_scale
    if not good.any():
        return ModelError(
            model, theta, force, good, np.full(truth.shape[1], np.nan), np.nan, np.nan
        )
    frms = float(np.sqrt(np.mean(((force[good] - f_truth[good]) / f_scale) ** 2)))
    return ModelError(
        model,
        theta,
        force,
        good,
        np.sqrt(np.mean(d**2, axis=0)),
        float(np.sqrt(np.mean(d**2))),
        frms,
    )


def plate_errors(
    models: dict[str, tuple[FloatArray, FloatArray, FloatArray | None]],
    states: Sequence[StructureState],
) -> list[ModelError]:
    """Each model (lengths, stiffness: (N,) or (N, N), motor vector or None), torque-driven
    on the plate (world frame, :func:`frem_plate`, warm-started along the states), against
    the structure's ``states``."""
    torques = [s.torque for s in states]
    out = []
    for name, (lengths, k, b) in models.items():
        run = frem_plate(lengths, k, torques, motor_vector=b)
        out.append(model_error(name, run.theta, run.force, run.converged_each, states))
    return out


def sphere_radius(design: Design, material: Material, scene: CircleScene) -> float:
    """The FREM sphere's radius: the tomato centre's distance to the undeformed mid-line (so the
    straight chain just touches it, as the structure's front face does)."""
    mesh = mesh_frame(design, material)
    ref = _markers(mesh.nodes[mesh.front_chain], mesh.nodes[mesh.back_chain], PAPER_LINKS)
    c0 = scene.centre(design, 0.0)
    a, b = ref[:-1], ref[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", c0 - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - c0, axis=1)))


def tomato_errors(
    models: dict[str, tuple[FloatArray, FloatArray]],
    states: Sequence[StructureState],
    radius: float,
) -> list[ModelError]:
    """Each model (lengths, clamped-base stiffness (N,) or (N, N)) against the tomato states:
    the clamped FREM against a sphere of ``radius`` at each state's centre (no motor torque),
    warm-started along the push."""
    from finray_model.frem.chain import Chain
    from finray_model.frem.loads import SphereContact
    from finray_model.frem.statics import StaticProblem

    out = []
    for name, (lengths, k) in models.items():
        kk = np.asarray(k, dtype=np.float64)
        chain = Chain(lengths, stiffness_matrix=kk) if kk.ndim == 2 else Chain(lengths, kk)
        thetas, forces, oks, warm = [], [], [], None
        for state in states:
            c = state.contact
            problem = StaticProblem(chain, [SphereContact((float(c[0]), float(c[1])), radius, 1)])
            res = problem.solve(0.0) if warm is None else problem.solve(0.0, theta0=warm)
            thetas.append(res.theta.copy())
            forces.append(float(np.linalg.norm(res.contact_forces[0])))
            oks.append(res.success)
            warm = res.theta if res.success else None
        out.append(model_error(name, np.array(thetas), np.array(forces), oks, states))
    return out
