"""
What the physics allows the controller's estimators to show, per sample.

The TDE's one-step estimate ``d = x_k - A_d x_{k-1} - B_d u_{k-1}`` (eq. 11) and the temperature
observer's estimate are only ever used as corrections of a model that is right to some tens of
percent. An estimate far outside what any plausible rig can produce comes from data that does
not belong together (two sources on one topic, a restarted device clock, a glitching sensor) or
from the estimators feeding each other; held over the horizon it would drive the MPC anywhere
(seen: a TDE estimate of 3.7e128). The bounds below are generous (a healthy run stays more than
ten times inside them, see docs/graph.md) so that they only ever catch the impossible.

Thermal (per bundle, degC per sample). Over one sample a bundle can warm by at most the energy
of full power, ``b P_max`` (``b = B_d[2, 0]``, about ``Ts / C_th``), and cool by at most
``(1 - a) dT_span`` (``a = A_d[2, 2]``) with ``dT_span = 2 (T_max - T_amb)``, a rise no intact
bundle reaches. The model predicts a change inside the same interval, so the true change minus
the predicted one is at most ``b P_max + (1 - a) dT_span``; ``PHYSICS_FACTOR`` (2) covers a rig
whose C_th, lambda and R are off the model by up to 50 %, and ``4 tol`` (``tol`` =
``mpc.observer_reading_tolerance``, the reading noise the controller allows for) the IR noise on
the two readings the difference is made of.

Mechanical (theta [rad], thetadot [rad/s] per sample). A torque ``tau`` acting on the joint over
one sample (zero-order hold) moves the state by ``B_tau tau``, ``B_tau`` the discretised torque
column ``[0, 1/J]``. The largest torque the bundles themselves can exert is
``tau_act = c r dT_max``; a load the joint is meant to hold, plus the model's share of errors in
k, b and c and the velocity estimate's noise, is taken as at most ``LOAD_FACTOR`` (5) times
that. Bound: ``|B_tau| LOAD_FACTOR tau_act``.

Observer (degC, estimate minus reading). The observer's error obeys
``e_k = (1 - g)(a e_{k-1} + w_k)`` with ``w`` the per-sample prediction error, at most the
thermal bound ``W`` above; so ``|e| <= (1 - g) W / g``, plus ``tol`` for the reading's own
noise. With gain 1 the estimate is the reading.
"""
from __future__ import annotations

import numpy as np

from . import model as mdl

PHYSICS_FACTOR = 2.0   # rig vs model (C_th, lambda, R off by up to 50 %)
LOAD_FACTOR = 5.0      # plausible load torque / largest actuation torque


def thermal_step_bound(dm: mdl.DiscreteModel, reading_tolerance: float) -> float:
    """Largest |TDE thermal estimate| [degC per sample] a plausible bundle can show."""
    m = dm.params
    a, b = float(dm.A[2, 2]), float(dm.B[2, 0])
    span = 2.0 * (m.T_max - m.T_amb)
    return PHYSICS_FACTOR * (b * mdl.max_power(m) + (1.0 - a) * span) + 4.0 * reading_tolerance


def torque_column(dm: mdl.DiscreteModel) -> np.ndarray:
    """ZOH response of the state to a unit torque [N m] held over one sample."""
    m = dm.params
    A, _ = mdl.continuous_matrices(m)
    B_tau = np.zeros((mdl.N_STATE, 1))
    B_tau[1, 0] = 1.0 / m.J
    return mdl.zoh(A, B_tau, dm.Ts)[1][:, 0]


def tde_bounds(dm: mdl.DiscreteModel, reading_tolerance: float) -> np.ndarray:
    """Per-state bound on the TDE's one-step estimate ``[theta, thetadot, dT1, dT2]``."""
    m = dm.params
    tau = LOAD_FACTOR * m.c * m.r * mdl.max_temperature_rise(m)
    mech = np.abs(torque_column(dm)[:2]) * tau
    thermal = thermal_step_bound(dm, reading_tolerance)
    return np.array([mech[0], mech[1], thermal, thermal])


def observer_bound(dm: mdl.DiscreteModel, gain: float, reading_tolerance: float) -> float:
    """Largest |observer estimate - reading| [degC] a healthy observer with ``gain`` shows."""
    return (1.0 - gain) / gain * thermal_step_bound(dm, reading_tolerance) + reading_tolerance
