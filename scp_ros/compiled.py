"""
The one way the package compiles its per-sample arithmetic: numba's ``njit``, cached on disk.

Plain-Python functions over floats and small numpy arrays, compiled for the signature given when
their module is imported, never at a first sample (the compiled code is kept next to the module,
or in numba's user cache when that is read-only, so later processes load it in milliseconds).
Division by zero gives inf / nan as numpy does, never an exception; bounds are not checked (the
callers own the arrays' shapes). ``f.py_func`` is the same function run by Python (for tests that
compare both).
"""
from __future__ import annotations

from numba import njit


def compiled(signature: str):
    """Compile the decorated function for ``signature`` (numba's notation) at import."""
    return njit(signature, cache=True, error_model='numpy', nogil=True)
