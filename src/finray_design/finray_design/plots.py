"""PNG plots of the design study: the layout of the paper's Figs. 10-13, and Pareto fronts.

:func:`plot_sweep` draws, for one swept parameter, the five panels of the paper's figures
((a) tip X, (b) tip Y, (c) total deformation, (d) max von Mises stress, (e) contact force),
each against the object displacement, one curve per parameter value.  docs/design_study.md.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .paper import METRICS
from .study import PARAMETER_LABELS

__all__ = ["plot_frem_fits", "plot_pareto", "plot_sweep"]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_sweep(
    parameter: str,
    values: Sequence[float],
    curves: Sequence[Sequence[Mapping[str, Any]] | None],
    path: str | Path,
    model: str = "beam",
) -> Path:
    """Figs. 10-13 layout for one parameter.

    Args:
        parameter: the Design field swept.
        values: its values.
        curves: for each value the metric points (``load`` = object displacement [m], the
            metrics in SI units) at increasing displacement, or None when the design failed.
        path: the PNG to write.
        model: named in the title.
    """
    plt = _pyplot()
    label, unit, factor = PARAMETER_LABELS[parameter]
    fig, axes = plt.subplots(1, 5, figsize=(20, 4.2), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    for k, (value, points) in enumerate(zip(values, curves, strict=True)):
        colour = cmap(k / max(len(values) - 1, 1))
        name = f"{label.split()[-1]} = {value * factor:g} {unit}"
        if points is None:
            axes[0].plot([], [], color=colour, linestyle=":", label=f"{name} (failed)")
            continue
        push = [0.0] + [1e3 * p["load"] for p in points]
        for ax, (metric, (_, munit, mfac)) in zip(axes, METRICS.items(), strict=True):
            del munit
            ax.plot(
                push,
                [0.0] + [float(p[metric]) * mfac for p in points],
                "o-",
                color=colour,
                markersize=3,
                label=name,
            )
    for letter, ax, (_, (text, munit, _)) in zip("abcde", axes, METRICS.items(), strict=True):
        ax.set_xlabel("object displacement [mm]")
        ax.set_ylabel(f"{text} [{munit}]")
        ax.set_title(f"({letter}) {text}")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(
        f"{label} sweep ({model} model); tip X = finray_base y (+ towards the object), "
        f"tip Y = x (along the finger)"
    )
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_pareto(
    objectives: Sequence[Sequence[float]],
    names: Sequence[str],
    highlight: Sequence[Sequence[float]],
    path: str | Path,
    title: str = "Pareto front",
) -> Path:
    """Pairwise scatter of the objective values of a Pareto set (and highlighted points)."""
    plt = _pyplot()
    n = len(names)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    fig, axes = plt.subplots(
        1, len(pairs), figsize=(5.5 * len(pairs), 4.5), constrained_layout=True, squeeze=False
    )
    for ax, (i, j) in zip(axes[0], pairs, strict=True):
        ax.scatter(
            [p[i] for p in objectives],
            [p[j] for p in objectives],
            s=14,
            label="Pareto set (fast model)",
        )
        if highlight:
            ax.scatter(
                [p[i] for p in highlight],
                [p[j] for p in highlight],
                marker="*",
                s=160,
                color="C3",
                label="highlighted",
            )
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j])
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_frem_fits(
    scenes: Sequence[tuple[str, str, Sequence[float], Any, Any, Sequence[Any]]],
    path: str | Path,
) -> Path:
    """FREM models against the structure, one row per scene: (a) joint angles at the last state
    where every model converged, (b) contact force along the load, (c) per-joint RMS angle error.

    Args:
        scenes: (title, load label, load values, structure theta (P, N), structure force (P,),
            errors: condense.ModelError list).
    """
    import numpy as np

    plt = _pyplot()
    fig, axes = plt.subplots(len(scenes), 3, figsize=(14, 4.2 * len(scenes)), squeeze=False)
    styles = ["s--", "^-.", "o-", "d:"]
    for row, (title, label, loads, truth, force, errors) in enumerate(scenes):
        theta = np.asarray(truth)
        joints = np.arange(1, theta.shape[1] + 1)
        ax = axes[row, 0]
        every = np.logical_and.reduce([e.converged for e in errors])
        k = int(np.flatnonzero(every)[-1]) if every.any() else len(loads) - 1
        ax.plot(joints, theta[k], "k*-", lw=2, label="structure")
        for e, st in zip(errors, styles, strict=False):
            if e.converged[k]:
                ax.plot(joints, e.theta[k], st, label=e.model)
        ax.axhline(0.0, color="0.7", lw=0.8)
        ax.set_xlabel("joint j")
        ax.set_ylabel(r"$\theta_j$ [rad]")
        ax.set_title(f"{title}: joint angles at {label} = {loads[k]:.3g}")
        ax.legend(fontsize=8)
        ax = axes[row, 1]
        ax.plot(loads, force, "k*-", lw=2, label="structure")
        for e, st in zip(errors, styles, strict=False):
            f = np.where(e.converged, e.force, np.nan)
            ax.plot(loads, f, st, label=e.model)
        ax.set_xlabel(label)
        ax.set_ylabel("contact force [N]")
        ax.set_title(f"{title}: contact force")
        ax.legend(fontsize=8)
        ax = axes[row, 2]
        width = 0.8 / max(1, len(errors))
        for i, e in enumerate(errors):
            ax.bar(
                joints + (i - 0.5 * (len(errors) - 1)) * width,
                100 * e.angle_rms,
                width,
                label=f"{e.model} (all {100 * e.angle_total:.0f} %)",
            )
        ax.set_xlabel("joint j")
        ax.set_ylabel("RMS angle error [% of max |theta|]")
        ax.set_title(f"{title}: angle error per joint")
        ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
