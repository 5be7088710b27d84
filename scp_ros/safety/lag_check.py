"""
The lag check of the plausibility monitor: a reading's own shape after a step of power (no ROS).

A healthy reading follows its bundle through a lag of at most ``lag_max``, and a bundle under a
held power moves along a first-order curve whose slope moves towards zero no faster than the
box's fastest time constant allows. Neither needs the bundle's gain, which the box knows only
to 0.69-1.56 x: a reading lagging 0.5-2 s passes the envelope on a fast rig (it looks like a
slower one), and with one bundle heated alone from cold it let the true bundle reach 81-94 degC
before this check. Two checks, on the power the layer let through and the reading alone:

* **step**: when the power rises by at least ``STEP_MIN_RATE`` worth of the slowest rig's
  heating over a power held before (``STEP_BEFORE`` s of it, or a cold idle rig), the
  reading less its trend from before, ``d``, is fitted over the next ``STEP_FIT`` s with
  ``h E_L - k D``: the extra energy let through since the step, seen through a lag ``L``,
  times a heating coefficient ``h``, less the extra loss, ``D`` the integral of ``d`` times a
  rate ``k`` inside the box's, for every ``L`` up to ``LAG_LONGEST``. A best ``L`` beyond
  ``lag_max + DEAD_MARGIN`` that fits better than every healthy ``L`` by more than
  ``noise_k^2`` noise variances is a lagging sensor. The trend before is taken at the highest
  curve the box allows (a falling one flattens at the fastest decay): what it leaves out bends
  ``d`` down, which only makes the best ``L`` smaller. Whatever the power does after the step
  (a cap, a pulse) is in ``E``.
* **slope**: under a power held over two adjacent windows of ``SLOPE_WINDOW`` s (and
  ``3 lag_max`` before them when the power fell to it), the newer window's slope must not fall
  below the older one's decayed at the box's fastest rate (with its convection), less
  ``noise_k`` sigmas of the two slopes, on two tests in a row, one every ``SLOPE_EVERY`` s. A
  reading that starts to lag (its slope drops to zero at once), freezes or drifts down while
  the power is held shows such a drop. Tested on every sample, the windows shifted by a
  fraction of their evidence per test and the false alarms grew with the sample rate (an idle
  reading at noise 0.25 degC: 0.05 per hour at 10 Hz, 2 at 100 Hz); every ``SLOPE_EVERY`` s
  they are about the same at any rate (0.05-0.12 per hour).

Times s, readings degC absolute, powers W in the layer's model units.
"""
from __future__ import annotations

from collections import deque
import math

import numpy as np

STEP_BEFORE = 2.0       # s of held power before a step for its trend (or a cold idle rig)
STEP_FIT = 2.0          # s after a step: the response fitted
STEP_MIN_RATE = 2.0     # degC/s: the least extra heating (slowest rig) a checked step gives
DEAD_MARGIN = 0.1       # s beyond lag_max: what timing and the trend leave uncertain
LAG_STEP = 0.02         # s, the resolution of the fitted lag
LAG_LONGEST = 3.0       # s, the longest lag fitted (slower readings: the envelope)
SLOPE_WINDOW = 0.6      # s, each of the two windows whose slopes are compared
SLOPE_EVERY = 0.1       # s between the slope tests (every sample up to 10 Hz)
HELD = 0.005            # relative (+ 0.05 W): two powers this close are the same held power


def _line(ts, ys) -> tuple[float, float, float, float]:
    """Least-squares line through (ts, ys): mean time, mean value, slope and sum (t - mean)^2."""
    n = len(ts)
    tm = sum(ts) / n
    ym = sum(ys) / n
    sxx = sum((t - tm) ** 2 for t in ts)
    sxy = sum((t - tm) * (y - ym) for t, y in zip(ts, ys))
    return tm, ym, (sxy / sxx if sxx > 0.0 else 0.0), sxx


class _Step:
    """A step of power being watched: where it started and the samples since."""

    def __init__(self, t: float, P0: float, level: float, slope: float):
        self.t, self.P0, self.level, self.slope = t, P0, level, slope
        self.samples: list[tuple[float, float, float]] = []    # (t, reading, power before it)


class LagCheck:
    """Step and slope checks of one bundle's reading (see the module docstring)."""

    def __init__(self, cfg, box):
        self.cfg, self.box = cfg, box
        Ts = cfg.Ts
        self.n_window = max(3, int(round(SLOPE_WINDOW / Ts)))
        self.slope_every = max(1, int(round(SLOPE_EVERY / Ts)))
        self.n_before = max(2, int(round(STEP_BEFORE / Ts)))
        self.settle = int(math.ceil(3.0 * cfg.lag_max / Ts))
        self.readings: deque[tuple[float, float]] = deque(
            maxlen=max(2 * self.n_window, self.n_before))
        self.powers: deque[float] = deque(maxlen=self.settle + 1)   # p of the last samples
        self.sigma = cfg.noise
        self.k = cfg.noise_k
        # the least rate a model watt gives: the slowest rig's heating coefficient
        self.h_lo = box.g_lo / box.C_hi
        self.lags = np.arange(0.0, LAG_LONGEST + 0.5 * LAG_STEP, LAG_STEP)
        self.reset()

    def reset(self) -> None:
        """Forget the history (a start, reset or gap in the readings)."""
        self.readings.clear()
        self.powers.clear()
        self.P: float | None = None       # the power held over the last ``since`` samples [W]
        self.since = 0
        self.rose = False                 # P is at least every power of the settle before it
        self.step: _Step | None = None
        self.outside = 0

    def add(self, t: float, y: float, P_lo: float, P_hi: float,
            P_mean: float | None = None) -> str | None:
        """
        Take reading ``y`` at ``t`` after ``[P_lo, P_hi]`` held since the previous one.

        ``P_mean``: the time average of the power over that sample, if known (else the middle
        of the range). Return the evidence of a lagging or drifting reading, else None.
        """
        p = P_mean if P_mean is not None and P_lo <= P_mean <= P_hi else 0.5 * (P_lo + P_hi)
        if self.step is None and self.readings:
            self.step = self._step_from(p)
        held = P_hi - P_lo <= HELD * P_hi + 0.05
        if held and self.P is not None and self._same(P_hi, self.P):
            self.since += 1
        else:
            self.P, self.since = (P_hi, 1) if held else (None, 0)
            self.rose = held and all(P_hi >= q or self._same(P_hi, q) for q in self.powers)
            self.outside = 0
        self.readings.append((t, y))
        self.powers.append(p)
        if self.step is not None:
            self.step.samples.append((t, y, p))
            if t - self.step.t >= STEP_FIT - 0.5 * self.cfg.Ts:
                step, self.step = self.step, None
                return self._check_step(step)
        return self._check_slope(t, y)

    @staticmethod
    def _same(a: float, b: float) -> bool:
        return abs(a - b) <= HELD * max(a, b) + 0.05

    def _step_from(self, p: float) -> _Step | None:
        """
        Return the step that a sample of power ``p`` starts, if it is one to check.

        The power held before (``self.P``) and the readings under it give the trend; the step
        starts at the last of them.
        """
        P0, cfg = self.P, self.cfg
        if P0 is None or (p - P0) * self.h_lo < STEP_MIN_RATE:
            return None
        past = list(self.readings)[-min(self.since, self.n_before):]
        t_s = past[-1][0]
        ys = [y for _, y in past]
        if len(past) >= self.n_before:
            tm, ym, slope, _ = _line([t for t, _ in past], ys)
            return _Step(t_s, P0, ym + slope * (t_s - tm), slope)
        if P0 <= 0.0 and all(abs(y - cfg.T_amb) <= cfg.idle_band for y in ys):
            return _Step(t_s, P0, sum(ys) / len(ys), 0.0)     # a cold idle rig
        return None

    def _decay(self, y: float) -> float:
        """Return the fastest relative decay [1/s] of a held bundle's slope at reading ``y``."""
        box = self.box
        x = max(y - self.cfg.T_amb + self.cfg.T_amb_tolerance, 0.0)
        return box.lam_hi * (1.0 + 2.0 * box.beta * x) / box.C_lo

    def _check_step(self, step: _Step) -> str | None:
        """Fit the lag of the response to ``step`` (once per step; see the module docstring)."""
        t, y, p = (np.array(c) for c in zip(*step.samples))
        u = t - step.t
        # the highest curve the trend before can follow: a falling one flattens at the box's
        # fastest decay (a rising one is taken straight, which is higher than it can be)
        bend = 0.5 * self._decay(float(y[-1])) * min(step.slope, 0.0)
        d = y - (step.level + step.slope * u - bend * u * u)
        # the extra energy since the step (E) and through each lag (E_L), exactly per sample
        # of constant power
        lags = self.lags
        with np.errstate(divide='ignore'):
            inv = np.where(lags > 0.0, 1.0 / lags, np.inf)
        E = np.zeros_like(lags)
        E_L = np.zeros_like(lags)
        X = np.empty((u.size, lags.size))
        t_prev = step.t
        for k in range(u.size):
            dt, q = t[k] - t_prev, p[k] - step.P0
            t_prev = t[k]
            E_next = E + q * dt
            E_L = E_next - q * lags + (E_L - E + q * lags) * np.exp(-dt * inv)
            E = E_next
            X[k] = E_L
        # the bundle's extra loss since the step: its rise integrated, times a rate the box
        # bounds (the rise is the reading's, so it lags as the loss does)
        D = np.cumsum(d * np.diff(np.concatenate([[step.t], t])))
        k_lo, k_hi = self.box.lam_lo / self.box.C_hi, self._decay(float(y[-1]))
        aa, ab, ad = (X * X).sum(axis=0), D @ X, d @ X
        bb, bd, dd = float(D @ D), float(D @ d), float(d @ d)
        if not aa[0] > 0.0:
            return None
        # least squares of d = h E_L - k D for each lag, k held inside the box
        det = aa * bb - ab * ab
        with np.errstate(divide='ignore', invalid='ignore'):
            k = np.where(det > 0.0, (ab * ad - aa * bd) / det, k_lo)
        k = np.clip(k, k_lo, k_hi)
        h = (ad + k * ab) / aa
        rss = dd + k * k * bb + 2.0 * k * bd - 2.0 * h * (ad + k * ab) + h * h * aa
        best = int(np.argmin(rss))
        healthy = lags <= self.cfg.lag_max + DEAD_MARGIN
        excess = float(rss[healthy].min() - rss[best])
        if healthy[best] or h[best] <= 0.0 or excess <= (self.k * self.sigma) ** 2:
            return None
        return (f'reading lags the power step {u[-1]:.2f} s ago by about {lags[best]:.2f} s '
                f'(a healthy sensor at most {self.cfg.lag_max:g} s; the fit at that lag is '
                f'better by {math.sqrt(excess) / self.sigma:.1f} noise sigmas)')

    def _check_slope(self, t: float, y: float) -> str | None:
        """
        Compare the slopes of the two newest windows under the held power.

        After the power rose to it, a healthy lag only steepens the reading at first; after it
        fell, the reading flattens for up to ``3 lag_max``, which the windows wait out.
        """
        n = self.n_window
        first = 2 * n + (0 if self.rose else self.settle)
        if self.since < first:
            self.outside = 0
            return None
        if (self.since - first) % self.slope_every:
            return None
        recent = list(self.readings)[-2 * n:]
        t_old, _, s_old, sxx_old = _line(*zip(*recent[:n]))
        t_new, _, s_new, sxx_new = _line(*zip(*recent[n:]))
        decayed = s_old * math.exp(-self._decay(y) * (t_new - t_old)) if s_old > 0.0 else s_old
        floor = decayed - self.k * self.sigma * math.sqrt(1.0 / sxx_old + 1.0 / sxx_new)
        if s_new >= floor:
            self.outside = 0
            return None
        self.outside += 1
        if self.outside < 2:
            return None
        return (f'reading {y:.2f} degC slowed from {s_old:+.2f} to {s_new:+.2f} degC/s within '
                f'{t_new - t_old:.2f} s under a held {self.P:.1f} W (a bundle at most to '
                f'{floor:+.2f} degC/s): it lags, drifts or froze')
