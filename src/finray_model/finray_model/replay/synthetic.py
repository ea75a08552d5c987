"""Synthetic bags with known truth, written by rosbags directly (tests, benchmark, demos).

:func:`write_synthetic_bag` simulates the paper's load-cell test quasi-statically with the FREM
statics (a motor-torque ramp, hold and release against the scene's contact) and writes what the
suite's nodes would have recorded: ``/finray/daq`` (torque with optional noise, load-cell
readings at the HX711 rate with ``load_cell_fresh``), ``/finray/motor/joint_states``,
``/finray/load_cell/wrench`` (on fresh readings, force along z of ``finray_load_cell``, as the
driver) and ``/finray/tracker/joint_states`` (true angles plus optional noise at the camera rate,
1-sigma in ``effort``).  The returned :class:`SyntheticTruth` holds the noise-free values.

See docs/replay.md.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from finray_bag.typestore import suite_typestore
from finray_model.convert import joint_names, stamp_fields, to_rosbags
from finray_model.frem.loads import MotorTorque
from finray_model.frem.statics import EquilibriumResult, StaticProblem
from finray_model.replay.errors import ReplayError

__all__ = ["SyntheticTruth", "torque_profile", "write_synthetic_bag"]

_T0_NS = 1_760_000_000_000_000_000  # an epoch-like start, so stamps exercise int64 nanoseconds


@dataclass
class SyntheticTruth:
    """Noise-free values behind a synthetic bag (stamps in ns)."""

    daq_t_ns: np.ndarray
    torque: np.ndarray
    force: np.ndarray  # contact-force magnitude [N]
    theta: np.ndarray  # (S, N) at the DAQ samples
    load_t_ns: np.ndarray  # fresh load-cell readings
    load_force: np.ndarray  # the readings written (noise included)
    frame_t_ns: np.ndarray
    frame_theta: np.ndarray  # (F, N) true angles at the frames
    frame_measured: np.ndarray  # (F, N) angles written (noise included, NaN = occluded)


def torque_profile(t: np.ndarray, peak: float, duration: float) -> np.ndarray:
    """0 for 10 % of the time, ramp to ``peak`` over 40 %, hold 30 %, ramp down 20 %."""
    u = np.asarray(t, dtype=float) / duration
    up = np.clip((u - 0.1) / 0.4, 0.0, 1.0)
    down = np.clip((u - 0.8) / 0.2, 0.0, 1.0)
    return peak * (up - down)


def write_synthetic_bag(
    path: str | os.PathLike[str],
    scene: Any,
    *,
    storage: str = "sqlite3",
    duration: float = 2.0,
    daq_rate: float = 1000.0,
    camera_rate: float = 60.0,
    load_cell_rate: float = 80.0,
    peak_torque: float | None = None,
    torque_noise: float = 0.0,
    load_noise: float = 0.0,
    angle_noise: float = 0.0,
    occlude: tuple[int, ...] = (),
    seed: int = 0,
    topics: tuple[str, ...] | None = None,
) -> SyntheticTruth:
    """Write a synthetic bag of the load-cell experiment for ``scene`` (module docstring).

    Args:
        path: bag directory to create (must not exist).
        scene: a frem/scene.py Scene (chain, loads, contacts, motor_torque).
        storage: "sqlite3" or "mcap".
        duration, daq_rate, camera_rate, load_cell_rate: timing [s], [Hz].
        peak_torque: torque of the hold [N m] (default: the scene's motor torque).
        torque_noise, load_noise, angle_noise: 1-sigma Gaussian noise on the written torque [N m],
            load-cell force [N] and tracked angles [rad].
        occlude: 1-based joints whose tracked angle is written as NaN (not measured).
        topics: subset of the topics to write (default all four).
    """
    plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}.get(storage)
    if plugin is None:
        raise ReplayError(f"unknown storage {storage!r}")
    rng = np.random.default_rng(seed)
    peak = float(scene.motor_torque if peak_torque is None else peak_torque)
    problem = StaticProblem(
        scene.chain,
        [*[ld for ld in scene.loads if not isinstance(ld, MotorTorque)], *scene.contacts],
        **getattr(scene, "solver", {}),
    )
    n = scene.chain.n
    store = suite_typestore()
    all_topics = (
        "/finray/daq",
        "/finray/motor/joint_states",
        "/finray/load_cell/wrench",
        "/finray/tracker/joint_states",
    )
    topics = all_topics if topics is None else tuple(topics)

    def solve(tau: float, warm: EquilibriumResult | None = None) -> EquilibriumResult:
        res = problem.solve(tau, warm_start=warm) if warm is not None else problem.solve(tau)
        if not res.success:
            res = problem.solve(tau)
        if not res.success:
            raise ReplayError(
                f"synthetic truth: static solve failed at torque {tau}: {res.message}"
            )
        return res

    S = int(round(duration * daq_rate)) + 1
    t_rel = np.arange(S) / daq_rate
    t_ns = _T0_NS + np.round(t_rel * 1e9).astype(np.int64)
    tau = torque_profile(t_rel, peak, duration)
    theta = np.zeros((S, n))
    force = np.zeros(S)
    res = None
    for i in range(S):
        res = solve(float(tau[i]), res)
        theta[i] = res.theta
        force[i] = float(res.multipliers.sum()) if res.multipliers.size else 0.0
    # HX711: a new conversion every 1/load_cell_rate s
    conv = np.floor(t_rel * load_cell_rate)
    fresh = np.r_[True, conv[1:] != conv[:-1]]
    load = force + (rng.normal(0.0, load_noise, S) if load_noise > 0 else 0.0)
    tau_meas = tau + (rng.normal(0.0, torque_noise, S) if torque_noise > 0 else 0.0)

    F = int(math.floor(duration * camera_rate)) + 1
    f_rel = np.arange(F) / camera_rate + 0.5 / daq_rate  # frames between DAQ samples
    f_rel = f_rel[f_rel <= duration]
    f_ns = _T0_NS + np.round(f_rel * 1e9).astype(np.int64)
    f_tau = torque_profile(f_rel, peak, duration)
    f_theta = np.zeros((f_rel.size, n))
    res = None
    for i, tq in enumerate(f_tau):
        res = solve(float(tq), res)
        f_theta[i] = res.theta
    meas = f_theta + (rng.normal(0.0, angle_noise, f_theta.shape) if angle_noise > 0 else 0.0)
    for j in occlude:
        meas[:, j - 1] = np.nan
    sig = np.full(n, angle_noise if angle_noise > 0 else 1e-3)

    events: list[tuple[int, str, dict[str, Any]]] = []
    for i in range(S):
        hdr = {"stamp": stamp_fields(int(t_ns[i])), "frame_id": "finray_motor"}
        if "/finray/daq" in topics:
            events.append(
                (
                    int(t_ns[i]),
                    "/finray/daq",
                    {
                        "header": hdr,
                        "seq": i,
                        "device_time_us": int(round(t_rel[i] * 1e6)),
                        "current": tau_meas[i] / 0.5,
                        "bus_voltage": 12.0,
                        "motor_torque": float(tau_meas[i]),
                        "load_cell_raw": int(round(load[i] * 1e4)),
                        "load_cell_force": float(load[i]) if fresh[i] else 0.0,
                        "load_cell_fresh": bool(fresh[i]),
                        "encoder_counts": int(round(theta[i, 0] / (2 * math.pi) * 4096)),
                        "encoder_angle": float(theta[i, 0]),
                        "motor_command": float(tau[i] / 1.0),
                        "status": 0,
                    },
                )
            )
        if "/finray/motor/joint_states" in topics:
            events.append(
                (
                    int(t_ns[i]),
                    "/finray/motor/joint_states",
                    {
                        "header": hdr,
                        "name": ["motor"],
                        "position": [float(theta[i, 0])],
                        "velocity": [],
                        "effort": [float(tau_meas[i])],
                    },
                )
            )
        if fresh[i] and "/finray/load_cell/wrench" in topics:
            events.append(
                (
                    int(t_ns[i]),
                    "/finray/load_cell/wrench",
                    {
                        "header": {
                            "stamp": stamp_fields(int(t_ns[i])),
                            "frame_id": "finray_load_cell",
                        },
                        "wrench": {"force": {"x": 0.0, "y": 0.0, "z": float(load[i])}},
                    },
                )
            )
    if "/finray/tracker/joint_states" in topics:
        for i in range(f_rel.size):
            events.append(
                (
                    int(f_ns[i]),
                    "/finray/tracker/joint_states",
                    {
                        "header": {"stamp": stamp_fields(int(f_ns[i])), "frame_id": "finray_base"},
                        "name": joint_names(n),
                        "position": [float(v) for v in meas[i]],
                        "velocity": [],
                        "effort": [
                            float(v) if np.isfinite(meas[i, j]) else math.inf
                            for j, v in enumerate(sig)
                        ],
                    },
                )
            )
    events.sort(key=lambda e: e[0])
    types = {
        "/finray/daq": "finray_interfaces/msg/DaqSample",
        "/finray/motor/joint_states": "sensor_msgs/msg/JointState",
        "/finray/load_cell/wrench": "geometry_msgs/msg/WrenchStamped",
        "/finray/tracker/joint_states": "sensor_msgs/msg/JointState",
    }
    with Writer(Path(path), version=9, storage_plugin=plugin) as writer:
        conns = {t: writer.add_connection(t, types[t], typestore=store) for t in topics}
        for stamp, topic, fields in events:
            msg = to_rosbags(store, types[topic], fields)
            writer.write(
                conns[topic], stamp + 200_000, bytes(store.serialize_cdr(msg, types[topic]))
            )
    return SyntheticTruth(t_ns, tau, force, theta, t_ns[fresh], load[fresh], f_ns, f_theta, meas)
