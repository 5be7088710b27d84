"""
Plausibility monitor (no ROS) for the IR readings of the safety layer.

It is the safety layer's own evidence that each IR reading still follows its bundle.

The monitor keeps an independent thermal model of each bundle, ``C dT' = g P - lambda dT``,
driven by the power the safety layer actually let through, with every parameter known only to
within a tolerance box (``C_th``, ``lambda`` and ``R`` each ``+-tol``; extra convective cooling
``lambda beta dT`` on top; the room within ``T_amb_tolerance``). Interval arithmetic over that box
(:class:`~scp_ros.safety.thermal_box.ThermalBox`) gives, from any past reading (an *anchor*), the
lowest and the highest temperature the bundle can have now, and through the sensor's lag
(anything from 0 to ``lag_max``) the range a healthy reading can take. These checks run on every
sample:

* **envelope**: from a sliding set of anchors up to ``window`` s old, the reading must stay
  inside the propagated range widened by the IR noise, on two consecutive samples. It catches a
  reading frozen or lagging while the bundle heats, falling faster than the bundle can cool,
  rising faster than it can heat, and large gain errors.
* **stuck**: a reading that does not change at all (spread within ``stuck_band`` over
  ``stuck_samples`` samples) while power flows or the bundle is away from ambient. Real IR
  noise (sigma >= 0.1 degC) makes an unchanged value over 8 samples practically impossible; an
  idle rig at ambient (zero power, within ``idle_band``) is not flagged.
* **twin** (both bundles, the evidence is ambiguous): two bundles held at the same power from
  about the same temperature rise alike, up to ``twin_tolerance`` (the bundle mismatch). A
  half-gain sensor on a rig at the hot corner of the box passes the envelope (it looks like a
  healthy rig at the cold corner) but not the other bundle under the same power.
* **angle** (both bundles, the evidence is ambiguous): over ``angle_window`` s, the change of
  the encoder angle must match the change the readings predict through the mechanical model,
  ``theta = c (dT2 - dT1) r / K`` with ``K = r^2 (2 k + kappa (dT1 + dT2))``, within the gain
  tolerance, a bundle mismatch bound and ``angle_tolerance``. Differences cancel a constant load
  torque; this is the evidence independent of the thermal parameters
  (:class:`~scp_ros.safety.angle_check.AngleCheck`).
* **identified envelope**: :class:`~scp_ros.safety.gain_identifier.GainIdentifier` finds each
  bundle's steady gain ``g / lambda`` (per ambient error and convection it has not ruled out)
  from the energy balance of its trusted history (a rig held hot for a while: to a few %), then
  its time constant from its own transients;
  :class:`~scp_ros.safety.identified_envelope.IdentifiedEnvelope` steps those models with
  consistent parameters from the same anchors, so a reading that does not move as the
  identified bundle must (a lag, a slow drift down at high power) leaves it within seconds, and
  its :meth:`power_ceiling` holds the power meanwhile.
* **identification refuted**: a checkpoint after which no vertex of the identification is left
  (the energy balance of the last ``IDENT_SPAN`` s fits no rig of the box) is a fault. A reading
  frozen at a hot state that keeps its noise passes the envelope (it looks like a held bundle)
  while the power let through heats the true bundle by a few degC a minute; the identification
  rules that out within about a minute (before, kept silently, the true bundle reached
  82-83.5 degC).
* **lag** (:class:`~scp_ros.safety.lag_check.LagCheck`, per bundle): the reading's response to a
  step of power fitted with a lag, and its slope under a held power, against what a sensor
  lagging at most ``lag_max`` shows; no gain needed, so a 0.5-3 s lag on a fast rig of the box
  (which looks like a slower one to the envelope) is caught too.
* the **bound** used by the safety layer's cap while a reading is :meth:`suspect` (it repeats
  the one before, or drops by more than two sigmas): the highest temperature the bundle can
  reach after the next sample, propagated from a reading ``bound_samples`` samples old (older
  than the stuck check needs to fire), so that while a fault is still being detected the true
  bundle is held below ``T_max + bound_overshoot`` even if the newest readings are already wrong.

Temperatures are degC absolute, powers W in the safety layer's units (``duty V^2 / R``), times s.
The anchors of both bundles are stepped at once, as numpy arrays.
"""
from __future__ import annotations

import math

import numpy as np

from .angle_check import AngleCheck
from .gain_identifier import GainIdentifier, IDENT_SPAN
from .heat_identifier import HeatIdentifier
from .identified_envelope import IdentifiedEnvelope
from .lag_check import LagCheck
from .monitor_config import MonitorConfig
from .thermal_box import rate_hi_of, rate_lo_of, ThermalBox
from ..compiled import compiled


ANCHOR_READINGS = 4   # an anchor is the mean of this many readings (noise sigma / 2)


class _Anchors:
    """
    One bundle's anchors, oldest first: its row of the monitor's arrays ``(field, bundle, k)``.

    Per anchor ``k``: the time ``t0`` [s] and mean reading ``y0`` [degC] it starts from, the
    bounds of the true rise (``lo``, ``hi``) and of the lagged reading (``ylo``, ``yhi``)
    propagated from it [degC above ``safety.T_amb``], and the energy let through since (J, for
    the evidence text). ``valid[k]``: slot ``k`` holds an anchor.
    """

    FIELDS = ('t0', 'y0', 'lo', 'hi', 'ylo', 'yhi', 'energy')

    def __init__(self, data: np.ndarray, valid: np.ndarray):
        self.data, self.valid = data, valid
        self.count = 0

    def __len__(self) -> int:
        return self.count

    def clear(self) -> None:
        """Forget every anchor."""
        self.count = 0
        self.valid[:] = False

    def add(self, t0: float, y0: float, lo: float, hi: float, ylo: float, yhi: float) -> None:
        """Append an anchor; the oldest goes when every slot is taken."""
        k = self.count
        if k == len(self.valid):
            self.data[:, :-1] = self.data[:, 1:]
            k -= 1
        self.data[:, k] = (t0, y0, lo, hi, ylo, yhi, 0.0)
        self.valid[k] = True
        self.count = k + 1

    def field(self, name: str, k: int) -> float:
        """Return field ``name`` of anchor ``k``."""
        return float(self.data[self.FIELDS.index(name), k])


class _Bundle:
    """Per-bundle state of the thermal checks."""

    def __init__(self):
        self.readings: list[float] = []     # newest last, at most max(stuck, bound + anchor) long
        self.powers: list[tuple[float, float]] = []   # (P_lo, P_hi) held before each reading
        self.lead: list[float] | None = None   # powers averaged over the slowest lag [W]
        self.anchors: _Anchors | None = None
        self.ident: GainIdentifier | None = None
        self.heat: HeatIdentifier | None = None
        self.env: IdentifiedEnvelope | None = None
        self.env_version = -1     # the identification the envelope has taken
        self.lag: LagCheck | None = None
        self.outside = 0
        self.fault: str | None = None

    def follow_lead(self, P_lo: float, P_hi: float, alpha: float) -> None:
        """Move the lead one sample towards the powers held [W] (``alpha``: the lag's weight)."""
        self.lead[0] += alpha * (P_lo - self.lead[0])
        self.lead[1] += alpha * (P_hi - self.lead[1])


class PlausibilityMonitor:
    """
    Holds both readings (and the angle) against the layer's own model of what it let through.

    Call :meth:`update` once per sample with the readings, the encoder angle and the range of
    model powers held since the previous sample. ``faults[i]`` is the latched evidence against
    sensor ``i + 1`` (None while plausible); a twin or angle fault latches both.
    """

    def __init__(self, cfg: MonitorConfig):
        self.cfg = cfg
        self.box = ThermalBox(cfg)
        self.n_read = cfg.noise_k * cfg.noise
        self.n_anchor = cfg.noise_k * cfg.noise / math.sqrt(ANCHOR_READINGS)
        # the bound: two sigmas of the anchor's mean (being wrong costs a fraction of a degC for a
        # sample, not a false trip)
        self.n_bound = 2.0 * cfg.noise / math.sqrt(ANCHOR_READINGS)
        self.n_drop = 2.0 * cfg.noise * math.sqrt(1.0 + 1.0 / ANCHOR_READINGS)
        self.alpha_lag = 1.0 - math.exp(-cfg.Ts / cfg.lag_max) if cfg.lag_max > 0.0 else 1.0
        self.anchor_every = max(1, int(round(cfg.anchor_spacing / cfg.Ts)))
        self.max_anchors = max(1, int(round(cfg.window / cfg.anchor_spacing)))
        self.history = max(cfg.stuck_samples, cfg.bound_samples + ANCHOR_READINGS) + 1
        self.angle = AngleCheck(cfg, self.anchor_every)
        # every anchor of both bundles: (field, bundle, anchor) as in _Anchors.FIELDS
        self._anchors = np.zeros((len(_Anchors.FIELDS), 2, self.max_anchors))
        self._heat_key: tuple | None = None    # the heating coefficients _heat holds
        self._valid = np.zeros((2, self.max_anchors), dtype=bool)
        # the lowest and highest reading each anchor allows, rewritten every sample
        self._bounds = (np.zeros((2, self.max_anchors)), np.zeros((2, self.max_anchors)))
        self.reset()

    def reset(self) -> None:
        """Forget every history and fault (a reset of the safety layer): the checks start anew."""
        self.bundles = [_Bundle(), _Bundle()]
        for i, b in enumerate(self.bundles):
            b.anchors = _Anchors(self._anchors[:, i], self._valid[i])
            b.ident = GainIdentifier(self.cfg, self.box)
            b.heat = HeatIdentifier(self.cfg, self.box)
            b.env = IdentifiedEnvelope(self.cfg, self.box, self.max_anchors, b.ident.a,
                                       b.ident.b)
            b.lag = LagCheck(self.cfg, self.box)
        self.angle_fault: str | None = None
        self.twin_fault: str | None = None
        self.restart()

    def restart(self) -> None:
        """Forget the histories but keep the faults (after a gap in the readings)."""
        self._twins: list[tuple[float, float, float]] = []   # (t, mean reading 1, mean reading 2)
        for b in self.bundles:
            b.lead = None
            b.anchors.clear()
            b.env.reset()
            b.env_version = -1
        self.samples = 0
        self._forget_sequences(self.bundles)

    def _forget_sequences(self, bundles: list[_Bundle]) -> None:
        """
        Forget what needs consecutive readings.

        The reading histories, identifications and lag checks of ``bundles``, and the twin and
        angle checks.
        """
        for b in bundles:
            b.readings.clear()
            b.powers.clear()
            b.ident.reset()
            b.heat.reset()
            b.lag.reset()
            b.outside = 0
        self._twins.clear()
        self._twin_outside = 0
        self.angle.restart()

    def skip(self, powers: tuple[tuple[float, float], ...]) -> None:
        """
        Carry the bounds across a sample without a trusted pair of readings.

        ``powers[i] = (P_lo, P_hi)`` [model W] held on bundle ``i`` over that sample. The anchors
        and the identified envelopes advance under them, so the reading that comes back is held
        against where the bundles can be by then, not where they were (restarting lost that: a
        reading back 20 degC low after 0.3 s of nan went unchecked; not advancing took the
        cooling meanwhile for a fault). What needs consecutive readings starts anew: the reading
        history, the identifications (whose envelope then stays as it is for one more sample),
        the lag, twin and angle checks.
        """
        held = [list(p) for p in powers]
        healthy = [b for b in self.bundles if b.fault is None]
        for b, (P_lo, P_hi) in zip(self.bundles, held):
            if b.fault is None:
                if b.lead is not None:
                    b.follow_lead(P_lo, P_hi, self.alpha_lag)
                b.env.step(P_lo, P_hi)
        self._forget_sequences(healthy)   # first: the anchors step with the box's heating
        self._advance_anchors(held)

    def still_stuck(self, i: int) -> bool:
        """
        Tell whether the last ``stuck_samples`` readings of sensor ``i`` are unchanged.

        A healthy, noisy sensor never repeats itself that long; whichever check caught it, it is
        stuck now.
        """
        window = self.bundles[i].readings[-self.cfg.stuck_samples:]
        return (len(window) >= self.cfg.stuck_samples
                and max(window) - min(window) <= self.cfg.stuck_band)

    @property
    def faults(self) -> tuple[str | None, str | None]:
        a = self.angle_fault or self.twin_fault
        return (self.bundles[0].fault or a, self.bundles[1].fault or a)

    # -- per sample ---------------------------------------------------------------------------
    def update(self, t: float, readings: tuple[float, float],
               powers: tuple[tuple[float, float], ...], theta: float | None = None,
               mean_powers: tuple[float | None, float | None] | None = None,
               ) -> list[tuple[tuple[int, ...], str]]:
        """
        Run every check on one sample; return the new faults.

        ``readings`` [degC], ``powers[i] = (P_lo, P_hi)`` model W held on bundle ``i`` since the
        previous sample, ``theta`` [rad] or None, ``mean_powers[i]`` the time average of the
        output [model W] since the previous sample for the gain identification (None: not
        known; without it the identification is off). Returns the new faults as (indices of the
        bundles they stop, evidence).
        """
        new: list[tuple[tuple[int, ...], str]] = []
        self.samples += 1
        held = [list(p) for p in powers]      # what each bundle's checks take as held [W]
        shifts = [0.0, 0.0]
        for i, b in enumerate(self.bundles):
            P_lo, P_hi = powers[i]
            b.readings.append(readings[i])
            b.powers.append((P_lo, P_hi))
            if len(b.readings) > self.history:
                del b.readings[0]
                del b.powers[0]
            if b.fault is not None:
                continue
            # the envelope runs on the time average of the output when it is known: the interval
            # of a sample is far wider at the thermal cap (its output changes every sample), and
            # the average is only shifted by at most one sample (the shift allowed at both ends)
            mean = None if mean_powers is None else mean_powers[i]
            shift, eps = 0.0, 1e-9 * (1.0 + P_hi)   # eps: rounding of the average
            if mean is not None and P_lo - eps <= mean <= P_hi + eps:
                P_lo = P_hi = min(max(mean, P_lo), P_hi)
                shift = self.cfg.Ts * self.box.g_hi * P_hi / self.box.C_lo
            # the truth leads a reading lagging by lag_max by the lag times the rate averaged
            # with the lag's own exponential weights: the rate under these averaged powers
            if b.lead is None:
                b.lead = [P_lo, P_hi]
            b.follow_lead(P_lo, P_hi, self.alpha_lag)
            held[i], shifts[i] = [P_lo, P_hi], shift
        low, high, first = self._step_anchors(readings, held, shifts)
        due = []     # the bundles that take a new anchor
        for i, b in enumerate(self.bundles):
            if b.fault is not None:
                continue
            y, (P_lo, P_hi), shift = readings[i], held[i], shifts[i]
            text = (self._check_envelope(i, b, t, y, P_lo, P_hi, shift, first[i], low[i], high[i])
                    or self._check_stuck(i, b)
                    or self._check_lag(i, b, t, y, powers[i],
                                       None if mean_powers is None else mean_powers[i]))
            if text is not None:
                b.fault = text
                new.append(((i,), text))
                continue
            if mean_powers is not None:
                b.ident.add(y - self.cfg.T_amb, P_hi, mean_powers[i])
                if b.ident.refuted:
                    b.fault = self._refuted(i, b, y)
                    new.append(((i,), b.fault))
                    continue
                b.heat.add(y - self.cfg.T_amb, P_hi, mean_powers[i])
                if b.ident.version != b.env_version:
                    b.env.set_gain(b.ident.gain, b.ident.tau)
                    b.env_version = b.ident.version
            if self.samples % self.anchor_every == 0 and len(b.readings) >= ANCHOR_READINGS:
                due.append(i)
        if due:
            self._new_anchors(due, t, shifts)
        healthy = not any(self.faults)
        if healthy and len(self.bundles[0].readings) >= ANCHOR_READINGS:
            text = self._check_twins(t, powers)
            if text is not None:
                self.twin_fault = text
                new.append(((0, 1), text))
        if theta is not None and not any(self.faults):
            text = self.angle.check(t, self.samples, readings, theta)
            if text is not None:
                self.angle_fault = text
                new.append(((0, 1), text))
        return new

    def _check_twins(self, t: float, powers) -> str | None:
        """
        Check that two bundles under the same power rise alike.

        Two bundles held at the same power from about the same temperature rise alike (up to
        the bundle mismatch); a sensor with a gain or lag error shows a different rise. Which
        one is wrong is not known: both.
        """
        cfg = self.cfg
        (a_lo, a_hi), (b_lo, b_hi) = powers
        same = max(a_hi - b_lo, b_hi - a_lo) <= 0.02 * max(a_hi, b_hi) + 0.5
        if not same:
            self._twins.clear()
            self._twin_outside = 0
            return None
        m1 = sum(self.bundles[0].readings[-ANCHOR_READINGS:]) / ANCHOR_READINGS
        m2 = sum(self.bundles[1].readings[-ANCHOR_READINGS:]) / ANCHOR_READINGS
        worst = None
        for t0, y1, y2 in self._twins:
            d1, d2 = m1 - y1, m2 - y2
            big = max(abs(d1), abs(d2))
            if big < cfg.twin_min_rise:
                continue
            if abs(d1 - d2) > cfg.twin_tolerance * big + 2.0 * self.n_anchor:
                worst = worst or (t0, y1, y2, d1, d2)
        if self.samples % self.anchor_every == 0 and abs(m1 - m2) <= 3.0:
            self._twins.append((t, m1, m2))
            if len(self._twins) > self.max_anchors:
                del self._twins[0]
        if worst is None:
            self._twin_outside = 0
            return None
        self._twin_outside += 1
        if self._twin_outside < 2:
            return None
        t0, y1, y2, d1, d2 = worst
        return (f'sensors 1 and 2 disagree: under the same power for {t - t0:.2f} s from '
                f'{y1:.2f} and {y2:.2f} degC they rose {d1:+.2f} and {d2:+.2f} degC (more than '
                f'{100 * cfg.twin_tolerance:.0f} % apart); which one is wrong is not known: '
                'both off')

    def _new_anchors(self, due: list[int], t: float, shifts: list[float]) -> None:
        """Start an anchor at ``t`` on each bundle in ``due`` from its last readings' mean."""
        box, n = self.box, self.n_anchor
        # the truth leads a reading lagging up to lag_max by the lag times the rate of the last
        # samples, which the powers held then bound (not only this sample's: the power may just
        # have changed), and the mean lags by half its length
        lag = self.cfg.lag_max + 0.5 * (ANCHOR_READINGS - 1) * self.cfg.Ts
        for i in due:
            b, shift = self.bundles[i], shifts[i]
            y = sum(b.readings[-ANCHOR_READINGS:]) / ANCHOR_READINGS
            x = y - self.cfg.T_amb
            P_bottom, P_top = b.lead
            lo = x - n - lag * max(-box.rate_lo(P_bottom, x, b.heat.heat), 0.0)
            hi = x + n + lag * max(box.rate_hi(P_top, x, b.heat.heat), 0.0) + shift
            b.anchors.add(t, y, lo, hi, x - n, x + n)
            b.env.anchor(t, x, P_top, P_bottom, shift)

    def _step_anchors(self, readings: tuple[float, float], held: list[list[float]],
                      shifts: list[float]) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """
        Advance every anchor of both bundles by one sample under the powers ``held`` [W].

        Return the lowest and highest reading (rise) each anchor allows now, ``(bundle, k)``,
        and per bundle the oldest anchor its reading [degC] is outside of (-1: none). A faulted
        bundle's rows are stepped too and never read (:func:`step_anchors`).
        """
        low, high = self._bounds
        first1, first2 = step_anchors(self._anchors, self._valid, self.box.c, np.array(held),
                                      self._heat_rows(), self.cfg.Ts, self.alpha_lag, True,
                                      float(readings[0]) - self.cfg.T_amb,
                                      float(readings[1]) - self.cfg.T_amb, self.n_read,
                                      float(shifts[0]), float(shifts[1]), low, high)
        return low, high, [first1, first2]

    def _advance_anchors(self, held: list[list[float]]) -> None:
        """Advance every anchor one sample under ``held[i] = [P_lo, P_hi]`` [W], no check."""
        low, high = self._bounds
        step_anchors(self._anchors, self._valid, self.box.c, np.array(held), self._heat_rows(),
                     self.cfg.Ts, self.alpha_lag, False, 0.0, 0.0, 0.0, 0.0, 0.0, low, high)

    def _heat_rows(self) -> np.ndarray:
        """
        Return the heating coefficients of both bundles as ``(bundle, h_lo/h_hi)`` [degC/J].

        Rebuilt only when an identification has narrowed one (every few samples at most).
        """
        key = (self.bundles[0].heat.heat, self.bundles[1].heat.heat)
        if key != self._heat_key:
            self._heat_key, self._heat = key, np.array(key, dtype=float)
        return self._heat

    def _check_envelope(self, i: int, b: _Bundle, t: float, y: float, P_lo: float,
                        P_hi: float, shift: float, k: int, low: np.ndarray, high: np.ndarray,
                        ) -> str | None:
        """Check the reading against the anchors (the oldest it is outside of: ``k``, -1: none)."""
        dT = y - self.cfg.T_amb
        worst = None
        if dT < -self.cfg.T_amb_tolerance - self.n_read:
            # a bundle is never colder than the room (a gain typo on the absolute reading)
            worst = (None, 'below the ambient', -self.cfg.T_amb_tolerance - self.n_read)
        elif k >= 0:
            worst = ((k, 'below the lowest', float(low[k])) if dT < low[k] else
                     (k, 'above the highest', float(high[k])))
        bounds = b.env.step(P_lo, P_hi)
        if worst is None and bounds is not None:
            low, high, t0 = bounds
            if dT < low - self.n_read - shift:
                worst = (t0, 'below the lowest', low - self.n_read - shift)
            elif dT > high + self.n_read:
                worst = (t0, 'above the highest', high + self.n_read)
        if worst is None:
            b.outside = 0
            return None
        b.outside += 1
        if b.outside < 2:
            return None
        an, where, bound = worst     # an: None (the room), an anchor's index (int) or a time
        if isinstance(an, float):
            K_lo, K_hi = b.env.gain_range()
            return (f'sensor {i + 1}: reading {y:.2f} degC is {where} '
                    f'{bound + self.cfg.T_amb:.2f} degC the identified model (steady gain '
                    f'{K_lo:.3f}-{K_hi:.3f} degC/W) allows from the reading {t - an:.2f} s ago '
                    f'with {P_hi:.1f} W let through now')
        if an is None:
            return (f'sensor {i + 1}: reading {y:.2f} degC is {where} {self.cfg.T_amb:g} degC '
                    f'by more than {-bound:.2f} degC')
        age = t - b.anchors.field('t0', an)
        energy = b.anchors.field('energy', an)
        return (f'sensor {i + 1}: reading {y:.2f} degC is {where} '
                f'{bound + self.cfg.T_amb:.2f} degC the thermal model allows from '
                f"{b.anchors.field('y0', an):.2f} degC {age:.2f} s ago with "
                f'{energy / max(age, self.cfg.Ts):.1f} W let through on average')

    @staticmethod
    def _refuted(i: int, b: _Bundle, y: float) -> str:
        """Return the evidence of an identification that no rig of the box fits any more."""
        before = ''
        if b.env.gain is not None:
            K_lo, K_hi = b.env.gain_range()
            before = (f' (the steady gain {K_lo:.3f}-{K_hi:.3f} degC/W identified before is '
                      'ruled out too)')
        return (f'sensor {i + 1}: reading {y:.2f} degC: the energy let through over the last '
                f'{IDENT_SPAN:g} s fits no rig of the box with these readings{before}: it '
                'froze, lags or drifts')

    @staticmethod
    def _check_lag(i: int, b: _Bundle, t: float, y: float, power, mean) -> str | None:
        text = b.lag.add(t, y, power[0], power[1], mean)
        return None if text is None else f'sensor {i + 1}: {text}'

    def _check_stuck(self, i: int, b: _Bundle) -> str | None:
        n = self.cfg.stuck_samples
        if self.cfg.noise <= 0.0 or len(b.readings) < n:
            return None
        window = b.readings[-n:]
        spread = max(window) - min(window)
        if spread > self.cfg.stuck_band:
            return None
        powered = max(p[1] for p in b.powers[-n:])
        if powered <= 0.0 and abs(window[-1] - self.cfg.T_amb) <= self.cfg.idle_band:
            return None  # an idle rig at ambient
        return (f'sensor {i + 1}: reading stuck at {window[-1]:.2f} degC '
                f'(spread {spread:.3f} degC over {n} samples) with up to {powered:.1f} W let '
                'through')

    # -- the bound the cap uses -----------------------------------------------------------------
    def suspect(self, i: int) -> bool:
        """
        Tell whether the newest reading of sensor ``i`` looks like a freeze or a fall.

        It repeats the one before (within ``stuck_band``), or dropped below the mean of the four
        before by more than two noise sigmas: the first sign of a frozen or falling sensor, seen on
        a few % of healthy samples.
        """
        r = self.bundles[i].readings
        if len(r) < 2:
            return False
        if abs(r[-1] - r[-2]) <= self.cfg.stuck_band:
            return True
        if len(r) < ANCHOR_READINGS + 1:
            return False
        before = sum(r[-ANCHOR_READINGS - 1:-1]) / ANCHOR_READINGS
        return r[-1] < before - self.n_drop

    def power_bound(self, i: int, T_limit: float) -> float:
        """
        Return the largest model power [W] for the next sample the bound allows.

        It keeps the highest possible temperature of bundle ``i``, from the reading
        ``bound_samples`` samples ago and the powers let through since, at or below ``T_limit``
        [degC]; 0 without enough history (a reading that repeats itself before there is any history
        is not trusted with heating).
        """
        b = self.bundles[i]
        D = self.cfg.bound_samples
        if len(b.readings) < D + ANCHOR_READINGS:
            return 0.0
        box = self.box
        end = len(b.readings) - D          # the anchor is the mean of readings[end-4:end]
        y = sum(b.readings[end - ANCHOR_READINGS:end]) / ANCHOR_READINGS
        hi = y - self.cfg.T_amb
        lag = self.cfg.sensor_lag + 0.5 * (ANCHOR_READINGS - 1) * self.cfg.Ts
        hi += self.n_bound + lag * max(0.0, box.rate_hi(b.powers[end - 1][1], hi))
        Ts = self.cfg.Ts
        for _, P_hi in b.powers[end:]:
            hi += Ts * box.rate_hi(P_hi, hi)
        return float(box.cap_power(hi, T_limit - self.cfg.T_amb))

    def power_ceiling(self, i: int, t: float, T_limit: float) -> float:
        """
        Return the largest model power [W] for the next sample under the identified ceiling.

        It keeps the highest rise of every rig with the identified steady gain of bundle ``i``,
        from every anchor younger than ``ceiling_window``, at or below ``T_limit`` [degC]; inf
        while the gain is not identified.
        """
        return self.bundles[i].env.power_ceiling(t, self.cfg.ceiling_window,
                                                 T_limit - self.cfg.T_amb)

    def rate_bound(self, i: int, P: float, dT: float) -> float:
        """
        Return the highest heating rate [degC/s] bundle ``i`` can have at rise ``dT`` under ``P``.

        ``P`` in model W held, ``dT`` [degC] above ``safety.T_amb``: over the tolerance box, over
        the rigs with the heating coefficient identified so far, and once the steady gain is
        identified over the rigs with that gain (a bundle held in equilibrium then has a rate
        near zero, however loose the box).
        """
        b = self.bundles[i]
        rate = self.box.rate_hi(P, dT, b.heat.heat)
        identified = b.env.rate_hi(P, dT)
        return rate if identified is None else min(rate, identified)


@compiled('UniTuple(int64, 2)(float64[:, :, ::1], boolean[:, ::1], float64[::1], '
          'float64[:, ::1], float64[:, ::1], float64, float64, boolean, float64, float64, '
          'float64, float64, float64, float64[:, ::1], float64[:, ::1])')
def step_anchors(data, valid, box, held, heat, Ts, alpha_lag, check, dT1, dT2, n_read, shift1,
                 shift2, low, high):
    """
    Advance every anchor ``data[:, bundle, k]`` one sample; with ``check``, the readings' test.

    Per bundle ``i`` under ``held[i] = (P_lo, P_hi)`` [W]: the true rise's bounds ``lo`` and
    ``hi`` move at the box's lowest and highest rate (:func:`rate_lo_of`, :func:`rate_hi_of` with
    the identified heating ``heat[i]``), the lagged ones follow them by ``alpha_lag``, the energy
    adds up. With ``check``: the lowest and highest reading each anchor allows into ``low``,
    ``high`` (the noise ``n_read`` and, at the low end, the timing ``shift``), and per bundle the
    oldest valid anchor the rise ``dT`` [degC above safety.T_amb] is outside of (-1: none).
    """
    lo, hi, ylo, yhi, energy = data[2], data[3], data[4], data[5], data[6]
    for i in range(2):
        P_lo, P_hi = held[i, 0], held[i, 1]
        for k in range(data.shape[2]):
            lo[i, k] += Ts * rate_lo_of(box, P_lo, lo[i, k], heat[i, 0], True)
            hi[i, k] += Ts * rate_hi_of(box, P_hi, hi[i, k], heat[i, 1], True)
            ylo[i, k] += alpha_lag * (lo[i, k] - ylo[i, k])
            yhi[i, k] += alpha_lag * (hi[i, k] - yhi[i, k])
            energy[i, k] += Ts * 0.5 * (P_lo + P_hi)
    first1, first2 = -1, -1
    if check:
        for i in range(2):
            dT, shift = (dT1, shift1) if i == 0 else (dT2, shift2)
            for k in range(data.shape[2]):
                a, b = lo[i, k], ylo[i, k]
                low[i, k] = (a if a != a or a < b else b) - n_read - shift
                a, b = hi[i, k], yhi[i, k]
                high[i, k] = (a if a != a or a > b else b) + n_read
                if valid[i, k] and (dT < low[i, k] or dT > high[i, k]):
                    if i == 0 and first1 < 0:
                        first1 = k
                    elif i == 1 and first2 < 0:
                        first2 = k
    return first1, first2
