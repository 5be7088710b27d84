"""
The one way the package compiles its per-sample arithmetic: numba's ``njit``, cached on disk.

Plain-Python functions over floats and small numpy arrays, compiled for the signature given when
their module is imported, never at a first sample (the compiled code is kept next to the module,
or in numba's user cache when that is read-only, so later processes load it in milliseconds;
with nowhere to write, ``NUMBA_CACHE_DIR`` names a folder, else each process compiles anew and
says so). Division by zero gives inf / nan as numpy does, never an exception; bounds are not
checked (the callers own the arrays' shapes). ``f.py_func`` is the same function run by Python
(for tests that compare both).
"""
from __future__ import annotations

import sys

from numba import njit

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
