"""
The ``controller/state`` record of one controller step (:class:`scp_ros.layouts.ControllerState`).

Built here for the ``mpc_controller`` node (which publishes it) and the offline runner (which
logs it), so both carry the same fields from the same source.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from .controller import STATUS_CODES
from ..layouts import ControllerState

if TYPE_CHECKING:
    from .controller import JointController, StepResult

NAN = float('nan')


def _estimates(controller: JointController | None) -> dict[str, float]:
    """Return the kappa estimate and prediction flag the state carries (nan without one)."""
    if controller is None:
        return {'kappa': NAN, 'kappa_std': NAN, 'kappa_excited': NAN, 'predicting': NAN}
    e = controller.kappa_estimator
    return {'kappa': float(controller.kappa), 'kappa_std': float(e.std),
            'kappa_excited': float(e.excited), 'predicting': float(controller.predicting)}


def step_state(t: float, result: StepResult, controller: JointController) -> ControllerState:
    """Return the state of the step at sample time ``t`` [s] that gave ``result``."""
    return ControllerState(
        t=float(t), theta_ref=float(result.theta_reference),
        T_sum_target=float(result.temperature_sum_target),
        stiffness_cmd=float(result.stiffness_command), power_1=float(result.power[0]),
        power_2=float(result.power[1]), solve_time=float(result.solve_time_s),
        status_code=float(STATUS_CODES[result.status]), **_estimates(controller))


def zero_heating_state(t: float, controller: JointController | None) -> ControllerState:
    """Return the state of a zero-heating command at ``t`` [s] (no step: references nan)."""
    return ControllerState(
        t=float(t), theta_ref=NAN, T_sum_target=NAN, stiffness_cmd=NAN, power_1=0.0,
        power_2=0.0, solve_time=0.0, status_code=float(STATUS_CODES['invalid_input']),
        **_estimates(controller))
