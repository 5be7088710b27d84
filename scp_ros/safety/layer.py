"""
Safety layer (no ROS, no I/O): keeps the muscles safe whatever is commanded.

It is the one place between ``pwm_cmd`` and the device. Its limits and thermal model are its own
``safety.*`` values (:mod:`scp_ros.safety.parameters`), cross-checked against ``model.*`` at
start-up (:func:`~scp_ros.safety.parameters.check_values`): a typo in the controller's model
cannot lift them.

Per output, in this order, each bundle's duty is

1. zero while disarmed (:meth:`SafetyLayer.arm`), while ``pwm_cmd`` has more than one publisher
   (:meth:`SafetyLayer.set_commanders`), before the first valid command and the first valid
   temperatures, on command timeout, on sensor timeout and while a measured temperature is not
   trusted (not finite, or below ``safety.T_min_plausible``: a failed sensor must not read as a
   cold bundle);
2. the commanded duty clamped to ``[0, duty_max]`` (with a throttled warning), where
   ``duty_max = min(safety.duty_max, safety.P_max safety.R / safety.V_supply^2)``;
3. zero while that bundle's cut-off (the mean of its last 3 readings above ``safety.T_cutoff``)
   or a sensor fault of the plausibility monitor (:mod:`scp_ros.safety.plausibility`) is latched,
   until :meth:`SafetyLayer.reset` (refused while the cause persists, and for a sensor fault
   while the bundle could still be at ``safety.T_reset`` by the power let through alone:
   :mod:`scp_ros.safety.power_bound`);
4. at most the thermal cap: the largest duty that keeps the bundle, started from the newest
   measured temperature corrected for the sensor lag, at or below
   ``safety.T_max - safety.thermal_margin`` after one sample;
5. while the newest reading looks like the first sample of a freeze or a fall, at most the
   bound from older readings (:meth:`SafetyLayer.bound_cap`);
6. once the monitor has identified that bundle's steady gain, at most the ceiling: the largest
   duty after which every rig with that gain, from each reading up to
   ``safety.ceiling_window`` old, stays at or below ``safety.T_max + safety.bound_overshoot``
   (:mod:`scp_ros.safety.identified_envelope`). A reading that starts to lag or drift cannot
   open more power than the evidence from before its onset allows;
7. on probation after a reset of a sensor fault (until ``safety.probation`` s of heating without
   a new one), at most the duty that keeps the power-only bound at or below
   ``safety.T_max - safety.thermal_margin``: a fault that persists is found again under power
   that cannot overheat the bundle.

The thermal cap uses the layer's own copy of the bundle model ``C_th dT' = P - lambda dT`` with
the power held over the sample, stepped *exactly*:
``dT_{k+1} = a dT_k + (1 - a) P / lambda`` with ``a = exp(-lambda Ts / C_th)``, so
``P_cap = lambda (dT_lim - a dT_k) / (1 - a)``. The paper's eq. 10 is the forward-Euler version
``P_cap = C_th (T_lim - T_k) / Ts + lambda (T_k - T_amb)``; for the model it is slightly
conservative, the exact step reaches the limit and no further. A lagging sensor reads low while a
bundle heats: behind a first-order lag ``tau`` the truth leads the reading by ``tau`` times its
rate low-passed with that lag. The cap starts from the reading plus that lead for the slowest
healthy sensor (``safety.sensor_lag_max``; a slower one is the monitor's to catch), with the
rate the highest a rig can have (:meth:`PlausibilityMonitor.rate_bound
<scp_ros.safety.plausibility.PlausibilityMonitor.rate_bound>`: the tolerance box, narrowed by the
identified heating coefficient and steady gain) under the power it let through, low-passed the
same way (deterministic: no derivative of a noisy reading). The margin covers the rest (noise,
one sample's model error).

Times ``now`` are seconds on whatever clock the caller uses (sim time in lockstep).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from .monitor_config import MonitorConfig
from .parameters import check_values, SAFETY
from .plausibility import PlausibilityMonitor
from .power_bound import PowerBound
from ..config.spec import COMMON, defaults_of

OK, WARN, ERROR = 0, 1, 2
# the level of each kind of message that is not an ERROR (see SafetyLayer.pop_messages)
MESSAGE_LEVELS = {'clamped': WARN, 'arm': OK, 'reset': OK}

COUNTER_NAMES = (
    'commands_accepted', 'dropped_nonfinite', 'dropped_wrong_size', 'clamped', 'bad_temperature',
    'thermal_cap_1', 'thermal_cap_2', 'bound_cap_1', 'bound_cap_2', 'ceiling_cap_1',
    'ceiling_cap_2',
    'trip_command_timeout', 'trip_sensor_timeout', 'trip_cutoff_1', 'trip_cutoff_2',
    'trip_sensor_1', 'trip_sensor_2', 'trip_commanders', 'resets', 'resets_refused',
    'probation_cap_1', 'probation_cap_2',
)


class SafetyLayer:
    """Turns untrusted duty commands and measured temperatures into the duties to send now."""

    def __init__(self, values: Mapping[str, Any], armed: bool = True):
        v = {**defaults_of(COMMON + SAFETY), **values}
        check_values(v, 'SafetyLayer')
        self.Ts = 1.0 / v['sample_rate']
        R, V, C, lam = v['safety.R'], v['safety.V_supply'], v['safety.C_th'], v['safety.lambda']
        self.power_per_duty = V * V / R  # W at duty 1
        self.duty_max = min(v['safety.duty_max'], v['safety.P_max'] / self.power_per_duty)
        self.T_amb = v['safety.T_amb']
        self.T_max = v['safety.T_max']
        self.T_limit = self.T_max - v['safety.thermal_margin']
        self.T_bound = self.T_max + v['safety.bound_overshoot']
        self.T_cutoff = v['safety.T_cutoff']
        self.T_reset = v['safety.T_reset']
        self.T_min_plausible = v['safety.T_min_plausible']
        self.command_timeout = v['safety.command_timeout']
        self.sensor_timeout = v['safety.sensor_timeout']
        self.warning_period = v['safety.warning_period']
        self.lam = lam
        self.C_th = C
        lag_max = v['safety.sensor_lag_max']
        self.lag_max = lag_max
        # the powers let through, low-passed with the slowest healthy lag (the cap's lead), on
        # the time between outputs (the bridge may compute several per sample, or stall)
        self._lead_power = [0.0, 0.0]
        self._t_lead: float | None = None
        self.use_angle = v['safety.angle_check']
        self.monitor = PlausibilityMonitor(MonitorConfig.from_values(v))
        self.plausibility = v['safety.plausibility_check']
        self.power_bound = PowerBound(self.monitor.box)
        self.probation_time = v['safety.probation']
        self.probation = [0.0, 0.0]    # s of heating left on probation, per bundle
        self._last_output = [0.0, 0.0]
        self.a = math.exp(-lam * self.Ts / C)  # one-sample decay of dT
        self.counters = dict.fromkeys(COUNTER_NAMES, 0)
        # two bundles as plain floats: this runs for every sample and command
        self._command = [0.0, 0.0]
        self._t_command: float | None = None
        self._temperatures = [math.nan, math.nan]
        self._t_temperatures: float | None = None
        self._recent: list[list[float]] = [[], []]   # last 3 trusted readings, for the cut-off
        self._duty_range = [[0.0, 0.0], [0.0, 0.0]]  # min/max duty output since the last reading
        self._duty_time = [0.0, 0.0]                  # duty x s output since the last reading
        self._t_output: float | None = None           # when the last output was made
        # how close to the next reading an output could reach the device on either side of its
        # sample (at_sample_edge: the bridge holds a command's output to the sample then)
        self.edge = v['safety.output_edge'] * self.Ts
        self._unsure_samples = 0                      # samples whose least power is not known
        self._cut = [False, False]
        self._armed = bool(armed)
        self._commanders = 1
        self._timed_out = {'command': False, 'sensor': False}
        self._active: list[str] = ['waiting for the first command and temperatures']
        self._level = WARN
        self._warnings: list[tuple[int, str]] = []   # (level, text) since the last pop
        self._last_warned: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    # -- inputs -----------------------------------------------------------------------------
    def command(self, data: Sequence[float], now: float) -> str | None:
        """Take a ``pwm_cmd`` payload at ``now`` [s]; return None if accepted, else why dropped."""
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
            self._warn('clamped', 'pwm_cmd {} clamped to [0, {:.4g}] -> {}', now,
                       values, self.duty_max, clamped)
        self._command = clamped
        self._t_command = now
        return None

    def observe(self, T1: float, T2: float, now: float, theta: float | None = None) -> None:
        """
        Take the newest measured bundle temperatures [degC absolute] at ``now`` [s].

        ``theta`` is the encoder angle [rad] of the same sample if known (the plausibility
        monitor's angle check).
        """
        T = [float(T1), float(T2)]
        trusted = [math.isfinite(x) and x >= self.T_min_plausible for x in T]
        if not (trusted[0] and trusted[1]):
            self.counters['bad_temperature'] += 1
            self._warn('bad_temperature', f'temperature reading {T} not finite or below '
                                          f'{self.T_min_plausible:g} degC (sensor fault?): '
                                          'zero heating', now)
            T = [x if ok else math.nan for x, ok in zip(T, trusted)]
        dt = math.inf if self._t_temperatures is None else abs(now - self._t_temperatures)
        self._temperatures = T
        self._t_temperatures = now
        if 2.0 * self.Ts < dt < math.inf:
            # this node stalled: the device's watchdog may have held zero heating meanwhile, so
            # for the samples that covered the stall the least power is not known (zero)
            self._unsure_samples = int(dt / self.Ts) + 1
        ranges = self._duty_range
        mean = self._mean_powers(now, dt)
        self._step_power_bound(T, trusted, ranges, dt)
        if self.plausibility:
            if self.sensor_timeout < dt < math.inf:
                self.monitor.restart()   # this node stalled: the history no longer describes
            unsure = self._unsure_samples > 0
            ppd = self.power_per_duty
            powers = ((0.0 if unsure else ranges[0][0] * ppd, ranges[0][1] * ppd),
                      (0.0 if unsure else ranges[1][0] * ppd, ranges[1][1] * ppd))
            if theta is not None and not (self.use_angle and math.isfinite(theta)):
                theta = None
            if unsure:
                mean = None
            if not (trusted[0] and trusted[1]):
                if dt < math.inf:
                    self.monitor.skip(powers)   # its bounds go on without the reading
            else:
                for stopped, text in self.monitor.update(now, (T[0], T[1]), powers, theta,
                                                         mean):
                    for i in stopped:
                        self.counters[f'trip_sensor_{i + 1}'] += 1
                    self._warnings.append((ERROR, text + ': zero heating until ~/reset'))
        self._duty_range = [[d, d] for d in self._last_output]
        self._unsure_samples = max(0, self._unsure_samples - 1)
        for i in range(2):
            if not math.isfinite(T[i]):
                continue
            recent = self._recent[i]
            recent.append(T[i])
            if len(recent) > 3:
                del recent[0]
            mean = sum(recent) / len(recent)
            if not self._cut[i] and mean > self.T_cutoff:
                self._cut[i] = True
                self.counters[f'trip_cutoff_{i + 1}'] += 1
                self._warn(f'cutoff_{i + 1}', f'bundle {i + 1} at {mean:.2f} degC (mean of the '
                                              f'last {len(recent)} readings) is above the '
                                              f'cut-off {self.T_cutoff:g} degC: off until ~/reset',
                           now)

    def _step_power_bound(self, T: list[float], trusted: list[bool], ranges, dt: float) -> None:
        """
        Advance the power-only bound over the ``dt`` s before this reading.

        The most the device can have held is the largest duty output meanwhile; a bundle's
        bound starts at its first trusted reading (plus the noise allowance). Heating counts
        down a bundle's probation.
        """
        for i in range(2):
            P_hi = ranges[i][1] * self.power_per_duty
            if dt < math.inf:
                self.power_bound.step(i, dt, P_hi)
                if self.probation[i] > 0.0 and P_hi > 0.0:
                    self.probation[i] = max(0.0, self.probation[i] - dt)
            if trusted[i]:
                self.power_bound.start(i, T[i] - self.T_amb + self.monitor.n_read)

    def _mean_powers(self, now: float, dt: float) -> tuple[float, float] | None:
        """Time average of the output [model W] since the previous reading (None: not known)."""
        ok = self._t_output is not None and self._t_output <= now and 0.0 < dt < 2.0 * self.Ts
        if ok:
            for i in range(2):
                self._duty_time[i] += self._last_output[i] * (now - self._t_output)
            self._t_output = now
        mean = (self._duty_time[0] * self.power_per_duty / dt,
                self._duty_time[1] * self.power_per_duty / dt) if ok else None
        self._duty_time = [0.0, 0.0]
        if self._t_output is not None:
            self._t_output = now    # the next average starts at this reading
        return mean

    def at_sample_edge(self, now: float, lead: float = 1.0) -> bool:
        """
        Tell whether an output sent at ``now`` [s] would land near the next reading.

        Near: from ``lead`` times ``edge`` before the reading expected one sample period after
        the last, to ``edge`` after it. On the wall clock the bridge holds a command's output
        then until that reading (:class:`~scp_ros.hardware.output_timing.OutputTiming`), so
        that the device takes it at a known sample whether it applies it at once or at its tick.
        """
        t = self._t_temperatures
        if t is None or self.edge <= 0.0:
            return False
        due = t + self.Ts
        return due - lead * self.edge <= now < due + self.edge

    def device_held_off(self) -> None:
        """
        Note that the device held its outputs off over the sample about to be observed.

        The device reports this (its watchdog or its own trip flag): the power let through then
        lies between zero and what was sent, so the monitor's model must not count on the heating.
        """
        self._unsure_samples = max(self._unsure_samples, 1)

    def set_commanders(self, count: int, now: float) -> None:
        """How many publishers ``pwm_cmd`` has now; more than one means zero heating."""
        if count > 1 and self._commanders <= 1:
            self.counters['trip_commanders'] += 1
            self._warn('commanders', f'{count} publishers on pwm_cmd: zero heating until only one '
                                     f'is left', now)
        self._commanders = int(count)

    def arm(self, enabled: bool, now: float) -> str:
        """Allow heating (enabled) or hold zero heating (disabled); return what happened."""
        changed = self._armed != bool(enabled)
        self._armed = bool(enabled)
        text = ('armed: heating allowed' if enabled else 'disarmed: zero heating') + \
            ('' if changed else ' (already)')
        if changed:
            self._warn('arm', text, now)
        return text

    @property
    def armed(self) -> bool:
        return self._armed

    def latched(self) -> list[str]:
        """Return the latched trips, in words (empty: none)."""
        out = [f'bundle {i + 1} cut off' for i in range(2) if self._cut[i]]
        out += [f'{f}' for f in dict.fromkeys(x for x in self.monitor.faults if x)]
        return out

    def reset(self, now: float) -> tuple[bool, str]:
        """
        Clear the latched trips (cut-off, sensor faults), unless a cause persists.

        Refused, with the reason, while a cause persists on a tripped bundle: its reading not
        trusted, at or above ``safety.T_reset``, or not changing at all; after a sensor fault,
        also while the power let through alone allows the bundle to be at or above
        ``safety.T_reset``, and after a twin fault until both read within ``safety.idle_band`` of
        each other at the room and the power-only bound allows both no higher (within
        ``T_amb_tolerance + idle_band`` of ``safety.T_amb``; from there the twin check holds them
        against each other again). The monitor
        then starts anew, and a bundle whose sensor tripped is on probation (see the module doc,
        7.).
        """
        latched = self.latched()
        if not latched:
            return True, 'nothing to reset'
        T = self._temperatures
        faults = self.monitor.faults
        reasons = []
        for i in (j for j in range(2) if self._cut[j] or faults[j]):
            if not math.isfinite(T[i]):
                reasons.append(f'bundle {i + 1} has no trusted reading')
            elif T[i] >= self.T_reset:
                reasons.append(f'bundle {i + 1} reads {T[i]:.2f} degC, not below safety.T_reset '
                               f'{self.T_reset:g} degC')
            if self.monitor.still_stuck(i):
                reasons.append(f'sensor {i + 1} still reads {T[i]:.2f} degC unchanged')
            rise = self.power_bound.rise[i]
            if faults[i] and rise is not None and rise >= self.T_reset - self.T_amb:
                wait = self.power_bound.cooling_time(i, self.T_reset - self.T_amb)
                reasons.append(f'bundle {i + 1} could still be at {rise + self.T_amb:.1f} degC by '
                               'the power let through (after a sensor fault its reading is no '
                               f'evidence): off for another {wait:.0f} s at most')
        # at the room both read alike whatever a gain error. The room is within T_amb_tolerance
        # of safety.T_amb (before, within idle_band of it: refused for ever in a room 3 degC off),
        # and that both are there the power let through alone must show, not the readings
        # (either may be the wrong one): its bound then allows no more than the room's error
        idle, room = self.monitor.cfg.idle_band, self.monitor.cfg.T_amb_tolerance
        rises = self.power_bound.rise
        at_room = (abs(T[0] - T[1]) <= idle
                   and all(abs(x - self.T_amb) <= room + idle for x in T)
                   and all(r is not None and r <= room + idle for r in rises))
        if self.monitor.twin_fault and not at_room:
            reasons.append(f'sensors 1 and 2 disagreed and read {T[0]:.2f} and {T[1]:.2f} degC: '
                           f'not before both read within {idle:g} degC of each other at the '
                           f'room and the power let through alone allows both there (within '
                           f'{room + idle:g} degC of safety.T_amb), where the twin check holds '
                           'them against each other from the start again')
        if reasons:
            self.counters['resets_refused'] += 1
            return False, 'reset refused: ' + '; '.join(reasons)
        for i in range(2):
            if faults[i]:
                self.probation[i] = self.probation_time
        self._cut = [False, False]
        self.monitor.reset()
        self.counters['resets'] += 1
        text = 'reset: cleared ' + '; '.join(latched)
        self._warn('reset', text, now)
        return True, text

    # -- output -----------------------------------------------------------------------------
    def thermal_cap(self, i: int, T_measured: float, lead_power: float | None = None) -> float:
        """
        Return the largest duty that keeps bundle ``i`` at or below the limit after one sample.

        The bundle starts from its reading ``T_measured`` [degC] plus the lead of the truth over a
        reading that lags by up to ``safety.sensor_lag_max`` (see the module doc), from
        ``lead_power``: the power let through, low-passed with that lag [model W] (default: as
        of the last output).
        """
        dT = T_measured - self.T_amb
        if self.lag_max > 0.0:
            P = self._lead_power[i] if lead_power is None else lead_power
            rate = (self.monitor.rate_bound(i, P, dT) if self.plausibility
                    else self.monitor.box.rate_hi(P, dT))
            dT += self.lag_max * max(rate, 0.0)
        p_cap = self.lam * ((self.T_limit - self.T_amb) - self.a * dT) / (1.0 - self.a)
        return min(max(p_cap / self.power_per_duty, 0.0), self.duty_max)

    def probation_cap(self, i: int) -> float:
        """
        Return the largest duty after which bundle ``i``'s power-only bound stays at the limit.

        The limit is ``safety.T_max - safety.thermal_margin``; without a bound yet, zero.
        """
        rise = self.power_bound.rise[i]
        if rise is None:
            return 0.0
        p = self.monitor.box.cap_power(rise, self.T_limit - self.T_amb)
        return min(max(p / self.power_per_duty, 0.0), self.duty_max)

    def bound_cap(self, i: int) -> float:
        """
        Return the largest duty the bound on the true temperature of bundle ``i`` allows.

        It keeps the highest temperature a rig in the tolerance box can reach, from a reading
        ``safety.bound_samples`` old, at or below ``safety.T_max + bound_overshoot``. Applied while
        the newest reading repeats the one before (a sensor may be freezing): until the stuck check
        decides, the bundle is held by evidence older than the freeze.
        """
        p = self.monitor.power_bound(i, self.T_bound)
        return min(max(p / self.power_per_duty, 0.0), self.duty_max)

    def output(self, now: float, commit: bool = True) -> np.ndarray:
        """
        Return the duties [0, duty_max] to send to the device now.

        ``commit`` False: only look (what limits the output now, the timeouts): the layer keeps
        counting on the duties it last committed, as the device holds them when nothing is sent.
        """
        lead = self._lead_at(now)
        active: list[str] = []
        level = OK
        command_stale = self._stale(self._t_command, self.command_timeout, now)
        sensor_stale = self._stale(self._t_temperatures, self.sensor_timeout, now)
        self._edge('command', command_stale and self._t_command is not None, now,
                   'valid pwm_cmd', self.command_timeout)
        self._edge('sensor', sensor_stale and self._t_temperatures is not None, now,
                   'temperatures', self.sensor_timeout)
        duty = [0.0, 0.0]
        if not self._armed:
            active.append('disarmed (~/enable): zero heating')
            level = WARN
        if self._commanders > 1:
            active.append(f'{self._commanders} publishers on pwm_cmd: zero heating')
            level = ERROR
        if self._t_command is None or self._t_temperatures is None:
            active.append('waiting for the first command and temperatures')
            level = max(level, WARN)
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
        # both bundles off; a cut-off too, as the device's trip does: the hot reading may be the
        # other bundle's (sensors swapped), and one antagonist alone drives the joint to its stop
        blocked = bool(active) or any(self._cut)
        faults = self.monitor.faults
        for i in range(2):
            if self._cut[i]:
                active.append(f'bundle {i + 1} cut off: both off')
                level = ERROR
            elif faults[i]:
                if faults[i] not in active:
                    active.append(faults[i])
                level = ERROR
            elif not blocked and self._command[i] == 0.0:
                duty[i] = self._command[i]   # every limit below is at least zero: none to ask
            elif not blocked:
                cap = self.thermal_cap(i, T[i], lead[i])
                if self._command[i] > cap:
                    self.counters[f'thermal_cap_{i + 1}'] += 1
                duty[i] = min(self._command[i], cap)
                if self.plausibility and duty[i] > 0.0 and self.monitor.suspect(i):
                    bound = self.bound_cap(i)
                    if duty[i] > bound:
                        self.counters[f'bound_cap_{i + 1}'] += 1
                        duty[i] = bound
                if self.plausibility and duty[i] > 0.0:
                    ceiling = self.monitor.power_ceiling(i, now, self.T_bound)
                    if duty[i] * self.power_per_duty > ceiling:
                        self.counters[f'ceiling_cap_{i + 1}'] += 1
                        duty[i] = ceiling / self.power_per_duty
                if self.probation[i] > 0.0:
                    cap = self.probation_cap(i)
                    if self.probation[1 - i] > 0.0:
                        # both on probation (after a twin or angle fault, or both sensors): one
                        # cap for both, so that equal commands stay equal for the twin check
                        cap = min(cap, self.probation_cap(1 - i))
                    if duty[i] > cap:
                        self.counters[f'probation_cap_{i + 1}'] += 1
                        duty[i] = cap
        for i in range(2):
            if self.probation[i] > 0.0 and not (self._cut[i] or faults[i]):
                active.append(f'bundle {i + 1} on probation after a sensor fault: heated only as '
                              'far as the power let through proves safe (another '
                              f'{self.probation[i]:.1f} s of heating)')
                level = max(level, WARN)
        if not self.plausibility:
            active.append('plausibility monitor off (safety.plausibility_check): readings trusted '
                          'as they are')
            level = max(level, WARN)
        self._active = active
        self._level = level
        if not commit:
            return np.array(duty)
        self._lead_power, self._t_lead = lead, now
        if self._t_output is not None and now >= self._t_output:
            for i in range(2):
                self._duty_time[i] += self._last_output[i] * (now - self._t_output)
        self._t_output = now
        self._last_output = duty
        for i in range(2):
            r = self._duty_range[i]
            r[0] = min(r[0], duty[i])
            r[1] = max(r[1], duty[i])
        return np.array(duty)

    @property
    def active(self) -> tuple[str, ...]:
        """
        Return what limits the output after the last :meth:`output`.

        Empty: the command passes, up to the thermal cap.
        """
        return tuple(self._active)

    def status(self) -> tuple[int, str, dict]:
        """(0 ok / 1 warn / 2 error, what limits the output now, counters by reason)."""
        message = '; '.join(self._active) if self._active else 'ok'
        return self._level, message, dict(self.counters)

    def pop_messages(self) -> list[tuple[int, str]]:
        """
        Return the messages (throttled) since the last call as ``(level, text)``.

        ERROR for what gives zero heating (a trip, a refused command or reading), WARN for a
        clamped command, OK for what the operator asked (arm, reset).
        """
        out, self._warnings = self._warnings, []
        return out

    def pop_warnings(self) -> list[str]:
        """Return the texts of :meth:`pop_messages`."""
        return [text for _, text in self.pop_messages()]

    # -- helpers ----------------------------------------------------------------------------
    def _lead_at(self, now: float) -> list[float]:
        """
        Return the power let through [model W] low-passed with lag_max up to ``now`` [s].

        The last committed output's duties were held since it; outputs at the same time change
        nothing, and a clock that went back starts the interval anew.
        """
        lead, t_prev = self._lead_power, self._t_lead
        if t_prev is None or now <= t_prev or self.lag_max <= 0.0:
            return list(lead)
        alpha = -math.expm1(-(now - t_prev) / self.lag_max)
        return [p + alpha * (d * self.power_per_duty - p) for p, d in zip(lead, self._last_output)]

    @staticmethod
    def _stale(t_last: float | None, timeout: float, now: float) -> bool:
        """
        Tell whether nothing arrived yet, or the last arrival is older than ``timeout``.

        Also stale: an arrival in the future by more than ``timeout`` (a clock that jumped back
        is not trusted).
        """
        return t_last is None or abs(now - t_last) > timeout

    def _edge(self, name: str, stale: bool, now: float, what: str, timeout: float) -> None:
        """Count a timeout trip once, when it begins (no ``what`` for ``timeout`` s)."""
        if stale and not self._timed_out[name]:
            self.counters[f'trip_{name}_timeout'] += 1
            self._warn(f'{name}_timeout', f'no {what} for more than {timeout:g} s: zero heating',
                       now)
        self._timed_out[name] = stale

    def _warn(self, key: str, text: str, now: float, *args) -> None:
        """Report ``text`` (formatted with ``args``, if any, only then), throttled per ``key``."""
        last = self._last_warned.get(key)
        if last is not None and 0.0 <= now - last < self.warning_period:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        n = self._suppressed.pop(key, 0)
        text = text.format(*args) if args else text
        self._warnings.append((MESSAGE_LEVELS.get(key, ERROR),
                               text + (f' ({n} similar suppressed)' if n else '')))
        self._last_warned[key] = now
