"""Which detection is which marker: base-to-tip ordering and frame-to-frame tracking.

Geometry gives the order.  Joint 1 sits on the motor axis, a fixed point of ``finray_base``,
and consecutive markers are held at distances the chain allows: exactly one link length for
dots on neighbouring joints, an interval for markers with joints between them.  With every
joint angle inside ``layout.joint_limit`` the tracker precomputes, by sampling the chain:

- the distance interval between every pair of markers up to ``max_skip`` apart (so a missing
  marker can be bridged), and between joint 1 and every marker;
- the interval of the turn angle between consecutive marker-to-marker segments.

:class:`MarkerOrderer` walks the chain from the base with a small beam search: each marker is
either given an unused detection that satisfies the intervals, or declared missing at a fixed
cost.  :class:`MarkerTrack` keeps the markers from frame to frame: constant-velocity prediction,
gated optimal assignment (``scipy.optimize.linear_sum_assignment``), then the same interval
checks; a marker that fails them is declared missing rather than kept in a wrong place, missing
markers are re-acquired from their neighbours, and the beam search runs again when too few are
left.  A marker is therefore never reported at another marker's detection: it is either
consistent with the finger's geometry or flagged missing.

See src/finray_tracker/README.md.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, SupportsIndex, overload

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from .angles import MarkerLayout, estimate_link_angles
from .errors import TrackerError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int_]
BoolArray = npt.NDArray[np.bool_]
#: :meth:`MarkerTrack.snapshot`: positions, velocities, ages, initialised, joint angles
TrackState = tuple[FloatArray, FloatArray, IntArray, bool, FloatArray]

__all__ = ["MarkerOrderer", "MarkerTrack", "OrderingParams", "OrderingResult"]


@dataclass(frozen=True)
class OrderingParams:
    """Settings of the ordering and tracking (plane units: metres).

    Attributes:
        distance_tolerance: slack added to the sampled distance intervals [m].
        turn_tolerance: slack added to the sampled turn-angle intervals [rad].
        max_skip: consecutive missing markers the chain walk may bridge.
        beam_width: states kept by the beam search.
        missing_cost: cost of declaring a marker missing (a good match costs < 1).
        gate: largest distance between a tracked marker's constant-velocity prediction and its
            detection [m].
        reacquire_gate: largest distance between a lost marker's chain prediction and a detection
            that re-acquires it, one frame after it was lost [m] ...
        reacquire_growth: ... growing by this much per further frame unseen [m/frame], up to 2 x
        ``gate``. min_tracked_fraction: below this fraction of markers kept, the tracker re-runs the
        chain walk. samples: chain configurations sampled to build the intervals.
        seed: seed of that sampling (the intervals are deterministic).
    """

    distance_tolerance: float = 0.0015
    turn_tolerance: float = 0.15
    max_skip: int = 2
    beam_width: int = 24
    missing_cost: float = 6.0
    gate: float = 0.004
    reacquire_gate: float = 0.002
    reacquire_growth: float = 0.001
    min_tracked_fraction: float = 0.5
    samples: int = 4096
    seed: int = 7

    def __post_init__(self) -> None:
        if self.distance_tolerance <= 0 or self.turn_tolerance <= 0 or self.gate <= 0:
            raise TrackerError("distance_tolerance, turn_tolerance and gate must be > 0")
        if self.max_skip < 0 or self.beam_width < 1 or self.samples < 16:
            raise TrackerError("need max_skip >= 0, beam_width >= 1, samples >= 16")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> OrderingParams:
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise TrackerError(f"unknown ordering parameter(s) {sorted(unknown)}")
        return cls(**data)


@dataclass
class OrderingResult:
    """Assignment of detections to the layout's markers.

    Attributes:
        assignment: (M,) detection index per marker, -1 = missing.
        cost: total cost of the assignment (lower is better).
        reinitialised: the chain walk ran (no usable track).
    """

    assignment: IntArray
    cost: float
    reinitialised: bool = False

    @property
    def visible(self) -> BoolArray:
        return self.assignment >= 0


def _turn(d1: FloatArray, d2: FloatArray) -> FloatArray:
    """Signed angle from direction d1 to d2 (broadcasting over leading axes; 0-d for one pair)."""
    return np.asarray(
        np.arctan2(d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0], np.sum(d1 * d2, axis=-1)),
        dtype=np.float64,
    )


class MarkerOrderer:
    """Base-to-tip ordering of unordered detections by a beam search along the chain."""

    def __init__(self, layout: MarkerLayout, params: OrderingParams | None = None) -> None:
        self.layout = layout
        self.params = params or OrderingParams()
        self._build_intervals()

    # ------------------------------------------------------------------ intervals
    def _build_intervals(self) -> None:
        p = self.params
        lay = self.layout
        n, M = lay.chain.n, lay.n_markers
        rng = np.random.default_rng(p.seed)
        lim = lay.joint_limit
        th = rng.uniform(-lim, lim, (p.samples, n))
        extra = np.stack(
            [np.zeros(n), np.full(n, lim), np.full(n, -lim), lim * (-1.0) ** np.arange(n)]
        )
        # the extremes of bounded bending: each joint at -lim, 0 or +lim for the first few joints
        th = np.concatenate((extra, th, np.sign(th) * lim))
        pos = lay.positions(th)  # (S, M, 2)
        pivot = np.array([lay.chain.base_offset, 0.0])
        self.pivot = pivot
        K = p.max_skip + 1
        self.d_lo = np.full((M, M), -np.inf)
        self.d_hi = np.full((M, M), np.inf)
        for k in range(M):
            for j in range(k + 1, min(M, k + K + 1)):
                d = np.linalg.norm(pos[:, j] - pos[:, k], axis=-1)
                self.d_lo[k, j], self.d_hi[k, j] = d.min(), d.max()
        r = np.linalg.norm(pos - pivot, axis=-1)
        self.r_lo, self.r_hi = r.min(axis=0), r.max(axis=0)
        # direction of each marker about the pivot (only meaningful away from it)
        ang = np.arctan2(pos[..., 1] - pivot[1], pos[..., 0] - pivot[0])
        self.a_lo, self.a_hi = ang.min(axis=0), ang.max(axis=0)
        self.a_valid = self.r_lo > 5 * p.distance_tolerance
        # turn between segments (i -> j) and (j -> k), for i < j < k within the skip window
        self.t_lo: dict[tuple[int, int, int], float] = {}
        self.t_hi: dict[tuple[int, int, int], float] = {}
        for i in range(M):
            for j in range(i + 1, min(M, i + K + 1)):
                for k in range(j + 1, min(M, j + K + 1)):
                    seg1, seg2 = pos[:, j] - pos[:, i], pos[:, k] - pos[:, j]
                    ok = (np.linalg.norm(seg1, axis=-1) > 1e-4) & (
                        np.linalg.norm(seg2, axis=-1) > 1e-4
                    )
                    if ok.all():
                        t = _turn(seg1, seg2)
                        self.t_lo[i, j, k], self.t_hi[i, j, k] = t.min(), t.max()

    @overload
    def pair_ok(self, k: SupportsIndex, j: SupportsIndex, dist: FloatArray) -> BoolArray: ...
    @overload
    def pair_ok(
        self, k: SupportsIndex, j: SupportsIndex, dist: np.floating[Any] | float
    ) -> np.bool_: ...
    def pair_ok(
        self, k: SupportsIndex, j: SupportsIndex, dist: FloatArray | np.floating[Any] | float
    ) -> BoolArray | np.bool_:
        """Distances between markers k < j that the chain allows (within tolerance); a scalar for
        one distance."""
        tol = self.params.distance_tolerance
        allowed: BoolArray | np.bool_ = (dist >= self.d_lo[k, j] - tol) & (
            dist <= self.d_hi[k, j] + tol
        )
        return allowed

    @overload
    def pair_cost(self, k: SupportsIndex, j: SupportsIndex, dist: FloatArray) -> FloatArray: ...
    @overload
    def pair_cost(
        self, k: SupportsIndex, j: SupportsIndex, dist: np.floating[Any] | float
    ) -> np.float64: ...
    def pair_cost(
        self, k: SupportsIndex, j: SupportsIndex, dist: FloatArray | np.floating[Any] | float
    ) -> FloatArray | np.float64:
        """Squared normalised excess of a distance outside the pair's interval (0 inside); a
        scalar for one distance."""
        tol = self.params.distance_tolerance
        ex = np.maximum(self.d_lo[k, j] - dist, 0.0) + np.maximum(dist - self.d_hi[k, j], 0.0)
        excess: FloatArray | np.float64 = (ex / tol) ** 2
        return excess

    def absolute_ok(self, k: SupportsIndex, xy: FloatArray) -> BoolArray | np.bool_:
        """Positions (..., 2) marker k can reach about the fixed joint 1 (a scalar for one)."""
        tol = self.params.distance_tolerance
        d = xy - self.pivot
        r = np.linalg.norm(d, axis=-1)
        ok: BoolArray | np.bool_ = (r >= self.r_lo[k] - tol) & (r <= self.r_hi[k] + tol)
        if self.a_valid[k]:
            a = np.arctan2(d[..., 1], d[..., 0])
            slack = tol / max(self.r_lo[k], 1e-9) + self.params.turn_tolerance
            ok &= (a >= self.a_lo[k] - slack) & (a <= self.a_hi[k] + slack)
        return ok

    def turn_ok(self, i: int, j: int, k: int, t: FloatArray) -> BoolArray:
        key = (i, j, k)
        if key not in self.t_lo:
            return np.ones_like(t, dtype=bool)
        tol = self.params.turn_tolerance
        return (t >= self.t_lo[key] - tol) & (t <= self.t_hi[key] + tol)

    # ------------------------------------------------------------------ chain walk
    def order(self, xy: npt.ArrayLike, confidence: npt.ArrayLike | None = None) -> OrderingResult:
        """Assign unordered plane detections (K, 2) to the markers, base to tip."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        Kd = xy.shape[0]
        M = self.layout.n_markers
        conf = np.ones(Kd) if confidence is None else np.asarray(confidence, float).reshape(Kd)
        p = self.params
        if Kd == 0:
            return OrderingResult(np.full(M, -1, dtype=np.int_), p.missing_cost * M, True)
        absok = np.stack([self.absolute_ok(k, xy) for k in range(M)])  # (M, K)
        # state: (cost, assignment tuple, used bitmask, last marker, prev marker (before last))
        beam: list[tuple[float, tuple[int, ...], int, int, int, int]] = [(0.0, (), 0, -1, -1, 0)]
        for k in range(M):
            new: list[tuple[float, tuple[int, ...], int, int, int, int]] = []
            for cost, asg, used, last, prev, gap in beam:
                if gap < p.max_skip:
                    new.append((cost + p.missing_cost, (*asg, -1), used, last, prev, gap + 1))
                cand = absok[k].copy()
                if used:
                    cand &= ~((used >> np.arange(Kd)) & 1).astype(bool)
                if last >= 0:
                    if k - last > p.max_skip + 1:
                        continue
                    d = np.linalg.norm(xy - xy[asg[last]], axis=1)
                    cand &= self.pair_ok(last, k, d)
                    c = self.pair_cost(last, k, d)
                    if prev >= 0:
                        t = _turn(xy[asg[last]] - xy[asg[prev]], xy - xy[asg[last]])
                        cand &= self.turn_ok(prev, last, k, t)
                else:
                    c = np.zeros(Kd)
                idx = np.flatnonzero(cand)
                for di in idx:
                    step = float(c[di]) + (1.0 - conf[di])
                    new.append((cost + step, (*asg, int(di)), used | (1 << int(di)), k, last, 0))
            if not new:
                break
            new.sort(key=lambda s: s[0])
            beam = new[: p.beam_width]
        best = min(beam, key=lambda s: s[0]) if beam else None
        if best is None or len(best[1]) < M:
            padded = np.full(M, -1, dtype=np.int_)
            if best is not None:
                padded[: len(best[1])] = best[1]
            cost = (
                p.missing_cost * M
                if best is None
                else best[0] + p.missing_cost * (M - len(best[1]))
            )
            return OrderingResult(padded, cost, True)
        return OrderingResult(np.array(best[1], dtype=int), best[0], True)

    def consistent(self, xy_markers: FloatArray) -> BoolArray:
        """Markers (M, 2; NaN = missing) that agree with their visible neighbours' geometry.

        Repeatedly drops the marker involved in most violations until no pair or turn check fails;
        returns the boolean mask of markers kept.
        """
        M = self.layout.n_markers
        keep: BoolArray = np.all(np.isfinite(xy_markers), axis=1)
        for k in np.flatnonzero(keep):
            if not self.absolute_ok(k, xy_markers[k]):
                keep[k] = False
        K = self.params.max_skip + 1
        while True:
            bad = np.zeros(M)
            vis = np.flatnonzero(keep)
            for a, b in itertools.pairwise(vis):
                if b - a <= K:
                    d = np.linalg.norm(xy_markers[b] - xy_markers[a])
                    if not self.pair_ok(a, b, d):
                        bad[a] += 1
                        bad[b] += 1
            for a, b, c in zip(vis[:-2], vis[1:-1], vis[2:], strict=True):
                if b - a <= K and c - b <= K:
                    t = _turn(xy_markers[b] - xy_markers[a], xy_markers[c] - xy_markers[b])
                    if not self.turn_ok(a, b, c, np.asarray(t)):
                        bad[a] += 0.5
                        bad[b] += 1
                        bad[c] += 0.5
            if not bad.any():
                return keep
            # drop the worst; ties: the marker farther from the base (the base is anchored)
            worst = int(np.flatnonzero(bad == bad.max())[-1])
            keep[worst] = False


class MarkerTrack:
    """Frame-to-frame association of detections with the layout's markers."""

    def __init__(
        self,
        layout: MarkerLayout,
        params: OrderingParams | None = None,
        orderer: MarkerOrderer | None = None,
    ) -> None:
        self.layout = layout
        self.params = params or OrderingParams()
        self.orderer = orderer or MarkerOrderer(layout, self.params)
        M = layout.n_markers
        self.position = np.full((M, 2), np.nan)
        self.velocity = np.zeros((M, 2))
        self.age = np.zeros(M, dtype=int)  # frames since last seen
        self.theta = np.zeros(layout.chain.n)  # last joint angles (held where unmeasured)
        self.initialised = False

    def reset(self) -> None:
        self.theta = np.zeros(self.layout.chain.n)
        self.position[:] = np.nan
        self.velocity[:] = 0.0
        self.age[:] = 0
        self.initialised = False

    def snapshot(self) -> TrackState:
        """The track state, for :meth:`restore`."""
        return (
            self.position.copy(),
            self.velocity.copy(),
            self.age.copy(),
            self.initialised,
            self.theta.copy(),
        )

    def restore(self, state: TrackState) -> None:
        pos, vel, age, init, theta = state
        self.position[:], self.velocity[:], self.age[:] = pos, vel, age
        self.initialised, self.theta = init, theta.copy()

    def predict(self) -> FloatArray | None:
        """Predicted plane positions (M, 2) of the markers in the next frame (None before the
        first): constant velocity for markers seen in the last frame, the chain at the held joint
        angles for the others (dot layouts)."""
        if not self.initialised:
            return None
        pred: FloatArray = self.position + self.velocity * (self.age[:, None] + 1)
        lost = self.age > 0
        if self.layout.kind == "dot" and lost.any() and not lost.all():
            last = np.where(lost[:, None], np.nan, self.position)
            pred[lost] = self.model_prediction(last)[0][lost]
        return pred

    def gate(self) -> FloatArray:
        """Per-marker association gate [m] for markers tracked in the last frame (around their
        constant-velocity prediction, so it bounds the change of velocity, not the velocity)."""
        return np.full(self.layout.n_markers, self.params.gate)

    def reacquire_gate(self) -> FloatArray:
        """Per-marker gate [m] around the chain prediction (:meth:`model_prediction`) of a lost
        marker: its error is that of one held joint angle, so it starts small and grows while the
        marker stays unseen (this frame counts as one more)."""
        p = self.params
        return np.minimum(p.reacquire_gate + p.reacquire_growth * self.age, 2.0 * p.gate)

    def update(
        self,
        xy: npt.ArrayLike,
        confidence: npt.ArrayLike | None = None,
        ids: npt.ArrayLike | None = None,
    ) -> OrderingResult:
        """Associate this frame's plane detections (K, 2) with the markers.

        With ``ids`` (ArUco ids, one per detection) the identity is given by the layout's
        ``aruco_id`` and only the geometric checks apply.
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        Kd = xy.shape[0]
        conf = np.ones(Kd) if confidence is None else np.asarray(confidence, float).reshape(Kd)
        M = self.layout.n_markers
        if ids is not None and self.layout.kind == "aruco":
            lookup = {m.aruco_id: k for k, m in enumerate(self.layout.markers)}
            asg = np.full(M, -1, dtype=np.int_)
            for di, i in enumerate(np.asarray(ids).reshape(-1)):
                k = lookup.get(int(i))
                if k is not None:
                    asg[k] = di
            result = OrderingResult(asg, 0.0, False)
            result.assignment = self._validate(xy, result.assignment)
            self._commit(xy, result.assignment)
            return result
        pred = self.predict()
        if pred is None:
            result = self.orderer.order(xy, conf)
        else:
            result, n_lost = self._associate(xy, conf, pred)
            n_vis = int(result.visible.sum())
            # Several markers seen in the last frame not found near their predictions, or too few
            # kept: the finger moved further than the track can follow -- walk the chain from the
            # base again.  A single lost marker (occluded, out of the image) is only re-acquired
            # near its chain prediction, so a stray blob cannot step into its place.
            jump = n_lost >= 2
            if (
                n_vis < M
                and Kd > n_vis
                and (jump or result.visible.mean() < self.params.min_tracked_fraction)
            ):
                fresh = self.orderer.order(xy, conf)
                if fresh.visible.sum() > n_vis:
                    result = fresh
        result.assignment = self._validate(xy, result.assignment)
        self._commit(xy, result.assignment)
        return result

    def _associate(
        self, xy: FloatArray, conf: FloatArray, pred: FloatArray
    ) -> tuple[OrderingResult, int]:
        """Gated assignment of the markers seen in the last frame, then re-acquisition of the
        others.

        Returns the result and how many markers seen in the last frame the gated assignment lost."""
        M, Kd = self.layout.n_markers, xy.shape[0]
        asg = np.full(M, -1, dtype=np.int_)
        recent = (self.age == 0) & np.all(np.isfinite(pred), axis=1)
        if Kd and recent.any():
            dist = np.linalg.norm(pred[:, None, :] - xy[None, :, :], axis=-1)
            gate = self.gate()[:, None]
            big = 1e6
            cost = np.where(recent[:, None] & (dist <= gate), dist / gate, big)
            rows, cols = linear_sum_assignment(cost)
            good = cost[rows, cols] < big
            asg[rows[good]] = cols[good]
        asg = self._validate(xy, asg)
        n_lost = int(np.sum(recent & (asg < 0)))
        if Kd and (asg < 0).any():
            asg = self._reacquire(xy, conf, asg)
        return OrderingResult(asg, float(self.params.missing_cost * np.sum(asg < 0)), False), n_lost

    def model_prediction(self, xy_markers: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Where every marker should be, given this frame's visible markers (M, 2; NaN = missing).

        Links measured now keep their orientation; the others follow their proximal neighbour
        with the joint angle held from the last frame (eq. 3: phi_i = phi_{i-1} + theta_i).  Each
        missing marker is then placed relative to the nearest visible marker (proximal first), so
        a stale angle near the base does not shift the whole chain.  Returns (positions (M, 2),
        joint angles (N,)).  Only for dot layouts (one point per marker).
        """
        la = estimate_link_angles(self.layout, xy_markers)
        phi = np.empty(self.layout.chain.n)
        prev = 0.0
        for i in range(phi.size):
            phi[i] = la.phi[i] if la.link_measured[i] else prev + self.theta[i]
            prev = phi[i]
        theta = np.diff(phi, prepend=0.0)
        model = self.layout.positions(theta)
        vis = np.flatnonzero(np.all(np.isfinite(xy_markers), axis=1))
        if vis.size:
            out = model.copy()
            for k in np.flatnonzero(~np.all(np.isfinite(xy_markers), axis=1)):
                lower = vis[vis < k]
                j = lower[-1] if lower.size else vis[0]
                out[k] = model[k] + xy_markers[j] - model[j]
            out[vis] = xy_markers[vis]
            model = out
        return model, theta

    def _validate(self, xy: FloatArray, asg: IntArray) -> IntArray:
        pts = np.full((self.layout.n_markers, 2), np.nan)
        vis = asg >= 0
        pts[vis] = xy[asg[vis]]
        keep = self.orderer.consistent(pts)
        out = asg.copy()
        out[~keep] = -1
        return out

    def _reacquire(self, xy: FloatArray, conf: FloatArray, asg: IntArray) -> IntArray:
        """Give missing markers an unused detection consistent with their visible neighbours and
        close to where the chain puts them (:meth:`model_prediction`)."""
        orderer = self.orderer
        K = self.params.max_skip + 1
        gate = self.reacquire_gate()
        used = np.zeros(xy.shape[0], dtype=bool)
        used[asg[asg >= 0]] = True
        model = None
        for k in np.flatnonzero(asg < 0):
            # base to tip: each re-acquired marker sharpens the next prediction
            if used.all():
                break
            if model is None:
                pts = np.full((self.layout.n_markers, 2), np.nan)
                pts[asg >= 0] = xy[asg[asg >= 0]]
                model, _ = self.model_prediction(pts)
            dpred = np.linalg.norm(xy - model[k], axis=1)
            cand = ~used & orderer.absolute_ok(k, xy) & (dpred <= gate[k])
            score = (dpred / gate[k]) ** 2 + (1.0 - conf)
            vis = np.flatnonzero(asg >= 0)
            lower, upper = vis[vis < k], vis[vis > k]
            if lower.size and k - lower[-1] <= K:
                a = lower[-1]
                d = np.linalg.norm(xy - xy[asg[a]], axis=1)
                cand &= orderer.pair_ok(a, k, d)
                score += orderer.pair_cost(a, k, d)
            if upper.size and upper[0] - k <= K:
                b = upper[0]
                d = np.linalg.norm(xy[asg[b]] - xy, axis=1)
                cand &= orderer.pair_ok(k, b, d)
                score += orderer.pair_cost(k, b, d)
            if not cand.any():
                continue
            score[~cand] = np.inf
            best = int(np.argmin(score))
            trial = asg.copy()
            trial[k] = best
            trial = self._validate(xy, trial)
            if trial[k] == best and np.all(trial[asg >= 0] == asg[asg >= 0]):
                asg = trial
                used[best] = True
                model = None
        return asg

    def _commit(self, xy: FloatArray, asg: IntArray) -> None:
        vis = asg >= 0
        if vis.any() and self.layout.kind == "dot":
            pts = np.full((self.layout.n_markers, 2), np.nan)
            pts[vis] = xy[asg[vis]]
            _, self.theta = self.model_prediction(pts)
        if not vis.any():
            self.age += 1
            if np.all(self.age > 30):
                self.reset()
            return
        new = xy[asg[vis]]
        old = self.position[vis]
        had = np.all(np.isfinite(old), axis=1) & self.initialised
        vel = np.zeros_like(new)
        steps = (self.age[vis] + 1)[:, None]
        vel[had] = (new[had] - old[had]) / steps[had]
        # light smoothing of the velocity (noise on the centroids)
        self.velocity[vis] = np.where(had[:, None], 0.5 * vel + 0.5 * self.velocity[vis], 0.0)
        self.position[vis] = new
        self.age[vis] = 0
        self.age[~vis] += 1
        self.velocity[~vis] *= 0.5
        self.initialised = True
