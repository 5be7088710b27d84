"""Safety layer (no ROS, no I/O): the one place between ``pwm_cmd`` and the device that keeps
the muscles safe whatever is commanded.

Per output, in this order, each bundle's duty is

1. zero before the first valid command and the first valid temperatures, on command timeout,
   on sensor timeout and while a measured temperature is not trusted (not finite, or below
   ``safety.T_min_plausible``: a failed sensor must not read as a cold bundle);
2. the commanded duty clamped to ``[0, duty_max]`` (with a throttled warning), where
   ``duty_max = min(safety.duty_max, model.P_max model.R / model.V_supply^2)``;
3. zero while that bundle's hard cut-off is tripped (measured above ``safety.T_cutoff``, held
   until the reading is back below ``safety.T_reset``);
4. at most the thermal cap: the largest duty that keeps the bundle, started from the newest
   measured temperature corrected for the sensor lag, at or below ``model.T_max - safety.thermal_margin`` after one sample.

The thermal cap uses the layer's own copy of the bundle model ``C_th dT' = P - lambda dT`` with
the power held over the sample, stepped *exactly*:
``dT_{k+1} = a dT_k + (1 - a) P / lambda`` with ``a = exp(-lambda Ts / C_th)``, so
``P_cap = lambda (dT_lim - a dT_k) / (1 - a)``. The paper's eq. 10 is the forward-Euler version
``P_cap = C_th (T_lim - T_k) / Ts + lambda (T_k - T_amb)``; for the model it is slightly
conservative, the exact step reaches the limit and no further. A lagging sensor (IR, first-order
lag ``safety.sensor_lag``) reads low while a bundle heats, by about lag x heating rate; the cap
starts from ``T_meas + lag max(0, (P_last - lambda dT_meas) / C_th)`` with ``P_last`` the power
it let through for the last sample (deterministic: no derivative of a noisy reading). The
margin covers the rest (noise, bundle mismatch).

Times ``now`` are seconds on whatever clock the caller uses (sim time in lockstep).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from .params import ParamError, Spec, defaults, register

SAFETY = [
    Spec('safety.duty_max', float, 1.0,
         'upper bound of the duty sent to the device; the effective bound is the smaller of this '
         'and model.P_max model.R / model.V_supply^2', '', 0.0, 1.0),
    Spec('safety.T_cutoff', float, 85.0,
         'hard cut-off: a measured bundle temperature above this turns that bundle off', 'degC', -50.0, 400.0),
    Spec('safety.T_reset', float, 70.0,
         'a cut-off bundle may heat again once its measured temperature is below this', 'degC', -50.0, 400.0),
    Spec('safety.T_min_plausible', float, 5.0,
         'a reading below this is a sensor fault (zero heating), not a cold bundle', 'degC', -50.0, 100.0),
    Spec('safety.command_timeout', float, 0.25,
         'no valid pwm_cmd for this long -> zero heating', 's', 1e-3, 60.0),
    Spec('safety.sensor_timeout', float, 0.25,
         'no valid temperatures for this long -> zero heating', 's', 1e-3, 60.0),
    Spec('safety.thermal_margin', float, 1.0,
         'the thermal cap holds the modelled next-sample temperature this far below model.T_max',
         'degC', 0.0, 100.0),
    Spec('safety.sensor_lag', float, 0.1,
         'first-order lag of the temperature sensors; the thermal cap adds this times the modelled '
         'heating rate to each reading (0: readings taken as the true temperature)', 's', 0.0, 100.0),
    Spec('safety.warning_period', float, 2.0,
         'the same kind of warning is reported at most once per this period', 's', 0.0, 3600.0),
]
register(SAFETY)

OK, WARN, ERROR = 0, 1, 2

COUNTER_NAMES = (
    'commands_accepted', 'dropped_nonfinite', 'dropped_wrong_size', 'clamped', 'bad_temperature',
    'thermal_cap_1', 'thermal_cap_2',
    'trip_command_timeout', 'trip_sensor_timeout', 'trip_cutoff_1', 'trip_cutoff_2',
)


def check_values(values: Mapping[str, Any], where: str = '') -> None:
    """Relations between safety parameters that single ranges cannot express."""
    at = f' in {where}' if where else ''
    if values['safety.T_reset'] >= values['safety.T_cutoff']:
        raise ParamError(f"parameter 'safety.T_reset'{at}: {values['safety.T_reset']} must be below "
                         f"safety.T_cutoff = {values['safety.T_cutoff']}")
    if values['safety.T_cutoff'] <= values['model.T_amb']:
        raise ParamError(f"parameter 'safety.T_cutoff'{at}: {values['safety.T_cutoff']} must be above "
                         f"model.T_amb = {values['model.T_amb']}")


class SafetyLayer:
    """Turns untrusted duty commands and measured temperatures into the duties to send now."""

    def __init__(self, values: Mapping[str, Any]):
        v = {**defaults(['', 'model', 'safety']), **values}
        check_values(v, 'SafetyLayer')
        self.Ts = 1.0 / v['sample_rate']
        R, V, C, lam = v['model.R'], v['model.V_supply'], v['model.C_th'], v['model.lambda']
        self.power_per_duty = V * V / R  # W at duty 1
        self.duty_max = min(v['safety.duty_max'], v['model.P_max'] / self.power_per_duty)
        self.T_amb = v['model.T_amb']
        self.T_limit = v['model.T_max'] - v['safety.thermal_margin']
        self.T_cutoff = v['safety.T_cutoff']
        self.T_reset = v['safety.T_reset']
        self.T_min_plausible = v['safety.T_min_plausible']
        self.command_timeout = v['safety.command_timeout']
        self.sensor_timeout = v['safety.sensor_timeout']
        self.warning_period = v['safety.warning_period']
        self.lam = lam
        self.C_th = C
        self.sensor_lag = v['safety.sensor_lag']
        self._last_output = [0.0, 0.0]
        self.a = math.exp(-lam * self.Ts / C)  # one-sample decay of dT
        self.counters = {name: 0 for name in COUNTER_NAMES}
        # two bundles as plain floats: this runs for every sample and command
        self._command = [0.0, 0.0]
        self._t_command: float | None = None
        self._temperatures = [math.nan, math.nan]
        self._t_temperatures: float | None = None
        self._cut = [False, False]
        self._timed_out = {'command': False, 'sensor': False}
        self._active: list[str] = ['waiting for the first command and temperatures']
        self._level = WARN
        self._warnings: list[str] = []
        self._last_warned: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    # -- inputs -----------------------------------------------------------------------------
    def command(self, data: Sequence[float], now: float) -> str | None:
        """A ``pwm_cmd`` payload at ``now`` [s]; None if accepted, else why it was dropped."""
        try:
            values = [float(x) for x in data]
        except (TypeError, ValueError):
            values = None
        if values is None or len(values) != 2:
            self.counters['dropped_wrong_size'] += 1
            size = 'not a sequence of numbers' if values is None else f'{len(values)} values'
            error = f'pwm_cmd dropped: {size}, expected 2 duties [duty_1, duty_2]'
            self._warn('dropped_wrong_size', error, now)
            return error
        if not (math.isfinite(values[0]) and math.isfinite(values[1])):
            self.counters['dropped_nonfinite'] += 1
            error = f'pwm_cmd dropped: non-finite duty {values}'
            self._warn('dropped_nonfinite', error, now)
            return error
        self.counters['commands_accepted'] += 1
        clamped = [min(max(x, 0.0), self.duty_max) for x in values]
        if clamped != values:
            self.counters['clamped'] += 1
            self._warn('clamped', f'pwm_cmd {values} clamped to [0, {self.duty_max:.4g}] '
                                  f'-> {clamped}', now)
        self._command = clamped
        self._t_command = now
        return None

    def observe(self, T1: float, T2: float, now: float) -> None:
        """Newest measured bundle temperatures [degC absolute] at ``now`` [s]."""
        T = [float(T1), float(T2)]
        trusted = [math.isfinite(x) and x >= self.T_min_plausible for x in T]
        if not (trusted[0] and trusted[1]):
            self.counters['bad_temperature'] += 1
            self._warn('bad_temperature', f'temperature reading {T} not finite or below '
                                          f'{self.T_min_plausible:g} degC (sensor fault?): zero heating', now)
            T = [x if ok else math.nan for x, ok in zip(T, trusted)]
        self._temperatures = T
        self._t_temperatures = now
        for i in range(2):
            if not math.isfinite(T[i]):
                continue
            if not self._cut[i] and T[i] > self.T_cutoff:
                self._cut[i] = True
                self.counters[f'trip_cutoff_{i + 1}'] += 1
                self._warn(f'cutoff_{i + 1}', f'bundle {i + 1} at {T[i]:.2f} degC is above the cut-off '
                                              f'{self.T_cutoff:g} degC: off until below {self.T_reset:g} degC', now)
            elif self._cut[i] and T[i] < self.T_reset:
                self._cut[i] = False
                self._warn(f'reset_{i + 1}', f'bundle {i + 1} back below {self.T_reset:g} degC: cut-off released', now)

    # -- output -----------------------------------------------------------------------------
    def thermal_cap(self, T_measured: float, last_duty: float = 0.0) -> float:
        """Largest duty that keeps the model bundle at or below the limit after one sample,
        from a reading ``T_measured`` [degC] taken while ``last_duty`` was applied."""
        dT = T_measured - self.T_amb
        heating_rate = (last_duty * self.power_per_duty - self.lam * dT) / self.C_th
        dT += self.sensor_lag * max(heating_rate, 0.0)
        p_cap = self.lam * ((self.T_limit - self.T_amb) - self.a * dT) / (1.0 - self.a)
        return min(max(p_cap / self.power_per_duty, 0.0), self.duty_max)

    def output(self, now: float) -> np.ndarray:
        """Duties [0, duty_max] to send to the device now."""
        active: list[str] = []
        level = OK
        command_stale = self._stale(self._t_command, self.command_timeout, now)
        sensor_stale = self._stale(self._t_temperatures, self.sensor_timeout, now)
        self._edge('command', command_stale and self._t_command is not None, now,
                   f'no valid pwm_cmd for more than {self.command_timeout:g} s: zero heating')
        self._edge('sensor', sensor_stale and self._t_temperatures is not None, now,
                   f'no temperatures for more than {self.sensor_timeout:g} s: zero heating')
        duty = [0.0, 0.0]
        if self._t_command is None or self._t_temperatures is None:
            active.append('waiting for the first command and temperatures')
            level = WARN
        if self._t_command is not None and command_stale:
            active.append('command timeout')
            level = max(level, WARN)
        if self._t_temperatures is not None and sensor_stale:
            active.append('sensor timeout')
            level = ERROR
        T = self._temperatures
        if not (math.isfinite(T[0]) and math.isfinite(T[1])) and self._t_temperatures is not None:
            active.append('temperature reading not trusted')
            level = ERROR
        blocked = bool(active)  # both bundles off
        for i in range(2):
            if self._cut[i]:
                active.append(f'bundle {i + 1} cut off')
                level = ERROR
            elif not blocked:
                cap = self.thermal_cap(T[i], self._last_output[i])
                if self._command[i] > cap:
                    self.counters[f'thermal_cap_{i + 1}'] += 1
                duty[i] = min(self._command[i], cap)
        self._active = active
        self._level = level
        self._last_output = duty
        return np.array(duty)

    @property
    def active(self) -> tuple[str, ...]:
        """What limits the output after the last :meth:`output` (empty: the command passes,
        up to the thermal cap)."""
        return tuple(self._active)

    def status(self) -> tuple[int, str, dict]:
        """(0 ok / 1 warn / 2 error, what limits the output now, counters by reason)."""
        message = '; '.join(self._active) if self._active else 'ok'
        return self._level, message, dict(self.counters)

    def pop_warnings(self) -> list[str]:
        """Warning texts (throttled) since the last call."""
        out, self._warnings = self._warnings, []
        return out

    # -- helpers ----------------------------------------------------------------------------
    @staticmethod
    def _stale(t_last: float | None, timeout: float, now: float) -> bool:
        """True if nothing arrived yet, or the last arrival is older than ``timeout`` (or in the
        future by more than ``timeout``: a clock that jumped back is not trusted)."""
        return t_last is None or abs(now - t_last) > timeout

    def _edge(self, name: str, stale: bool, now: float, text: str) -> None:
        """Count a timeout trip once, when it begins."""
        if stale and not self._timed_out[name]:
            self.counters[f'trip_{name}_timeout'] += 1
            self._warn(f'{name}_timeout', text, now)
        self._timed_out[name] = stale

    def _warn(self, key: str, text: str, now: float) -> None:
        last = self._last_warned.get(key)
        if last is not None and 0.0 <= now - last < self.warning_period:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        n = self._suppressed.pop(key, 0)
        self._warnings.append(text + (f' ({n} similar suppressed)' if n else ''))
        self._last_warned[key] = now
