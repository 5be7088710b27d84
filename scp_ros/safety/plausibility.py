"""
Plausibility monitor (no ROS, plain floats) for the IR readings of the safety layer.

It is the safety layer's own evidence that each IR reading still follows its bundle.

The monitor keeps an independent thermal model of each bundle, ``C dT' = g P - lambda dT``,
driven by the power the safety layer actually let through, with every parameter known only to
within a tolerance box (``C_th``, ``lambda`` and ``R`` each ``+-tol``; extra convective cooling
``lambda beta dT`` on top). Interval arithmetic over that box gives, from any past reading (an
*anchor*), the lowest and the highest temperature the bundle can have now, and through the
sensor's lag (anything from 0 to ``lag_max``) the range a healthy reading can take. These checks
run on every sample, each on plain floats:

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
  torque; this is the evidence independent of the thermal parameters (it starts
  ``ANGLE_SETTLE`` s after a start or reset, once the arm has settled under its load).
* **steady gain** (narrows the envelope): :class:`GainIdentifier` finds each bundle's
  ``g / lambda`` from the energy balance of its trusted history (a rig held hot for a while:
  to ~1 %); the envelope's rates then also obey it.
* the **bound** used by the safety layer's cap while a reading is :meth:`suspect` (it repeats
  the one before, or drops by more than two sigmas): the highest temperature the bundle can
  reach after the next sample, propagated from a reading ``bound_samples`` samples old (older
  than the stuck check needs to fire), so that while a fault is still being detected the true
  bundle is held below ``T_max + bound_overshoot`` even if the newest readings are already wrong.

Temperatures are degC absolute, powers W in the safety layer's units (``duty V^2 / R``), times s.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping


@dataclass(frozen=True)
class MonitorConfig:
    """Everything the monitor assumes (the safety layer builds it from ``safety.*``)."""

    Ts: float                  # s, sample period
    C_th: float                # J/degC
    lam: float                 # W/degC
    T_amb: float               # degC
    T_amb_tolerance: float     # degC, how well the ambient is known
    tolerance: float           # relative, on C_th, lambda and R
    convection_beta: float     # 1/degC, extra cooling allowed on top of lambda (1 + tol)
    noise: float               # degC, IR noise sigma bound
    noise_k: float             # allowance in sigmas
    lag_max: float             # s, the slowest lag a healthy sensor has
    sensor_lag: float          # s, the lag the bound corrects the anchor reading for
    window: float              # s, oldest envelope anchor
    anchor_spacing: float      # s between envelope anchors
    stuck_samples: int
    stuck_band: float          # degC
    idle_band: float           # degC
    bound_samples: int
    # mechanical model for the angle check
    c: float
    k: float
    r: float
    kappa: float
    mech_tau: float            # s, b/k: theta follows the temperature difference with this lag
    mech_tolerance: float      # relative, on c, k and kappa
    bundle_mismatch: float     # relative, c of one bundle against the other
    angle_tolerance: float     # rad
    angle_window: float        # s
    twin_tolerance: float      # relative: two bundles under the same power rise alike
    twin_min_rise: float       # degC: the twin check compares rises from this size on

    @classmethod
    def from_values(cls, v: Mapping[str, Any]) -> 'MonitorConfig':
        return cls(
            Ts=1.0 / v['sample_rate'], C_th=v['safety.C_th'], lam=v['safety.lambda'],
            T_amb=v['safety.T_amb'], T_amb_tolerance=v['safety.T_amb_tolerance'],
            tolerance=v['safety.model_tolerance'],
            convection_beta=v['safety.convection_beta'], noise=v['safety.ir_noise'],
            noise_k=v['safety.noise_k'], lag_max=v['safety.sensor_lag_max'],
            sensor_lag=v['safety.sensor_lag'],
            window=v['safety.envelope_window'], anchor_spacing=v['safety.anchor_spacing'],
            stuck_samples=v['safety.stuck_samples'], stuck_band=v['safety.stuck_band'],
            idle_band=v['safety.idle_band'], bound_samples=v['safety.bound_samples'],
            c=v['model.c'], k=v['model.k'], r=v['model.r'], kappa=v['model.kappa'],
            mech_tau=v['model.b'] / v['model.k'], mech_tolerance=v['safety.angle_gain_tolerance'],
            bundle_mismatch=v['safety.bundle_mismatch'],
            angle_tolerance=math.radians(v['safety.angle_tolerance']),
            angle_window=v['safety.angle_window'], twin_tolerance=v['safety.twin_tolerance'],
            twin_min_rise=v['safety.twin_min_rise'])


ANCHOR_READINGS = 4   # an anchor is the mean of this many readings (noise sigma / 2)
ANGLE_SETTLE = 3.0    # s after a start or reset before the angle check takes its first anchor
IDENT_STEP = 1.0      # s between the checkpoints of the steady-gain identification
IDENT_MIN = 5.0       # s, shortest span it compares
IDENT_SPAN = 60.0     # s, longest span it compares
IDENT_END = 15        # readings averaged at each end of a span
IDENT_WIDTH = 1.25    # a span is used when its gain interval is at most this wide (hi / lo)


class ThermalBox:
    """Fastest and slowest temperature rate over the tolerance box (interval arithmetic)."""

    def __init__(self, cfg: MonitorConfig):
        tol = cfg.tolerance
        self.Ts = cfg.Ts
        self.g_lo, self.g_hi = 1.0 / (1.0 + tol), 1.0 / (1.0 - tol)   # true/model power (R)
        self.lam_lo, self.lam_hi = cfg.lam * (1.0 - tol), cfg.lam * (1.0 + tol)
        self.C_lo, self.C_hi = cfg.C_th * (1.0 - tol), cfg.C_th * (1.0 + tol)
        self.beta = cfg.convection_beta

        self.tau_lo, self.tau_hi = self.C_lo / self.lam_hi, self.C_hi / self.lam_lo
        self.T_amb_tolerance = cfg.T_amb_tolerance

    def _offset(self, P: float, gain: tuple[float, ...]) -> float:
        """
        Return what an ambient off by ``T_amb_tolerance`` changes in ``tau dT'`` [degC].

        With an identified ``gain`` it is absorbed at the mean power of the spans it came from,
        ``gain[4:6]``, and shows as ``offset (P / P_mean - 1)`` away from it.
        """
        return self.T_amb_tolerance * max(abs(P / gain[4] - 1.0), abs(P / gain[5] - 1.0))

    def rate_hi(self, P: float, dT: float, gain: tuple[float, ...] | None = None) -> float:
        """
        Return the highest dT' [degC/s] any rig in the box has at rise ``dT`` under power ``P``.

        ``P`` in model W; with an identified ``gain`` of :class:`GainIdentifier`, only the rigs
        with that steady gain.
        """
        num = P * self.g_hi - (self.lam_lo * dT if dT >= 0.0 else self.lam_hi * dT)
        rate = num / (self.C_lo if num > 0.0 else self.C_hi)
        if gain is not None:
            # tau dT' = K P - dT (1 + b dT), with K's interval linear in b: its ends b = 0, beta
            n = max(gain[1] * P - dT, gain[3] * P - dT * (1.0 + self.beta * dT))
            n += self._offset(P, gain)
            rate = min(rate, n / (self.tau_lo if n > 0.0 else self.tau_hi))
        return rate

    def rate_lo(self, P: float, dT: float, gain: tuple[float, ...] | None = None) -> float:
        """Lowest dT' [degC/s] (fastest cooling, slowest heating)."""
        lam = self.lam_hi * (1.0 + self.beta * dT) if dT >= 0.0 else self.lam_lo
        num = P * self.g_lo - lam * dT
        rate = num / (self.C_hi if num > 0.0 else self.C_lo)
        if gain is not None:
            n = min(gain[0] * P - dT, gain[2] * P - dT * (1.0 + self.beta * dT))
            n -= self._offset(P, gain)
            rate = max(rate, n / (self.tau_hi if n > 0.0 else self.tau_lo))
        return rate

    def cap_power(self, dT_hi: float, dT_limit: float) -> float:
        """Largest model power after which the highest rise stays at or below ``dT_limit``."""
        headroom = (dT_limit - dT_hi) / self.Ts
        if headroom <= 0.0:
            # the bound is at or above the limit: at most the power under which it cannot rise
            return max(0.0, self.lam_lo * dT_hi / self.g_hi)
        return (self.C_lo * headroom + self.lam_lo * dT_hi) / self.g_hi


class GainIdentifier:
    """
    Identify one bundle's steady gain ``K = g / lambda`` [degC per model W] online.

    From its trusted history, by the energy balance between two checkpoints (every
    ``IDENT_STEP`` s, up to ``IDENT_SPAN`` s back, at least ``IDENT_MIN`` s apart):
    ``tau (dT_1 - dT_0) = K E - integral of dT (1 + b dT) dt``, with ``E`` the model energy let
    through, ``tau = C_th / lambda`` anywhere in the box and ``b`` in ``[0, convection_beta]``.
    What happens between the checkpoints does not matter, only their ends: a rig held at a
    temperature for a while gives ``K`` to a few %, a heating transient nothing (its interval
    is wider than ``IDENT_WIDTH`` and not used). ``E`` is the time integral of the layer's own
    output, known up to one sample at each end (the ``(P_lo, P_hi)`` interval of every sample
    would be far too wide at the thermal cap, whose output changes every sample). The ends are
    means of ``IDENT_END`` readings, allowed ``noise_k`` sigmas and the sensor lag (``lag_max``
    times the rate seen at each end). ``gain`` is the intersection of every usable interval
    ending in the last ``IDENT_SPAN`` s as ``(K_lo, K_hi)`` for ``b = 0`` then ``b = beta``, then
    the range of the spans' mean powers [model W] (an ambient off by ``a`` is absorbed into
    ``K`` there), or None. An empty intersection keeps the gain identified before it.
    """

    def __init__(self, cfg: MonitorConfig, box: ThermalBox):
        self.cfg, self.box = cfg, box
        self.step = max(1, int(round(IDENT_STEP / cfg.Ts)))
        self.min_age = IDENT_MIN / cfg.Ts
        self.keep = max(1, int(round(IDENT_SPAN / IDENT_STEP)))
        self.e_end = cfg.noise_k * cfg.noise / math.sqrt(IDENT_END)
        self.e_rate = cfg.noise_k * cfg.noise * math.sqrt(2.0 / IDENT_END) / (IDENT_END * cfg.Ts)
        self.reset()

    def reset(self) -> None:
        """Forget everything (a restart or reset of the monitor)."""
        self.gain: tuple[float, ...] | None = None
        self.results: list[tuple[float, ...]] = []   # one per checkpoint
        self.restart()

    def restart(self) -> None:
        """Forget the checkpoints (the output is not known for a sample), keep the results."""
        self.k = 0
        self.E = self.L0 = self.L2 = 0.0
        self.recent: list[tuple[float, float, float, float, float]] = []  # (dT, P_hi, E, L0, L2)
        self.points: list[tuple[int, float, float, float, float, float, float]] = []

    def add(self, dT: float, P_hi: float, P_mean: float | None) -> None:
        """
        Take one trusted sample.

        ``dT`` [degC] is the rise read after the layer's output averaged ``P_mean`` [model W]
        (at most ``P_hi``) since the previous reading; None (not known: a stall, the device held
        off) starts the checkpoints anew.
        """
        if P_mean is None:
            self.restart()
            return
        Ts = self.cfg.Ts
        if self.recent:
            self.E += Ts * P_mean
            prev = self.recent[-1][0]
            self.L0 += 0.5 * Ts * (prev + dT)
            self.L2 += 0.5 * Ts * (prev * prev + dT * dT)
        self.k += 1
        self.recent.append((dT, P_hi, self.E, self.L0, self.L2))
        m = IDENT_END
        if len(self.recent) > 2 * m:
            del self.recent[0]
        if self.k % self.step or len(self.recent) < 2 * m:
            return
        r = self.recent
        y = sum(q[0] for q in r[-m:]) / m
        rate = (y - sum(q[0] for q in r[:m]) / m) / (m * Ts)
        c = r[-1 - m // 2]                       # the centre of the end mean
        P_edge = max(q[1] for q in r[-m // 2 - 2:-m // 2 + 1])
        point = (self.k - m // 2, y, abs(rate), P_edge, c[2], c[3], c[4])
        found = [self._interval(old, point) for old in self.points
                 if point[0] - old[0] >= self.min_age]
        found = [q for q in found if q is not None]
        self.points.append(point)
        if len(self.points) > self.keep:
            del self.points[0]
        if found:
            self.results.append(_meet(found))
            if len(self.results) > self.keep:
                del self.results[0]
            g = _meet(self.results)
            if g[0] <= g[1] and g[2] <= g[3]:
                self.gain = g

    def _interval(self, p0, p1) -> tuple[float, ...] | None:
        cfg, box = self.cfg, self.box
        _, y0, r0, P0, E0, A0, B0 = p0
        _, y1, r1, P1, E1, A1, B1 = p1
        d = y1 - y0
        slack = math.sqrt(2.0) * self.e_end + cfg.lag_max * (r0 + r1 + 2.0 * self.e_rate)
        L0 = A1 - A0
        L_slack = (cfg.lag_max * (abs(d) + slack)
                   + cfg.noise_k * cfg.noise * cfg.Ts * math.sqrt(p1[0] - p0[0]))
        E = E1 - E0
        E_lo, E_hi = E - cfg.Ts * (P0 + P1), E + cfg.Ts * (P0 + P1)
        tl, th = box.tau_lo, box.tau_hi
        out = []
        for L in (L0, L0 + box.beta * (B1 - B0)):
            lo = L - L_slack + min(tl * (d - slack), th * (d - slack))
            hi = L + L_slack + max(tl * (d + slack), th * (d + slack))
            if lo <= 0.0 or E_lo <= 0.0 or hi / E_lo > IDENT_WIDTH * lo / E_hi:
                return None
            out += [lo / E_hi, hi / E_lo]
        P_mean = E / (cfg.Ts * (p1[0] - p0[0]))
        return (out[0], out[1], out[2], out[3], P_mean, P_mean)


def _meet(intervals: list[tuple[float, ...]]) -> tuple[float, ...]:
    """
    Intersect gain intervals.

    Intervals are ``(K_lo, K_hi)`` for ``b = 0`` then ``b = beta``, then the range of their
    mean powers.
    """
    return (max(q[0] for q in intervals), min(q[1] for q in intervals),
            max(q[2] for q in intervals), min(q[3] for q in intervals),
            min(q[4] for q in intervals), max(q[5] for q in intervals))


class _Anchor:
    """Bounds of the true rise and of the lagged reading, propagated from one past reading."""

    __slots__ = ('t0', 'y0', 'lo', 'hi', 'ylo', 'yhi', 'energy')

    def __init__(self, t0: float, y0: float, lo: float, hi: float, ylo: float, yhi: float):
        self.t0, self.y0 = t0, y0
        self.lo, self.hi, self.ylo, self.yhi = lo, hi, ylo, yhi
        self.energy = 0.0   # J let through since the anchor (for the evidence text)


class _Bundle:
    """Per-bundle state of the thermal checks."""

    def __init__(self):
        self.readings: list[float] = []     # newest last, at most max(stuck, bound + anchor) long
        self.powers: list[tuple[float, float]] = []   # (P_lo, P_hi) held before each reading
        self.anchors: list[_Anchor] = []
        self.ident: GainIdentifier | None = None
        self.outside = 0
        self.fault: str | None = None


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
        # mechanical model
        tol = cfg.mech_tolerance
        self.gain_lo = cfg.c * (1.0 - tol) * cfg.r / ((1.0 + tol) * cfg.r * cfg.r)
        self.gain_hi = cfg.c * (1.0 + tol) * cfg.r / ((1.0 - tol) * cfg.r * cfg.r)
        self.alpha_mech = 1.0 - math.exp(-cfg.Ts / cfg.mech_tau) if cfg.mech_tau > 0.0 else 1.0
        self.alpha_filter = 1.0 - math.exp(-cfg.Ts / 0.5)
        self.angle_every = self.anchor_every
        self.angle_slots = max(1, int(round(cfg.angle_window / (self.angle_every * cfg.Ts))))
        self.reset()

    def reset(self) -> None:
        """Forget every history and fault (a reset of the safety layer): the checks start anew."""
        self.bundles = [_Bundle(), _Bundle()]
        for b in self.bundles:
            b.ident = GainIdentifier(self.cfg, self.box)
        self.angle_fault: str | None = None
        self.twin_fault: str | None = None
        self.restart()

    def restart(self) -> None:
        """Forget the histories but keep the faults (after a gap in the readings)."""
        for b in self.bundles:
            b.readings.clear()
            b.powers.clear()
            b.anchors.clear()
            b.ident.reset()
            b.outside = 0
        self.samples = 0
        self._theta_f = self._u_m = self._u_f = None
        self._angle_ring: list[tuple[float, float, float, float, float]] = []
        self._twins: list[tuple[float, float, float]] = []   # (t, mean reading 1, mean reading 2)
        self._twin_outside = 0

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
        for i, b in enumerate(self.bundles):
            y = readings[i]
            P_lo, P_hi = powers[i]
            b.readings.append(y)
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
            text = self._check_envelope(i, b, t, y, P_lo, P_hi, shift) or self._check_stuck(i, b)
            if text is not None:
                b.fault = text
                new.append(((i,), text))
                continue
            if mean_powers is not None:
                b.ident.add(y - self.cfg.T_amb, P_hi, mean_powers[i])
            if self.samples % self.anchor_every == 0 and len(b.readings) >= ANCHOR_READINGS:
                self._new_anchor(b, t, P_lo, P_hi, shift)
        healthy = not any(self.faults)
        if healthy and len(self.bundles[0].readings) >= ANCHOR_READINGS:
            text = self._check_twins(t, powers)
            if text is not None:
                self.twin_fault = text
                new.append(((0, 1), text))
        if theta is not None and not any(self.faults):
            text = self._check_angle(t, readings, theta)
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

    def _new_anchor(self, b: _Bundle, t: float, P_lo: float, P_hi: float, shift: float) -> None:
        box = self.box
        y = sum(b.readings[-ANCHOR_READINGS:]) / ANCHOR_READINGS
        dT = y - self.cfg.T_amb
        # the true temperature is ahead of the reading by the sensor lag times its rate (and the
        # mean lags by half its length); a slower lag shows through the lagged bounds below
        lag = self.cfg.sensor_lag + 0.5 * (ANCHOR_READINGS - 1) * self.cfg.Ts
        g = b.ident.gain
        lo = dT - self.n_anchor - lag * max(0.0, -box.rate_lo(P_lo, dT, g))
        hi = dT + self.n_anchor + lag * max(0.0, box.rate_hi(P_hi, dT, g)) + shift
        b.anchors.append(_Anchor(t, y, lo, hi, dT - self.n_anchor, dT + self.n_anchor))
        if len(b.anchors) > self.max_anchors:
            del b.anchors[0]

    def _check_envelope(self, i: int, b: _Bundle, t: float, y: float, P_lo: float,
                        P_hi: float, shift: float) -> str | None:
        box, Ts, a, g = self.box, self.cfg.Ts, self.alpha_lag, b.ident.gain
        dT = y - self.cfg.T_amb
        worst = None
        if dT < -self.cfg.T_amb_tolerance - self.n_read:
            # a bundle is never colder than the room (a gain typo on the absolute reading)
            worst = (None, 'below the ambient', -self.cfg.T_amb_tolerance - self.n_read)
        for an in b.anchors:
            an.lo += Ts * box.rate_lo(P_lo, an.lo, g)
            an.hi += Ts * box.rate_hi(P_hi, an.hi, g)
            an.ylo += a * (an.lo - an.ylo)
            an.yhi += a * (an.hi - an.yhi)
            an.energy += Ts * 0.5 * (P_lo + P_hi)
            low = min(an.lo, an.ylo) - self.n_read - shift
            high = max(an.hi, an.yhi) + self.n_read
            if dT < low:
                worst = worst or (an, 'below the lowest', low)
            elif dT > high:
                worst = worst or (an, 'above the highest', high)
        if worst is None:
            b.outside = 0
            return None
        b.outside += 1
        if b.outside < 2:
            return None
        an, where, bound = worst
        if an is None:
            return (f'sensor {i + 1}: reading {y:.2f} degC is {where} {self.cfg.T_amb:g} degC '
                    f'by more than {-bound:.2f} degC')
        age = t - an.t0
        return (f'sensor {i + 1}: reading {y:.2f} degC is {where} '
                f'{bound + self.cfg.T_amb:.2f} degC the thermal model allows from '
                f'{an.y0:.2f} degC {age:.2f} s ago with {an.energy / max(age, Ts):.1f} W let '
                'through on average')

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

    def _check_angle(self, t: float, readings: tuple[float, float], theta: float) -> str | None:
        cfg = self.cfg
        dT1, dT2 = readings[0] - cfg.T_amb, readings[1] - cfg.T_amb
        S = dT1 + dT2
        K = 2.0 * cfg.k + cfg.kappa * S        # stiffness / r^2
        u = (dT2 - dT1) / K                    # theta = c r u / r^2 ... gains below
        if self._theta_f is None:
            self._theta_f, self._u_m, self._u_f = theta, u, u
        self._u_m += self.alpha_mech * (u - self._u_m)
        self._u_f += self.alpha_filter * (self._u_m - self._u_f)
        self._theta_f += self.alpha_filter * (theta - self._theta_f)
        if self.samples % self.angle_every or self.samples * cfg.Ts < ANGLE_SETTLE:
            return None
        ring = self._angle_ring
        ring.append((t, self._theta_f, self._u_f, dT1, dT2))
        if len(ring) <= self.angle_slots:
            return None
        t0, th0, u0, dT1_0, dT2_0 = ring.pop(0)
        d_theta = self._theta_f - th0
        du = self._u_f - u0
        lo, hi = sorted((self.gain_lo * du, self.gain_hi * du))
        # one bundle's c may differ from the other's by the mismatch (times the larger change of
        # a rise); the mechanical lag is known to within the tolerance (times the transient)
        slack = (cfg.bundle_mismatch * self.gain_hi * max(abs(dT1 - dT1_0), abs(dT2 - dT2_0)) / K
                 + cfg.angle_tolerance
                 + 2.0 * cfg.mech_tolerance * self.gain_hi * abs(u - self._u_m))
        if lo - slack <= d_theta <= hi + slack:
            return None
        deg = math.degrees
        return (f'sensors 1 and 2 disagree with the encoder: over {t - t0:.1f} s the angle moved '
                f'{deg(d_theta):+.2f} deg, the readings ({readings[0]:.2f}, '
                f'{readings[1]:.2f} degC) predict {deg(lo):+.2f} to {deg(hi):+.2f} deg '
                f'(+-{deg(slack):.2f} deg); one of them is wrong, which is not known: both off')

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
        return box.cap_power(hi, T_limit - self.cfg.T_amb)
