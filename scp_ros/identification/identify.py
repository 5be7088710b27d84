"""
System identification: characterisation data (CSV) -> the ``model`` section of the params file.

One function per test of the paper's protocol (section II-III), each returning a
:class:`FitResult` with every estimate's 95 % confidence interval (from the least-squares
Jacobian or the regression covariance, assuming white residuals), the fit quality (R^2,
residual RMS) of each fitted signal and the data against the fit for a figure.

- ``thermal``: ``C_th dT/dt = P - lambda (T - T_amb)`` seen through the IR sensor's first-order
  lag (known, ``plant.ir.lag_s`` of the config) -> ``C_th``, ``lambda`` (+ ``T_amb``).
- ``isometric``: force against temperature at a fixed length -> ``c`` (the slope is
  ``c + kappa x``; ``kappa`` from the config removes the length part when a displacement column
  is given).
- ``isothermal``: the paper's third-order force-strain fit at each held temperature ->
  ``k(T)``; a line through ``k(T)`` -> ``k`` at ambient and ``kappa``.
- ``dynamic``: a load lifted by the bundle under power steps, ``m xddot = m g - F`` with
  ``F = b xdot + k x + k3 x^3 + c dT + kappa dT x`` (``k``, ``c``, ``kappa`` known) -> ``b``.
- ``joint``: joint angle against both bundle temperatures -> the gain ``c / (2 k r)`` and the
  thermal and mechanical time constants, a check of a full model against joint data.

Each test is fitted in its own module of this package (named as the test); this one reads the
files and dispatches by test name. Bad data raise :class:`IdentificationError` naming the file
and the column.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .dataset import Dataset, IdentificationError, read_csv
from .dynamic import identify_dynamic
from .isometric import identify_isometric
from .isothermal import identify_isothermal
from .joint import identify_joint
from .results import FitResult
from .thermal import identify_thermal

IDENTIFIERS: dict[str, Callable[[Sequence[Dataset], Mapping[str, Any]], FitResult]] = {
    'thermal': identify_thermal,
    'isometric': identify_isometric,
    'isothermal': identify_isothermal,
    'dynamic': identify_dynamic,
    'joint': identify_joint,
}


def identify(test: str, paths: Sequence[str | Path], known: Mapping[str, Any]) -> FitResult:
    """
    Read ``paths`` as ``test`` data and fit.

    ``known`` holds flat config values (``model.k``).
    """
    if test not in IDENTIFIERS:
        raise IdentificationError(f'unknown test {test!r}; expected one of '
                                  f'{", ".join(IDENTIFIERS)}')
    if not paths:
        raise IdentificationError(f'a {test} fit needs at least one data file')
    datasets = [read_csv(p, test) for p in paths]
    with np.errstate(over='ignore', invalid='ignore'):
        result = IDENTIFIERS[test](datasets, known)
    bad = [e.name for e in result.estimates if not math.isfinite(e.value)]
    if bad:
        raise IdentificationError(f'{", ".join(result.files)}: the {test} fit diverged '
                                  f'({", ".join(bad)} not finite)')
    return result
