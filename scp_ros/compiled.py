"""
The one way the package compiles its per-sample arithmetic: numba's ``njit``, cached on disk.

Plain-Python functions over floats and small numpy arrays, compiled for the signature given when
their module is imported, never at a first sample (the compiled code is kept next to the module,
or in numba's user cache when that is read-only, so later processes load it in milliseconds;
with nowhere to write, ``NUMBA_CACHE_DIR`` names a folder, else each process compiles anew and
says so). Division by zero gives inf / nan as numpy does, never an exception; bounds are not
checked (the callers own the arrays' shapes). ``f.py_func`` is the same function run by Python
(for tests that compare both); :func:`entry_point` calls it without numba's type dispatch.
"""
from __future__ import annotations

import sys

from numba import njit
import numpy as np

_OPTIONS = {'error_model': 'numpy', 'nogil': True}
_warned = []


def compiled(signature: str):
    """Compile the decorated function for ``signature`` (numba's notation) at import."""
    def decorate(func):
        try:
            return njit(signature, cache=True, **_OPTIONS)(func)
        except RuntimeError as exc:       # numba: 'cannot cache function ...: no locator'
            if 'cannot cache' not in str(exc):
                raise
            if not _warned:
                _warned.append(True)
                print(f'scp_ros: no writable place for the compiled code ({exc}); compiling in '
                      'this process (about 15 s at start-up): set NUMBA_CACHE_DIR to a '
                      'writable folder', file=sys.stderr)
            return njit(signature, cache=False, **_OPTIONS)(func)
    return decorate


def entry_point(func):
    """
    Return the compiled ``func`` as a plain call, numba's type dispatch skipped.

    For a per-sample call whose arguments are always of its one declared signature (the
    package's own contiguous float64 arrays, floats, its step state): the dispatch looks each
    argument's type up in Python first (1.5 us for the controller's step state alone), the
    call itself then converts them as usual (0.2-0.9 us).
    """
    (signature,) = func.signatures
    return func.overloads[signature].entry_point


def assign_in_place(owner, name: str, values) -> None:
    """
    Set ``owner.name`` to the array ``values``, in place when it already has their shape.

    A compiled step that holds an object's arrays (not the object) keeps working on the live
    ones when a setting is changed.
    """
    current = getattr(owner, name, None)
    if isinstance(current, np.ndarray) and current.shape == np.shape(values):
        current[...] = values
    else:
        setattr(owner, name, np.array(values, dtype=float))
