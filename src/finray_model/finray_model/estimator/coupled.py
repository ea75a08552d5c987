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

from .config import EstimatorConfig
from .errors import EstimatorError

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


def coupled_torque_sensitivity(
    tangent: np.ndarray, gradients: np.ndarray, active: np.ndarray, motor_vector: np.ndarray
) -> np.ndarray:
    """|d lam_c / d tau| for every contact (0 for open ones) of a coupled chain.

    Differentiating R = K theta - tau b - Q - G^T lam = 0 and the closed gaps g_c = 0 gives
    [T, -G_a^T; G_a, 0] [dtheta; dlam] = [b; 0] (kernels.torque_sensitivity with b = e_1).
    Joints whose tangent row and column and gradient column are empty (a free hinge with no
    distal load) are left out; NaN when the system is singular.
    """
    T = np.asarray(tangent, dtype=float)
    G = np.asarray(gradients, dtype=float)
    act = np.asarray(active, dtype=bool)
    b = np.asarray(motor_vector, dtype=float)
    Ga = G[act]
    keep = np.any(T != 0.0, axis=0) | np.any(T != 0.0, axis=1) | np.any(Ga != 0.0, axis=0)
    idx = np.flatnonzero(keep)
    m, na = idx.size, Ga.shape[0]
    A = np.zeros((m + na, m + na))
    A[:m, :m] = T[np.ix_(idx, idx)]
    A[:m, m:] = -Ga[:, idx].T
    A[m:, :m] = Ga[:, idx]
    rhs = np.zeros(m + na)
    rhs[:m] = b[idx]
    out = np.zeros(G.shape[0])
    try:
        x = np.linalg.solve(A, rhs)
    except np.linalg.LinAlgError:
        out[:] = np.nan
        return out
    out[np.flatnonzero(act)] = np.abs(x[m:])
    return out
