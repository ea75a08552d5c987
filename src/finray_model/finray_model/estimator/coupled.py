"""What the estimator does with a coupled joint stiffness K and motor vector b (no rclpy).

A coupled chain (docs/frem_coupled.md) runs only the sensorless quasi-static estimate, through
:meth:`~finray_model.frem.statics.StaticProblem.solve` sample by sample: the compiled single-sample
and batch kernels, the fused Gauss-Newton and the dynamic models take diag(k) with the motor on
joint 1.  :func:`check_coupled` refuses the configurations that would need them and says how the
others run (the force uncertainty's d lam / d tau with dR/dtau = -b is
:func:`.kernels.motor_torque_sensitivity`).  See docs/frem_coupled.md ("The estimator").
"""

from __future__ import annotations

from .config import EstimatorConfig
from .errors import EstimatorError

__all__ = ["check_coupled"]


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
