"""
The controller's figures for a status report (the ``mpc_controller`` node's /diagnostics).

Solver, fallbacks, estimator resets, the kappa estimate with the params-file line that keeps it
for the next run, and the scalar-setpoint prediction; plain values, formatted for a key/value
report.
"""
from __future__ import annotations

from typing import Any, TYPE_CHECKING

if TYPE_CHECKING:
    from .controller import JointController


def status_values(c: JointController | None) -> dict[str, Any]:
    """Return the figures of controller ``c`` (None: not built yet) by name."""
    if c is None:
        return {'solver': '', 'fallback_count': 0, 'tde_resets': 0, 'observer_resets': 0}
    e = c.kappa_estimator
    return {'solver': c.solver, 'fallback_count': c.fallback_count, 'tde_resets': c.tde_resets,
            'observer_resets': c.observer_resets,
            'kappa_estimation': bool(c.values['mpc.kappa_estimation']),
            'kappa': f'{c.kappa:.4f}', 'kappa_fit': f'{e.fit:.4f}', 'kappa_std': f'{e.std:.4f}',
            'kappa_excited': e.excited, 'kappa_at_bound': e.at_bound,
            'kappa_keep': f'model.kappa: {c.kappa:.4f}  (in the params file for the next run)',
            'reference_prediction': c.predicting, 'reference_steps': c.predictor.steps}
