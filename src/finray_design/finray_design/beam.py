"""The fast model: a 2D co-rotational Timoshenko beam frame of the finger's walls and ribs.

The frame of :meth:`Design.frame` is cut into beam elements (:mod:`.beam_mesh`: rigid joints,
rigid end zones where members of finite thickness meet, the base clamped to the motor hub), and
the total potential (strain energy of the elements, :mod:`.beam_kernels`, + penalty energy of
the frictionless rigid contacts - work of the dead loads and the motor) is minimised by Newton's
method with an energy (Armijo) line search, from load factor 0 to 1 in adaptive steps.  As in
the FE truth the problem is written in the frame of the base: a motor rotation theta turns the
world, so the load-cell plane is seen at R(-theta); theta is prescribed (circle: 0; angle
control) or an unknown with the motor work -tau*theta (torque control).

Every load step must pass a residual check, a penetration check (the penalty is raised and the
step redone until the largest penetration is below ``penetration_tol``) and a path check (the
contact force may not jump away from its extrapolation by more than ``path_tol``); an answer is
reported as converged only if every step passed, and then carries the same :class:`Metrics` as
the FE.  docs/design_fast_model.md has the model, its conventions and its accuracy.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .beam_kernels import contact_energy, element_end_forces, frame_energy
from .beam_mesh import BeamMesh, MeshControls, mesh_frame
from .errors import DesignError
from .geometry import Design
from .material import Material
from .metrics import (
    ForceDisplacementCurve,
    Metrics,
    contact_length,
    total_deformation,
    wrap_angle,
)
from .scene import CircleScene, LoadCellScene, Scene

__all__ = [
    "BeamControls",
    "BeamProblem",
    "BeamResult",
    "RigidCircle",
    "RigidPlane",
    "problem_from_design",
    "solve_beam",
    "solve_problem",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
# a Newton correction this small [m, rad] is at the round-off of positions ~0.1 m: the state
# cannot be improved, whatever the residual's absolute size
_ROUND_OFF_STEP = 1e-14


@dataclass(frozen=True)
class BeamControls:
    """Load stepping, Newton and contact settings of a fast-model solve (SI units).

    Attributes:
        mesh: element sizes and joint model (:class:`MeshControls`).
        initial_step, min_step, max_step: load-factor increments (of 1).
        grow: increment factor after an easy step (at most ``easy_iterations`` Newton steps).
        easy_iterations: see ``grow``.
        max_iterations: Newton iterations before a step is cut.
        residual_tol: Newton converges when every force residual is below ``residual_tol`` [N]
            + ``residual_rtol`` * max(|contact force|, |dead load|) and every moment residual
            below that times ``moment_length``.
        residual_rtol, moment_length: see ``residual_tol``.
        penetration_tol: largest accepted penetration of a node into a rigid object [m].
        penalty: contact penalty per node [N/m]; None: ``0.2 * effective modulus * L``
            (then raised until the penetration check holds).
        path_tol: largest relative jump of the contact force from its linear extrapolation.
    """

    mesh: MeshControls = field(default_factory=MeshControls)
    initial_step: float = 0.1
    min_step: float = 1e-4
    max_step: float = 0.25
    grow: float = 1.6
    easy_iterations: int = 6
    max_iterations: int = 30
    residual_tol: float = 1e-9
    residual_rtol: float = 1e-5
    moment_length: float = 1e-3
    penetration_tol: float = 1e-5
    penalty: float | None = None
    path_tol: float = 0.05

    def __post_init__(self) -> None:
        if not 0.0 < self.min_step <= self.initial_step <= 1.0 or self.max_step < self.min_step:
            raise DesignError(
                "beam controls: need 0 < min_step <= initial_step <= 1 and max_step >= min_step"
            )
        for name in (
            "residual_tol",
            "residual_rtol",
            "moment_length",
            "penetration_tol",
            "path_tol",
            "grow",
        ):
            if not getattr(self, name) > 0.0:
                raise DesignError(f"beam controls: {name} must be positive")
        if self.penalty is not None and not self.penalty > 0.0:
            raise DesignError("beam controls: penalty must be positive (or null)")


@dataclass(frozen=True)
class RigidCircle:
    """A rigid circle, world centre ``start + s * motion``, touching the nodes ``nodes`` at
    radius ``radius + offset`` (``offset``: half the wall thickness, the outer face)."""

    radius: float
    start: tuple[float, float]
    motion: tuple[float, float]
    nodes: tuple[int, ...]
    offset: float = 0.0


@dataclass(frozen=True)
class RigidPlane:
    """A rigid plane fixed in the world (point, unit normal into the finger) touching ``nodes``
    at distance ``offset`` (half the wall thickness)."""

    point: tuple[float, float]
    normal: tuple[float, float]
    nodes: tuple[int, ...]
    offset: float = 0.0


@dataclass(frozen=True)
class BeamProblem:
    """A meshed frame with its loads (all scaled by the load factor s in [0, 1]).

    Attributes:
        mesh: the frame.
        circles, planes: rigid objects.
        nodal_loads: (3 n,) dead nodal forces and moments at full load [N, N m], base frame.
        base_angle: prescribed base rotation at full load [rad] (without ``motor_torque``).
        motor_torque: base torque at full load [N m]; None: the angle is prescribed.
        load_name, load_scale: what the force-displacement curve's load axis is.
    """

    mesh: BeamMesh
    circles: tuple[RigidCircle, ...] = ()
    planes: tuple[RigidPlane, ...] = ()
    nodal_loads: FloatArray | None = None
    base_angle: float = 0.0
    motor_torque: float | None = None
    load_name: str = "object displacement [m]"
    load_scale: float = 1.0


@dataclass(frozen=True)
class BeamResult:
    """The outcome of a fast-model solve; ``metrics`` and the shapes are None unless
    ``converged``.

    Attributes:
        converged: every load step passed its residual, penetration and path checks.
        message: what happened (why it stopped, when not converged).
        steps, rejected_steps, newton_iterations: load-stepping statistics.
        metrics: the figures of merit (:mod:`.metrics`) at full load.
        max_penetration: largest node penetration at full load [m].
        penalty: final penalty per node [N/m].
        n_elements, n_dofs: model size.
        solve_seconds: wall time of the solve (meshing included) [s].
        base_moment: moment of the contact forces about the finray_base origin [N m].
        tip_position: world position of the tip material point [m].
        front_wall, back_wall: (m, 2) deformed wall centre lines, base to tip (world) [m].
        front_surface: (m, 2) deformed outer face of the front wall (world) [m].
        displacements: (n, 3) node dofs (u, v, theta) in the base frame.
        load_factor: the load factor s of this state (1: full load).
        states: the converged states at the ``stops`` of :func:`solve_problem` (each a result
            like this one at its load factor, its curve up to there), in order; empty unless
            stops were asked for.
    """

    converged: bool
    message: str
    steps: int
    rejected_steps: int
    newton_iterations: int
    metrics: Metrics | None
    max_penetration: float
    penalty: float
    n_elements: int
    n_dofs: int
    solve_seconds: float
    base_moment: float = 0.0
    tip_position: tuple[float, float] = (math.nan, math.nan)
    front_wall: FloatArray | None = None
    back_wall: FloatArray | None = None
    front_surface: FloatArray | None = None
    displacements: FloatArray | None = None
    load_factor: float = 1.0
    states: tuple[BeamResult, ...] = ()


# ---------------------------------------------------------------------------- assembly
class _System:
    """Sparsity pattern, assembly and evaluation of one problem."""

    def __init__(self, problem: BeamProblem, penalty: float) -> None:
        self.problem = problem
        mesh = problem.mesh
        self.mesh = mesh
        self.n_node_dofs = 3 * mesh.n_nodes
        self.torque_controlled = problem.motor_torque is not None
        if self.torque_controlled and not (problem.planes or problem.circles):
            raise DesignError("beam problem: a torque-controlled base needs an object to push on")
        self.theta_dof = self.n_node_dofs if self.torque_controlled else -1
        self.ndof = self.n_node_dofs + (1 if self.torque_controlled else 0)
        self.penalty = penalty
        clamped = set(mesh.clamped)
        self.objects: list[tuple[int, IntArray, RigidCircle | RigidPlane]] = []
        objects: tuple[RigidCircle | RigidPlane, ...] = (*problem.circles, *problem.planes)
        for obj in objects:
            nodes = np.array([n for n in obj.nodes if n not in clamped], dtype=np.int64)
            self.objects.append((0 if isinstance(obj, RigidCircle) else 1, nodes, obj))
        # pattern
        el = mesh.elements
        edofs = np.column_stack(
            [
                3 * el[:, 0],
                3 * el[:, 0] + 1,
                3 * el[:, 0] + 2,
                3 * el[:, 1],
                3 * el[:, 1] + 1,
                3 * el[:, 1] + 2,
            ]
        )
        rows = [np.repeat(edofs, 6, axis=1).ravel()]
        cols = [np.tile(edofs, (1, 6)).ravel()]
        cdofs_all = []
        for _, nodes, _ in self.objects:
            t = np.full(len(nodes), self.theta_dof if self.torque_controlled else 3 * 0)
            cd = np.column_stack([3 * nodes, 3 * nodes + 1, t])
            cdofs_all.append(cd)
            rows.append(np.repeat(cd, 3, axis=1).ravel())
            cols.append(np.tile(cd, (1, 3)).ravel())
        diag = np.arange(self.ndof)
        rows.append(diag)
        cols.append(diag)
        r, c = np.concatenate(rows), np.concatenate(cols)
        pattern = sp.coo_matrix((np.ones(len(r)), (r, c)), shape=(self.ndof, self.ndof)).tocsr()
        pattern.sum_duplicates()
        pattern.sort_indices()
        self.indptr, self.indices = pattern.indptr, pattern.indices
        keys = np.repeat(np.arange(self.ndof), np.diff(self.indptr)) * self.ndof + self.indices
        self.positions = np.searchsorted(
            keys, edofs[:, :, None] * self.ndof + edofs[:, None, :]
        ).astype(np.int64)
        self.contact_positions = [
            np.searchsorted(keys, cd[:, :, None] * self.ndof + cd[:, None, :]).astype(np.int64)
            for cd in cdofs_all
        ]
        self.nnz = len(self.indices)
        fixed = np.zeros(self.ndof, dtype=bool)
        for n in mesh.clamped:
            fixed[3 * n : 3 * n + 3] = True
        self.fixed = fixed
        row_of = np.repeat(np.arange(self.ndof), np.diff(self.indptr))
        self.fixed_entries = np.flatnonzero(fixed[row_of] | fixed[self.indices])
        self.fixed_diag = np.searchsorted(keys, np.flatnonzero(fixed) * (self.ndof + 1))
        self.force_rows = np.flatnonzero(
            ~fixed & (np.arange(self.ndof) % 3 != 2) & (np.arange(self.ndof) < self.n_node_dofs)
        )
        self.moment_rows = np.flatnonzero(~fixed & ~np.isin(np.arange(self.ndof), self.force_rows))
        loads = problem.nodal_loads
        self.dead = np.zeros(self.ndof)
        if loads is not None:
            self.dead[: self.n_node_dofs] = loads
        self.gaps = [np.zeros(len(nodes)) for _, nodes, _ in self.objects]

    def theta(self, q: FloatArray, s: float) -> float:
        if self.torque_controlled:
            return float(q[self.theta_dof])
        return s * self.problem.base_angle

    def _object_data(self, obj: RigidCircle | RigidPlane, s: float) -> tuple[FloatArray, float]:
        if isinstance(obj, RigidCircle):
            centre = np.array([obj.start[0] + s * obj.motion[0], obj.start[1] + s * obj.motion[1]])
            return centre, obj.radius + obj.offset
        n = np.array(obj.normal)
        return n, float(n @ np.array(obj.point)) + obj.offset

    def evaluate(self, q: FloatArray, s: float, want: int) -> tuple[float, FloatArray, Any]:
        """(potential, gradient, tangent CSR data) at state q and load factor s."""
        mesh = self.mesh
        grad = np.zeros(self.ndof)
        kdata = np.zeros(self.nnz if want >= 2 else 1)
        pos = self.positions if want >= 2 else np.zeros((1, 6, 6), dtype=np.int64)
        energy = frame_energy(
            mesh.nodes,
            q,
            mesh.elements,
            mesh.length,
            mesh.angle,
            mesh.axial,
            mesh.bending,
            mesh.shear_parameter,
            grad,
            kdata,
            pos,
            want,
        )
        theta = self.theta(q, s)
        for (kind, nodes, obj), cpos, gaps in zip(
            self.objects, self.contact_positions, self.gaps, strict=True
        ):
            data, value = self._object_data(obj, s)
            energy += contact_energy(
                mesh.nodes,
                q,
                theta,
                self.theta_dof,
                nodes,
                kind,
                data,
                value,
                self.penalty,
                grad,
                kdata,
                cpos if want >= 2 else np.zeros((1, 3, 3), dtype=np.int64),
                gaps,
                want,
            )
        energy -= s * float(self.dead @ q)
        grad -= s * self.dead
        if self.torque_controlled:
            torque = s * float(self.problem.motor_torque or 0.0)
            energy -= torque * q[self.theta_dof]
            grad[self.theta_dof] -= torque
        grad[self.fixed] = 0.0
        if want >= 2:
            kdata[self.fixed_entries] = 0.0
            kdata[self.fixed_diag] = 1.0
        return energy, grad, kdata

    def contact_forces(
        self, q: FloatArray, s: float
    ) -> tuple[FloatArray, float, list[tuple[IntArray, FloatArray]]]:
        """(world resultant on the finger, its moment about the origin, per object (nodes,
        gaps))."""
        theta = self.theta(q, s)
        rot = _rotation(theta)
        total = np.zeros(2)
        moment = 0.0
        out = []
        self.evaluate_gaps(q, s)
        for (kind, nodes, obj), gaps in zip(self.objects, self.gaps, strict=True):
            x = self.mesh.nodes[nodes] + q[3 * nodes[:, None] + np.arange(2)]
            w = x @ rot.T
            data, _ = self._object_data(obj, s)
            if kind == 0:
                d = w - data
                n = d / np.linalg.norm(d, axis=1)[:, None]
            else:
                n = np.broadcast_to(data, w.shape)
            p = self.penalty * np.maximum(-gaps, 0.0)
            f = p[:, None] * n
            total += f.sum(axis=0)
            moment += float(np.sum(w[:, 0] * f[:, 1] - w[:, 1] * f[:, 0]))
            out.append((nodes, gaps.copy()))
        return total, moment, out

    def evaluate_gaps(self, q: FloatArray, s: float) -> None:
        self.evaluate(q, s, 0)

    def max_penetration(self) -> float:
        """Largest penetration at the last evaluated state [m]."""
        worst = [float(-g.min()) for g in self.gaps if len(g)]
        return max([0.0, *worst])

    def residual_ok(
        self, grad: FloatArray, scale: float, tol: float, rtol: float, length: float
    ) -> bool:
        bound = tol + rtol * scale
        if not np.all(np.isfinite(grad)):
            return False
        fmax = float(np.max(np.abs(grad[self.force_rows]))) if len(self.force_rows) else 0.0
        mmax = float(np.max(np.abs(grad[self.moment_rows]))) if len(self.moment_rows) else 0.0
        return fmax <= bound and mmax <= bound * length


def _rotation(theta: float) -> FloatArray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


# ---------------------------------------------------------------------------- Newton
def _newton(
    system: _System, q: FloatArray, s: float, ctl: BeamControls, force_scale: float
) -> tuple[bool, int, str, FloatArray]:
    """Newton with an Armijo energy line search at load factor s, from q."""
    q = q.copy()
    for it in range(1, ctl.max_iterations + 1):
        energy, grad, kdata = system.evaluate(q, s, 2)
        fc, _, _ = system.contact_forces(q, s)
        scale = max(force_scale, float(np.linalg.norm(fc)))
        if system.residual_ok(grad, scale, ctl.residual_tol, ctl.residual_rtol, ctl.moment_length):
            return True, it - 1, "converged", q
        tangent = sp.csc_matrix(
            (kdata, system.indices, system.indptr), shape=(system.ndof, system.ndof)
        )  # symmetric: CSR == CSC^T
        try:
            step = -_factor(tangent).solve(grad)
        except RuntimeError as err:
            return False, it, f"singular tangent ({err})", q
        if np.all(np.isfinite(step)) and float(np.max(np.abs(step))) <= _ROUND_OFF_STEP:
            return True, it, "converged (Newton correction at round-off)", q
        slope = float(grad @ step)
        if not (np.all(np.isfinite(step)) and slope < 0.0):
            return False, it, "tangent not positive along the Newton step", q
        alpha = 1.0
        while True:
            trial = q + alpha * step
            e_new, _, _ = system.evaluate(trial, s, 0)
            if math.isfinite(e_new) and e_new <= energy + 1e-4 * alpha * slope + 1e-15 * abs(
                energy
            ):
                break
            alpha *= 0.5
            if alpha < 1e-6:
                # near the round-off floor of the energy: accept a step that reduces the
                # residual instead (Newton on the gradient)
                trial = _residual_step(system, q, step, s, float(np.linalg.norm(grad)))
                if trial is None:
                    return False, it, "line search failed (the energy does not decrease)", q
                break
        q = trial
    return False, ctl.max_iterations, "Newton did not converge in the iteration limit", q


def _factor(tangent: sp.csc_matrix) -> Any:
    """Sparse LU of the symmetric tangent: diagonal pivots in a minimum-degree order (little
    fill), threshold pivoting only if a diagonal pivot vanishes."""
    try:
        return spla.splu(
            tangent,
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
    except RuntimeError:
        return spla.splu(tangent, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=1.0)


def _residual_step(
    system: _System, q: FloatArray, step: FloatArray, s: float, norm: float
) -> FloatArray | None:
    """The first of q + step, q + step/2, q + step/4 whose residual norm is below ``norm``."""
    for alpha in (1.0, 0.5, 0.25):
        trial = q + alpha * step
        if float(np.linalg.norm(system.evaluate(trial, s, 1)[1])) < norm:
            return trial
    return None


def _check_stops(stops: Sequence[float]) -> tuple[float, ...]:
    out = tuple(float(x) for x in stops)
    if any(not (0.0 < x <= 1.0) for x in out) or any(b <= a for a, b in itertools.pairwise(out)):
        raise DesignError(f"beam solve: stops must increase within (0, 1], got {out}")
    return out


def solve_problem(
    problem: BeamProblem,
    controls: BeamControls | None = None,
    *,
    stops: Sequence[float] = (),
    on_state: Callable[[BeamResult], None] | None = None,
) -> BeamResult:
    """Solve a meshed problem from load factor 0 to 1 (see the module docstring).

    Args:
        problem: the meshed frame and its loads.
        controls: load stepping, Newton and contact settings.
        stops: load factors in (0, 1], increasing, where the adaptive stepping must land; the
            state at each is returned in ``states`` (a load path; 1 is always solved).
        on_state: called with each stop's state as it is reached (progress).
    """
    ctl = controls or BeamControls()
    pending = list(_check_stops(stops))
    states: list[BeamResult] = []
    started = time.perf_counter()
    mesh = problem.mesh
    e_mod_width = float(np.max(mesh.axial[~mesh.rigid] / mesh.thickness[~mesh.rigid]))
    penalty0 = ctl.penalty if ctl.penalty is not None else 0.2 * e_mod_width
    system = _System(problem, penalty0)
    q = np.zeros(system.ndof)
    if system.torque_controlled:  # start just pressing the plane (a non-singular tangent)
        bodies: list[RigidCircle | RigidPlane] = [*problem.circles, *problem.planes]
        first = bodies[0]
        lever = max(
            math.hypot(*(first.start if isinstance(first, RigidCircle) else first.point)), 1e-6
        )
        q[system.theta_dof] = 0.5 * ctl.penetration_tol / lever
    dead_scale = (
        float(np.max(np.abs(system.dead[system.force_rows]))) if np.any(system.dead) else 0.0
    )
    history = [(0.0, q.copy())]
    loads, forces = [0.0], [0.0]
    s, ds = 0.0, ctl.initial_step
    steps = rejected = iterations = 0

    def fail(msg: str) -> BeamResult:
        return BeamResult(
            False,
            msg,
            steps,
            rejected,
            iterations,
            None,
            math.nan,
            system.penalty,
            mesh.n_elements,
            system.ndof,
            time.perf_counter() - started,
        )

    while s < 1.0 - 1e-12:
        ds = min(ds, 1.0 - s)
        target = s + ds
        # land on the next stop (and take it whole when it is just ahead: no sliver steps)
        step = ds
        if pending and target >= pending[0] - 1e-3 * ds:
            target, step = pending[0], pending[0] - s
        starts = [q]
        if len(history) >= 2:  # secant predictor
            (s0, q0), (s1, q1) = history[-2], history[-1]
            starts.insert(0, q1 + (target - s1) / (s1 - s0) * (q1 - q0))
        ok, reason, q_new = False, "", q
        for guess in starts:
            ok, nit, reason, q_new = _newton(system, guess, target, ctl, dead_scale * target)
            iterations += nit
            if ok:
                break
        if ok:
            system.evaluate_gaps(q_new, target)
            penetration = system.max_penetration()
            if penetration > ctl.penetration_tol:
                rejected += 1
                system.penalty *= max(4.0, 2.0 * penetration / ctl.penetration_tol)
                if system.penalty > 1e8 * penalty0:
                    return fail(f"penetration not below {ctl.penetration_tol} m at s = {s:.4g}")
                continue
            f_now = float(np.linalg.norm(system.contact_forces(q_new, target)[0]))
            if len(loads) >= 2 and forces[-1] > 0.0:
                slope = (forces[-1] - forces[-2]) / (loads[-1] - loads[-2])
                path_err = abs(f_now - (forces[-1] + slope * step)) / max(f_now, 1e-3)
                if path_err > ctl.path_tol:
                    ok, reason = False, f"force off the extrapolated path by {path_err:.3g}"
        if not ok:
            rejected += 1
            ds *= 0.5
            if ds < ctl.min_step:
                return fail(f"load step below min_step at s = {s:.4g} ({reason})")
            continue
        q = q_new
        s = target
        steps += 1
        history = [*history[-1:], (s, q.copy())]
        loads.append(s)
        forces.append(f_now)
        if pending and s >= pending[0]:
            pending.pop(0)
            states.append(
                _result(
                    system,
                    q,
                    _curve(problem, loads, forces),
                    ctl,
                    s,
                    steps=steps,
                    rejected=rejected,
                    iterations=iterations,
                    seconds=time.perf_counter() - started,
                )
            )
            if on_state is not None:
                on_state(states[-1])
        if nit <= ctl.easy_iterations:
            ds = min(ds * ctl.grow, ctl.max_step)
    final = _result(
        system,
        q,
        _curve(problem, loads, forces),
        ctl,
        1.0,
        steps=steps,
        rejected=rejected,
        iterations=iterations,
        seconds=time.perf_counter() - started,
    )
    return replace(final, states=tuple(states)) if states else final


def _curve(problem: BeamProblem, loads: list[float], forces: list[float]) -> ForceDisplacementCurve:
    return ForceDisplacementCurve(
        tuple(x * problem.load_scale for x in loads), tuple(forces), problem.load_name
    )


# ---------------------------------------------------------------------------- metrics
def _section_stress(mesh: BeamMesh, end_forces: FloatArray) -> float:
    """Largest von Mises stress of the flexible elements from beam theory [Pa].

    At both ends of every element: the outer fibre, sigma_xx = |N| / A + 6 |M| / (L h^2), and
    the centre line, sigma_xx = N / A with the peak shear tau = 1.5 V / A (V = (M1 + M2) / l).
    In plane strain sigma_zz = nu sigma_xx (eps_zz = 0), so sigma_vm = sqrt((1 - nu + nu^2)
    sigma_xx^2 + 3 tau^2); in plane stress sigma_zz = 0.
    """
    flex = ~mesh.rigid
    area = mesh.width * mesh.thickness[flex]
    n, m1, m2 = end_forces[flex, 0], end_forces[flex, 1], end_forces[flex, 2]
    nu = mesh.poisson_ratio
    factor = 1.0 - nu + nu * nu if mesh.plane_strain else 1.0
    bending = 6.0 * np.maximum(np.abs(m1), np.abs(m2)) / (mesh.width * mesh.thickness[flex] ** 2)
    fibre = np.sqrt(factor) * (np.abs(n) / area + bending)
    tau = 1.5 * np.abs(m1 + m2) / mesh.length[flex] / area
    axis = np.sqrt(factor * (n / area) ** 2 + 3.0 * tau**2)
    return float(max(fibre.max(initial=0.0), axis.max(initial=0.0)))


def _fibre_displacements(mesh: BeamMesh, q: FloatArray, rot: FloatArray) -> FloatArray:
    """World displacements of the outer fibres (+-h/2) at both ends of every element."""
    el = mesh.elements
    normal0 = np.column_stack([-np.sin(mesh.angle), np.cos(mesh.angle)])
    out = []
    for end in (0, 1):
        nodes = el[:, end]
        x = mesh.nodes[nodes] + q[3 * nodes[:, None] + np.arange(2)]
        th = q[3 * nodes + 2]
        for side in (-0.5, 0.5):
            d0 = side * mesh.thickness[:, None] * normal0
            d = np.column_stack(
                [
                    np.cos(th) * d0[:, 0] - np.sin(th) * d0[:, 1],
                    np.sin(th) * d0[:, 0] + np.cos(th) * d0[:, 1],
                ]
            )
            out.append((x + d) @ rot.T - (mesh.nodes[nodes] + d0))
    return np.concatenate(out)


def _result(
    system: _System,
    q: FloatArray,
    curve: ForceDisplacementCurve,
    ctl: BeamControls,
    s: float,
    *,
    steps: int,
    rejected: int,
    iterations: int,
    seconds: float,
) -> BeamResult:
    """The converged state q at load factor s with its metrics and shapes."""
    mesh, problem = system.mesh, system.problem
    theta = system.theta(q, s)
    rot = _rotation(theta)
    u = q[: system.n_node_dofs].reshape(-1, 3)
    x = mesh.nodes + u[:, :2]
    world = x @ rot.T
    displacement = np.concatenate([world - mesh.nodes, _fibre_displacements(mesh, q, rot)])
    tip_rot = _rotation(float(u[mesh.tip_node, 2]))
    tip_world = rot @ (x[mesh.tip_node] + tip_rot @ mesh.tip_offset)
    tip_disp = tip_world - (mesh.nodes[mesh.tip_node] + mesh.tip_offset)
    end_forces = element_end_forces(
        mesh.nodes,
        q,
        mesh.elements,
        mesh.length,
        mesh.angle,
        mesh.axial,
        mesh.bending,
        mesh.shear_parameter,
    )
    force, moment, per_object = system.contact_forces(q, s)
    # outer face of the front wall and its contact state
    chain = mesh.front_chain
    normals = mesh.front_normals()
    th = u[chain, 2]
    offset = (
        0.5
        * mesh.front_thickness
        * np.column_stack(
            [
                np.cos(th) * normals[:, 0] - np.sin(th) * normals[:, 1],
                np.sin(th) * normals[:, 0] + np.cos(th) * normals[:, 1],
            ]
        )
    )
    surface = (x[chain] + offset) @ rot.T
    gap_tol = 0.1 * ctl.penetration_tol
    in_contact = np.zeros(len(chain), dtype=bool)
    where = {int(n): k for k, n in enumerate(chain)}
    for nodes, gaps in per_object:
        for n, g in zip(nodes, gaps, strict=True):
            if int(n) in where and g <= gap_tol:
                in_contact[where[int(n)]] = True
    wrap = 0.0
    if problem.circles:
        c = problem.circles[0]
        wrap = wrap_angle(
            surface,
            in_contact,
            np.array([c.start[0] + s * c.motion[0], c.start[1] + s * c.motion[1]]),
        )
    grad_int = np.zeros(system.ndof)
    frame_energy(
        mesh.nodes,
        q,
        mesh.elements,
        mesh.length,
        mesh.angle,
        mesh.axial,
        mesh.bending,
        mesh.shear_parameter,
        grad_int,
        np.zeros(1),
        np.zeros((1, 6, 6), dtype=np.int64),
        1,
    )
    reaction = np.zeros(2)
    for n in mesh.clamped:
        reaction += grad_int[3 * n : 3 * n + 2]
    reaction = rot @ reaction
    max_pen = system.max_penetration()
    metrics = Metrics(
        tip_axial=float(tip_disp[0]),
        tip_transverse=float(tip_disp[1]),
        total_deformation=total_deformation(displacement),
        max_von_mises=_section_stress(mesh, end_forces),
        contact_force=(float(force[0]), float(force[1])),
        contact_length=contact_length(surface, in_contact),
        wrap_angle=wrap,
        curve=curve,
        base_angle=theta,
        base_reaction=(float(reaction[0]), float(reaction[1])),
    )
    return BeamResult(
        True,
        "converged",
        steps,
        rejected,
        iterations,
        metrics,
        max_pen,
        system.penalty,
        mesh.n_elements,
        system.ndof,
        seconds,
        base_moment=moment,
        tip_position=(float(tip_world[0]), float(tip_world[1])),
        front_wall=world[chain],
        back_wall=world[mesh.back_chain],
        front_surface=surface,
        displacements=u.copy(),
        load_factor=s,
    )


# ---------------------------------------------------------------------------- designs
def problem_from_design(
    design: Design, material: Material, scene: Scene, mesh_controls: MeshControls | None = None
) -> BeamProblem:
    """The design's frame meshed for the scene, with the scene's rigid object."""
    t_half = 0.5 * design.front_wall
    if isinstance(scene, CircleScene):
        mesh = mesh_frame(design, material, mesh_controls, front_outer_x=(scene.contact_x,))
        start = scene.centre(design, 0.0)
        motion = scene.centre(design, 1.0) - start
        circle = RigidCircle(
            scene.radius,
            (float(start[0]), float(start[1])),
            (float(motion[0]), float(motion[1])),
            tuple(int(n) for n in mesh.front_chain),
            offset=t_half,
        )
        return BeamProblem(
            mesh, circles=(circle,), load_name="object displacement [m]", load_scale=scene.push
        )
    if isinstance(scene, LoadCellScene):
        mesh = mesh_frame(design, material, mesh_controls, front_outer_x=(scene.contact_x,))
        centre = scene.button_centre(design)
        button = RigidCircle(
            scene.tip_radius,
            (float(centre[0]), float(centre[1])),
            (0.0, 0.0),
            tuple(int(n) for n in mesh.front_chain),
            offset=t_half,
        )
        if scene.control == "torque":
            return BeamProblem(
                mesh,
                circles=(button,),
                motor_torque=scene.motor_torque,
                load_name="motor torque [N m]",
                load_scale=scene.motor_torque,
            )
        return BeamProblem(
            mesh,
            circles=(button,),
            base_angle=scene.base_angle,
            load_name="base angle [rad]",
            load_scale=scene.base_angle,
        )
    raise DesignError(f"unknown scene {scene!r}")


def solve_beam(
    design: Design, material: Material, scene: Scene, controls: BeamControls | None = None
) -> BeamResult:
    """The fast model for one design in one scene (the entry point sweeps call).

    Returns:
        BeamResult with ``converged`` and the metrics at full load (None if not converged).
    """
    ctl = controls or BeamControls()
    started = time.perf_counter()
    result = solve_problem(problem_from_design(design, material, scene, ctl.mesh), ctl)
    return _replace_time(result, time.perf_counter() - started)


def _replace_time(result: BeamResult, seconds: float) -> BeamResult:
    return replace(result, solve_seconds=seconds)
