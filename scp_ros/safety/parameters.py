"""
The safety layer's own parameters (``safety.*``) and the relations between them.

The layer's limits and thermal model are its own copy, not ``model.*``: :func:`check_values`
(called from the config loader's cross-check for every node) enforces what single ranges cannot
express and holds ``model.*`` to ``safety.*`` within ``safety.cross_check_tolerance``, naming the
parameter that is off.
"""
from __future__ import annotations

from typing import Any, Mapping

from ..config.spec import ParamError, Spec

SAFETY = [
    # protected limits: the layer's own copy, cross-checked against model.* at start-up
    Spec('safety.R', float, 3.4, "electrical resistance of one bundle (the layer's own value)",
         'ohm', 1e-3, 1e4),
    Spec('safety.V_supply', float, 30.0, 'supply voltage switched by the PWM stage', 'V',
         1e-3, 1e4),
    Spec('safety.P_max', float, 75.0, 'hardware power limit per bundle', 'W', 1e-3, 1e5),
    Spec('safety.T_max', float, 80.0, 'maximum temperature of a bundle: the thermal cap holds the '
         'readings below it and the bound holds the true bundle below it', 'degC', 0.0, 400.0),
    Spec('safety.C_th', float, 7.81, "thermal mass of one bundle (the layer's thermal model)",
         'J/degC', 1e-3, 1e5),
    Spec('safety.lambda', float, 0.651, "heat conductivity to ambient (the layer's thermal model)",
         'W/degC', 1e-4, 1e3),
    Spec('safety.T_amb', float, 25.0, "ambient temperature of the layer's thermal model", 'degC',
         -50.0, 100.0),
    Spec('safety.cross_check_tolerance', float, 0.1,
         'start-up check: model.R, V_supply, P_max, C_th, lambda may differ from safety.* by at '
         'most this fraction (model.T_max must not exceed safety.T_max, model.T_amb within '
         'safety.T_amb_tolerance)', '', 0.0, 1.0),
    Spec('safety.T_amb_tolerance', float, 5.0,
         'the room is within this of safety.T_amb: |model.T_amb - safety.T_amb| at most this at '
         'start-up, a reading further below it is a sensor fault', 'degC', 0.0, 100.0),
    Spec('safety.duty_max', float, 1.0,
         'upper bound of the duty sent to the device; the effective bound is the smaller of this '
         'and safety.P_max safety.R / safety.V_supply^2', '', 0.0, 1.0),
    Spec('safety.T_cutoff', float, 80.0,
         'hard cut-off: the mean of the last 3 readings of a bundle above this turns it off, '
         'latched until ~/reset (at most safety.T_max)', 'degC', -50.0, 400.0),
    Spec('safety.T_reset', float, 70.0,
         'a reset is refused while a bundle reads at or above this', 'degC', -50.0, 400.0),
    Spec('safety.probation', float, 30.0,
         'after a reset of a sensor fault, the bundle is heated only as far as the power let '
         'through alone proves safe (the tolerance box from the first trusted reading on) until '
         'it has been heated this long without a new fault', 's', 0.0, 3600.0),
    Spec('safety.T_min_plausible', float, 5.0,
         'a reading below this is a sensor fault (zero heating), not a cold bundle', 'degC',
         -50.0, 100.0),
    Spec('safety.command_timeout', float, 0.25,
         'no valid pwm_cmd for this long -> zero heating', 's', 1e-3, 60.0),
    Spec('safety.sensor_timeout', float, 0.25,
         'no valid temperatures for this long -> zero heating', 's', 1e-3, 60.0),
    Spec('safety.thermal_margin', float, 1.0,
         'the thermal cap holds the modelled next-sample temperature this far below safety.T_max',
         'degC', 0.0, 100.0),
    Spec('safety.sensor_lag', float, 0.1,
         'typical first-order lag of the temperature sensors: the bound on a suspect reading and '
         'the identified ceiling correct their anchor reading for it (the thermal cap takes '
         'safety.sensor_lag_max)', 's', 0.0, 100.0),
    Spec('safety.output_edge', float, 0.2,
         'on the wall clock the bridge holds the output of a command arriving within this '
         'fraction of the sample period of the next expected sample until that sample (once one '
         'is held, from twice this before it; sent at most three times this later if the sample '
         'is late): sent then, it could reach a device that takes the newest duty at its tick on '
         'either side of it, and the energy the layer counts would not be what the device took '
         '(0: never held)', '', 0.0, 0.4),
    Spec('safety.warning_period', float, 2.0,
         'the same kind of warning is reported at most once per this period', 's', 0.0, 3600.0),
    # plausibility monitor (scp_ros/safety/plausibility.py)
    Spec('safety.plausibility_check', bool, True,
         "hold the readings against the layer's own model (false only to bench-test the other "
         'protections: every finite reading is then trusted, reported as WARN)'),
    Spec('safety.model_tolerance', float, 0.2,
         'the true C_th, lambda and R of a healthy bundle are within this fraction of safety.*',
         '', 0.0, 0.9),
    Spec('safety.convection_beta', float, 0.003,
         'extra convective cooling a healthy bundle may have: lambda (1 + tol)(1 + beta dT)',
         '1/degC', 0.0, 1.0),
    Spec('safety.ir_noise', float, 0.25,
         'largest IR noise sigma of a healthy sensor (0: noise-free sensors, the stuck check is '
         'off)', 'degC', 0.0, 10.0),
    Spec('safety.noise_k', float, 4.0, 'noise allowance of the envelope check, in sigmas', '',
         1.0, 20.0),
    Spec('safety.sensor_lag_max', float, 0.3,
         'slowest lag of a healthy IR sensor: the thermal cap adds the lead of the truth over a '
         'reading lagging this much, a reading lagging more is a fault (at least '
         'safety.sensor_lag)', 's', 0.0, 100.0),
    Spec('safety.envelope_window', float, 5.0, 'age of the oldest envelope anchor', 's',
         0.04, 600.0),
    Spec('safety.anchor_spacing', float, 0.2, 'time between envelope anchors', 's', 0.001, 60.0),
    Spec('safety.stuck_samples', int, 8,
         'a reading unchanged (within safety.stuck_band) over this many samples while heating or '
         'away from ambient is stuck', '', 3, 10000),
    Spec('safety.stuck_band', float, 0.005, 'spread that counts as unchanged', 'degC', 0.0, 10.0),
    Spec('safety.idle_band', float, 2.0,
         'a constant reading at zero power within this of safety.T_amb is an idle rig, not stuck',
         'degC', 0.0, 100.0),
    Spec('safety.bound_samples', int, 6,
         'the bound on the true temperature starts from the reading this many samples old (at '
         'least safety.stuck_samples - 2, so a frozen reading is caught before it is used)', '',
         1, 1000),
    Spec('safety.ceiling_window', float, 5.0,
         "once a bundle's steady gain is identified, the power is also limited so that every "
         'rig with that gain, from each reading up to this old, stays at or below '
         'safety.T_max + safety.bound_overshoot (0: off)', 's', 0.0, 600.0),
    Spec('safety.bound_overshoot', float, 0.5,
         'the highest temperature a rig in the tolerance box can reach is held at or below '
         'safety.T_max + this', 'degC', 0.0, 50.0),
    Spec('safety.angle_gain_tolerance', float, 0.2,
         'angle check: model.c, model.k and model.kappa are known to within this fraction', '',
         0.0, 0.9),
    Spec('safety.bundle_mismatch', float, 0.1,
         "angle check: the c of one bundle may differ from the other's by this fraction", '',
         0.0, 1.0),
    Spec('safety.angle_tolerance', float, 1.0,
         'angle check: change of load torque, encoder resolution and dynamics, as angle', 'deg',
         0.0, 180.0),
    Spec('safety.angle_window', float, 4.0, 'angle check: the change over this time is compared',
         's', 0.1, 600.0),
    Spec('safety.twin_tolerance', float, 0.3,
         'twin check: two bundles under the same power from about the same temperature rise alike '
         'to within this fraction (bundle mismatch of C_th and R)', '', 0.0, 10.0),
    Spec('safety.twin_min_rise', float, 2.0, 'twin check: rises compared from this size on',
         'degC',          0.0, 100.0),
    Spec('safety.angle_check', bool, True,
         'hold the encoder angle against the readings (needs the angle from the bridge)'),
]

# (safety name, model name): relative cross-check at start-up
CROSS_CHECKED = (('safety.R', 'model.R'), ('safety.V_supply', 'model.V_supply'),
                 ('safety.P_max', 'model.P_max'), ('safety.C_th', 'model.C_th'),
                 ('safety.lambda', 'model.lambda'))


def check_values(values: Mapping[str, Any], where: str = '') -> None:
    """
    Check the relations between safety parameters (and against model.*).

    These are what single ranges cannot express; each failure names the parameter. Called by
    params.cross_check for every node.
    """
    at = f' in {where}' if where else ''
    v = values
    if v['safety.T_cutoff'] > v['safety.T_max']:
        raise ParamError(f"parameter 'safety.T_cutoff'{at}: {v['safety.T_cutoff']} must be at "
                         f"most safety.T_max = {v['safety.T_max']}")
    if v['safety.T_reset'] >= v['safety.T_cutoff']:
        raise ParamError(f"parameter 'safety.T_reset'{at}: {v['safety.T_reset']} must be below "
                         f"safety.T_cutoff = {v['safety.T_cutoff']}")
    if v['safety.T_cutoff'] <= v['safety.T_amb']:
        raise ParamError(f"parameter 'safety.T_cutoff'{at}: {v['safety.T_cutoff']} must be above "
                         f"safety.T_amb = {v['safety.T_amb']}")
    if v['safety.bound_samples'] < v['safety.stuck_samples'] - 2:
        raise ParamError(f"parameter 'safety.bound_samples'{at}: {v['safety.bound_samples']} "
                         'must be at least safety.stuck_samples - 2 = '
                         f"{v['safety.stuck_samples'] - 2}")
    if v['safety.sensor_lag'] > v['safety.sensor_lag_max']:
        raise ParamError(f"parameter 'safety.sensor_lag'{at}: {v['safety.sensor_lag']} must be at "
                         f"most safety.sensor_lag_max = {v['safety.sensor_lag_max']}")
    tol = v['safety.cross_check_tolerance']
    for mine, theirs in CROSS_CHECKED:
        if theirs in v and abs(v[theirs] - v[mine]) > tol * abs(v[mine]):
            raise ParamError(f"parameter '{theirs}'{at}: {v[theirs]:g} disagrees with the safety "
                             f"layer's {mine} = {v[mine]:g} by more than "
                             f'safety.cross_check_tolerance = {tol:g} '
                             '(a typo? the safety layer keeps its own copy of the limits)')
    if 'model.T_max' in v and v['model.T_max'] > v['safety.T_max']:
        raise ParamError(f"parameter 'model.T_max'{at}: {v['model.T_max']:g} is above the safety "
                         f"layer's safety.T_max = {v['safety.T_max']:g}")
    if ('model.T_amb' in v
            and abs(v['model.T_amb'] - v['safety.T_amb']) > v['safety.T_amb_tolerance']):
        raise ParamError(f"parameter 'model.T_amb'{at}: {v['model.T_amb']:g} disagrees with "
                         f"safety.T_amb = {v['safety.T_amb']:g} by more than "
                         f"safety.T_amb_tolerance = {v['safety.T_amb_tolerance']:g} degC")
