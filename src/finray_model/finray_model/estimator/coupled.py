"""What the estimator does with a coupled joint stiffness K and motor vector b (no rclpy).

A coupled chain (docs/frem_coupled.md) runs only the sensorless quasi-static estimate, through
:meth:`~finray_model.frem.statics.StaticProblem.solve` sample by sample: the compiled single-sample
and batch kernels, the fused Gauss-Newton and the dynamic models take diag(k) with the motor on
joint 1.  :func:`check_coupled` refuses the configurations that would need them and says how the
others run; :func:`coupled_torque_sensitivity` is the force uncertainty's d lam / d tau with
dR/dtau = -b.  See docs/frem_coupled.md ("The estimator").
"""

from __future__ import annotations

import numpy as np

from finray_model.frem.compiled import compiled

from .config import EstimatorConfig
from .errors import EstimatorError
from .kernels import solve_small

__all__ = ["check_coupled", "coupled_torque_sensitivity"]


def check_coupled(config: EstimatorConfig) -> str:
    """The note on how an estimator of a coupled chain runs with ``config``.

    Raises:
        EstimatorError: a dynamic fidelity or mode ``fused`` (neither takes K).
    """
    if config.fidelity != "quasi_static":
        raise EstimatorError(
            f"fidelity {config.fidelity} takes the paper's diagonal joint stiffness with the "
            "motor on joint 1; this chain has a coupled stiffness_matrix or motor_vector "
            "(docs/frem_coupled.md): use fidelity quasi_static"
        )
    if config.mode == "fused":
        raise EstimatorError(
            "mode fused takes the paper's diagonal joint stiffness; this chain has a coupled "
            "stiffness_matrix or motor_vector (docs/frem_coupled.md): use mode sensorless or auto"
        )
    note = (
        "coupled joint stiffness: sensorless quasi-static estimate through StaticProblem.solve "
        "per sample (the compiled kernels take diag(k))"
    )
    if config.mode == "auto":
        note += "; mode auto estimates sensorless only (tracker frames are not fused)"
    return note


@compiled
def coupled_torque_sensitivity(
    tangent: np.ndarray, gradients: np.ndarray, active: np.ndarray, motor_vector: np.ndarray
) -> np.ndarray:
    """|d lam_c / d tau| for every contact (0 for open ones) of a coupled chain.

    Differentiating R = K theta - tau b - Q - G^T lam = 0 and the closed gaps g_c = 0 gives
    [T, -G_a^T; G_a, 0] [dtheta; dlam] = [b; 0] (:func:`.kernels.torque_sensitivity` solves it
    with b = e_1).  Joints whose tangent row and column and gradient column are empty (a free
    hinge with no distal load) are left out; NaN when the system is singular.
    """
    n = tangent.shape[0]
    nc = gradients.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    for j in range(n):
        for i in range(n):
            if tangent[j, i] != 0.0 or tangent[i, j] != 0.0:
                keep[j] = True
        for c in range(nc):
            if active[c] and gradients[c, j] != 0.0:
                keep[j] = True
    idx = np.flatnonzero(keep)
    cidx = np.flatnonzero(active)
    m = idx.size
    A = np.zeros((m + cidx.size, m + cidx.size))
    rhs = np.zeros(m + cidx.size)
    for a in range(m):
        for bb in range(m):
            A[a, bb] = tangent[idx[a], idx[bb]]
        for k in range(cidx.size):
            A[a, m + k] = -gradients[cidx[k], idx[a]]
            A[m + k, a] = gradients[cidx[k], idx[a]]
        rhs[a] = motor_vector[idx[a]]
    out = np.zeros(nc)
    x, ok = solve_small(A, rhs)
    if not ok:
        out[:] = np.nan
        return out
    for k in range(cidx.size):
        out[cidx[k]] = abs(x[m + k])
    return out
