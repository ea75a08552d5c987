"""Replay analysis: align the bag's streams, rerun the estimator, compare with the sensors.

Pipeline (:func:`replay`):

1. :func:`read_streams` pulls the inputs out of the bag into arrays: the DAQ samples (motor
   torque, load cell, status; ``/finray/daq``, or ``/finray/motor/joint_states`` efforts when a
   bag has no DAQ topic), the tracker's link angles (``/finray/tracker/joint_states``) and the
   load cell (the DAQ samples flagged ``load_cell_fresh``, else ``/finray/load_cell/wrench``).
2. :func:`run_estimator` reruns :class:`finray_model.estimator.Estimator` per DAQ sample for each
   requested fidelity (``sensorless``), and once more with the tracked angles (``fused``).
3. :func:`compare_angles` / :func:`compare_force` compare the estimates with the tracker and
   the load cell; :func:`table_vi` condenses the angles into the layout of the paper's Table VI;
   :func:`speed_rows` puts solve-time percentiles beside the error each run achieves.

Alignment rules (docs/replay.md):

- time base: the messages' ``header.stamp`` (sample/capture times), not the bag's receive
  times (used only when a header stamp is zero); streams are sorted by stamp, repeated DAQ
  sequence numbers are dropped;
- the DAQ samples drive the estimator; a tracker frame is fused into the first DAQ sample at or
  after its stamp (causal, as live), if that sample is at most ``max_tracker_age`` later;
- predicted vs tracked angles: the sensorless estimates are interpolated linearly to each
  tracker frame's stamp between the two bracketing estimates (both converged, at most
  ``max_gap`` apart); fused estimates are compared with the frame they fused;
- estimated vs load-cell force: sensorless estimates interpolated to each load-cell reading's
  stamp (same rule); fused estimates against the load cell interpolated to their stamps;
- only converged estimates and measured (finite) angles take part.
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

import numpy as np

from finray_bag.cdr import decode_columns
from finray_bag.reader import BagReader
from finray_model.convert import load_cell_from_wrench, stamp_ns
from finray_model.estimator import (
    FIDELITIES,
    Estimate,
    Estimator,
    EstimatorConfig,
    Sample,
    TrackedAngles,
)
from finray_model.frem_source import source_label
from finray_model.replay.errors import ReplayError

_T = TypeVar("_T")

__all__ = [
    "TOPICS",
    "AngleComparison",
    "DaqStream",
    "ForceComparison",
    "LoadStream",
    "ReplayResult",
    "RunResult",
    "SpeedRow",
    "Streams",
    "TableVI",
    "TrackerStream",
    "compare_angles",
    "compare_force",
    "peak_window",
    "percentiles",
    "read_streams",
    "replay",
    "run_estimator",
    "speed_rows",
    "table_vi",
]

#: Topics the replay reads (fixed names of the suite).
TOPICS = {
    "daq": "/finray/daq",
    "motor": "/finray/motor/joint_states",
    "load_cell": "/finray/load_cell/wrench",
    "tracker": "/finray/tracker/joint_states",
    "estimate": "/finray/model/estimate",
}


# ====================================================================== streams
@dataclass
class DaqStream:
    """Input samples, sorted by stamp: stamp [ns], seq, motor torque [N m], load-cell force [N]
    (NaN unless fresh), status bits."""

    t_ns: np.ndarray
    seq: np.ndarray
    torque: np.ndarray
    load: np.ndarray
    status: np.ndarray
    topic: str

    @property
    def size(self) -> int:
        return int(self.t_ns.size)

    @property
    def duration(self) -> float:
        """Span of the stamps [s]."""
        return float(self.t_ns[-1] - self.t_ns[0]) * 1e-9 if self.size > 1 else 0.0

    @property
    def rate(self) -> float:
        """Median sample rate [Hz]."""
        if self.size < 2:
            return math.nan
        return float(1e9 / np.median(np.diff(self.t_ns)))

    def torque_at(self, t_ns: np.ndarray) -> np.ndarray:
        """Motor torque interpolated at the given stamps."""
        out: np.ndarray = np.interp(t_ns.astype(float), self.t_ns.astype(float), self.torque)
        return out


@dataclass
class TrackerStream:
    """Tracked link angles per frame: stamp [ns], theta (M, N) (NaN = not measured), sigma (M,
    N)."""

    t_ns: np.ndarray
    theta: np.ndarray
    sigma: np.ndarray
    topic: str

    @property
    def size(self) -> int:
        return int(self.t_ns.size)

    @property
    def rate(self) -> float:
        if self.size < 2:
            return math.nan
        return float(1e9 / np.median(np.diff(self.t_ns)))


@dataclass
class LoadStream:
    """Load-cell readings: stamp [ns], force [N] (positive = the finger pushes on the cell)."""

    t_ns: np.ndarray
    force: np.ndarray
    source: str

    @property
    def size(self) -> int:
        return int(self.t_ns.size)


@dataclass
class Streams:
    """Everything the replay uses from a bag."""

    daq: DaqStream
    tracker: TrackerStream | None
    load_cell: LoadStream | None
    recorded_scene: str | None = None
    warnings: list[str] = field(default_factory=list)


def _stamp(msg: Any, bag_ns: int) -> int:
    ns = stamp_ns(msg.header.stamp)
    return ns if ns > 0 else int(bag_ns)


def _progress(iterable: Iterable[_T], total: int, desc: str, enabled: bool) -> Iterable[_T]:
    if not enabled:
        return iterable
    from tqdm import tqdm

    bar: Iterable[_T] = tqdm(
        iterable, total=total, desc=desc, unit="msg", leave=False, mininterval=0.5
    )
    return bar


def read_streams(bag: BagReader, *, n_joints: int | None = None, progress: bool = False) -> Streams:
    """Read the replay's input streams from an open bag.

    Raises:
        ReplayError: no motor torque source (neither DAQ nor motor joint states) in the bag, or
            no usable sample on it.
    """
    (torque_topic,) = bag.require(
        (TOPICS["daq"], TOPICS["motor"]), what="with the motor torque to run the model from"
    )
    tracker_topic = TOPICS["tracker"] if bag.count(TOPICS["tracker"]) else None
    # the DAQ carries the load cell itself; the wrench topic only stands in for it
    wrench_topic = (
        TOPICS["load_cell"]
        if bag.count(TOPICS["load_cell"]) and torque_topic != TOPICS["daq"]
        else None
    )
    estimate_topic = TOPICS["estimate"] if bag.count(TOPICS["estimate"]) else None
    wanted = [t for t in (torque_topic, tracker_topic, wrench_topic) if t]
    total = sum(bag.count(t) for t in wanted) + (1 if estimate_topic else 0)
    daq_rows: list[tuple[int, int, float, float, int]] = []
    trk_rows: list[tuple[int, list[str], np.ndarray, np.ndarray]] = []
    wr_rows: list[tuple[int, float]] = []
    recorded_scene = None
    daq_raw: list[bytes] = []
    daq_bag_ns: list[int] = []
    daq_type = ""
    it = bag.raw_messages(wanted)
    for conn, bag_ns, data in _progress(it, total, "reading", progress):
        topic = conn.topic
        if topic == TOPICS["daq"] and topic == torque_topic:  # decoded all at once below
            daq_raw.append(data)
            daq_bag_ns.append(bag_ns)
            daq_type = conn.msgtype
            continue
        msg = bag.deserialize(data, conn.msgtype, topic)
        if topic == torque_topic:  # motor joint states: effort = torque
            if len(msg.effort):
                daq_rows.append(
                    (_stamp(msg, bag_ns), len(daq_rows), float(msg.effort[0]), math.nan, 0)
                )
        elif topic == tracker_topic:
            trk_rows.append(
                (
                    _stamp(msg, bag_ns),
                    list(msg.name),
                    np.asarray(msg.position, dtype=float),
                    np.asarray(msg.effort, dtype=float),
                )
            )
        elif topic == wrench_topic:
            t, f = load_cell_from_wrench(msg)
            wr_rows.append((t if t > 0 else int(bag_ns), f))
    if estimate_topic:  # the scene the live node used, from its first estimate
        for conn, _, data in bag.raw_messages([estimate_topic]):
            recorded_scene = str(bag.deserialize(data, conn.msgtype, estimate_topic).scene) or None
            break
    if daq_raw:
        t_all, seq_all, tq_all, ld_all, st_all = _daq_columns(bag, daq_type, daq_raw, daq_bag_ns)
    else:  # motor joint states (or nothing)
        t_all = np.array([r[0] for r in daq_rows], dtype=np.int64)
        seq_all = np.array([r[1] for r in daq_rows], dtype=np.int64)
        tq_all = np.array([r[2] for r in daq_rows], dtype=float)
        ld_all = np.array([r[3] for r in daq_rows], dtype=float)
        st_all = np.array([r[4] for r in daq_rows], dtype=np.int64)
    if not t_all.size:
        raise ReplayError(f"bag {bag.path}: {torque_topic} has no usable samples (no motor torque)")
    warnings: list[str] = []
    order = np.argsort(t_all, kind="stable")
    if torque_topic == TOPICS["daq"]:
        _, first = np.unique(seq_all[order], return_index=True)
        keep = np.zeros(order.size, dtype=bool)
        keep[first] = True
        if (~keep).sum():
            warnings.append(f"{(~keep).sum()} repeated DAQ sequence numbers dropped")
        order = order[keep]
    daq = DaqStream(
        t_ns=t_all[order],
        seq=seq_all[order],
        torque=tq_all[order],
        load=ld_all[order],
        status=st_all[order],
        topic=torque_topic,
    )
    gaps = np.diff(daq.seq) if torque_topic == TOPICS["daq"] else np.zeros(0)
    if gaps.size and np.any(gaps > 1):
        warnings.append(f"{int((gaps[gaps > 1] - 1).sum())} DAQ samples missing (sequence gaps)")

    tracker = None
    if trk_rows:
        n = n_joints or max(len(r[2]) for r in trk_rows)
        M = len(trk_rows)
        theta = np.full((M, n), np.nan)
        sigma = np.full((M, n), np.nan)
        for m, (_, names, pos, eff) in enumerate(trk_rows):
            idx = _joint_index(names, pos.size, n)
            ok = idx >= 0
            theta[m, idx[ok]] = pos[ok]
            if eff.size == pos.size:
                sigma[m, idx[ok]] = eff[ok]
        t_trk = np.array([r[0] for r in trk_rows], dtype=np.int64)
        o = np.argsort(t_trk, kind="stable")
        tracker = TrackerStream(t_trk[o], theta[o], sigma[o], tracker_topic or "")

    load = None
    fresh = np.isfinite(daq.load)
    if fresh.any():
        load = LoadStream(daq.t_ns[fresh], daq.load[fresh], f"{TOPICS['daq']} (load_cell_fresh)")
    elif torque_topic == TOPICS["daq"] and bag.count(TOPICS["load_cell"]):
        # a DAQ without fresh load-cell readings: fall back to the wrench topic
        for conn, bag_ns, data in bag.raw_messages([TOPICS["load_cell"]]):
            t, f = load_cell_from_wrench(bag.deserialize(data, conn.msgtype, conn.topic))
            wr_rows.append((t if t > 0 else int(bag_ns), f))
        wrench_topic = TOPICS["load_cell"]
    if load is None and wr_rows:
        t_wr = np.array([r[0] for r in wr_rows], dtype=np.int64)
        o = np.argsort(t_wr, kind="stable")
        load = LoadStream(
            t_wr[o], np.array([r[1] for r in wr_rows])[o], f"{wrench_topic} (force.z)"
        )
    return Streams(daq, tracker, load, recorded_scene, warnings)


#: DaqSample fields the replay uses.
_DAQ_FIELDS = (
    "header.stamp.sec",
    "header.stamp.nanosec",
    "seq",
    "motor_torque",
    "load_cell_force",
    "load_cell_fresh",
    "status",
)


def _daq_columns(
    bag: BagReader, msgtype: str, raws: list[bytes], bag_ns: list[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(stamp, seq, torque, load or NaN, status) arrays of the DAQ messages: columnar
    (finray_bag/cdr.py) when the type is flat, else one message at a time."""
    cols = None
    if bag.typestore is not None and msgtype not in bag.type_sources.missing:
        cols = decode_columns(bag.typestore, msgtype, raws, _DAQ_FIELDS)
    if cols is None:
        msgs = [bag.deserialize(data, msgtype, TOPICS["daq"]) for data in raws]
        cols = {
            "header.stamp.sec": np.array([m.header.stamp.sec for m in msgs], dtype=np.int64),
            "header.stamp.nanosec": np.array(
                [m.header.stamp.nanosec for m in msgs], dtype=np.int64
            ),
            "seq": np.array([m.seq for m in msgs], dtype=np.int64),
            "motor_torque": np.array([m.motor_torque for m in msgs], dtype=float),
            "load_cell_force": np.array([m.load_cell_force for m in msgs], dtype=float),
            "load_cell_fresh": np.array([bool(m.load_cell_fresh) for m in msgs]),
            "status": np.array([m.status for m in msgs], dtype=np.int64),
        }
    stamp = cols["header.stamp.sec"].astype(np.int64) * 1_000_000_000 + cols[
        "header.stamp.nanosec"
    ].astype(np.int64)
    stamp = np.where(
        stamp > 0, stamp, np.asarray(bag_ns, dtype=np.int64)
    )  # a zero stamp: the bag's time
    load = np.where(cols["load_cell_fresh"] != 0, cols["load_cell_force"].astype(float), math.nan)
    return (
        stamp,
        cols["seq"].astype(np.int64),
        cols["motor_torque"].astype(float),
        load,
        cols["status"].astype(np.int64),
    )


def _joint_index(names: Sequence[str], size: int, n: int) -> np.ndarray:
    """Column of each position: by name joint_<i> when named, else in order."""
    idx = np.full(size, -1, dtype=np.int64)
    if len(names) == size and size:
        for k, name in enumerate(names):
            if name.startswith("joint_") and name[6:].isdigit() and 1 <= int(name[6:]) <= n:
                idx[k] = int(name[6:]) - 1
        return idx
    m = min(size, n)
    idx[:m] = np.arange(m)
    return idx


# ====================================================================== estimator runs
@dataclass
class RunResult:
    """One pass of the estimator over the bag (one fidelity, one source)."""

    fidelity: str
    source: str
    daq_index: np.ndarray  # index of each processed sample in the DaqStream
    frame_index: np.ndarray  # tracker frame fused into it (-1: none)
    t_ns: np.ndarray
    theta: np.ndarray  # (S, N)
    force: np.ndarray  # (S, 2)
    force_sigma: np.ndarray
    in_contact: np.ndarray
    converged: np.ndarray
    valid: np.ndarray
    solve_time: np.ndarray
    iterations: np.ndarray
    wall_time: float
    fidelity_used: list[str]
    estimates: list[Estimate] | None = None
    cpu_time: float = math.nan  # process CPU time of the pass (excludes waiting for a busy CPU)
    frem: str = "scene"  # where the FREM's parameters came from (finray_model.frem_source)
    notes: list[str] = field(default_factory=list)  # what the report must warn about this pass

    @property
    def key(self) -> str:
        """``fidelity/source``; prefixed ``frem:`` for a FREM source other than the scene."""
        run = f"{self.fidelity}/{self.source}"
        return run if self.frem == "scene" else f"{self.frem}:{run}"

    @property
    def size(self) -> int:
        return int(self.t_ns.size)

    @property
    def force_magnitude(self) -> np.ndarray:
        out: np.ndarray = np.hypot(self.force[:, 0], self.force[:, 1])
        return out


def fused_schedule(
    daq: DaqStream, tracker: TrackerStream, max_age_ns: int
) -> tuple[np.ndarray, np.ndarray]:
    """(daq indices, frame indices): each frame goes to the first DAQ sample at/after its stamp."""
    pos = np.searchsorted(daq.t_ns, tracker.t_ns, side="left")
    ok = pos < daq.size
    ok[ok] &= (daq.t_ns[pos[ok]] - tracker.t_ns[ok]) <= max_age_ns
    frames = np.flatnonzero(ok & np.any(np.isfinite(tracker.theta), axis=1))
    d = pos[frames]
    # two frames before one sample: the later frame wins
    last = np.r_[d[1:] != d[:-1], True] if d.size else np.zeros(0, dtype=bool)
    return d[last], frames[last]


def run_estimator(
    streams: Streams,
    make_estimator: Callable[..., Estimator],
    *,
    fidelity: str,
    source: str = "sensorless",
    every: int = 1,
    keep: bool = False,
    progress: bool = False,
    **estimator_kwargs: Any,
) -> RunResult:
    """Rerun the estimator over the DAQ samples.

    Args:
        streams: from :func:`read_streams`.
        make_estimator: ``make_estimator(fidelity=..., mode=..., **estimator_kwargs)`` -> Estimator.
        fidelity: model fidelity of the pass.
        source: ``"sensorless"`` (every ``every``-th sample, torque only) or ``"fused"`` (the
            samples that receive a tracker frame, see :func:`fused_schedule`).
        every: process every ``every``-th DAQ sample (sensorless passes).
        keep: keep the :class:`Estimate` objects (for writing a bag).
    """
    daq, tracker = streams.daq, streams.tracker
    if source == "fused":
        if tracker is None:
            raise ReplayError("a fused pass needs the tracker's joint states in the bag")
        est = make_estimator(fidelity=fidelity, mode="fused", **estimator_kwargs)
        d_idx, f_idx = fused_schedule(daq, tracker, est.max_tracker_age_ns)
    elif source == "sensorless":
        est = make_estimator(fidelity=fidelity, mode="sensorless", **estimator_kwargs)
        d_idx = np.arange(0, daq.size, max(1, int(every)))
        f_idx = np.full(d_idx.size, -1)
    else:
        raise ReplayError(f"unknown source {source!r}")
    S, n = d_idx.size, est.chain.n
    # numba: loaded once per process (per argument types), not part of the timing
    est.warm_kernels()
    notes: list[str] = []
    cold = False  # solve every sample from scratch (the warm start is not to be trusted)
    if source == "sensorless" and not keep and est.batch_available:
        # the fast path: the same solves as Estimator.update, straight into arrays
        start = time.perf_counter()
        cpu0 = time.process_time()
        b = est.sensorless_batch(
            daq.t_ns[d_idx], daq.seq[d_idx], daq.torque[d_idx], daq.status[d_idx]
        )
        wall = time.perf_counter() - start
        cpu = time.process_time() - cpu0
        disagree = (
            _batch_disagreement(
                daq, d_idx, b.theta, b.converged, make_estimator, fidelity, estimator_kwargs
            )
            if fidelity == "quasi_static"
            else None
        )
        if disagree is not None:  # never report a fast path that is not the estimator's answer
            notes.append(
                f"the warm-started solve disagrees with a cold Estimator.update ({disagree}): "
                "every sample solved cold instead (reset before each update; its solve times "
                "are a cold solve's). The live node's warm-started estimator gives the other "
                "answer: an estimator defect to fix, not the model's"
            )
            est = make_estimator(fidelity=fidelity, mode="sensorless", **estimator_kwargs)
            cold = True
        else:
            return RunResult(
                fidelity,
                source,
                d_idx,
                f_idx,
                b.stamp_ns,
                b.theta,
                b.contact_force,
                b.contact_force_sigma,
                b.in_contact,
                b.converged,
                b.valid,
                b.solve_time,
                b.iterations,
                wall,
                [fidelity],
                None,
                cpu,
            )
    theta = np.full((S, n), np.nan)
    force = np.full((S, 2), np.nan)
    sig = np.full(S, np.nan)
    inc = np.zeros(S, dtype=bool)
    conv = np.zeros(S, dtype=bool)
    valid = np.zeros(S, dtype=bool)
    st = np.zeros(S)
    nit = np.zeros(S, dtype=np.int64)
    used: set[str] = set()
    kept: list[Estimate] | None = [] if keep else None
    t_ns, seq, tq, ld, stat = daq.t_ns, daq.seq, daq.torque, daq.load, daq.status
    start = time.perf_counter()
    cpu0 = time.process_time()
    rng = _progress(range(S), S, f"{fidelity}/{source}", progress)
    for k in rng:
        i = int(d_idx[k])
        tracked = None
        fi = int(f_idx[k])
        if fi >= 0 and tracker is not None:
            tracked = TrackedAngles(int(tracker.t_ns[fi]), tracker.theta[fi], tracker.sigma[fi])
        if cold:
            est.reset()
        e = est.update(
            Sample(int(t_ns[i]), int(seq[i]), float(tq[i]), tracked, float(ld[i]), int(stat[i]))
        )
        theta[k] = e.joint_angles
        force[k] = e.contact_force
        sig[k] = e.contact_force_sigma
        inc[k] = e.in_contact
        conv[k] = e.converged
        valid[k] = e.valid
        st[k] = e.solve_time
        nit[k] = e.iterations
        used.add(e.fidelity)
        if kept is not None:
            kept.append(e)
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu0
    return RunResult(
        fidelity,
        source,
        d_idx,
        f_idx,
        t_ns[d_idx],
        theta,
        force,
        sig,
        inc,
        conv,
        valid,
        st,
        nit,
        wall,
        sorted(used),
        kept,
        cpu,
        notes=notes,
    )


def _batch_disagreement(
    daq: DaqStream,
    d_idx: np.ndarray,
    theta: np.ndarray,
    converged: np.ndarray,
    make_estimator: Callable[..., Estimator],
    fidelity: str,
    estimator_kwargs: Mapping[str, Any],
    *,
    atol: float = 1e-6,
) -> str | None:
    """None if the quasi-static batch pass gives what ``Estimator.update`` gives at three
    samples (the largest torque, the middle, the last; each solved cold), else what differs.

    The batch pass is a compiled fast path of the same solves; a chain it does not handle
    (e.g. a free hinge) must not reach the report as if it were the estimator's answer.
    """
    if not d_idx.size:
        return None
    tq = daq.torque[d_idx]
    finite = np.where(np.isfinite(tq), np.abs(tq), -np.inf)
    picks = sorted({int(np.argmax(finite)), d_idx.size // 2, d_idx.size - 1})
    for k in picks:
        i = int(d_idx[k])
        probe = make_estimator(fidelity=fidelity, mode="sensorless", **estimator_kwargs)
        e = probe.update(
            Sample(
                int(daq.t_ns[i]), int(daq.seq[i]), float(tq[k]), None, math.nan, int(daq.status[i])
            )
        )
        if bool(e.converged) != bool(converged[k]):
            return (
                f"at {float(tq[k]):.4g} N m: converged {bool(converged[k])} against "
                f"{bool(e.converged)}"
            )
        if e.converged and not np.allclose(e.joint_angles, theta[k], atol=atol, rtol=0.0):
            worst = float(np.max(np.abs(np.asarray(e.joint_angles) - theta[k])))
            return f"at {float(tq[k]):.4g} N m its angles differ by up to {worst:.3g} rad"
    return None


# ====================================================================== comparisons
def _interp_rows(
    t_src: np.ndarray, y_src: np.ndarray, ok_src: np.ndarray, t_dst: np.ndarray, max_gap_ns: int
) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of rows y_src (S, ...) at t_dst; (values, usable mask)."""
    ts = t_src[ok_src]
    ys = y_src[ok_src]
    out_shape = (t_dst.size, *y_src.shape[1:])
    if ts.size == 0:
        return np.full(out_shape, np.nan), np.zeros(t_dst.size, dtype=bool)
    hi = np.searchsorted(ts, t_dst, side="left")
    exact = (hi < ts.size) & (ts[np.minimum(hi, ts.size - 1)] == t_dst)
    lo = np.clip(hi - 1, 0, ts.size - 1)
    hi_c = np.clip(hi, 0, ts.size - 1)
    inside = (hi > 0) & (hi < ts.size) & ((ts[hi_c] - ts[lo]) <= max_gap_ns)
    usable = inside | exact
    w = np.zeros(t_dst.size)
    span = (ts[hi_c] - ts[lo]).astype(float)
    np.divide((t_dst - ts[lo]).astype(float), span, out=w, where=span > 0)
    w = np.where(exact, 1.0, w)
    lo = np.where(exact, hi_c, lo)
    w = w.reshape((-1,) + (1,) * (y_src.ndim - 1))
    vals = ys[lo] * (1.0 - w) + ys[hi_c] * w
    vals[~usable] = np.nan
    return vals, usable


@dataclass
class AngleComparison:
    """Predicted vs tracked link angles of one run at the tracker frames used."""

    key: str
    frame_index: np.ndarray  # tracker frames compared
    t_ns: np.ndarray
    measured: np.ndarray  # (F, N), NaN = not measured
    predicted: np.ndarray  # (F, N)
    torque: np.ndarray  # motor torque at the frames [N m]

    @property
    def error(self) -> np.ndarray:
        """predicted - measured (F, N) [rad] (NaN where not measured)."""
        out: np.ndarray = self.predicted - self.measured
        return out

    @property
    def n_frames(self) -> int:
        return int(self.t_ns.size)

    def rms(self) -> np.ndarray:
        """RMS error per joint [rad]."""
        e = self.error
        with np.errstate(invalid="ignore"), _quiet():
            return np.sqrt(np.nanmean(e**2, axis=0)) if e.size else np.full(e.shape[1], np.nan)

    def max_abs(self) -> np.ndarray:
        e = np.abs(self.error)
        return (
            np.nanmax(np.where(np.isfinite(e), e, -np.inf), axis=0)
            if e.shape[0]
            else np.full(e.shape[1], np.nan)
        )

    def rms_all(self) -> float:
        e = self.error[np.isfinite(self.error)]
        return float(np.sqrt(np.mean(e**2))) if e.size else math.nan

    def max_all(self) -> float:
        e = np.abs(self.error[np.isfinite(self.error)])
        return float(e.max()) if e.size else math.nan


def compare_angles(
    run: RunResult, streams: Streams, *, max_gap: float = 0.01
) -> AngleComparison | None:
    """Predicted vs tracked angles (alignment rules in the module docstring); None without
    tracker."""
    tr = streams.tracker
    if tr is None or tr.size == 0:
        return None
    if run.source == "fused":
        ok = (run.frame_index >= 0) & run.converged
        frames = run.frame_index[ok]
        pred = run.theta[ok]
    else:
        pred, usable = _interp_rows(run.t_ns, run.theta, run.converged, tr.t_ns, int(max_gap * 1e9))
        frames = np.flatnonzero(usable)
        pred = pred[usable]
    meas = tr.theta[frames]
    t = tr.t_ns[frames]
    return AngleComparison(run.key, frames, t, meas, pred, streams.daq.torque_at(t))


def peak_window(torque: np.ndarray, fraction: float = 0.98) -> np.ndarray:
    """Mask of the samples where |torque| >= fraction * max |torque| (the hold at the applied
    moment)."""
    a = np.abs(np.asarray(torque, dtype=float))
    if a.size == 0 or not np.isfinite(a).any():
        return np.zeros(a.size, dtype=bool)
    out: np.ndarray = a >= fraction * np.nanmax(a)
    return out


@dataclass
class TableVI:
    """Per link: measured (tracker), predicted, error % = 100 |pred - meas| / |meas| (paper, Table
    VI)."""

    key: str
    measured: np.ndarray
    predicted: np.ndarray
    error_pct: np.ndarray
    abs_error: np.ndarray
    n_frames: int
    window: str


def table_vi(
    cmp: AngleComparison, *, window: str = "peak", fraction: float = 0.98, min_angle: float = 1e-3
) -> TableVI:
    """The Table VI layout for one run: means over the window's frames.

    ``window`` = "peak": frames where |motor torque| >= ``fraction`` of its maximum (the hold
    at the applied moment, as the paper's final link angles); "all": every compared frame.
    Error % is NaN where |measured| < ``min_angle`` (the paper's relative error is undefined).
    """
    if window == "peak":
        sel = peak_window(cmp.torque, fraction)
        label = f"frames with |motor torque| >= {fraction:.0%} of its peak"
        if not sel.any():
            sel = np.ones(cmp.n_frames, dtype=bool)
            label = "all frames (no frame at the torque peak)"
    elif window == "all":
        sel = np.ones(cmp.n_frames, dtype=bool)
        label = "all frames"
    else:
        raise ReplayError(f"unknown Table VI window {window!r} (peak or all)")
    meas = cmp.measured[sel]
    pred = np.where(np.isfinite(meas), cmp.predicted[sel], np.nan)
    with np.errstate(invalid="ignore"), _quiet():
        m = np.nanmean(meas, axis=0) if meas.size else np.full(cmp.measured.shape[1], np.nan)
        p = np.nanmean(pred, axis=0) if pred.size else np.full(cmp.measured.shape[1], np.nan)
    err = np.abs(p - m)
    with np.errstate(divide="ignore", invalid="ignore"):
        pct = np.where(np.abs(m) >= min_angle, 100.0 * err / np.abs(m), np.nan)
    return TableVI(cmp.key, m, p, pct, err, int(sel.sum()), label)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence NumPy's RuntimeWarnings (means of empty or all-NaN columns give NaN)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


@dataclass
class ForceComparison:
    """Estimated contact-force magnitude vs the load cell, over time."""

    key: str
    t_ns: np.ndarray
    measured: np.ndarray
    estimated: np.ndarray
    torque: np.ndarray

    @property
    def error(self) -> np.ndarray:
        out: np.ndarray = self.estimated - self.measured
        return out

    @property
    def n(self) -> int:
        return int(self.t_ns.size)

    @property
    def rmse(self) -> float:
        return float(np.sqrt(np.mean(self.error**2))) if self.n else math.nan

    @property
    def max_abs(self) -> float:
        return float(np.abs(self.error).max()) if self.n else math.nan

    @property
    def range(self) -> float:
        return float(self.measured.max() - self.measured.min()) if self.n else math.nan

    @property
    def pct_of_range(self) -> float:
        r = self.range
        return 100.0 * self.rmse / r if self.n and r > 0 else math.nan

    def peak(self, fraction: float = 0.98) -> tuple[float, float, float]:
        """(measured mean, estimated mean, error %) over the torque-peak window."""
        sel = peak_window(self.torque, fraction)
        if not sel.any():
            return math.nan, math.nan, math.nan
        m, e = float(self.measured[sel].mean()), float(self.estimated[sel].mean())
        return m, e, (100.0 * abs(e - m) / abs(m) if m != 0 else math.nan)


def compare_force(
    run: RunResult, streams: Streams, *, max_gap: float = 0.01
) -> ForceComparison | None:
    """Estimated |contact force| vs load cell (alignment rules in the module docstring)."""
    lc = streams.load_cell
    if lc is None or lc.size == 0:
        return None
    mag = run.force_magnitude
    if run.source == "fused":
        ok = run.converged
        t = run.t_ns[ok]
        meas, usable = _interp_rows(
            lc.t_ns, lc.force, np.ones(lc.size, dtype=bool), t, int(0.05 * 1e9)
        )
        est = mag[ok][usable]
        meas = meas[usable]
        t = t[usable]
    else:
        est, usable = _interp_rows(run.t_ns, mag, run.converged, lc.t_ns, int(max_gap * 1e9))
        t = lc.t_ns[usable]
        meas = lc.force[usable]
        est = est[usable]
    return ForceComparison(run.key, t, meas, est, streams.daq.torque_at(t))


# ====================================================================== speed vs error
def percentiles(x: np.ndarray, q: Sequence[float] = (50, 90, 99)) -> list[float]:
    """Percentiles of the finite values (NaN when none)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return [float(np.percentile(x, qq)) if x.size else math.nan for qq in q]


@dataclass
class SpeedRow:
    """One run's cost beside the error it achieves."""

    key: str
    fidelity: str
    source: str
    samples: int
    p50_us: float
    p90_us: float
    p99_us: float
    converged_pct: float
    realtime_factor: float
    angle_rms: float
    angle_max: float
    force_rmse: float
    force_pct_range: float


def speed_rows(
    runs: Sequence[RunResult],
    angles: Mapping[str, AngleComparison],
    forces: Mapping[str, ForceComparison],
    streams: Streams,
) -> list[SpeedRow]:
    """Solve-time percentiles per fidelity/source beside their angle and force errors."""
    rows = []
    for r in runs:
        p50, p90, p99 = (v * 1e6 for v in percentiles(r.solve_time))
        span = float(r.t_ns[-1] - r.t_ns[0]) * 1e-9 if r.size > 1 else 0.0
        a, f = angles.get(r.key), forces.get(r.key)
        rows.append(
            SpeedRow(
                r.key,
                r.fidelity,
                r.source,
                r.size,
                p50,
                p90,
                p99,
                100.0 * float(r.converged.mean()) if r.size else math.nan,
                span / r.wall_time if r.wall_time > 0 else math.nan,
                a.rms_all() if a else math.nan,
                a.max_all() if a else math.nan,
                f.rmse if f else math.nan,
                f.pct_of_range if f else math.nan,
            )
        )
    return rows


# ====================================================================== the whole replay
@dataclass
class ReplayResult:
    """Everything the report shows."""

    bag_path: str
    storage: str
    topics: dict[str, tuple[str, int]]
    scene: str
    streams: Streams
    runs: list[RunResult]
    angles: dict[str, AngleComparison]
    forces: dict[str, ForceComparison]
    tables: dict[str, TableVI]
    speed: list[SpeedRow]
    timing: dict[str, float]
    warnings: list[str]
    options: dict[str, Any]

    def run(self, fidelity: str, source: str = "sensorless", frem: str = "scene") -> RunResult:
        for r in self.runs:
            if r.fidelity == fidelity and r.source == source and r.frem == frem:
                return r
        raise KeyError(f"{frem}:{fidelity}/{source}")


def replay(
    bag: BagReader,
    scene: Any,
    *,
    fidelities: Iterable[str] = ("quasi_static",),
    fused: bool = True,
    every: int = 1,
    keep_estimates: bool = False,
    progress: bool = False,
    max_gap: float = 0.01,
    table_window: str = "peak",
    estimator_options: Mapping[str, Any] | None = None,
    streams: Streams | None = None,
    frem_source: str = "scene",
) -> ReplayResult:
    """Run the whole analysis on an open bag.

    Args:
        bag: the open bag.
        scene: a scene (frem/scene.py) the estimator is built from.
        fidelities: model fidelities of the sensorless passes.
        fused: also run the fused pass when the bag has the tracker's angles.
        every: process every ``every``-th DAQ sample in the sensorless passes.
        keep_estimates: keep the estimates of the first fidelity (sensorless) and the fused
            pass (for ``--write-bag``).
        max_gap: largest gap between two estimates an interpolation may bridge [s].
        table_window: "peak" or "all" (see :func:`table_vi`).
        estimator_options: fields of the :class:`EstimatorConfig` the estimators are built with.
        streams: the bag's streams, when already read (:func:`read_streams`).
        frem_source: where ``scene``'s FREM parameters came from ("scene", "fitted" or
            "coupled", finray_model.frem_source): recorded in each run (its key is prefixed
            ``fitted:``, ``coupled:``).

    A scene with a coupled joint stiffness (docs/frem_coupled.md) runs only the sensorless
    quasi-static pass: the other fidelities and the fused pass are skipped with a warning.

    Raises:
        ReplayError: an unknown fidelity; a coupled scene with no quasi-static fidelity asked.
    """
    fidelities = list(fidelities)
    for f in fidelities:
        if f not in FIDELITIES:
            raise ReplayError(f"unknown fidelity {f!r}; choose from {FIDELITIES}")
    skipped: list[str] = []
    if scene.chain.coupled:  # the estimator takes K in the sensorless quasi-static pass only
        prefix = "" if frem_source == "scene" else f"{frem_source}:"
        why = "skipped: the coupled joint stiffness runs quasi-static sensorless only"
        skipped = [f"{prefix}{f}/sensorless: {why}" for f in fidelities if f != "quasi_static"]
        fidelities = [f for f in fidelities if f == "quasi_static"]
        if not fidelities:
            raise ReplayError(
                f"scene {getattr(scene, 'name', '')} has a coupled joint stiffness: it runs "
                "the quasi_static fidelity only"
            )
        if fused:
            skipped.append(f"{prefix}quasi_static/fused: {why}")
            fused = False
    opts = dict(estimator_options or {})
    config = EstimatorConfig(**opts)
    # numba loads its compiled kernels once per process (per argument types): not part of the timing
    Estimator.from_scene(scene, config).warm_kernels()
    t_start = time.perf_counter()
    cpu_start = time.process_time()
    n = scene.chain.n
    if streams is None:
        streams = read_streams(bag, n_joints=n, progress=progress)
    t_read = time.perf_counter() - t_start
    warnings = list(bag.warnings) + list(streams.warnings) + skipped
    if streams.tracker is not None and streams.tracker.theta.shape[1] != n:
        warnings.append(
            f"tracker has {streams.tracker.theta.shape[1]} angles, the scene {n} joints"
        )

    def make(fidelity: str, mode: str, **kw: Any) -> Estimator:
        return Estimator.from_scene(scene, replace(config, fidelity=fidelity, mode=mode, **kw))

    runs: list[RunResult] = []
    for i, fid in enumerate(fidelities):
        runs.append(
            run_estimator(
                streams,
                make,
                fidelity=fid,
                source="sensorless",
                every=every,
                keep=keep_estimates and i == 0,
                progress=progress,
                uncertainty=keep_estimates and i == 0,
            )
        )
    if fused and streams.tracker is not None:
        runs.append(
            run_estimator(
                streams,
                make,
                fidelity="quasi_static",
                source="fused",
                keep=keep_estimates,
                progress=progress,
                uncertainty=True,
            )
        )
    for r in runs:
        r.frem = frem_source
        warnings.extend(f"{r.key}: {note}" for note in r.notes)
    angles: dict[str, AngleComparison] = {}
    forces: dict[str, ForceComparison] = {}
    tables: dict[str, TableVI] = {}
    for r in runs:
        a = compare_angles(r, streams, max_gap=max_gap)
        if a is not None and a.n_frames:
            angles[r.key] = a
            tables[r.key] = table_vi(a, window=table_window)
        fc = compare_force(r, streams, max_gap=max_gap)
        if fc is not None and fc.n:
            forces[r.key] = fc
    for r in runs:
        bad = int((~r.converged).sum())
        if bad:
            warnings.append(
                f"{r.key}: {bad} of {r.size} estimates did not converge (left out of the "
                f"comparisons)"
            )
    total = time.perf_counter() - t_start
    cpu = time.process_time() - cpu_start
    timing = {
        "read_s": t_read,
        "total_s": total,
        "cpu_s": cpu,
        "bag_duration_s": streams.daq.duration,
        **{f"run_{r.key}_s": r.wall_time for r in runs},
    }
    timing["realtime_factor"] = streams.daq.duration / total if total > 0 else math.nan
    timing["realtime_factor_cpu"] = streams.daq.duration / cpu if cpu > 0 else math.nan
    return ReplayResult(
        str(bag.path),
        bag.storage,
        {k: (v.msgtype, v.count) for k, v in bag.topics.items()},
        getattr(scene, "name", ""),
        streams,
        runs,
        angles,
        forces,
        tables,
        speed_rows(runs, angles, forces, streams),
        timing,
        warnings,
        {
            "fidelities": fidelities,
            "every": every,
            "max_gap": max_gap,
            "table_window": table_window,
            "frem_sources": [frem_source],
            "frem_scenes": {frem_source: getattr(scene, "name", "")},
            "frem_labels": {frem_source: source_label(frem_source, scene)},
            **opts,
        },
    )
