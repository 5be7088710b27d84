"""
Setpoint profiles as functions of time, with preview over a horizon.

A :class:`Profile` gives the desired angle [rad] and either a stiffness [N m/rad] or the paper's
temperature offset ``T_s`` [degC] at any time, and knows its angle steps (for the metrics'
steady-state windows). The paper's experiments (design notes, "The paper's experiments") are
named profiles; others come from flags or a profile YAML.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from ..units import DEG


class ProfileError(ValueError):
    """A profile definition that cannot be used; the message names the field."""


@dataclass(frozen=True)
class Constant:
    value: float

    def __call__(self, t):
        return np.full(np.shape(t), self.value, dtype=float) if np.ndim(t) else self.value


@dataclass(frozen=True)
class Steps:
    """Piecewise constant: ``values[i]`` from ``times[i]`` on (``times[0]`` <= every t used)."""

    times: tuple[float, ...]
    values: tuple[float, ...]

    def __post_init__(self):
        if len(self.times) != len(self.values) or not self.times:
            raise ProfileError('steps: times and values must be non-empty and of the same length')
        if any(b <= a for a, b in zip(self.times, self.times[1:])):
            raise ProfileError('steps: times must be strictly increasing')

    def __call__(self, t):
        idx = np.searchsorted(np.asarray(self.times), t, side='right') - 1
        vals = np.asarray(self.values)[np.clip(idx, 0, len(self.values) - 1)]
        return vals if np.ndim(t) else float(vals)


@dataclass(frozen=True)
class Sines:
    """``offset + sum_i amplitude_i sin(2 pi f_i t + phase_i)``."""

    offset: float
    amplitudes: tuple[float, ...]
    frequencies: tuple[float, ...]
    phases: tuple[float, ...] = ()

    def __post_init__(self):
        if len(self.amplitudes) != len(self.frequencies):
            raise ProfileError('sine: amplitudes and frequencies must have the same length')
        if self.phases and len(self.phases) != len(self.amplitudes):
            raise ProfileError('sine: phases must match amplitudes in length')

    def __call__(self, t):
        t_arr = np.asarray(t, dtype=float)
        out = np.full(t_arr.shape, self.offset)
        phases = self.phases or (0.0,) * len(self.amplitudes)
        for a, f, p in zip(self.amplitudes, self.frequencies, phases):
            out = out + a * np.sin(2.0 * math.pi * f * t_arr + p)
        return out if np.ndim(t) else float(out)


@dataclass(frozen=True)
class Profile:
    """Angle [rad] plus a stiffness [N m/rad] or temperature offset [degC] over ``duration`` s."""

    name: str
    duration: float
    angle: Any
    stiffness: Any = None
    temperature_offset: Any = None
    angle_step_times: tuple[float, ...] = (0.0,)
    settle_s: float = 20.0
    notes: str = ''

    def __post_init__(self):
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ProfileError(
                f'profile {self.name}: duration must be a positive number of seconds'
            )
        if self.stiffness is not None and self.temperature_offset is not None:
            raise ProfileError(
                f'profile {self.name}: give a stiffness or a temperature offset, not both'
            )

    def steady_windows(self, margin_s: float = 0.8) -> list[tuple[float, float]]:
        """
        Return the windows where the metrics judge tracking, as ``[(start, end)]``.

        Each runs from ``settle_s`` after an angle step to ``margin_s`` before the next (or the
        end).
        """
        steps = list(self.angle_step_times) + [self.duration + margin_s]
        return [(a + self.settle_s, b - margin_s) for a, b in zip(steps, steps[1:])
                if b - margin_s > a + self.settle_s]


#: stiffness_hold's joint stiffness commands [N m/rad]: the paper's T_s 5, 10, 15 degC at 5 deg
#: converted with the default model, ``r^2 (2 k + kappa (K |theta_d| + T_s))`` (r 0.025 m, k 319
#: N/m, kappa 3 N/(m degC), K 200 degC/rad), to 0.1 mN m/rad.
STIFFNESS_HOLD_COMMANDS = (0.4408, 0.4502, 0.4596)


def stiffness_hold() -> Profile:
    """
    Fig. 8: hold 5 deg while the joint stiffness steps every 60 s (180 s).

    The commands are :data:`STIFFNESS_HOLD_COMMANDS` (the paper's T_s steps 5 -> 10 -> 15 degC
    as the default model's stiffness). With the 10 g tip weight at 5 deg the truth can hold
    0.424-0.471 N m/rad at ``plant.kappa`` 1.5, 0.451-0.539 at 3 and 0.492-0.621 at 5 (bundles
    within 79 degC, :func:`scp_ros.experiments.metrics.reachable_stiffness`): no command is
    reachable on both the softest and the stiffest of these, and the metrics report the
    unreachable part.
    """
    return Profile('stiffness_hold', 180.0, Constant(5 * DEG),
                   stiffness=Steps((0.0, 60.0, 120.0), STIFFNESS_HOLD_COMMANDS), settle_s=20.0)


def angle_steps() -> Profile:
    """Fig. 9: angle 5 <-> 10 deg every 60 s; T_s 5 <-> 10 degC every 60 s, offset 30 s (240 s)."""
    return Profile(
        'angle_steps',
        240.0,
        Steps((0.0, 60.0, 120.0, 180.0), (5 * DEG, 10 * DEG, 5 * DEG, 10 * DEG)),
        temperature_offset=Steps((0.0, 30.0, 90.0, 150.0, 210.0), (5.0, 10.0, 5.0, 10.0, 5.0)),
        angle_step_times=(0.0, 60.0, 120.0, 180.0),
        settle_s=15.0,
    )


def composite_sine() -> Profile:
    """
    Fig. 10: angle 7.5 + 1.5 sin(2 pi 0.02 t) + 1.0 sin(2 pi 0.1 t) deg.

    T_s = 10 + 5 sin(2 pi 0.01 t) degC.
    """
    return Profile('composite_sine', 200.0, Sines(7.5 * DEG, (1.5 * DEG, 1.0 * DEG), (0.02, 0.1)),
                   temperature_offset=Sines(10.0, (5.0,), (0.01,)), settle_s=20.0)


def tde_ablation() -> Profile:
    """
    Fig. 7: set-point regulation at 5 deg, T_s 10 degC, under the paper's disturbance.

    The runner adds ``d_k``; see :func:`paper_disturbance`.
    """
    return Profile('tde_ablation', 120.0, Constant(5 * DEG), temperature_offset=Constant(10.0),
                   settle_s=20.0)


def paper_disturbance(t):
    """
    Return the paper's simulated disturbance ``d_k`` at ``t``.

    ``d_k = 0.0005 (1 + 0.01 sin(2 pi 0.01 t)) [1, 1, 1, 1]``, per sample, in the model's state
    units.
    """
    return 0.0005 * (1.0 + 0.01 * np.sin(2.0 * math.pi * 0.01 * np.asarray(t))) * np.ones(4)


PAPER_EXPERIMENTS = {
    'stiffness_hold': stiffness_hold,
    'angle_steps': angle_steps,
    'composite_sine': composite_sine,
    'tde_ablation': tde_ablation,
}


def constant(angle: float, stiffness: float | None = None, temperature_offset: float | None = None,
             duration: float = 3600.0) -> Profile:
    """Hold one angle [rad] with a stiffness [N m/rad] or T_s [degC] (default T_s = 10 degC)."""
    if stiffness is None and temperature_offset is None:
        temperature_offset = 10.0
    return Profile(
        'constant',
        duration,
        Constant(angle),
        stiffness=None if stiffness is None else Constant(stiffness),
        temperature_offset=None if temperature_offset is None else Constant(temperature_offset),
    )


class StallingScalars:
    """
    Scalar setpoints from a publisher that stalls and then sends its backlog at once.

    Each sample's value is queued; the publisher delivers its queue every sample for a random
    ``between`` samples, then stalls for ``burst - 1`` samples and delivers the ``burst``
    queued values together, all timed at the sample they arrive in (as a stalled ``setpoint``
    process under load looks to the controller). Seeded: the same seed gives the same stalls.
    """

    def __init__(self, seed: int = 0, burst: tuple[int, int] = (5, 8),
                 between: tuple[int, int] = (3, 8)):
        self.burst, self.between = burst, between
        self._rng = np.random.default_rng(seed)
        self._queue: list[float] = []
        self._regular_left = int(self._rng.integers(between[0], between[1] + 1))
        self._stall_left = 0

    def deliver(self, t: float, value: float) -> list[tuple[float, float]]:
        """Queue this sample's ``value``; return the ``(time [s], value)`` pairs sent at ``t``."""
        self._queue.append(float(value))
        if self._stall_left > 0:
            self._stall_left -= 1
            if self._stall_left > 0:
                return []
        elif self._regular_left > 0:
            self._regular_left -= 1
        else:
            self._stall_left = int(self._rng.integers(self.burst[0], self.burst[1] + 1)) - 1
            self._regular_left = int(self._rng.integers(self.between[0], self.between[1] + 1))
            return []
        sent, self._queue = [(t, v) for v in self._queue], []
        return sent


def _signal(spec: Any, what: str, scale: float = 1.0):
    """
    Build a signal from a YAML value.

    The value is a number, ``{steps: {times, values}}`` or ``{sine: {...}}``.
    """
    if isinstance(spec, bool):
        raise ProfileError(f'{what}: expected a number or a mapping, got {spec!r}')
    if isinstance(spec, (int, float)):
        if not math.isfinite(spec):
            raise ProfileError(f'{what}: {spec!r} is not a finite number')
        return Constant(float(spec) * scale)
    if not isinstance(spec, Mapping) or len(spec) != 1:
        raise ProfileError(
            f'{what}: expected a number, {{steps: ...}} or {{sine: ...}}, got {spec!r}'
        )
    kind, body = next(iter(spec.items()))
    try:
        if kind == 'steps':
            return Steps(tuple(float(t) for t in body['times']),
                         tuple(float(v) * scale for v in body['values']))
        if kind == 'sine':
            return Sines(float(body.get('offset', 0.0)) * scale,
                         tuple(float(a) * scale for a in body['amplitudes']),
                         tuple(float(f) for f in body['frequencies']),
                         tuple(float(p) for p in body.get('phases', ())))
    except (KeyError, TypeError) as exc:
        raise ProfileError(f'{what}: {kind} needs {exc}') from None
    raise ProfileError(f"{what}: unknown signal type '{kind}' (use steps or sine)")


def profile_from_mapping(doc: Mapping[str, Any], name: str = 'custom') -> Profile:
    """
    Build a profile from a mapping.

    The mapping has ``duration`` [s], ``angle_deg`` (or ``angle`` in rad), and optionally
    ``stiffness`` [N m/rad] or ``temperature_offset`` [degC], ``settle_s``.
    """
    known = {
        'duration',
        'angle_deg',
        'angle',
        'stiffness',
        'temperature_offset',
        'settle_s',
        'name',
    }
    unknown = set(doc) - known
    if unknown:
        raise ProfileError(
            f'profile {name}: unknown keys {sorted(unknown)}; allowed: {sorted(known)}'
        )
    if ('angle' in doc) == ('angle_deg' in doc):
        raise ProfileError(f'profile {name}: give exactly one of angle (rad) or angle_deg')
    angle = (
        _signal(doc['angle'], 'angle')
        if 'angle' in doc
        else _signal(doc['angle_deg'], 'angle_deg', DEG)
    )
    steps = angle.times if isinstance(angle, Steps) else (0.0,)
    try:
        duration = float(doc.get('duration', 3600.0))
    except (TypeError, ValueError):
        raise ProfileError(
            f"profile {name}: duration {doc.get('duration')!r} is not a number"
        ) from None
    return Profile(
        str(doc.get('name', name)),
        duration,
        angle,
        stiffness=_signal(doc['stiffness'], 'stiffness') if 'stiffness' in doc else None,
        temperature_offset=(
            _signal(doc['temperature_offset'], 'temperature_offset')
            if 'temperature_offset' in doc
            else None
        ),
        angle_step_times=tuple(steps),
        settle_s=float(doc.get('settle_s', 20.0)),
    )


def profile_from_yaml(path: str | Path) -> Profile:
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ProfileError(f'profile file {path}: {exc}') from None
    if not isinstance(doc, Mapping):
        raise ProfileError(f'profile file {path}: expected a mapping')
    return profile_from_mapping(doc, path.stem)


def step(start: float, end: float, at: float = 10.0, duration: float = 60.0, **kw) -> Profile:
    """Angle step [rad] from ``start`` to ``end`` at ``at`` s."""
    return _with_tail(Profile('step', duration, Steps((0.0, at), (start, end)),
                              angle_step_times=(0.0, at), settle_s=kw.pop('settle_s', 15.0)), **kw)


def multi_step(values: Sequence[float], period: float = 60.0, **kw) -> Profile:
    """Angles [rad] each held for ``period`` s."""
    times = tuple(period * i for i in range(len(values)))
    return _with_tail(Profile('multi_step', period * len(values), Steps(times, tuple(values)),
                              angle_step_times=times, settle_s=kw.pop('settle_s', 15.0)), **kw)


def sine(
    offset: float, amplitude: float, frequency: float, duration: float = 200.0, **kw
) -> Profile:
    """Angle sine [rad] ``offset + amplitude sin(2 pi f t)``."""
    return _with_tail(Profile('sine', duration, Sines(offset, (amplitude,), (frequency,))), **kw)


def _with_tail(
    p: Profile, stiffness: float | None = None, temperature_offset: float | None = None
) -> Profile:
    if stiffness is None and temperature_offset is None:
        temperature_offset = 10.0
    return Profile(
        p.name,
        p.duration,
        p.angle,
        stiffness=None if stiffness is None else Constant(stiffness),
        temperature_offset=None if temperature_offset is None else Constant(temperature_offset),
        angle_step_times=p.angle_step_times,
        settle_s=p.settle_s,
    )


def named_profile(name: str) -> Profile:
    """One of the paper's experiments by name."""
    try:
        return PAPER_EXPERIMENTS[name]()
    except KeyError:
        raise ProfileError(
            f"unknown profile '{name}'; known: {', '.join(PAPER_EXPERIMENTS)}"
        ) from None
