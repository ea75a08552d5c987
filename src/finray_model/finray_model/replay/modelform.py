"""Model-form error: the FREM's predictions against the measured truth, per FREM source.

On the simulated rig with the structural plant (or on the real bench) the tracker's link angles
and the load cell are the truth: they come from the finger, not from the FREM.  The FREM's
prediction is its sensorless estimate (motor torque only) -- what a controller would use --
so ``prediction - truth`` is the error of the model's form and parameters (plus the sensors'
noise), not of the estimator's fusion.  :func:`model_form` condenses one or more replays of
the same bag, one per FREM source (finray_model.frem_source: the scene's parabolic law, the FREM
fitted from the structure), into the layout of the paper's Table VI: a "truth (structure)" row,
one row per FREM and their errors in % of the truth, per link and for the contact force, over
the hold at the peak torque; :func:`merge_results` joins the replays into one result for the
report (runs keyed ``fitted:...`` for the fitted source).  :attr:`ModelForm.findings` says in
sentences where a FREM cannot follow the truth.  See docs/replay.md ("Model-form error").
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from finray_model.frem_source import source_label
from finray_model.replay.analysis import ReplayResult, RunResult, peak_window
from finray_model.replay.errors import ReplayError

__all__ = [
    "ModelForm",
    "ModelFormRow",
    "merge_results",
    "model_form",
    "prediction_run",
]

FloatArray = npt.NDArray[np.float64]

#: A joint "cannot be followed" when its angle error exceeds this fraction of the largest truth
#: angle; the contact force when its error exceeds this fraction of the truth.
THRESHOLD = 0.05


@dataclass(frozen=True)
class ModelFormRow:
    """One FREM's prediction over the hold, against the truth.

    Attributes:
        source: FREM source ("scene" or "fitted").
        label: its row name ("FREM (parabolic law)", ...).
        run_key: the replay run the prediction comes from (a sensorless pass).
        angles: mean predicted link angles over the hold frames (N,) [rad].
        abs_error: |predicted - truth| per link [rad].
        error_pct: 100 |predicted - truth| / |truth| per link (NaN where |truth| < 1 mrad).
        error_pct_of_max: 100 |predicted - truth| / max |truth| per link.
        force: mean predicted contact-force magnitude over the hold readings [N].
        force_error_pct: 100 |force - truth| / truth.
        angle_frames: tracker frames averaged; force_readings: load-cell readings averaged.
    """

    source: str
    label: str
    run_key: str
    angles: FloatArray
    abs_error: FloatArray
    error_pct: FloatArray
    error_pct_of_max: FloatArray
    force: float
    force_error_pct: float
    angle_frames: int
    force_readings: int


@dataclass(frozen=True)
class ModelForm:
    """The model-form table (paper Table VI layout) and what it means.

    Attributes:
        truth_angles: mean tracked link angles over the hold frames (N,) [rad] (NaN: not
            tracked).
        truth_force: mean load-cell force over the hold readings [N] (NaN: no load cell).
        truth_frames, truth_readings: tracker frames and load-cell readings averaged.
        rows: one per FREM source, in the order given.
        window: which samples are the hold.
        threshold: the fraction above which a finding says the FREM cannot follow.
        findings: plain sentences: per FREM, where it cannot follow the truth (or that it does).
    """

    truth_angles: FloatArray
    truth_force: float
    truth_frames: int
    truth_readings: int
    rows: tuple[ModelFormRow, ...]
    window: str
    threshold: float
    findings: tuple[str, ...]

    @property
    def max_truth_angle(self) -> float:
        a = np.abs(self.truth_angles[np.isfinite(self.truth_angles)])
        return float(a.max()) if a.size else math.nan


def prediction_run(res: ReplayResult, source: str) -> RunResult | None:
    """The run that is the FREM's prediction for ``source``: its sensorless quasi-static pass
    (else its first sensorless pass); None if there is none."""
    sensorless = [r for r in res.runs if r.frem == source and r.source == "sensorless"]
    for r in sensorless:
        if r.fidelity == "quasi_static":
            return r
    return sensorless[0] if sensorless else None


def _links(idx: Sequence[int]) -> str:
    names = [str(i + 1) for i in idx]
    if len(names) == 1:
        return f"link {names[0]}"
    return "links " + ", ".join(names[:-1]) + " and " + names[-1]


def _hold_mean(values: FloatArray, torque: FloatArray, fraction: float) -> tuple[FloatArray, int]:
    """Column means over the rows at the torque peak (NaN-aware), and how many rows."""
    sel = peak_window(torque, fraction)
    rows = values[sel]
    if not rows.shape[0]:
        return np.full(values.shape[1:], np.nan), 0
    finite = np.isfinite(rows)
    count = finite.sum(axis=0)
    total = np.where(finite, rows, 0.0).sum(axis=0)
    mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return np.asarray(mean, dtype=np.float64), int(rows.shape[0])


def model_form(
    res: ReplayResult,
    sources: Sequence[str] | None = None,
    *,
    fraction: float = 0.98,
    threshold: float = THRESHOLD,
    min_angle: float = 1e-3,
) -> ModelForm:
    """The model-form table of a (merged) replay, against the truth streams.

    The truth is read from the streams themselves (tracker angles at their frames, load-cell
    readings), never from an estimate.  The hold = the samples where |motor torque| >=
    ``fraction`` of its maximum (as :func:`~finray_model.replay.analysis.table_vi`).

    Args:
        res: a replay (:func:`merge_results` of one replay per FREM source).
        sources: FREM sources to tabulate (default: every source among the runs, in order).
        threshold: fraction of the largest truth angle (angles) or of the truth (force) above
            which the findings say the FREM cannot follow.
        min_angle: truth angles below this [rad] have no relative error (Table VI's % is
            undefined at 0).

    Raises:
        ReplayError: a source without a sensorless pass, or no truth stream at all.
    """
    streams = res.streams
    if sources is None:
        sources = list(dict.fromkeys(r.frem for r in res.runs))
    tracker, cell = streams.tracker, streams.load_cell
    if tracker is None and cell is None:
        raise ReplayError("no truth to compare with: the bag has neither tracker nor load cell")
    n = res.runs[0].theta.shape[1] if res.runs else 0
    if tracker is not None and tracker.size:
        truth_angles, frames = _hold_mean(
            np.asarray(tracker.theta, dtype=np.float64),
            np.asarray(streams.daq.torque_at(tracker.t_ns), dtype=np.float64),
            fraction,
        )
    else:
        truth_angles, frames = np.full(n, np.nan), 0
    if cell is not None and cell.size:
        f, readings = _hold_mean(
            np.asarray(cell.force, dtype=np.float64)[:, None],
            np.asarray(streams.daq.torque_at(cell.t_ns), dtype=np.float64),
            fraction,
        )
        truth_force = float(f[0])
    else:
        truth_force, readings = math.nan, 0
    largest = np.abs(truth_angles[np.isfinite(truth_angles)])
    max_truth = float(largest.max()) if largest.size else math.nan

    labels: Mapping[str, str] = res.options.get("frem_labels", {})
    rows: list[ModelFormRow] = []
    for source in sources:
        run = prediction_run(res, source)
        if run is None:
            raise ReplayError(f"FREM source {source!r} has no sensorless pass to predict with")
        angles = np.full(truth_angles.shape, np.nan)
        a_frames = 0
        cmp = res.angles.get(run.key)
        if cmp is not None and cmp.n_frames:
            angles, a_frames = _hold_mean(
                np.where(np.isfinite(cmp.measured), cmp.predicted, np.nan),
                np.asarray(cmp.torque, dtype=np.float64),
                fraction,
            )
        force, f_readings = math.nan, 0
        fc = res.forces.get(run.key)
        if fc is not None and fc.n:
            fm, f_readings = _hold_mean(
                np.asarray(fc.estimated, dtype=np.float64)[:, None],
                np.asarray(fc.torque, dtype=np.float64),
                fraction,
            )
            force = float(fm[0])
        err = np.abs(angles - truth_angles)
        with np.errstate(divide="ignore", invalid="ignore"):
            pct = np.where(
                np.abs(truth_angles) >= min_angle, 100.0 * err / np.abs(truth_angles), np.nan
            )
            pct_max = 100.0 * err / max_truth if max_truth > 0 else np.full(err.shape, np.nan)
        f_pct = (
            100.0 * abs(force - truth_force) / abs(truth_force)
            if math.isfinite(force) and math.isfinite(truth_force) and truth_force != 0
            else math.nan
        )
        rows.append(
            ModelFormRow(
                source,
                labels.get(source) or source_label(source),
                run.key,
                np.asarray(angles, dtype=np.float64),
                np.asarray(err, dtype=np.float64),
                np.asarray(pct, dtype=np.float64),
                np.asarray(pct_max, dtype=np.float64),
                force,
                f_pct,
                a_frames,
                f_readings,
            )
        )
    window = f"|motor torque| >= {fraction:.0%} of its peak (the hold)"
    findings = tuple(_findings(truth_angles, truth_force, max_truth, rows, threshold))
    return ModelForm(
        np.asarray(truth_angles, dtype=np.float64),
        truth_force,
        frames,
        readings,
        tuple(rows),
        window,
        threshold,
        findings,
    )


def _findings(
    truth: FloatArray,
    truth_force: float,
    max_truth: float,
    rows: Sequence[ModelFormRow],
    threshold: float,
) -> list[str]:
    """Per FREM, in words: the links it cannot follow (and how), and the contact force."""
    out: list[str] = []
    limit = 100.0 * threshold
    for row in rows:
        parts: list[str] = []
        bad = np.flatnonzero(np.isfinite(row.error_pct_of_max) & (row.error_pct_of_max > limit))
        if bad.size:
            errs = ", ".join(f"{row.abs_error[j]:.3g}" for j in bad)
            parts.append(
                f"at {_links([int(j) for j in bad])} its angles are off by {errs} rad, more than "
                f"{limit:.3g} % of the largest truth angle ({max_truth:.3g} rad)"
            )
            # links the structure bends but the chain leaves (nearly) straight
            still = [
                int(j)
                for j in bad
                if abs(truth[j]) > threshold * max_truth
                and abs(row.angles[j]) < 0.1 * abs(truth[j])
            ]
            if still:
                ang = ", ".join(f"{truth[j]:+.3g}" for j in still)
                tail = still == list(range(still[0], truth.size))  # the distal links, to the tip
                parts.append(
                    f"the structure bends {_links(still)} ({ang} rad) while the chain keeps "
                    "them (nearly) at rest"
                    + (
                        ": the distal links curl (the Fin Ray effect), which a chain loaded only "
                        "up to its contact link cannot show"
                        if tail
                        else ""
                    )
                )
            # links bent the other way round (both clearly bent, opposite signs)
            wrong = [
                int(j)
                for j in bad
                if min(abs(truth[j]), abs(row.angles[j])) > threshold * max_truth
                and truth[j] * row.angles[j] < 0
            ]
            if wrong:
                parts.append(
                    f"at {_links(wrong)} it bends the other way ("
                    + "; ".join(
                        f"link {j + 1}: truth {truth[j]:+.3g}, FREM {row.angles[j]:+.3g} rad"
                        for j in wrong
                    )
                    + ")"
                )
        if math.isfinite(row.force_error_pct) and row.force_error_pct > limit:
            parts.append(
                f"its contact force {row.force:.4g} N is {row.force_error_pct:.3g} % off the "
                f"load cell's {truth_force:.4g} N"
            )
        if parts:
            out.append(f"{row.label} cannot follow the truth: " + "; ".join(parts) + ".")
        else:
            worst = (
                float(np.nanmax(row.error_pct_of_max))
                if np.isfinite(row.error_pct_of_max).any()
                else math.nan
            )
            force = (
                f" and its contact force within {row.force_error_pct:.3g} %"
                if math.isfinite(row.force_error_pct)
                else ""
            )
            out.append(
                f"{row.label} follows the truth: every link angle within {worst:.3g} % of the "
                f"largest truth angle (limit {limit:.3g} %){force}."
            )
    return out


def merge_results(results: Sequence[ReplayResult]) -> ReplayResult:
    """One result holding the runs of several replays of the same bag (one per FREM source;
    their run keys differ by the ``fitted:`` prefix).  Bag, streams and scene are the first's;
    timings and warnings are joined."""
    if not results:
        raise ReplayError("nothing to merge")
    if len(results) == 1:
        return results[0]
    first = results[0]
    keys = [r.key for res in results for r in res.runs]
    if len(set(keys)) != len(keys):
        raise ReplayError(f"replays to merge share run keys: {sorted(keys)}")
    timing: dict[str, float] = dict(first.timing)
    for res in results[1:]:
        for k, v in res.timing.items():
            if k.startswith("run_"):
                timing[k] = v
        timing["total_s"] += res.timing["total_s"]
        timing["cpu_s"] += res.timing["cpu_s"]
    dur = timing["bag_duration_s"]
    timing["realtime_factor"] = dur / timing["total_s"] if timing["total_s"] > 0 else math.nan
    timing["realtime_factor_cpu"] = dur / timing["cpu_s"] if timing["cpu_s"] > 0 else math.nan
    warnings = list(dict.fromkeys(w for res in results for w in res.warnings))
    options = dict(first.options)
    options["frem_sources"] = [s for res in results for s in res.options.get("frem_sources", [])]
    for key in ("frem_scenes", "frem_labels"):
        options[key] = {k: v for res in results for k, v in res.options.get(key, {}).items()}
    return ReplayResult(
        first.bag_path,
        first.storage,
        first.topics,
        first.scene,
        first.streams,
        [r for res in results for r in res.runs],
        {k: v for res in results for k, v in res.angles.items()},
        {k: v for res in results for k, v in res.forces.items()},
        {k: v for res in results for k, v in res.tables.items()},
        [row for res in results for row in res.speed],
        timing,
        warnings,
        options,
    )
