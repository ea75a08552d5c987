"""YAML scenes: chain + loads + contacts + solver options (also read by the live model node).

Schema (SI units; links/joints 1-based; every key optional unless marked)::

    name: load_cell_test             # used in ModelEstimate.scene
    description: free text
    chain:                           # one of: preset / lengths / calibration / rod
      preset: paper                  # Table III lengths (13, 10 x 6, 29 mm)
      lengths: [0.013, 0.010, ...]   # or explicit link lengths [m]
      base_offset: 0.0               # a_0 [m]
      stiffness: {law: parabolic, k1: 0.897}    # eq. 19, or a list k_1..k_N [N m/rad]
      stiffness_matrix: [[...], ...] # or a coupled joint stiffness K (N x N, symmetric positive
                                     #   definite; zero rows: free hinges) [N m/rad]
      motor_vector: [1.0, ...]       # optional b (b_1 = 1): the motor torque acts as tau b
      damping: {law: parabolic, c1: 0.090}      # eq. 19, or a list c_1..c_N [N m s/rad]
      calibration: calib.yaml        # a file written by `finray-frem identify --output`
                                     # (its chain: section; path relative to the scene file)
      rod: {length: 0.102, ei: 0.0114}          # or a continuum rod, discretised with
      layout: paper                  #   layout "paper" or "hencky" (frem.layouts) into
      num_elements: 8                #   num_elements elements
    motor_torque: 0.4944             # [N m], joint 1 (the live node overrides it per sample)
    loads:
      - {type: fixed_force, link: 5, offset: 0.005, force: [0.0, -5.6]}
      - {type: follower_force, s: 0.048, magnitude: -3.0}   # s: arc length instead of link/offset
      - {type: joint_torque, joint: 3, torque: 0.01}
    contacts:
      - {type: plane, link: 5, offset: 0.005, point: [0.048, 0.0], normal: [0.0, -1.0]}
      - {type: point, point: [0.05, 0.002], side: 1}
      - {type: sphere, center: [0.077, 0.032], radius: 0.030, side: 1}
    solver: {rtol: 1e-10, atol: 1e-12, gap_tol: 1e-12, max_iter: 100, max_step: 0.5,
             continuation: auto, branch: follow}
    reference: {...}                 # optional continuum reference (frem.elastica) for this scene
    experiment:                      # optional: what the live model node must serve
                                     #   (finray_model.live)
      inputs: [motor_torque, load_cell, tracked_angles]   # the inputs that exist (default: all)
      accuracy: {tip_position: 1.0e-3}   # wanted tip-position accuracy [m], or {relative: 0.05}
                                     #   (of the tip deflection at motor_torque; default 0.05)
      sample_rate: 1000              # input (DAQ) sample rate [Hz]; the output resolution
      bandwidth: 0.05                # [Hz] fastest significant content of the inputs; omitted: the
                                     #   inputs are taken as quasi-static (slow against every mode)
      contact_stiffness: 1.0e5       # [N/m] penalty stiffness of the contacts in the dynamic models
      layouts: [paper, hencky]       # chain.rod without num_elements: layouts the builder may use
      max_elements: 64               # chain.rod without num_elements: largest N the builder may use
    structure:                       # optional: the finger this FREM models (finray_design; read
      design: paper_optimum          #   by finray_sim's structural plant, opaque here: a mapping)
      material: {youngs_modulus: 54.8e6}
      contact: {type: plate, x: 0.048}
    fitted: load_cell_test_fitted.yaml   # optional: FREM parameters fitted from that structure
                                     #   (a file name, relative to the scene's directory;
                                     #   written by `finray-design fit-frem`)
    fitted_coupled: load_cell_test_fitted_coupled.yaml   # optional: the same with a coupled
                                     #   joint stiffness K (quasi-static only; same rules)

A ``chain.rod`` chain knows its layout (``Scene.layout``) and how much of the motor torque reaches
joint 1 (``Scene.motor_gain``: the paper layout lumps a compliant base in series with the first
element, frem.layouts); the scene's ``motor_torque`` is applied times that gain.

Errors are :class:`~finray_model.frem.errors.SceneError` naming the file and the offending key.
See docs/frem.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import elastica as el
from . import layouts
from .chain import PAPER_LENGTHS, Chain, parabolic_law
from .errors import FremError, SceneError
from .loads import (
    Contact,
    FixedForce,
    FollowerForce,
    JointTorque,
    Load,
    MotorTorque,
    PlaneContact,
    PointContact,
    SphereContact,
)
from .statics import EquilibriumResult, StaticProblem

__all__ = [
    "INPUTS",
    "SCENE_DIR",
    "Experiment",
    "Scene",
    "chain_from_mapping",
    "load_scene",
    "locate_arclength",
    "scene_from_mapping",
    "scene_path",
    "write_calibration",
]


def _scene_dir() -> Path:
    """The example scenes: the source tree's config/scenes, else the installed share directory."""
    src = Path(__file__).resolve().parents[2] / "config" / "scenes"
    if src.is_dir():
        return src
    try:  # installed (colcon): share/finray_model/config/scenes
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("finray_model")) / "config" / "scenes"
    except Exception:  # noqa: BLE001 - not installed / no ament index: use the source tree
        return src


#: Example scenes shipped with the package.
SCENE_DIR = _scene_dir()

_SOLVER_KEYS = {"rtol", "atol", "gap_tol", "max_iter", "max_step", "max_active_set_changes"}
_SOLVE_KEYS = {"continuation", "branch", "initial_steps", "min_step"}


#: Inputs an experiment may provide (``experiment.inputs``).
INPUTS = ("motor_torque", "load_cell", "tracked_angles")


@dataclass(frozen=True)
class Experiment:
    """The ``experiment:`` section: what a live model must serve (see the module docstring).

    Attributes:
        inputs: the inputs that exist (subset of :data:`INPUTS`).
        tip_tolerance: wanted tip-position accuracy [m] (None: given as relative).
        relative_tolerance: wanted accuracy relative to the tip deflection (None: given in m).
        sample_rate: input sample rate [Hz].
        bandwidth: fastest significant input frequency [Hz]; None = quasi-static inputs.
        contact_stiffness: penalty stiffness of the contacts in the dynamic models [N/m].
        layouts: layouts the builder may choose for a ``chain.rod`` chain.
        max_elements: largest N the builder may choose for a ``chain.rod`` chain.
        given: False when the scene has no ``experiment:`` section (these are the defaults).
    """

    inputs: tuple[str, ...] = INPUTS
    tip_tolerance: float | None = None
    relative_tolerance: float | None = 0.05
    sample_rate: float = 1000.0
    bandwidth: float | None = None
    contact_stiffness: float = 1e5
    layouts: tuple[str, ...] = ("paper", "hencky")
    max_elements: int = 64
    given: bool = False

    @property
    def input_timescale(self) -> float:
        """Time scale of the inputs, 1/(2 pi bandwidth) [s] (inf for quasi-static inputs)."""
        return math.inf if not self.bandwidth else 1.0 / (2.0 * math.pi * self.bandwidth)

    @property
    def resolution(self) -> float:
        """Output resolution: the sample period [s]."""
        return 1.0 / self.sample_rate


@dataclass
class Scene:
    """A scene: the chain, its loads and contacts, the motor torque and solver options.

    ``layout`` and ``motor_gain`` describe a chain discretised from a rod (``chain.rod``): the
    generalised torque on joint 1 is ``motor_gain`` times the motor torque (1 for a chain given
    by its elements).  ``experiment`` is the optional ``experiment:`` section, ``spec`` the
    mapping the scene was read from.
    """

    name: str
    chain: Chain
    loads: list[Load] = field(default_factory=list)
    contacts: list[Contact] = field(default_factory=list)
    motor_torque: float = 0.0
    solver: dict[str, Any] = field(default_factory=dict)
    solve_options: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    reference: Mapping[str, Any] | None = None
    source: Path | None = None
    layout: str = "paper"
    motor_gain: float = 1.0
    experiment: Experiment | None = None
    spec: Mapping[str, Any] | None = None
    structure: Mapping[str, Any] | None = None
    fitted: str | None = None
    fitted_coupled: str | None = None

    def fitted_path(self) -> Path | None:
        """The file ``fitted`` names (relative to the scene's directory), or None."""
        if self.fitted is None:
            return None
        path = Path(self.fitted)
        if self.source is not None and not path.is_absolute():
            path = self.source.parent / path
        return path

    def problem(self) -> StaticProblem:
        """The packed static problem (build once, solve many times)."""
        return StaticProblem(
            self.chain,
            [MotorTorque(self.motor_torque * self.motor_gain), *self.loads, *self.contacts],
            **self.solver,
        )

    def solve(self, motor_torque: float | None = None, **kwargs: Any) -> EquilibriumResult:
        """Solve the scene (``kwargs`` override the scene's solve options).

        ``motor_torque`` [N m] replaces the scene's (it reaches joint 1 times ``motor_gain``).
        """
        opts = {**self.solve_options, **kwargs}
        tau = None if motor_torque is None else float(motor_torque) * self.motor_gain
        return self.problem().solve(tau, **opts)


def _where(ctx: str) -> str:
    return f" ({ctx})" if ctx else ""


def _num(d: Mapping[str, Any], key: str, ctx: str, default: float | None = None) -> float:
    if key not in d:
        if default is None:
            raise SceneError(f"missing key '{key}'{_where(ctx)}")
        return float(default)
    try:
        v = float(d[key])
    except (TypeError, ValueError):
        raise SceneError(f"'{key}' must be a number, got {d[key]!r}{_where(ctx)}") from None
    return v


def _law(spec: Any, n: int, name: str, first: str, ctx: str) -> np.ndarray:
    if spec is None:
        return np.zeros(n)
    if isinstance(spec, Mapping):
        law = spec.get("law", "parabolic")
        if law == "parabolic":
            return parabolic_law(_num(spec, first, f"{ctx}.{name}"), n)
        if law == "uniform":
            return np.full(n, _num(spec, "value", f"{ctx}.{name}"))
        raise SceneError(f"{name}.law must be 'parabolic' or 'uniform', got {law!r}{_where(ctx)}")
    if np.isscalar(spec):
        return np.full(n, float(spec))  # type: ignore[arg-type]  # a YAML scalar: a number or str
    arr = np.asarray(spec, dtype=float).reshape(-1)
    if arr.size != n:
        raise SceneError(f"{name} has {arr.size} entries, the chain {n} joints{_where(ctx)}")
    return arr


def chain_from_mapping(
    spec: Mapping[str, Any], base_dir: Path | None = None, ctx: str = "chain"
) -> Chain:
    """A :class:`Chain` from a scene's ``chain`` section (see the module docstring)."""
    return _chain_layout_gain(spec, base_dir, ctx)[0]


def _chain_layout_gain(
    spec: Mapping[str, Any] | None, base_dir: Path | None = None, ctx: str = "chain"
) -> tuple[Chain, str, float]:
    """The chain, its layout and the motor gain on joint 1 (``chain.rod``: from frem.layouts)."""
    if spec is None:
        spec = {"preset": "paper"}
    if not isinstance(spec, Mapping):
        raise SceneError(f"chain must be a mapping{_where(ctx)}")
    try:
        if "calibration" in spec:
            path = Path(spec["calibration"])
            if base_dir is not None and not path.is_absolute():
                path = base_dir / path
            data = _read_yaml(path)
            if not isinstance(data, Mapping) or "chain" not in data:
                raise SceneError(f"calibration file {path} has no 'chain' section")
            return _chain_layout_gain(data["chain"], path.parent, f"{path}: chain")
        if "rod" in spec:
            disc = _discretised(spec, ctx)
            return disc.chain, disc.layout, disc.motor_gain
        if "lengths" in spec:
            lengths = np.asarray(spec["lengths"], dtype=float).reshape(-1)
        elif spec.get("preset", "paper") == "paper":
            lengths = PAPER_LENGTHS
        else:
            raise SceneError(
                f"unknown chain preset {spec.get('preset')!r} (known: paper){_where(ctx)}"
            )
        n = lengths.size
        c = _law(spec.get("damping"), n, "damping", "c1", ctx)
        offset = _num(spec, "base_offset", ctx, 0.0)
        motor = spec.get("motor_vector")
        if "stiffness_matrix" in spec:  # a coupled chain (docs/frem_coupled.md)
            if "stiffness" in spec:
                raise SceneError(
                    f"give either stiffness or stiffness_matrix, not both{_where(ctx)}"
                )
            matrix = np.asarray(spec["stiffness_matrix"], dtype=float)
            chain = Chain(
                lengths, damping=c, base_offset=offset, stiffness_matrix=matrix, motor_vector=motor
            )
            return chain, "paper", 1.0
        k = _law(
            spec.get("stiffness", {"law": "parabolic", "k1": 0.897}), n, "stiffness", "k1", ctx
        )
        return Chain(lengths, k, c, offset, motor_vector=motor), "paper", 1.0
    except FremError as err:
        raise SceneError(f"{err}{_where(ctx)}") from None
    except (TypeError, ValueError, KeyError) as err:
        raise SceneError(f"malformed chain section: {err!s}{_where(ctx)}") from None


def _discretised(spec: Mapping[str, Any], ctx: str) -> layouts.Discretisation:
    """Chain from a continuum rod with a layout (finray_model.frem.layouts, frem.elastica)."""
    rod, base = rod_and_base(spec, ctx)
    return layouts.discretise(
        rod, int(spec.get("num_elements", 8)), spec.get("layout", "paper"), base
    )


def rod_and_base(spec: Mapping[str, Any], ctx: str = "chain") -> tuple[el.Rod, el.Base]:
    """The continuum rod and base (frem.elastica ``Rod``, ``Base``) of a ``chain.rod`` section."""
    rd = spec["rod"]
    if (
        not isinstance(rd, Mapping)
        or "length" not in rd
        or not ("ei" in rd or {"ei0", "apex"} <= set(rd))
    ):
        raise SceneError(
            f"chain.rod needs 'length' and 'ei', or 'length', 'ei0' and 'apex'{_where(ctx)}"
        )
    rod = (
        el.Rod.uniform(rd["length"], rd["ei"])
        if "ei" in rd
        else el.Rod.parabolic(rd["length"], rd["ei0"], rd["apex"])
    )
    base_spec = spec.get("base", {}) or {}
    if not isinstance(base_spec, Mapping) or set(base_spec) - {
        "stiffness",
        "motor_torque",
        "angle",
    }:
        raise SceneError(f"chain.base takes stiffness, motor_torque and angle{_where(ctx)}")
    return rod, el.Base(**dict(base_spec))


def locate_arclength(chain: Chain, s: float) -> tuple[int, float]:
    """(link, offset) of the point at arc length ``s`` along the undeformed chain (a joint belongs
    to the proximal link, the tip to the last link)."""
    starts = chain.joint_arclength
    ends = starts + chain.lengths
    if not (np.isfinite(s) and starts[0] - 1e-12 <= s <= ends[-1] + 1e-12):
        raise SceneError(f"arc length {s} m is outside the chain [{starts[0]:g}, {ends[-1]:g}] m")
    i = int(np.clip(np.searchsorted(ends, s - 1e-12), 0, chain.n - 1))
    return i + 1, float(np.clip(s - starts[i], 0.0, chain.lengths[i]))


def _link_offset(chain: Chain, d: Mapping[str, Any], ctx: str) -> tuple[int, float]:
    if "s" in d:
        return locate_arclength(chain, _num(d, "s", ctx))
    if "link" not in d:
        raise SceneError(f"give 'link' and 'offset', or 's' (arc length){_where(ctx)}")
    return int(d["link"]), _num(d, "offset", ctx, 0.0)


def _load(chain: Chain, d: Mapping[str, Any], ctx: str) -> Load:
    kind = d.get("type")
    if kind == "fixed_force":
        link, off = _link_offset(chain, d, ctx)
        # a missing vector reaches the load's own check (LoadError: "must have 2 components")
        return FixedForce(link, off, d.get("force"))  # type: ignore[arg-type]
    if kind == "follower_force":
        link, off = _link_offset(chain, d, ctx)
        return FollowerForce(link, off, _num(d, "magnitude", ctx))
    if kind == "joint_torque":
        return JointTorque(_num(d, "torque", ctx), int(d.get("joint", 1)))
    raise SceneError(
        f"unknown load type {kind!r} (fixed_force, follower_force, joint_torque){_where(ctx)}"
    )


def _contact(chain: Chain, d: Mapping[str, Any], ctx: str) -> Contact:
    kind = d.get("type")
    if kind == "plane":
        link, off = _link_offset(chain, d, ctx)
        point = d.get("point")  # missing: the contact's own check reports it
        return PlaneContact(link, off, point, d.get("normal", (0.0, -1.0)))  # type: ignore[arg-type]
    if kind == "point":
        return PointContact(d.get("point"), int(d.get("side", 1)))  # type: ignore[arg-type]
    if kind == "sphere":
        return SphereContact(
            d.get("center", d.get("centre")), _num(d, "radius", ctx), int(d.get("side", 1))
        )
    raise SceneError(f"unknown contact type {kind!r} (plane, point, sphere){_where(ctx)}")


def scene_from_mapping(
    data: Mapping[str, Any], base_dir: Path | None = None, source: Path | None = None
) -> Scene:
    """A :class:`Scene` from a parsed YAML mapping."""
    where = str(source) if source else "scene"
    if not isinstance(data, Mapping):
        raise SceneError(f"{where}: a scene must be a mapping, got {type(data).__name__}")
    known = {
        "name",
        "description",
        "chain",
        "motor_torque",
        "loads",
        "contacts",
        "solver",
        "reference",
        "experiment",
        "structure",
        "fitted",
        "fitted_coupled",
    }
    unknown = set(data) - known
    if unknown:
        raise SceneError(
            f"{where}: unknown top-level keys {sorted(unknown)} (known: {sorted(known)})"
        )
    chain, layout, gain = _chain_layout_gain(data.get("chain"), base_dir, f"{where}: chain")
    experiment = (
        _experiment(data.get("experiment"), f"{where}: experiment")
        if "experiment" in data
        else None
    )
    structure = data.get("structure")
    if structure is not None and (
        not isinstance(structure, Mapping) or not all(isinstance(k, str) for k in structure)
    ):
        raise SceneError(
            f"{where}: structure must be a mapping (design, material, contact), got "
            f"{type(structure).__name__}"
        )
    fitted = data.get("fitted")
    if fitted is not None and (not isinstance(fitted, str) or not fitted.strip()):
        raise SceneError(f"{where}: fitted must be a file name, got {fitted!r}")
    fitted_coupled = data.get("fitted_coupled")
    if fitted_coupled is not None and (
        not isinstance(fitted_coupled, str) or not fitted_coupled.strip()
    ):
        raise SceneError(f"{where}: fitted_coupled must be a file name, got {fitted_coupled!r}")
    loads, contacts = [], []
    try:
        for i, d in enumerate(data.get("loads") or []):
            loads.append(_load(chain, d, f"{where}: loads[{i}]"))
        for i, d in enumerate(data.get("contacts") or []):
            contacts.append(_contact(chain, d, f"{where}: contacts[{i}]"))
    except (FremError, AttributeError) as err:
        raise SceneError(f"{where}: {err}") from None
    solver = dict(data.get("solver") or {})
    bad = set(solver) - _SOLVER_KEYS - _SOLVE_KEYS
    if bad:
        raise SceneError(
            f"{where}: unknown solver keys {sorted(bad)} (known: "
            f"{sorted(_SOLVER_KEYS | _SOLVE_KEYS)})"
        )
    popts = {k: v for k, v in solver.items() if k in _SOLVER_KEYS}
    sopts = {k: v for k, v in solver.items() if k in _SOLVE_KEYS}
    if (
        "continuation" in sopts
        and isinstance(sopts["continuation"], str)
        and sopts["continuation"] != "auto"
    ):
        sopts["continuation"] = {"true": True, "false": False, "always": True, "never": False}.get(
            sopts["continuation"].lower(), sopts["continuation"]
        )
    scene = Scene(
        str(data.get("name", source.stem if source else "scene")),
        chain,
        loads,
        contacts,
        _num(data, "motor_torque", where, 0.0),
        popts,
        sopts,
        str(data.get("description", "")),
        data.get("reference"),
        source,
        layout,
        gain,
        experiment,
        data,
        dict(structure) if structure is not None else None,
        fitted,
        fitted_coupled,
    )
    scene.problem()  # validate every option and load against the chain now
    return scene


def _read_yaml(path: Path) -> Any:
    try:
        with Path(path).open() as fh:
            return yaml.safe_load(fh)
    except OSError as err:
        raise SceneError(f"Could not read {path}: {err}") from None
    except yaml.YAMLError as err:
        raise SceneError(f"Could not parse YAML {path}: {err}") from None


def scene_path(path: str | Path) -> Path:
    """The file of a scene: ``path`` itself, or for a bare name (e.g. ``load_cell_test``) the
    shipped scene of that name in :data:`SCENE_DIR`."""
    p = Path(path)
    if not p.exists() and not p.suffix and len(p.parts) == 1:
        shipped = SCENE_DIR / f"{p.name}.yaml"
        if not shipped.exists():
            have = sorted(q.stem for q in SCENE_DIR.glob("*.yaml")) if SCENE_DIR.is_dir() else []
            raise SceneError(
                f"no scene file {str(p)!r} and no shipped scene of that name in {SCENE_DIR} "
                f"(shipped: {have or 'none found'})"
            )
        p = shipped
    return p


def load_scene(path: str | Path) -> Scene:
    """Read a scene file; a bare name (e.g. ``load_cell_test``) is looked up in
    :data:`SCENE_DIR`."""
    p = scene_path(path)
    return scene_from_mapping(_read_yaml(p), p.parent, p)


_EXPERIMENT_KEYS = {
    "inputs",
    "accuracy",
    "sample_rate",
    "bandwidth",
    "contact_stiffness",
    "layouts",
    "max_elements",
}


def _positive(d: Mapping[str, Any], key: str, ctx: str) -> float:
    v = _num(d, key, ctx)
    if not (math.isfinite(v) and v > 0):
        raise SceneError(f"'{key}' must be a finite number > 0, got {d[key]!r}{_where(ctx)}")
    return v


def _experiment(spec: Any, ctx: str) -> Experiment:
    """Parse and validate the ``experiment:`` section."""
    if spec is None:
        spec = {}
    if not isinstance(spec, Mapping):
        raise SceneError(f"experiment must be a mapping{_where(ctx)}")
    unknown = set(spec) - _EXPERIMENT_KEYS
    if unknown:
        raise SceneError(
            f"unknown keys {sorted(unknown)} (known: {sorted(_EXPERIMENT_KEYS)}){_where(ctx)}"
        )
    kw: dict[str, Any] = {"given": True}
    if "inputs" in spec:
        inputs = spec["inputs"]
        if isinstance(inputs, str) or not isinstance(inputs, (list, tuple)):
            raise SceneError(
                f"inputs must be a list of {list(INPUTS)}, got {inputs!r}{_where(ctx)}"
            )
        bad = [i for i in inputs if i not in INPUTS]
        if bad:
            raise SceneError(f"unknown inputs {bad} (known: {list(INPUTS)}){_where(ctx)}")
        kw["inputs"] = tuple(i for i in INPUTS if i in inputs)
    if "accuracy" in spec:
        acc = spec["accuracy"]
        if (
            not isinstance(acc, Mapping)
            or len(acc) != 1
            or not set(acc) <= {"tip_position", "relative"}
        ):
            raise SceneError(
                "accuracy must be {tip_position: <m>} or {relative: <fraction of the tip "
                f"deflection>}}, got {acc!r}{_where(ctx)}"
            )
        if "tip_position" in acc:
            kw["tip_tolerance"] = _positive(acc, "tip_position", f"{ctx}.accuracy")
            kw["relative_tolerance"] = None
        else:
            kw["relative_tolerance"] = _positive(acc, "relative", f"{ctx}.accuracy")
    for key in ("sample_rate", "contact_stiffness"):
        if key in spec:
            kw[key] = _positive(spec, key, ctx)
    if spec.get("bandwidth") is not None:
        bw = _num(spec, "bandwidth", ctx)
        if not (math.isfinite(bw) and bw >= 0):
            raise SceneError(
                f"'bandwidth' must be a finite number >= 0 [Hz], got "
                f"{spec['bandwidth']!r}{_where(ctx)}"
            )
        kw["bandwidth"] = bw or None
    if "layouts" in spec:
        lays = spec["layouts"]
        if (
            isinstance(lays, str)
            or not isinstance(lays, (list, tuple))
            or not lays
            or any(x not in layouts.LAYOUTS for x in lays)
        ):
            raise SceneError(
                f"layouts must be a non-empty list of {sorted(layouts.LAYOUTS)}, got "
                f"{lays!r}{_where(ctx)}"
            )
        kw["layouts"] = tuple(lays)
    if "max_elements" in spec:
        m = spec["max_elements"]
        if isinstance(m, bool) or not isinstance(m, int) or m < 1:
            raise SceneError(f"max_elements must be an integer >= 1, got {m!r}{_where(ctx)}")
        kw["max_elements"] = m
    exp = Experiment(**kw)
    if exp.bandwidth and exp.bandwidth > 0.5 * exp.sample_rate:
        raise SceneError(
            f"bandwidth {exp.bandwidth:g} Hz is above the Nyquist frequency of the sample rate "
            f"{exp.sample_rate:g} Hz{_where(ctx)}"
        )
    return exp


def write_calibration(
    path: str | Path,
    lengths: Any,
    k1: float,
    c1: float | None = None,
    *,
    base_offset: float = 0.0,
    extra: Mapping[str, Any] | None = None,
) -> None:
    """Write a calibration YAML (``chain:`` section a scene can reference) for a parabolic chain."""
    chain: dict[str, Any] = {
        "lengths": [float(v) for v in np.asarray(lengths, dtype=float)],
        "base_offset": float(base_offset),
        "stiffness": {"law": "parabolic", "k1": float(k1)},
    }
    if c1 is not None and np.isfinite(c1):
        chain["damping"] = {"law": "parabolic", "c1": float(c1)}
    doc = {"chain": chain}
    if extra:
        doc["identification"] = dict(extra)
    with Path(path).open("w") as fh:
        yaml.safe_dump(doc, fh, sort_keys=False)
