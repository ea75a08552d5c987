"""The shipped designs (config/designs/*.yaml) and how a design is named: a shipped name or a path.

``paper_optimum`` names config/designs/paper_optimum.yaml (the source tree's, else the installed
share directory's); anything else is read as a YAML path.  docs/design.md.
"""

from __future__ import annotations

from pathlib import Path

from .errors import DesignError
from .geometry import Design, load_design

__all__ = ["DESIGN_DIR", "design_path", "named_design"]


def _design_dir() -> Path:
    """config/designs of the source tree, else of the installed share directory."""
    src = Path(__file__).resolve().parents[1] / "config" / "designs"
    if src.is_dir():
        return src
    try:  # installed (colcon): share/finray_design/config/designs
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("finray_design")) / "config" / "designs"
    except Exception:  # noqa: BLE001 - not installed / no ament index: the source tree
        return src


#: The designs shipped with the package.
DESIGN_DIR = _design_dir()


def design_path(name: str | Path, base_dir: Path | None = None) -> Path:
    """The YAML file of a design: a bare name (no suffix, no directory) is a shipped design, else
    a path (relative to ``base_dir`` if given and the path is relative).

    Raises:
        DesignError: a bare name that is not shipped.
    """
    p = Path(name)
    if not p.suffix and len(p.parts) == 1:
        shipped = DESIGN_DIR / f"{p.name}.yaml"
        if not shipped.is_file():
            have = sorted(q.stem for q in DESIGN_DIR.glob("*.yaml")) if DESIGN_DIR.is_dir() else []
            raise DesignError(f"no shipped design {str(p)!r} in {DESIGN_DIR} (shipped: {have})")
        return shipped
    if base_dir is not None and not p.is_absolute():
        p = base_dir / p
    return p


def named_design(name: str | Path, base_dir: Path | None = None) -> Design:
    """The design ``name`` names (:func:`design_path`), read and validated."""
    return load_design(design_path(name, base_dir))
