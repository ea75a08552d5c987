"""Where the FREM's parameters come from: the scene itself, or the FREM fitted from its structure.

A scene (finray_model.frem.scene) models a finger whose structural design it may name
(``structure:``); ``fitted:`` names the FREM scene fitted from that structure by
``finray-design fit-frem`` (a file in the same directory), ``fitted_coupled:`` the one with a
coupled joint stiffness K (docs/frem_coupled.md).  Source ``"scene"`` is the scene as written
(the paper's parabolic stiffness law, Table V); ``"fitted"`` is the diagonal fitted scene,
``"coupled"`` the coupled one (the quasi-static fidelity only: :data:`QUASI_STATIC_ONLY`).  The
model node (``frem_source``), ``finray-bringup --frem-source`` and ``finray-replay
--frem-source`` resolve a source here, so that all three say the same thing and fail the same
way.  No rclpy.  See docs/replay.md ("FREM sources").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from finray_model.frem.chain import parabolic_law
from finray_model.frem.errors import SceneError
from finray_model.frem.scene import Scene, load_scene, scene_path

__all__ = [
    "FREM_SOURCES",
    "QUASI_STATIC_ONLY",
    "SOURCE_LABELS",
    "FremSource",
    "FremSourceError",
    "available_sources",
    "check_fidelity",
    "load_frem_source",
    "source_label",
    "stiffness_summary",
]

#: The FREM parameter sources, in report order.
FREM_SOURCES = ("scene", "fitted", "coupled")

#: Sources whose chain only the quasi-static estimator takes (a coupled K, docs/frem_coupled.md).
QUASI_STATIC_ONLY = ("coupled",)

#: The scene key naming each fitted source's file.
_SOURCE_KEYS = {"fitted": "fitted", "coupled": "fitted_coupled"}

#: How the reports name each source (the rows of the model-form table); a "scene" source whose
#: stiffness is not the parabolic law is named by its scene instead (:func:`source_label`).
SOURCE_LABELS = {
    "scene": "FREM (parabolic law)",
    "fitted": "FREM (fitted from the structure)",
    "coupled": "FREM (coupled, fitted from the structure)",
}


class FremSourceError(SceneError):
    """A FREM source that cannot be loaded (unknown, or a scene without a fitted file)."""


@dataclass(frozen=True)
class FremSource:
    """A resolved FREM source.

    Attributes:
        source: "scene", "fitted" or "coupled".
        scene: the scene the FREM is built from (for "fitted"/"coupled": the fitted scene).
        base: the scene the source was resolved from (the one naming ``fitted:``).
        path: the file ``scene`` was read from.
    """

    source: str
    scene: Scene
    base: Scene
    path: Path

    @property
    def label(self) -> str:
        return source_label(self.source, self.scene)

    def summary(self) -> str:
        """One line: source, file and the chain's stiffness (what the node logs at start)."""
        return (
            f"FREM source {self.source} ({self.label}): {self.path.name}, "
            f"{stiffness_summary(self.scene)}"
        )


def source_label(source: str, scene: Scene | None = None) -> str:
    """The report's name of a FREM source: :data:`SOURCE_LABELS`, except that a "scene" source
    whose joint stiffnesses do not follow the parabolic law (eq. 19) is "FREM (scene NAME)"
    (e.g. a fitted scene replayed as the bag's recorded scene)."""
    label = SOURCE_LABELS.get(source, f"FREM ({source})")
    if source == "scene" and scene is not None:
        k = np.asarray(scene.chain.stiffness, dtype=float)
        if not np.allclose(k, parabolic_law(float(k[0]), k.size), rtol=1e-9, atol=1e-12):
            label = f"FREM (scene {scene.name})"
    return label


def stiffness_summary(scene: Scene) -> str:
    """The chain's joint stiffnesses k_1..k_N [N m/rad] in a few significant figures (a coupled
    chain: the diagonal of K, marked so, and the motor vector b)."""
    chain = scene.chain
    k = np.asarray(chain.stiffness, dtype=float)
    text = ", ".join(f"{v:.4g}" for v in k)
    if not chain.coupled:
        return f"N = {k.size}, stiffness k = [{text}] N m/rad"
    b = ", ".join(f"{v:.4g}" for v in chain.motor_generalised_force)
    return f"N = {k.size}, coupled stiffness K, diagonal [{text}] N m/rad, motor vector b = [{b}]"


def available_sources(scene: Scene) -> tuple[str, ...]:
    """The sources a scene offers, in report order: "scene", then "fitted" and "coupled" where
    it names their files (``fitted:``, ``fitted_coupled:``)."""
    named = {"fitted": scene.fitted, "coupled": scene.fitted_coupled}
    return ("scene", *(s for s in FREM_SOURCES[1:] if named[s] is not None))


def check_fidelity(source: str, fidelity: str) -> None:
    """Refuse a fidelity the source's chain does not take (FremSourceError, one line)."""
    if source in QUASI_STATIC_ONLY and fidelity != "quasi_static":
        raise FremSourceError(
            f"FREM source {source!r} (a coupled joint stiffness, docs/frem_coupled.md) takes "
            f"the quasi_static fidelity only, not {fidelity}"
        )


def load_frem_source(scene: str | Path | Scene, source: str = "scene") -> FremSource:
    """Resolve a FREM source of a scene (file, shipped name, or a loaded Scene).

    Raises:
        FremSourceError: unknown source; "fitted" ("coupled") for a scene without a
            ``fitted:`` (``fitted_coupled:``) key, or whose file does not exist.
        SceneError: an unreadable or invalid scene (the base or the fitted one).
    """
    if source not in FREM_SOURCES:
        raise FremSourceError(
            f"unknown FREM source {source!r}; choose from {', '.join(FREM_SOURCES)}"
        )
    if isinstance(scene, Scene):
        base = scene
        base_path = scene.source if scene.source is not None else Path(f"{scene.name}.yaml")
    else:
        base_path = scene_path(scene)
        base = load_scene(base_path)
    if source == "scene":
        return FremSource("scene", base, base, base_path)
    key = _SOURCE_KEYS[source]
    name = base.fitted if source == "fitted" else base.fitted_coupled
    if name is None:
        raise FremSourceError(
            f"scene {base.name} ({base_path}) names no fitted FREM (no '{key}:' key): FREM "
            f"source '{source}' needs the scene fitted from its structure (finray-design fit-frem)"
        )
    fitted = Path(name)  # a file name beside the scene file (docs/replay.md)
    if not fitted.is_absolute():
        fitted = base_path.parent / fitted
    if not fitted.is_file():
        raise FremSourceError(
            f"scene {base.name} ({base_path}) names the fitted FREM {name!r}, but "
            f"{fitted} does not exist (write it with finray-design fit-frem)"
        )
    return FremSource(source, load_scene(fitted), base, fitted)
