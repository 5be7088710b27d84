"""
DAQP's own C functions on one persistent workspace, called from compiled code.

:class:`~scp_ros.control.mpc.DaqpBackend` solves through DAQP's Python ``Model`` (``update`` then
``solve``: a Python call each, a copy of the solution). The controller's compiled step instead
calls the two C functions that ``Model`` calls, ``daqp_update_ldp`` and ``daqp_solve``, on a
workspace set up here exactly as ``Model.setup`` does (``allocate_daqp_settings``, then
``setup_daqp_main`` with the default settings), with the problem pointing at the MPC's own
``f``, ``bu``, ``bl`` and the solution written into :attr:`DaqpDirect.x`: the same solver, the
same arithmetic, no Python between the QP's data and its solution.

The structs' layouts are DAQP's C headers of the releases in :data:`WORKSPACE_BYTES`; any other
installed release, or a build whose answer to a small known QP differs from ``daqp.solve``'s,
keeps the Python route (:func:`unavailable` says why). The calls go through function addresses
held in an array (:func:`_call_update`, :func:`_call_solve`), so the compiled code is cacheable.
"""
from __future__ import annotations

import ctypes
from functools import lru_cache
import importlib.metadata

from llvmlite import ir
from numba import types
from numba.extending import intrinsic
import numpy as np

from ..compiled import compiled

# sizeof(DAQPWorkspace) per DAQP release whose headers this module follows (csrc/include/types.h)
WORKSPACE_BYTES = {'0.11.0': 328}
# DAQP's infinite bound (constants.h)
DAQP_INF = 1e30
# DAQP_UPDATE_v | DAQP_UPDATE_d (constants.h): a new linear term and new bounds, as Model.update
UPDATE_F_AND_BOUNDS = 4 | 8
# the entries of DaqpDirect.handle
UPDATE_FN, SOLVE_FN, WORK, PROBLEM, RESULT = range(5)
# DAQPResult (api.h) as float64 words: x, lam, fval, soft_slack, (exitflag, iter), (nodes),
# solve_time, setup_time; exitflag is the int32 at byte 32
RESULT_WORDS, EXITFLAG_INT32, SOLVE_TIME_WORD = 8, 8, 6


class _Problem(ctypes.Structure):
    """DAQPProblem (types.h)."""

    _fields_ = [('n', ctypes.c_int), ('m', ctypes.c_int), ('ms', ctypes.c_int),
                ('H', ctypes.c_void_p), ('f', ctypes.c_void_p), ('A', ctypes.c_void_p),
                ('bupper', ctypes.c_void_p), ('blower', ctypes.c_void_p),
                ('sense', ctypes.c_void_p), ('break_points', ctypes.c_void_p),
                ('nh', ctypes.c_int), ('problem_type', ctypes.c_int)]


class _Result(ctypes.Structure):
    """DAQPResult (api.h)."""

    _fields_ = [('x', ctypes.c_void_p), ('lam', ctypes.c_void_p), ('fval', ctypes.c_double),
                ('soft_slack', ctypes.c_double), ('exitflag', ctypes.c_int),
                ('iter', ctypes.c_int), ('nodes', ctypes.c_int),
                ('solve_time', ctypes.c_double), ('setup_time', ctypes.c_double)]


@intrinsic
def _call_update(typingctx, fn, mask, work, problem):
    """``int daqp_update_ldp(int mask, DAQPWorkspace*, DAQPProblem*)`` at the address ``fn``."""
    sig = types.int32(types.int64, types.int32, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        fn, mask, work, problem = args
        ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.IntType(32), [ir.IntType(32), ptr, ptr])
        return builder.call(builder.inttoptr(fn, fnty.as_pointer()),
                            [mask, builder.inttoptr(work, ptr), builder.inttoptr(problem, ptr)])
    return sig, codegen


@intrinsic
def _call_solve(typingctx, fn, result, work):
    """``void daqp_solve(DAQPResult*, DAQPWorkspace*)`` at the address ``fn``."""
    sig = types.void(types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        fn, result, work = args
        ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr, ptr])
        builder.call(builder.inttoptr(fn, fnty.as_pointer()),
                     [builder.inttoptr(result, ptr), builder.inttoptr(work, ptr)])
        return context.get_dummy_value()
    return sig, codegen


@compiled('int64(int64[::1], float64[::1])')
def solve_bound(handle, result):
    """
    Solve the QP the workspace ``handle`` is bound to, with its ``f`` and bounds as they are now.

    Return DAQP's exit flag (1: optimal; the update's own flag if it failed); the solution is in
    the bound ``x``, DAQP's solve time [s] in ``result[SOLVE_TIME_WORD]``.
    """
    result[SOLVE_TIME_WORD] = 0.0          # no time but this solve's
    flag = _call_update(handle[UPDATE_FN], np.int32(UPDATE_F_AND_BOUNDS), handle[WORK],
                        handle[PROBLEM])
    if flag < 0:
        return flag
    _call_solve(handle[SOLVE_FN], handle[RESULT], handle[WORK])
    return result.view(np.int32)[EXITFLAG_INT32]


def _library():
    import daqp
    return ctypes.CDLL(daqp.__file__)


class DaqpDirect:
    """
    One DAQP workspace for ``min 1/2 x'Hx + f'x  s.t. bl <= [x; G x] <= bu``.

    It is bound to the caller's arrays ``f``, ``bu``, ``bl`` (read at every solve, so they must
    stay these arrays; what they hold when it is built does not matter); the solution goes to
    :attr:`x`. ``H`` and ``G`` are copied.
    """

    def __init__(self, H: np.ndarray, G: np.ndarray, f: np.ndarray, bu: np.ndarray,
                 bl: np.ndarray):
        lib = _library()
        n, m = H.shape[0], bu.shape[0]
        self.H, self.G = np.array(H, dtype=float, order='C'), np.array(G, dtype=float, order='C')
        self.f, self.bu, self.bl = f, bu, bl
        self.sense = np.zeros(m, dtype=np.intc)
        self.x, self.lam = np.zeros(n), np.zeros(m)
        for name, a in (('f', f), ('bu', bu), ('bl', bl)):
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError(f'DaqpDirect: {name} must be a contiguous float64 array')
        if f.shape != (n,) or bl.shape != (m,) or self.G.shape != (m - n, n):
            raise ValueError(f'DaqpDirect: shapes H {H.shape}, G {self.G.shape}, f {f.shape}, '
                             f'bu {bu.shape}, bl {bl.shape} do not fit together')
        # set up on neutral data (no bound active): only H and G are factorised here, every
        # solve updates the LDP from the bound arrays as Model.update does
        neutral = np.zeros(n), np.full(m, DAQP_INF), np.full(m, -DAQP_INF)
        self._problem = _Problem(n, m, n, self.H.ctypes.data, neutral[0].ctypes.data,
                                 self.G.ctypes.data if self.G.size else None,
                                 neutral[1].ctypes.data, neutral[2].ctypes.data,
                                 self.sense.ctypes.data, None, 0, 0)
        self.result = np.zeros(RESULT_WORDS)
        header = _Result.from_buffer(self.result)
        header.x, header.lam = self.x.ctypes.data, self.lam.ctypes.data
        self._work = ctypes.create_string_buffer(WORKSPACE_BYTES[importlib.metadata.version(
            'daqp')])
        self._lib = lib
        lib.allocate_daqp_settings(self._work)
        setup_time = ctypes.c_double()
        flag = lib.setup_daqp_main(ctypes.byref(self._problem), self._work,
                                   ctypes.byref(setup_time), 0)
        self._set_up = flag >= 0
        if not self._set_up:
            raise ValueError(f'DaqpDirect: DAQP set-up failed (exit flag {flag})')
        self._problem.f, self._problem.bupper, self._problem.blower = (
            f.ctypes.data, bu.ctypes.data, bl.ctypes.data)
        address = ctypes.addressof
        self.handle = np.array([ctypes.cast(lib.daqp_update_ldp, ctypes.c_void_p).value,
                                ctypes.cast(lib.daqp_solve, ctypes.c_void_p).value,
                                address(self._work), address(self._problem),
                                self.result.ctypes.data], dtype=np.int64)

    def solve(self) -> int:
        """Solve with the bound arrays as they are now; DAQP's exit flag (1: optimal)."""
        return int(solve_bound(self.handle, self.result))

    def __del__(self):
        if getattr(self, '_set_up', False):
            self._set_up = False
            self._lib.free_daqp_workspace(self._work)   # Model's order: it frees the settings
            self._lib.free_daqp_ldp(self._work)


@lru_cache(maxsize=1)
def unavailable() -> str | None:
    """
    Say why the C route cannot be used here (None: it can).

    The installed DAQP must be a release in :data:`WORKSPACE_BYTES` and give its ``Model``'s
    answer, bit for bit, to a small QP with bounds and a general row (both sides active), set up
    and then updated.
    """
    try:
        version = importlib.metadata.version('daqp')
        import daqp
    except (importlib.metadata.PackageNotFoundError, ImportError) as exc:
        return f'daqp is not installed ({exc})'
    if version not in WORKSPACE_BYTES:
        return (f'daqp {version} is not a release whose C layout scp_ros knows '
                f'({", ".join(WORKSPACE_BYTES)}): its Python API is used')
    H = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]])
    G = np.array([[1.0, 1.0, 1.0]])
    f = np.array([-8.0, -3.0, 1.0])
    bu = np.array([1.5, 2.0, 2.0, 2.0])
    bl = np.array([-1.0, -1.0, 0.25, -1e30])
    model = daqp.Model()
    model.setup(H, f, G, bu, bl)
    try:
        direct = DaqpDirect(H, G, f, bu, bl)
    except (OSError, AttributeError, ValueError) as exc:
        return f'daqp {version}: its C functions could not be called ({exc})'
    for f_last in (1.0, -5.0):          # as set up, then updated (the bound row no longer active)
        f[2] = f_last
        flag = direct.solve()
        model.update(f=f, bupper=bu, blower=bl)
        x, _, expected_flag, _ = model.solve()
        if flag != expected_flag or not np.array_equal(direct.x, x):
            return (f'daqp {version}: the C route answered a known QP with {direct.x} (flag '
                    f'{flag}), daqp.Model with {x} (flag {expected_flag}): its Python API is '
                    'used')
    return None
