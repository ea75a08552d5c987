"""The structure tables on disk: keyed by what decides them, never trusted when they do not fit.

A table (:mod:`.structure_table`) is stored as ``<key>.npz`` (NumPy, no pickles) under the cache
directory: the argument, else ``$FINRAY_CACHE_DIR``, else ``$XDG_CACHE_HOME/finray``, else
``~/.cache/finray`` (its ``structure/`` subdirectory).  The key is the SHA-256 of the canonical
JSON of (design values, material, contact, table settings, code version), the code version the
hash of the finray_design and finray_sim sources that produce the table.  A file that cannot be
read, has missing or malformed arrays, or carries another key or format (stale) is rebuilt, and
stderr says why; writes go to a temporary file renamed into place.  docs/architecture.md.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import os
import sys
import zipfile
from pathlib import Path

import numpy as np

from finray_design.cache import SOLVER_MODULES, canonical_json, code_version

from .errors import SimError
from .structure_table import StructureSpec, StructureTable, TableSettings, build_table

__all__ = ["FORMAT", "cache_dir", "load_table", "read_table", "table_code_version", "table_key"]

#: Version of the file layout (a change makes old files stale).
FORMAT = 1

#: finray_design modules whose source decides a table (the beam solver's and the markers').
DESIGN_MODULES = (*SOLVER_MODULES, "load_path", "fit_frem", "designs")

_ARRAYS = ("delta", "torque", "force", "nodes", "markers", "angles")


@functools.cache
def table_code_version() -> str:
    """Hash (16 hex digits) of the sources that produce a table (read once per process)."""
    digest = hashlib.sha256(code_version(DESIGN_MODULES).encode())
    here = Path(__file__).resolve().parent
    for name in ("structure_table", "structure_cache"):
        digest.update((here / f"{name}.py").read_bytes())
    return digest.hexdigest()[:16]


def table_key(spec: StructureSpec, settings: TableSettings, version: str | None = None) -> str:
    """The cache key of a table (SHA-256 hex)."""
    doc = {
        "structure": spec.to_key_mapping(),
        "settings": settings.to_mapping(),
        "code": version if version is not None else table_code_version(),
        "format": FORMAT,
    }
    return hashlib.sha256(canonical_json(doc).encode()).hexdigest()


def cache_dir(directory: str | os.PathLike[str] | None = None) -> Path:
    """Where tables are kept (see the module docstring)."""
    if directory is not None:
        root = Path(directory)
    elif os.environ.get("FINRAY_CACHE_DIR"):
        root = Path(os.environ["FINRAY_CACHE_DIR"])
    elif os.environ.get("XDG_CACHE_HOME"):
        root = Path(os.environ["XDG_CACHE_HOME"]) / "finray"
    else:
        root = Path.home() / ".cache" / "finray"
    return root / "structure"


def read_table(path: Path, key: str) -> StructureTable:
    """The table stored at ``path`` under ``key``.

    Raises:
        SimError: unreadable, truncated, malformed or stale (the message says which).
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            stored = {name: data[name] for name in data.files}
    except FileNotFoundError:
        raise SimError("no cached table") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise SimError(f"unreadable ({type(err).__name__}: {err})") from None
    missing = [
        n
        for n in (
            *_ARRAYS,
            "key",
            "format",
            "polyline_nodes",
            "polyline_starts",
            "widths",
            "kinds",
            "build_seconds",
        )
        if n not in stored
    ]
    if missing:
        raise SimError(f"malformed (missing {', '.join(missing)})")
    if int(stored["format"]) != FORMAT:
        raise SimError(f"stale (format {int(stored['format'])}, expected {FORMAT})")
    if str(stored["key"]) != key:
        raise SimError("stale (built for another design, material, setting or code version)")
    flat = stored["polyline_nodes"].astype(np.int64)
    starts = stored["polyline_starts"].astype(np.int64)
    if starts.ndim != 1 or starts.size < 2 or starts[0] != 0 or starts[-1] != flat.size:
        raise SimError("malformed (polyline index)")
    polylines = tuple(flat[a:b] for a, b in itertools.pairwise(starts))
    try:
        arrays = {n: np.asarray(stored[n], dtype=np.float64) for n in _ARRAYS}
        return StructureTable(
            arrays["delta"],
            arrays["torque"],
            arrays["force"],
            arrays["nodes"],
            arrays["markers"],
            arrays["angles"],
            polylines=polylines,
            widths=tuple(float(w) for w in stored["widths"]),
            kinds=tuple(str(k) for k in stored["kinds"]),
            key=key,
            build_seconds=float(stored["build_seconds"]),
        )
    except (SimError, ValueError, TypeError) as err:
        raise SimError(f"malformed ({err})") from None


def write_table(path: Path, table: StructureTable) -> None:
    """Store ``table`` at ``path`` atomically (temporary file + rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    lengths = [p.size for p in table.polylines]
    np.savez(
        tmp,
        **{n: getattr(table, n) for n in _ARRAYS},
        key=np.array(table.key),
        format=np.array(FORMAT),
        polyline_nodes=np.concatenate(table.polylines),
        polyline_starts=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        widths=np.array(table.widths),
        kinds=np.array(table.kinds),
        build_seconds=np.array(table.build_seconds),
    )
    os.replace(tmp, path)


def load_table(
    spec: StructureSpec,
    settings: TableSettings | None = None,
    *,
    directory: str | os.PathLike[str] | None = None,
    progress: bool = True,
) -> StructureTable:
    """The cached table of ``spec``, or a new build (cached; a cache that cannot be written is
    reported on stderr and the table used anyway).

    Raises:
        SimError: the build fails (see :func:`.structure_table.build_table`).
    """
    cfg = settings or TableSettings()
    key = table_key(spec, cfg)
    path = cache_dir(directory) / f"{key}.npz"
    try:
        return read_table(path, key)
    except SimError as err:
        if path.exists():
            print(f"structure table cache {path}: {err}; rebuilding", file=sys.stderr, flush=True)
    table = build_table(spec, cfg, key=key, progress=progress)
    try:
        write_table(path, table)
    except OSError as err:
        print(f"structure table cache {path}: cannot write ({err})", file=sys.stderr, flush=True)
    return table
