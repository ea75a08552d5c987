"""Replay report: Markdown + JSON summary + PNG plots (matplotlib, Agg backend).

Files written into the output directory (:data:`REPORT_FILES`):

- ``report.md``: bag summary, the model-form error (FREM predictions per FREM source against
  the truth: tracker angles and load cell, in the layout of the paper's Table VI, with findings
  in words: finray_model.replay.modelform), the Table VI layout per run, contact force against
  the load cell, speed against error over fidelities and FREM sources, warnings, the plots;
- ``summary.json``: the same numbers, machine-readable (SI units; solve times in microseconds);
- ``angles.png``: tracked vs predicted link angles over time (one panel per joint);
- ``force.png``: estimated contact force vs the load cell over time, with the motor torque;
- ``errors.png``: histograms of the angle errors and of the force errors per run;
- ``model_form.png``: per link, the truth (tracker) against each FREM's prediction over the
  motor torque, and the contact force against the load cell.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from finray_model.frem_source import source_label
from finray_model.replay.analysis import ReplayResult
from finray_model.replay.errors import ReplayError
from finray_model.replay.modelform import ModelForm, model_form, prediction_run

__all__ = [
    "MODEL_FORM_HEADING",
    "PLOT_FILES",
    "REPORT_FILES",
    "SPEED_HEADING",
    "fmt",
    "markdown",
    "model_form_or_none",
    "summary_dict",
    "write_report",
]

PLOT_FILES = ("angles.png", "force.png", "errors.png", "model_form.png")
MODEL_FORM_HEADING = "Model-form error: FREM against the truth (layout of the paper's Table VI)"
SPEED_HEADING = "Speed against error (errors against the truth: tracker angles, load cell)"
REPORT_FILES = ("report.md", "summary.json", *PLOT_FILES)


def fmt(x: float, digits: int = 3, *, pct: bool = False) -> str:
    """A number for the tables: ``digits`` significant figures, "—" for NaN/None."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    s = f"{x:.{digits}g}" if not pct else f"{x:.{digits}g} %"
    return s


def _num(x: Any) -> Any:
    """JSON-safe number (NaN/inf -> None)."""
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.ndarray):
        return [_num(v) for v in x.tolist()]
    if isinstance(x, (list, tuple)):
        return [_num(v) for v in x]
    return x


def model_form_or_none(res: ReplayResult) -> ModelForm | None:
    """The model-form table of a replay (finray_model.replay.modelform), None when the bag has
    no truth stream or a FREM source no sensorless pass."""
    try:
        return model_form(res)
    except ReplayError:
        return None


def _truth_label(res: ReplayResult) -> str:
    return f"truth ({res.options.get('truth', 'structure')})"


def _model_form_dict(mf: ModelForm, res: ReplayResult) -> dict[str, Any]:
    return {
        "truth_label": _truth_label(res),
        "window": mf.window,
        "threshold": mf.threshold,
        "truth": {
            "angles": _num(mf.truth_angles),
            "force": _num(mf.truth_force),
            "frames": mf.truth_frames,
            "readings": mf.truth_readings,
        },
        "rows": {
            row.source: {
                "label": row.label,
                "run": row.run_key,
                "scene": res.options.get("frem_scenes", {}).get(row.source),
                "angles": _num(row.angles),
                "abs_error": _num(row.abs_error),
                "error_pct": _num(row.error_pct),
                "error_pct_of_max": _num(row.error_pct_of_max),
                "force": _num(row.force),
                "force_error_pct": _num(row.force_error_pct),
                "frames": row.angle_frames,
                "readings": row.force_readings,
            }
            for row in mf.rows
        },
        "findings": list(mf.findings),
    }


def summary_dict(res: ReplayResult) -> dict[str, Any]:
    """Every number of the report, JSON-ready."""
    s = res.streams
    out: dict[str, Any] = {
        "bag": {
            "path": res.bag_path,
            "storage": res.storage,
            "topics": {k: {"type": v[0], "count": v[1]} for k, v in res.topics.items()},
        },
        "scene": res.scene,
        "options": {k: _num(v) for k, v in res.options.items()},
        "streams": {
            "daq": {
                "topic": s.daq.topic,
                "samples": s.daq.size,
                "rate_hz": _num(s.daq.rate),
                "duration_s": _num(s.daq.duration),
            },
            "tracker": None
            if s.tracker is None
            else {
                "topic": s.tracker.topic,
                "frames": s.tracker.size,
                "rate_hz": _num(s.tracker.rate),
            },
            "load_cell": None
            if s.load_cell is None
            else {"source": s.load_cell.source, "readings": s.load_cell.size},
        },
        "runs": {},
        "timing": {k: _num(v) for k, v in res.timing.items()},
        "warnings": list(res.warnings),
    }
    for r in res.runs:
        entry: dict[str, Any] = {
            "fidelity": r.fidelity,
            "source": r.source,
            "samples": r.size,
            "converged": int(r.converged.sum()),
            "fidelity_used": r.fidelity_used,
            "wall_time_s": r.wall_time,
        }
        tb = res.tables.get(r.key)
        if tb is not None:
            a = res.angles[r.key]
            entry["table_vi"] = {
                "window": tb.window,
                "frames": tb.n_frames,
                "measured": _num(tb.measured),
                "predicted": _num(tb.predicted),
                "error_pct": _num(tb.error_pct),
                "abs_error": _num(tb.abs_error),
            }
            entry["angles"] = {
                "frames": a.n_frames,
                "rms_per_joint": _num(a.rms()),
                "max_per_joint": _num(a.max_abs()),
                "rms": _num(a.rms_all()),
                "max": _num(a.max_all()),
            }
        f = res.forces.get(r.key)
        if f is not None:
            pm, pe, pp = f.peak()
            entry["force"] = {
                "samples": f.n,
                "rmse": _num(f.rmse),
                "max_abs_error": _num(f.max_abs),
                "range": _num(f.range),
                "pct_of_range": _num(f.pct_of_range),
                "peak_measured": _num(pm),
                "peak_estimated": _num(pe),
                "peak_error_pct": _num(pp),
            }
        out["runs"][r.key] = entry
    frem = {r.key: r.frem for r in res.runs}
    out["speed"] = [
        {"frem_source": frem.get(row.key, "scene"), **{k: _num(v) for k, v in vars(row).items()}}
        for row in res.speed
    ]
    mf = model_form_or_none(res)
    out["model_form"] = None if mf is None else _model_form_dict(mf, res)
    return out


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def markdown(res: ReplayResult, *, plots: bool = True) -> str:
    """The report as Markdown."""
    s = res.streams
    L: list[str] = ["# finray replay report", ""]
    L += [
        f"- Bag: `{res.bag_path}` ({res.storage})",
        f"- Scene: `{res.scene}`",
        f"- Fidelities: {', '.join(res.options.get('fidelities', []))}; every "
        f"{res.options.get('every', 1)} sample(s); Table VI window: "
        f"{res.options.get('table_window')}",
        f"- DAQ: {s.daq.size} samples on `{s.daq.topic}`, {fmt(s.daq.rate, 4)} Hz, "
        f"{fmt(s.daq.duration, 4)} s",
        "- Tracker: "
        + (
            "none"
            if s.tracker is None
            else f"{s.tracker.size} frames on `{s.tracker.topic}`, {fmt(s.tracker.rate, 4)} Hz"
        ),
        "- Load cell: "
        + (
            "none"
            if s.load_cell is None
            else f"{s.load_cell.size} readings from `{s.load_cell.source}`"
        ),
        f"- Processing: {fmt(res.timing['total_s'], 3)} s for "
        f"{fmt(res.timing['bag_duration_s'], 4)} s of data = "
        f"**{fmt(res.timing['realtime_factor'], 3)}x real time** (CPU time "
        f"{fmt(res.timing['cpu_s'], 3)} s: {fmt(res.timing['realtime_factor_cpu'], 3)}x)",
        "",
    ]
    L += ["## Topics", ""]
    L += _table(
        ["topic", "type", "messages"],
        [[f"`{k}`", f"`{v[0]}`", str(v[1])] for k, v in sorted(res.topics.items())],
    )
    L += [""]
    L += _model_form_section(res, model_form_or_none(res))

    L += ["## Link angles (layout of the paper's Table VI)", ""]
    if not res.tables:
        L += ["No tracker angles in the bag: nothing to compare the predicted angles with.", ""]
    for key, tb in res.tables.items():
        n = tb.measured.size
        L += [
            f"### {key}",
            "",
            f"Means over {tb.n_frames} {tb.window}; error % = 100 |predicted − "
            "measured| / |measured| (— where |measured| < 1 mrad).",
            "",
        ]
        L += _table(
            ["Link"] + [str(i) for i in range(1, n + 1)],
            [
                ["**Measured (tracker)** [rad]"] + [fmt(v, 3) for v in tb.measured],
                [f"**Predicted ({key})** [rad]"] + [fmt(v, 3) for v in tb.predicted],
                ["**Error**"] + [fmt(v, 3, pct=True) for v in tb.error_pct],
                ["**\\|error\\|** [rad]"] + [fmt(v, 2) for v in tb.abs_error],
            ],
        )
        a = res.angles[key]
        L += [
            "",
            f"Over all {a.n_frames} compared frames: RMS error per link [rad]: "
            + ", ".join(fmt(v, 2) for v in a.rms())
            + f"; overall RMS {fmt(a.rms_all(), 3)} rad, "
            f"max {fmt(a.max_all(), 3)} rad.",
            "",
        ]

    L += ["## Contact force vs load cell", ""]
    if not res.forces:
        L += ["No load-cell readings in the bag.", ""]
    else:
        rows = []
        for key, f in res.forces.items():
            pm, pe, pp = f.peak()
            rows.append(
                [
                    key,
                    str(f.n),
                    fmt(f.rmse),
                    fmt(f.max_abs),
                    fmt(f.range),
                    fmt(f.pct_of_range, 3, pct=True),
                    fmt(pm, 4),
                    fmt(pe, 4),
                    fmt(pp, 3, pct=True),
                ]
            )
        L += _table(
            [
                "run",
                "readings",
                "RMSE [N]",
                "max \\|error\\| [N]",
                "range [N]",
                "RMSE / range",
                "peak: load cell [N]",
                "peak: estimate [N]",
                "peak error",
            ],
            rows,
        )
        L += ["", "Peak = readings where |motor torque| ≥ 98 % of its maximum (the hold).", ""]

    L += [f"## {SPEED_HEADING}", ""]
    frem = {r.key: r.frem for r in res.runs}
    L += _table(
        [
            "FREM",
            "run",
            "samples",
            "solve p50 [µs]",
            "p90 [µs]",
            "p99 [µs]",
            "real-time factor",
            "converged",
            "angle RMS [rad]",
            "angle max [rad]",
            "force RMSE [N]",
            "force RMSE / range",
        ],
        [
            [
                _source_label(res, frem.get(r.key, "scene")),
                r.key,
                str(r.samples),
                fmt(r.p50_us),
                fmt(r.p90_us),
                fmt(r.p99_us),
                fmt(r.realtime_factor),
                fmt(r.converged_pct, 4, pct=True),
                fmt(r.angle_rms),
                fmt(r.angle_max),
                fmt(r.force_rmse),
                fmt(r.force_pct_range, 3, pct=True),
            ]
            for r in res.speed
        ],
    )
    L += [
        "",
        "Solve time = wall time of one `Estimator.update` (the live node's per-sample cost); the "
        "real-time factor of a run is the data span it covers over its wall time.  The errors "
        "are against the truth streams (the tracker's angles, the load cell), never against "
        "another estimate: for a sensorless run they are the FREM's model-form error (plus "
        "the sensors' noise); a fused run takes the tracked angles as an input, so its angle "
        "error measures the fusion, not the model.",
        "",
    ]
    if plots:
        L += [
            "## Plots",
            "",
            "![link angles](angles.png)",
            "",
            "![contact force](force.png)",
            "",
            "![error histograms](errors.png)",
            "",
            "![model-form error: truth against each FREM](model_form.png)",
            "",
        ]
    L += [
        "## Method",
        "",
        "Sensorless: the quasi-static unilateral-contact solve (FREM statics, motor torque on "
        "joint 1) given only the motor torque, warm-started; dynamic fidelities step the "
        "first-order / full model between samples with a penalty contact.  Fused: weighted least "
        "squares of the equilibrium residual (σ_τ), the tracked angles (their σ) and the closed "
        "contacts' gaps, by Gauss–Newton from the sensorless solution (docs/replay.md).",
        "",
    ]
    if res.warnings:
        L += ["## Warnings", ""] + [f"- {w}" for w in res.warnings] + [""]
    return "\n".join(L)


def _source_label(res: ReplayResult, source: str) -> str:
    labels = res.options.get("frem_labels", {})
    return str(labels.get(source) or source_label(source))


def _model_form_section(res: ReplayResult, mf: ModelForm | None) -> list[str]:
    L = [f"## {MODEL_FORM_HEADING}", ""]
    if mf is None:
        return [*L, "No truth stream (tracker or load cell) in the bag: no model-form error.", ""]
    truth = _truth_label(res)
    scenes = res.options.get("frem_scenes", {})
    tracker = (
        f"what the tracker measured from the finger's markers ({mf.truth_frames} frames)"
        if mf.truth_frames
        else "no tracker angles (none in the bag at the hold)"
    )
    cell = (
        f"the load cell ({mf.truth_readings} readings)"
        if mf.truth_readings
        else "no load cell (none in the bag at the hold)"
    )
    L += [
        f"Truth = {tracker} and {cell}, means over {mf.window}.  Each FREM "
        "row is that FREM's sensorless prediction from the motor torque alone (the run named "
        "below), so FREM − truth is the model's form and parameter error (plus sensor noise).  "
        "Error = 100 |FREM − truth| / |truth| (— where |truth| < 1 mrad); "
        '"of max" = 100 |FREM − truth| / (largest |truth angle|).',
        "",
    ]
    n = mf.truth_angles.size
    header = ["", *[f"Link {i}" for i in range(1, n + 1)], "Contact force [N]"]
    rows = [
        [f"**{truth}** [rad]"] + [fmt(v, 3) for v in mf.truth_angles] + [fmt(mf.truth_force, 4)]
    ]
    for row in mf.rows:
        rows.append(
            [f"**{row.label}** [rad]"] + [fmt(v, 3) for v in row.angles] + [fmt(row.force, 4)]
        )
    for row in mf.rows:
        rows.append(
            [f"**Error: {row.label}**"]
            + [fmt(v, 3, pct=True) for v in row.error_pct]
            + [fmt(row.force_error_pct, 3, pct=True)]
        )
    for row in mf.rows:
        rows.append(
            [f"**Error of max: {row.label}**"]
            + [fmt(v, 3, pct=True) for v in row.error_pct_of_max]
            + [""]
        )
    L += _table(header, rows)
    L += [""]
    L += [
        f"- {row.label}: run `{row.run_key}`"
        + (f", scene `{scenes[row.source]}`" if row.source in scenes else "")
        for row in mf.rows
    ]
    L += ["", "**What this means:**", ""] + [f"- {f}" for f in mf.findings] + [""]
    return L


def _thin(t: np.ndarray, *ys: np.ndarray, limit: int = 4000) -> tuple[np.ndarray, ...]:
    """Every k-th point so that a line has at most ``limit`` points (plots only)."""
    k = max(1, int(math.ceil(len(t) / limit)))
    return (t[::k], *(y[::k] for y in ys))


def _plots(res: ReplayResult, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = res.streams
    t0 = s.daq.t_ns[0]

    def sec(t: np.ndarray) -> np.ndarray:
        return np.asarray((np.asarray(t) - t0) * 1e-9, dtype=np.float64)

    files = []
    n = res.runs[0].theta.shape[1] if res.runs else 0
    cols = 2 if n > 1 else 1
    rows_ = max(1, math.ceil(n / cols))
    fig, axes = plt.subplots(
        rows_, cols, figsize=(11, 2.2 * rows_ + 0.8), sharex=True, squeeze=False
    )
    for j in range(n):
        ax = axes[j // cols][j % cols]
        if s.tracker is not None:
            ax.plot(
                sec(s.tracker.t_ns), s.tracker.theta[:, j], ".", ms=3, color="k", label="tracker"
            )
        for r in res.runs:
            tt, yy = _thin(sec(r.t_ns), r.theta[:, j])
            ax.plot(tt, yy, "x" if r.source == "fused" else "-", lw=1, ms=3, label=r.key)
        ax.set_ylabel(f"θ{j + 1} [rad]")
        ax.grid(alpha=0.3)
    for k in range(n, rows_ * cols):
        axes[k // cols][k % cols].axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    if n:
        axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle("Link angles: tracked vs predicted")
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.08, top=0.93, wspace=0.25, hspace=0.3)
    files.append(out / "angles.png")
    fig.savefig(files[-1], dpi=90)
    plt.close(fig)

    fig, (ax, axt) = plt.subplots(
        2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    if s.load_cell is not None:
        ax.plot(sec(s.load_cell.t_ns), s.load_cell.force, ".", ms=3, color="k", label="load cell")
    for r in res.runs:
        tt, ff = _thin(sec(r.t_ns), r.force_magnitude)
        ax.plot(tt, ff, "x" if r.source == "fused" else "-", lw=1, ms=3, label=f"{r.key} |f|")
    ax.set_ylabel("contact force [N]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    axt.plot(*_thin(sec(s.daq.t_ns), s.daq.torque), lw=1)
    axt.set_ylabel("motor torque [N m]")
    axt.set_xlabel("time [s]")
    axt.grid(alpha=0.3)
    fig.suptitle("Contact force: estimate vs load cell")
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.09, top=0.93, hspace=0.1)
    files.append(out / "force.png")
    fig.savefig(files[-1], dpi=90)
    plt.close(fig)

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for key, a in res.angles.items():
        e = a.error[np.isfinite(a.error)]
        if e.size:
            a1.hist(e, bins=40, alpha=0.5, label=key, histtype="stepfilled")
    a1.set_xlabel("predicted − tracked angle [rad]")
    a1.set_ylabel("count")
    a1.set_title("angle errors (all links)")
    for key, f in res.forces.items():
        if f.n:
            a2.hist(f.error, bins=40, alpha=0.5, label=key, histtype="stepfilled")
    a2.set_xlabel("estimated − load cell [N]")
    a2.set_title("force errors")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.13, top=0.92, wspace=0.2)
    files.append(out / "errors.png")
    fig.savefig(files[-1], dpi=90)
    plt.close(fig)
    files.append(_model_form_plot(res, out / "model_form.png", plt))
    return files


def _model_form_plot(res: ReplayResult, path: Path, plt: Any) -> Path:
    """Per link: the tracker's angle (truth) and each FREM's sensorless prediction against the
    motor torque; last panel: the contact force against the load cell."""
    s = res.streams
    sources = list(dict.fromkeys(r.frem for r in res.runs))
    preds = [(src, prediction_run(res, src)) for src in sources]
    n = res.runs[0].theta.shape[1] if res.runs else 0
    cols = 3
    rows_ = max(1, math.ceil((n + 1) / cols))
    fig, axes = plt.subplots(rows_, cols, figsize=(12, 2.6 * rows_ + 0.8), squeeze=False)
    truth = _truth_label(res)
    for j in range(n + 1):
        ax = axes[j // cols][j % cols]
        if j < n and s.tracker is not None:
            ax.plot(
                s.daq.torque_at(s.tracker.t_ns),
                s.tracker.theta[:, j],
                ".",
                ms=2,
                color="k",
                zorder=3,
                label=truth,
            )
        elif j == n and s.load_cell is not None:
            ax.plot(
                s.daq.torque_at(s.load_cell.t_ns),
                s.load_cell.force,
                ".",
                ms=2,
                color="k",
                zorder=3,
                label=f"{truth}: load cell",
            )
        for src, run in preds:
            if run is None:
                continue
            tau = s.daq.torque[run.daq_index]
            y = run.theta[:, j] if j < n else run.force_magnitude
            ok = run.converged
            tt, yy = _thin(tau[ok], y[ok])
            ax.plot(tt, yy, ".", ms=1.5, label=_source_label(res, src))
        ax.set_ylabel(f"θ{j + 1} [rad]" if j < n else "contact force [N]")
        ax.set_xlabel("motor torque [N m]")
        ax.grid(alpha=0.3)
    for k in range(n + 1, rows_ * cols):
        axes[k // cols][k % cols].axis("off")
    axes[0][0].legend(fontsize=7, loc="best", markerscale=4)
    fig.suptitle("Model-form error: truth against each FREM's sensorless prediction")
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.07, top=0.93, wspace=0.3, hspace=0.45)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _json_value(value: Any) -> Any:
    """JSON form of the option objects a summary carries (config dataclasses)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    raise TypeError(f"summary: {type(value).__name__} is not JSON serialisable")


def write_report(res: ReplayResult, out_dir: str | Path, *, plots: bool = True) -> dict[str, Path]:
    """Write report.md, summary.json and (``plots``) the PNGs into ``out_dir`` (created if
    needed)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    if plots:
        for p in _plots(res, out):
            files[p.name] = p
    (out / "summary.json").write_text(
        json.dumps(summary_dict(res), indent=2, default=_json_value), encoding="utf-8"
    )
    files["summary.json"] = out / "summary.json"
    (out / "report.md").write_text(markdown(res, plots=plots), encoding="utf-8")
    files["report.md"] = out / "report.md"
    return files
