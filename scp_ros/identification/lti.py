"""
Responses of linear time-invariant systems to sampled inputs (exact zero-order hold).

The identification fits simulate their models here: :func:`lti_response` for a state-space
model with piecewise-constant inputs, :func:`first_order_lag` for a lag driven by a smooth input.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm
from scipy.signal import lfilter


def _mode_step(w, h):
    """
    Exact ZOH step of ``z' = w z + v``: ``z+ = a z + g v``.

    Here ``a = e^{w h}`` and ``g = (a - 1) / w``.
    """
    a = np.exp(w * h)
    small = np.abs(w * h) < 1e-12
    g = np.where(small, h, (a - 1.0) / np.where(small, 1.0, w))
    return a, g


def lti_response(A: np.ndarray, B: np.ndarray, t: np.ndarray, u: np.ndarray,
                 x0: np.ndarray) -> np.ndarray:
    """
    States at the times ``t`` of ``x' = A x + B u`` with ``u[k]`` held over ``[t_k, t_k+1)``.

    The hold is an exact zero-order hold. Modal form: one recursive filter per mode for uniform
    sampling, a per-sample modal step otherwise; matrix exponentials only for a defective ``A``.
    Returns shape ``(len(t), n)``.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    u = np.asarray(u, dtype=float).reshape(len(t), -1)
    dt = np.diff(t)
    X = np.empty((len(t), n))
    X[0] = x0
    if len(t) == 1:
        return X
    w, V = np.linalg.eig(A)
    if np.linalg.cond(V) < 1e8:
        Vinv = np.linalg.inv(V)
        z0 = Vinv @ x0
        W = u[:-1] @ (Vinv @ B).T
        Z = np.empty((len(t) - 1, n), dtype=complex)
        if np.allclose(dt, dt[0], rtol=1e-6, atol=0.0):
            a, g = _mode_step(w, dt[0])
            k = np.arange(1, len(t))[:, None]
            for i in range(n):
                Z[:, i] = lfilter([g[i]], [1.0, -a[i]], W[:, i])
            Z += a[None, :] ** k * z0[None, :]
        else:
            a, g = _mode_step(w[None, :], dt[:, None])
            gW = g * W
            z = z0.astype(complex)
            for i in range(len(dt)):
                z = a[i] * z + gW[i]
                Z[i] = z
        X[1:] = np.real(Z @ V.T)
        return X
    m = B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    x = np.asarray(x0, dtype=float)
    for i, h in enumerate(dt):
        key = round(float(h), 12)
        if key not in cache:
            E = expm(M * h)
            cache[key] = (E[:n, :n], E[:n, n:])
        Ad, Bd = cache[key]
        x = Ad @ x + Bd @ u[i]
        X[i + 1] = x
    return X


def first_order_lag(t: np.ndarray, u: np.ndarray, tau: float, y0: float) -> np.ndarray:
    """``tau y' = u - y`` for a sampled smooth ``u`` (mean of both ends held per sample)."""
    u_mid = np.append(0.5 * (u[:-1] + u[1:]), u[-1])
    return lti_response(np.array([[-1.0 / tau]]), np.array([[1.0 / tau]]), t, u_mid,
                        np.array([y0]))[:, 0]
