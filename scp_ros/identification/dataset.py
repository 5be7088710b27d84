"""
What a fit reads: one characterisation test's CSV file, checked, and the known config values.

Bad data raise :class:`IdentificationError` naming the file and the column.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

MIN_POINTS = 20

TESTS = {
    'thermal': ('time_s', 'power_w', 'temperature_c'),
    'isometric': ('time_s', 'temperature_c', 'force_n'),
    'isothermal': ('time_s', 'displacement_m', 'force_n', 'temperature_c'),
    'dynamic': ('time_s', 'power_w', 'temperature_c', 'displacement_m', 'load_kg'),
    'joint': ('time_s', 'duty_1', 'duty_2', 'temperature_1_c', 'temperature_2_c', 'theta_rad'),
}
OPTIONAL = {
    'thermal': ('ambient_c',),
    'isometric': ('displacement_m',),
    'isothermal': (),
    'dynamic': ('ambient_c',),
    'joint': (),
}


class IdentificationError(ValueError):
    """Data that cannot identify anything; the message names the file and the column."""


@dataclass(frozen=True)
class Dataset:
    """One CSV test file: the columns a test uses, as float arrays (SI units, degC)."""

    path: str
    columns: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def has(self, name: str) -> bool:
        return name in self.columns

    @property
    def n(self) -> int:
        return len(self.columns['time_s'])

    def error(self, column: str, problem: str) -> IdentificationError:
        return IdentificationError(f"{self.path}: column '{column}': {problem}")


def read_csv(path: str | Path, test: str) -> Dataset:
    """
    Read one test file: header row, numeric rows.

    The required columns of ``test`` must exist and be finite, with strictly increasing
    ``time_s`` and at least :data:`MIN_POINTS` rows.
    """
    if test not in TESTS:
        raise IdentificationError(f'unknown test {test!r}; expected one of {", ".join(TESTS)}')
    path = Path(path)
    try:
        with path.open(newline='') as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise IdentificationError(f'{path}: cannot read the file ({exc.strerror})') from None
    except UnicodeDecodeError:
        raise IdentificationError(f'{path}: not a text (CSV) file') from None
    if not rows:
        raise IdentificationError(f'{path}: empty file; expected a header row naming the columns')
    header = [h.strip() for h in rows[0]]
    wanted = TESTS[test] + OPTIONAL[test]
    missing = [c for c in TESTS[test] if c not in header]
    if missing:
        raise IdentificationError(
            f"{path}: column '{missing[0]}' is missing (a {test} test needs "
            f"{', '.join(TESTS[test])}; the header has {', '.join(header) or 'nothing'})")
    body = [r for r in rows[1:] if any(cell.strip() for cell in r)]
    columns: dict[str, np.ndarray] = {}
    for name in wanted:
        if name not in header:
            continue
        j = header.index(name)
        values = np.empty(len(body))
        for i, row in enumerate(body):
            cell = row[j].strip() if j < len(row) else ''
            try:
                values[i] = float(cell)
            except ValueError:
                raise IdentificationError(
                    f"{path}: column '{name}': row {i + 2} holds {cell!r}, not a number") from None
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise IdentificationError(
                f"{path}: column '{name}': {bad.size} NaN or infinite value(s), first at row "
                f'{bad[0] + 2}')
        columns[name] = values
    data = Dataset(str(path), columns)
    if data.n < MIN_POINTS:
        raise data.error('time_s', f'only {data.n} rows; a {test} fit needs at least {MIN_POINTS}')
    dt = np.diff(data['time_s'])
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise data.error('time_s', f'time is not strictly increasing at row {i + 3} '
                                   f'({data["time_s"][i]:g} s then {data["time_s"][i + 1]:g} s)')
    return data


def require_excitation(data: Dataset, column: str, min_range: float, unit: str, why: str) -> None:
    """Refuse a test whose input ``column`` spans less than ``min_range``: it excites nothing."""
    span = float(np.ptp(data[column]))
    if span < min_range:
        raise data.error(column, f'spans only {span:.3g} {unit} (needs at least {min_range:g} '
                                 f'{unit}): {why}')


def known_value(known: Mapping[str, Any], name: str, test: str) -> float:
    """Return the known config value ``name`` (``model.k``) a ``test`` fit needs, or refuse."""
    if name not in known:
        raise IdentificationError(f'a {test} fit needs the known value {name}; '
                                  'pass --config FILE with it')
    return float(known[name])


def ir_sensor_lag(known: Mapping[str, Any]) -> float:
    """
    Return the IR sensor's first-order lag [s].

    It is ``plant.ir.lag_s`` (none on a ``plant.nominal`` rig).
    """
    if known.get('plant.nominal', False):
        return 0.0
    return float(known.get('plant.ir.lag_s', 0.0))
