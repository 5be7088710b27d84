"""
Condensed MPC of paper eq. 7-8 (SI units) and its QP solver backends.

Prediction over ``N`` samples with the TDE disturbance held (eq. 11):
``X = Phi x_0 + Gam U + Psi d`` where ``X = [x_1; ...; x_N]`` and ``U = [u_0; ...; u_{N-1}]``.
Cost (eq. 7 with SI weights plus a power-change term):

    sum_j  w_theta (theta_j - theta_ref_j)^2 + w_sum (dT1_j + dT2_j - S_j)^2
           + w_u |u_{j-1}|^2 + w_du |u_{j-1} - u_{j-2}|^2,     j = 1..N, u_{-1} = previous input

which is ``1/2 U' H U + f' U`` with ``H`` fixed (built once, rebuilt only when a weight changes)
and ``f`` affine in ``(x_0, d, references, u_prev)``. Constraints: box bounds on every input
(hardware limit, eq. 10 on the first move) and optional horizon rows ``dT_j <= dT_ceiling``
(upper rows ``Gam_T U <= dT_ceiling - free_T``; their right side is clipped at 0 so ``U = 0``
is always feasible: heating can only raise a temperature).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import time

import numpy as np
import scipy.sparse as sp

from . import daqp_direct
from .daqp_direct import DaqpDirect
from .model import DiscreteModel
from .mpc_settings import SOLVERS
from ..compiled import compiled


@dataclass(frozen=True)
class Weights:
    theta: float
    sum: float  # noqa: A003 (a field, read as w.sum: it shadows no builtin in any scope)
    u: float
    du: float


@dataclass
class QPSolution:
    u: np.ndarray | None     # (2N,) W, None when the solver failed
    ok: bool
    message: str
    solve_time_s: float


class Backend:
    """A QP ``min 1/2 U'HU + f'U  s.t. lb <= U <= ub, G U <= h`` solved repeatedly."""

    name = ''

    def __init__(self, H: np.ndarray, G: np.ndarray):
        self.H = H
        self.G = G

    def set_hessian(self, H: np.ndarray) -> None:
        self.H = H

    def bind(self, f: np.ndarray, bu: np.ndarray, bl: np.ndarray) -> None:
        """Take the arrays every later solve gets (the MPC's own); a backend may keep them."""

    def solve(self, f, lb, ub, h) -> tuple[np.ndarray | None, str]:
        raise NotImplementedError

    def solve_stacked(self, f, bu, bl, lb, ub, h) -> tuple[np.ndarray | None, str]:
        """
        :meth:`solve` with the bounds also given stacked as DAQP takes them.

        ``bu = [ub; h]``, ``bl = [lb; -1e30...]`` (``lb``, ``ub``, ``h`` are views of them).
        """
        return self.solve(f, lb, ub, h)


class DaqpBackend(Backend):
    """
    DAQP on one persistent workspace, bounds as simple bounds.

    Bound to the MPC's arrays (:meth:`bind`), it solves through DAQP's C functions
    (:mod:`~scp_ros.control.daqp_direct`, :attr:`direct`), which the controller's compiled step
    also calls; otherwise, or where that route is not available (:attr:`route` says why),
    through DAQP's Python ``Model``.
    """

    name = 'daqp'

    def __init__(self, H, G):
        super().__init__(H, G)
        import daqp
        self._daqp = daqp
        self.model = None
        self.direct: DaqpDirect | None = None
        self.route = 'Python API (not bound)'
        self._bound: tuple[np.ndarray, ...] | None = None

    def set_hessian(self, H):
        super().set_hessian(H)
        self.model = None
        if self._bound is not None:
            self.bind(*self._bound)

    def bind(self, f, bu, bl):
        self._bound = (f, bu, bl)
        self.direct = None
        reason = daqp_direct.unavailable()
        if reason is None:
            try:
                self.direct = DaqpDirect(self.H, self.G, f, bu, bl)
                self.route = 'C API (compiled step)'
            except ValueError as exc:        # DAQP refused to set the matrices up
                reason = str(exc)
        if self.direct is None:
            self.route = f'Python API: {reason}'

    def solve(self, f, lb, ub, h):
        n = lb.shape[0]
        # general rows after the simple bounds (DAQP's convention); they have no lower bound
        bu, bl = np.empty(n + h.shape[0]), np.full(n + h.shape[0], -1e30)
        bu[:n], bu[n:], bl[:n] = ub, h, lb
        return self.solve_stacked(f, bu, bl, lb, ub, h)

    def solve_stacked(self, f, bu, bl, lb, ub, h):
        direct = self.direct
        if direct is not None and f is direct.f and bu is direct.bu and bl is direct.bl:
            flag = direct.solve()
            if flag != 1:
                return None, f'daqp exit flag {flag}'
            return direct.x.copy(), 'ok'
        if self.model is None:
            model = self._daqp.Model()
            flag, _ = model.setup(np.ascontiguousarray(self.H), f, np.ascontiguousarray(self.G),
                                  bu, bl)
            if flag < 0:            # set up again at the next solve, not never again
                return None, f'daqp set-up exit flag {flag}'
            self.model = model
        else:
            self.model.update(f=f, bupper=bu, blower=bl)
        x, _, flag, _ = self.model.solve()
        if flag != 1:
            return None, f'daqp exit flag {flag}'
        return np.asarray(x, dtype=float), 'ok'


# OSQP's accuracy and iteration limit, the same for both routes to it (osqp_direct, qpsolvers_osqp)
OSQP_SETTINGS = {'eps_abs': 1e-7, 'eps_rel': 1e-7, 'polishing': False, 'max_iter': 20000}


class OsqpBackend(Backend):
    """OSQP 1.x used directly: set up once, then only ``q``, ``l``, ``u`` are updated."""

    name = 'osqp_direct'

    def __init__(self, H, G):
        super().__init__(H, G)
        import osqp
        self._osqp = osqp
        self.solver = None

    def set_hessian(self, H):
        super().set_hessian(H)
        self.solver = None

    def solve(self, f, lb, ub, h):
        osqp = self._osqp
        n = self.H.shape[0]
        lower = np.concatenate([lb, np.full(h.shape, -np.inf)])
        u = np.concatenate([ub, h])
        if self.solver is None:
            A = sp.vstack([sp.identity(n, format='csc'), sp.csc_matrix(self.G)], format='csc')
            self.solver = osqp.OSQP()
            self.solver.setup(P=sp.triu(sp.csc_matrix(self.H), format='csc'), q=f, A=A, l=lower,
                              u=u, verbose=False, warm_starting=True, **OSQP_SETTINGS)
        else:
            self.solver.update(q=f, l=lower, u=u)
        res = self.solver.solve(raise_error=False)
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED:
            return None, f'osqp status {res.info.status}'
        return np.asarray(res.x, dtype=float), 'ok'


class QpsolversBackend(Backend):
    """Any solver qpsolvers offers (``solve_qp`` with the previous solution as initial guess)."""

    def __init__(self, H, G, solver: str):
        super().__init__(H, G)
        import qpsolvers
        if solver not in qpsolvers.available_solvers:
            raise ValueError(
                f"parameter 'mpc.solver': qpsolvers backend '{solver}' is not installed "
                f"(available: {', '.join(qpsolvers.available_solvers)})"
            )
        self._qpsolvers = qpsolvers
        self.solver = solver
        self.name = solver if solver in ('quadprog', 'proxqp') else f'qpsolvers_{solver}'
        self._prev = None
        self._Hs = sp.csc_matrix(H) if solver == 'osqp' else H

    def set_hessian(self, H):
        super().set_hessian(H)
        self._Hs = sp.csc_matrix(H) if self.solver == 'osqp' else H

    def solve(self, f, lb, ub, h):
        G = self.G if self.G.shape[0] else None
        hh = h if self.G.shape[0] else None
        kw = {}
        if self.solver == 'osqp':
            G = sp.csc_matrix(G) if G is not None else None
            kw = OSQP_SETTINGS
        x = self._qpsolvers.solve_qp(self._Hs, f, G, hh, lb=lb, ub=ub, solver=self.solver,
                                     initvals=self._prev, **kw)
        if x is None:
            return None, f'{self.solver} found no solution'
        self._prev = x
        return np.asarray(x, dtype=float), 'ok'


def make_backend(solver: str, H: np.ndarray, G: np.ndarray) -> Backend:
    if solver == 'daqp':
        return DaqpBackend(H, G)
    if solver == 'osqp_direct':
        return OsqpBackend(H, G)
    if solver.startswith('qpsolvers_'):
        return QpsolversBackend(H, G, solver[len('qpsolvers_'):])
    if solver in ('quadprog', 'proxqp'):
        return QpsolversBackend(H, G, solver)
    raise ValueError(
        f"parameter 'mpc.solver': unknown solver '{solver}'; one of {', '.join(SOLVERS)}"
    )


class CondensedMPC:
    """Eq. 7-8 condensed to the inputs: matrices built once, vectors updated per step."""

    def __init__(self, model: DiscreteModel, N: int, weights: Weights, solver: str = 'daqp',
                 horizon_temperature_limit: bool = True, tolerance: float = 1e-6):
        if N < 1:
            raise ValueError(f"parameter 'mpc.N_p': horizon must be at least 1, got {N}")
        self.model = model
        self.N = N
        self.nx, self.nu = model.B.shape
        self.tolerance = tolerance
        A, B = model.A, model.B
        nx, nu = self.nx, self.nu
        Phi = np.zeros((N * nx, nx))
        Gam = np.zeros((N * nx, N * nu))
        Psi = np.zeros((N * nx, nx))
        powers = [np.eye(nx)]
        for j in range(N):
            powers.append(powers[-1] @ A)
        S = np.zeros((nx, nx))
        for j in range(
            N
        ):  # row block j is x_{j+1} = A^{j+1} x_0 + sum_i A^{j-i} B u_i + sum A^i d
            Phi[j * nx:(j + 1) * nx] = powers[j + 1]
            S = S + powers[j]
            Psi[j * nx:(j + 1) * nx] = S
            for i in range(j + 1):
                Gam[j * nx:(j + 1) * nx, i * nu:(i + 1) * nu] = powers[j - i] @ B
        self.Phi, self.Gam, self.Psi = Phi, Gam, Psi
        self.i_theta = np.arange(N) * nx
        self._T_rows = np.sort(np.concatenate([np.arange(N) * nx + 2, np.arange(N) * nx + 3]))
        self.Gt = Gam[self.i_theta]                                          # angles
        self.Gs = Gam[np.arange(N) * nx + 2] + Gam[np.arange(N) * nx + 3]     # temperature sums
        self.GT = Gam[self._T_rows]                                          # both temperatures
        # difference operator (D U)_j = u_j - u_{j-1}; u_{-1} (the previous input) enters f
        self.D = np.eye(N * nu) - np.eye(N * nu, k=-nu)
        self.horizon_temperature_limit = horizon_temperature_limit
        self.solver_name = solver
        # per-step data as one matrix-vector product on one stacked vector
        # z = [x0 (nx), d (nx), theta_ref (N), sum_ref (N), u_prev (nu), dT_ceiling (1)]
        self._z = np.zeros(2 * nx + 2 * N + nu + 1)
        self.weights = weights
        self.H = self._hessian(weights)
        self._M = self._data_map(weights)
        self._fh = np.zeros(self._M.shape[0])     # M z, written in place per step
        self.f = self._fh[:N * nu]                # the QP's linear term, a view of it
        self._set_rows()
        self._make_backend()

    def _set_rows(self) -> None:
        """
        Set the horizon rows in use: ``G`` and the bounds stacked as DAQP takes them.

        ``bu = [ub; h]``, ``bl = [lb; -1e30...]`` with views ``ub``, ``lb`` (the bounds on every
        move [W]: the caller's, kept across a change of the rows) and ``h`` (the rows' right side
        :func:`qp_data` writes).
        """
        n = self.N * self.nu
        self.G = np.ascontiguousarray(self._G())
        self.G_transposed = np.ascontiguousarray(self.G.T)     # the check's copy (violation)
        bu, bl = np.full(n + self.G.shape[0], np.inf), np.full(n + self.G.shape[0], -1e30)
        bu[:n], bl[:n] = (self.ub, self.lb) if hasattr(self, 'ub') else (np.inf, -np.inf)
        self.bu, self.bl = bu, bl
        self.ub, self.lb, self.h = bu[:n], bl[:n], bu[n:]

    def _make_backend(self) -> None:
        self.backend = make_backend(self.solver_name, self.H, self.G)
        self.backend.bind(self.f, self.bu, self.bl)

    def _G(self) -> np.ndarray:
        return self.GT if self.horizon_temperature_limit else np.zeros((0, self.N * self.nu))

    def _hessian(self, w: Weights) -> np.ndarray:
        n = self.N * self.nu
        H = 2.0 * (w.theta * self.Gt.T @ self.Gt + w.sum * self.Gs.T @ self.Gs
                   + w.u * np.eye(n) + w.du * self.D.T @ self.D)
        return 0.5 * (H + H.T)

    def _data_map(self, w: Weights) -> np.ndarray:
        """
        ``M`` with ``M z = [f; dT_ceiling - free temperatures]`` (see ``_z``).

        Eq. 7's linear term and the horizon rows' right side (before clipping at 0) as one product
        per step.
        """
        N, nx, nu = self.N, self.nx, self.nu
        free_theta = np.hstack([self.Phi[self.i_theta], self.Psi[self.i_theta]])
        sum_rows = [np.arange(N) * nx + 2, np.arange(N) * nx + 3]
        free_sum = (np.hstack([self.Phi[sum_rows[0]], self.Psi[sum_rows[0]]])
                    + np.hstack([self.Phi[sum_rows[1]], self.Psi[sum_rows[1]]]))
        F_u = np.zeros((N * nu, nu))
        F_u[:nu] = -2.0 * w.du * np.eye(nu)
        F = np.hstack(
            [
                2.0 * (w.theta * self.Gt.T @ free_theta + w.sum * self.Gs.T @ free_sum),
                -2.0 * w.theta * self.Gt.T,
                -2.0 * w.sum * self.Gs.T,
                F_u,
                np.zeros((N * nu, 1)),
            ]
        )
        T_rows = self._T_rows
        ceiling = np.zeros((T_rows.size, F.shape[1]))
        ceiling[:, :2 * nx] = -np.hstack([self.Phi[T_rows], self.Psi[T_rows]])
        ceiling[:, -1] = 1.0
        return np.vstack([F, ceiling])

    def set_weights(self, w: Weights) -> None:
        if w != self.weights:
            self.weights = w
            self.H = self._hessian(w)
            self._M = self._data_map(w)
            self.backend.set_hessian(self.H)

    def set_horizon_temperature_limit(self, on: bool) -> None:
        if on != self.horizon_temperature_limit:
            self.horizon_temperature_limit = on
            self._set_rows()
            self._make_backend()

    def free_response(self, x0: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Predicted ``X`` with ``U = 0`` (stacked ``x_1..x_N``)."""
        return self.Phi @ x0 + self.Psi @ d

    def linear_term(self, free: np.ndarray, theta_ref: np.ndarray, sum_ref: np.ndarray,
                    u_prev: np.ndarray) -> np.ndarray:
        w = self.weights
        N, nx = self.N, self.nx
        e_theta = free[self.i_theta] - theta_ref
        e_sum = free[np.arange(N) * nx + 2] + free[np.arange(N) * nx + 3] - sum_ref
        f = 2.0 * (w.theta * self.Gt.T @ e_theta + w.sum * self.Gs.T @ e_sum)
        f[:self.nu] -= 2.0 * w.du * u_prev
        return f

    def solve(self, x0, d, theta_ref, sum_ref, u_prev, lb, ub, dT_ceiling: float) -> QPSolution:
        """
        Solve one QP.

        ``theta_ref``, ``sum_ref`` of length ``N`` (at ``x_1..x_N``), bounds of length ``2N`` [W],
        ``dT_ceiling`` the horizon temperature limit [degC above ambient].
        """
        c = np.ascontiguousarray
        self.lb[:], self.ub[:] = lb, ub
        qp_data(self._M, self._z, c(x0, dtype=float), c(d, dtype=float),
                c(theta_ref, dtype=float), c(sum_ref, dtype=float), c(u_prev, dtype=float),
                float(dT_ceiling), self._fh, self.h)
        return self.solve_prepared()

    def solve_prepared(self) -> QPSolution:
        """
        Solve the QP whose ``f``, ``h`` :func:`qp_data` wrote last, with the bounds ``lb``, ``ub``.

        A solution that is not finite or violates the constraints by more than the tolerance
        (:func:`violation`) is refused.
        """
        f, lb, ub, h = self.f, self.lb, self.ub, self.h
        start = time.perf_counter()
        try:
            u, message = self.backend.solve_stacked(f, self.bu, self.bl, lb, ub, h)
        except Exception as exc:  # noqa: BLE001 - a solver error must never stop the loop
            u, message = None, f'{self.backend.name} raised {type(exc).__name__}: {exc}'
        elapsed = time.perf_counter() - start
        if u is None:
            return QPSolution(None, False, message, elapsed)
        # a non-finite entry makes the violation nan
        viol = (violation(np.ascontiguousarray(u, dtype=float), lb, ub, self.G_transposed, h)
                if u.shape == lb.shape else math.nan)
        refused = refusal(viol, self.tolerance, ub)
        if refused:
            return QPSolution(None, False, self.refusal_message(refused, viol), elapsed)
        return QPSolution(u, True, 'ok', elapsed)

    def refusal_message(self, refused: int, viol: float) -> str:
        """Say why :func:`refusal` refused a solution (its code ``refused``)."""
        if refused == NOT_FINITE:
            return f'{self.backend.name} returned a non-finite solution'
        return f'{self.backend.name} solution violates constraints by {viol:.3g}'

    def cost(self, U, x0, d, theta_ref, sum_ref, u_prev) -> float:
        """Value of the QP objective (without constants) at ``U``; for tests."""
        f = self.linear_term(self.free_response(x0, d), theta_ref, sum_ref, u_prev)
        return float(0.5 * U @ self.H @ U + f @ U)


@compiled('void(float64[:, ::1], float64[::1], float64[::1], float64[::1], float64[::1], '
          'float64[::1], float64[::1], float64, float64[::1], float64[::1])')
def qp_data(M, z, x0, d, theta_ref, sum_ref, u_prev, dT_ceiling, fh, h):
    """
    Write ``fh = M z`` (the linear term, then the horizon rows' right side) and ``h``.

    ``z = [x0, d, theta_ref, sum_ref, u_prev, dT_ceiling]`` (see ``CondensedMPC._z``); ``h`` the
    rows' right side clipped at 0 (``U = 0`` stays feasible), length 0 without the rows.
    """
    nx, N, nu = x0.shape[0], theta_ref.shape[0], u_prev.shape[0]
    z[:nx] = x0
    z[nx:2 * nx] = d
    z[2 * nx:2 * nx + N] = theta_ref
    z[2 * nx + N:2 * nx + 2 * N] = sum_ref
    z[2 * nx + 2 * N:2 * nx + 2 * N + nu] = u_prev
    z[-1] = dT_ceiling
    fh[:] = np.dot(M, z)          # BLAS's product, as numpy's
    n = N * nu
    for i in range(h.shape[0]):
        h[i] = max(fh[n + i], 0.0)


@compiled('float64(float64[::1], float64[::1], float64[::1], float64[:, ::1], float64[::1])')
def violation(u, lb, ub, Gt, h):
    """
    Return the largest constraint violation of ``u`` (nan if ``u`` or a bound is not finite).

    The largest of ``lb - u``, ``u - ub`` and ``G u - h``; ``Gt`` is ``G`` transposed (the
    product a sum of its rows, which the compiler vectorises).
    """
    worst = -math.inf
    for i in range(u.shape[0]):
        if not (math.isfinite(u[i]) and math.isfinite(lb[i]) and math.isfinite(ub[i])):
            return math.nan
        worst = max(worst, lb[i] - u[i], u[i] - ub[i])
    rows = np.zeros(Gt.shape[1])
    for j in range(Gt.shape[0]):
        for i in range(rows.shape[0]):
            rows[i] += Gt[j, i] * u[j]
    for i in range(rows.shape[0]):
        if not math.isfinite(h[i]):
            return math.nan
        worst = max(worst, rows[i] - h[i])
    return worst


# the codes of refusal()
NOT_FINITE, VIOLATES = 1, 2


@compiled('int64(float64, float64, float64[::1])')
def refusal(viol, tolerance, ub):
    """
    Refuse a solution whose largest violation (:func:`violation`) is ``viol``: 0 (accepted).

    :data:`NOT_FINITE` (nan: a non-finite entry) or :data:`VIOLATES`: above ``tolerance``
    (at least 1e-9) in W and per W of the largest upper bound ``ub``.
    """
    if not math.isfinite(viol):
        return NOT_FINITE
    tol = max(tolerance, 1e-9)
    largest = -math.inf
    for i in range(ub.shape[0]):
        largest = max(largest, ub[i])
    if viol > tol and viol > tol * (1.0 + abs(largest)):
        return VIOLATES
    return 0
