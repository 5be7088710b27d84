"""
Controller benchmarks: MPC step time per solver, horizon scaling and the offline speed.

Measured: the MPC step time per solver on a real closed-loop sequence, a naive baseline measured
in the same run, horizon scaling, and the offline closed loop's real-time factor.

Every solver replays the same recorded sequence of samples and setpoints (taken from a closed
loop of the default controller on the truth plant), so the figures compare like with like; the
first moves are compared against the default solver's to show equal accuracy. Next to the default
(DAQP) step, :func:`bare_daqp` solves the very QPs that replay handed to DAQP again, with nothing
but DAQP's own ``update`` + ``solve`` on one workspace (and cold, ``daqp.solve`` from scratch):
the step's cost beyond the solve is the package's own; :func:`step_parts` says where it goes.
"""
from __future__ import annotations

from dataclasses import dataclass
import time

import numpy as np

from scp_ros.config.loader import JointConfig
from scp_ros.control import controller as controller_module
from scp_ros.control.controller import JointController
from scp_ros.control.joint_sample import JointSample
from scp_ros.control.mpc import CondensedMPC
from scp_ros.control.mpc_settings import SOLVERS
from scp_ros.experiments.profiles import Profile
from scp_ros.experiments.runner import ProfileSetpoints, run_profile
from scp_ros.hardware.bridge import SampleProcessor
from scp_ros.sim.rig import SimulatedRig


def stats_ms(seconds) -> dict:
    a = np.asarray(seconds, dtype=float) * 1e3
    return {'median': float(np.median(a)), 'p99': float(np.percentile(a, 99)),
            'max': float(a.max()), 'mean': float(a.mean()), 'n': int(a.size)}


@dataclass
class Recording:
    """Samples a closed loop fed to the controller, in order."""

    samples: list[JointSample]
    duties: np.ndarray


def record_closed_loop(config: JointConfig, profile: Profile, duration: float) -> Recording:
    """Run the default controller in closed loop on the truth plant; keep every sample."""
    rig = SimulatedRig(config)
    proc = SampleProcessor.from_values(config.values)
    ctrl = JointController(config.values)
    sp = ProfileSetpoints(profile, ctrl, rig.Ts, duration)
    samples, duties = [], []
    for _ in range(int(round(duration / rig.Ts))):
        s = proc.process(rig.frame())
        sp.apply(s.t)
        res = ctrl.step(s)
        samples.append(s)
        duties.append(res.duty)
        rig.apply(res.duty)
    return Recording(samples, np.array(duties))


class NaiveController(JointController):
    """
    The baseline: rebuilds the whole condensed QP with numpy every step.

    It solves it with ``qpsolvers.solve_qp(..., solver='osqp')`` (no persistent solver, no warm
    start).
    """

    def step(self, sample):
        self.mpc = CondensedMPC(self.dm, self.N, self._weights(self.values), 'qpsolvers_osqp',
                                self.values['mpc.horizon_temperature_limit'],
                                self.values['mpc.solver_tolerance'])
        self.mpc.lb[:], self.mpc.ub[:] = 0.0, self.p_max
        return super().step(sample)


def replay(config: JointConfig, profile: Profile, rec: Recording, controller_cls=JointController,
           keep_qps: bool = False, **overrides) -> dict:
    """
    Time ``controller.step`` (vector update + TDE + solve) over the recorded samples.

    ``keep_qps``: also return each QP the backend got (``qps``: copies of f and of the stacked
    bounds bu, bl) and the backend (``backend``), for :func:`bare_daqp`.
    """
    cfg = config.with_values(**overrides) if overrides else config
    ctrl = controller_cls(cfg.values)
    sp = ProfileSetpoints(profile, ctrl, cfg.sample_time, rec.samples[-1].t + cfg.sample_time)
    qps: list[tuple[np.ndarray, ...]] = []
    mpc = ctrl.mpc
    step_s, solve_s, duties = [], [], []
    for s in rec.samples:
        sp.apply(s.t)
        t0 = time.perf_counter_ns()
        res = ctrl.step(s)
        step_s.append((time.perf_counter_ns() - t0) * 1e-9)
        solve_s.append(res.solve_time_s)
        duties.append(res.duty)
        if keep_qps:    # the QP the step solved: nothing changes its data after the solve
            qps.append((mpc.f.copy(), mpc.bu.copy(), mpc.bl.copy()))
    out = {'solver': ctrl.solver, 'step_ms': stats_ms(step_s), 'solve_ms': stats_ms(solve_s),
           'fallbacks': ctrl.fallback_count, 'duties': np.array(duties)}
    if keep_qps:
        out.update(qps=qps, backend=ctrl.mpc.backend)
    return out


def bare_daqp(backend, qps: list[tuple[np.ndarray, ...]]) -> dict:
    """
    Solve ``qps`` (f, bu, bl as the controller gave them) with DAQP alone; time each solve.

    Warm: one workspace set up with the controller's H and G, then per QP only DAQP's
    ``update`` + ``solve`` are timed (the least a step can spend on its QP through DAQP's Python
    API: the baseline). C: the same two calls through DAQP's C functions
    (:class:`~scp_ros.control.daqp_direct.DaqpDirect`, as the compiled step calls them), timed
    around one compiled call from Python. Cold: ``daqp.solve`` with every matrix, a workspace
    built per call.
    """
    import daqp
    from scp_ros.control.daqp_direct import DaqpDirect
    H, G = np.ascontiguousarray(backend.H), np.ascontiguousarray(backend.G)
    sense = np.zeros(H.shape[0] + G.shape[0], dtype=np.int32)
    f, bu, bl = (np.array(a) for a in qps[0])
    direct = DaqpDirect(H, G, f, bu, bl)
    model = None
    warm, c_api, cold = [], [], []
    for fq, buq, blq in qps:
        if model is None:
            model = daqp.Model()
            model.setup(H, fq, G, buq, blq)
        t0 = time.perf_counter_ns()
        model.update(f=fq, bupper=buq, blower=blq)
        model.solve()
        warm.append((time.perf_counter_ns() - t0) * 1e-9)
        f[:], bu[:], bl[:] = fq, buq, blq
        t0 = time.perf_counter_ns()
        direct.solve()
        c_api.append((time.perf_counter_ns() - t0) * 1e-9)
        t0 = time.perf_counter_ns()
        daqp.solve(H, fq, G, buq, blq, sense)
        cold.append((time.perf_counter_ns() - t0) * 1e-9)
    return {'warm_ms': stats_ms(warm), 'c_api_ms': stats_ms(c_api), 'cold_ms': stats_ms(cold)}


# the parts of JointController.step timed by step_parts: label -> attribute path from the
# controller ('core.' a function of step_core)
STEP_PARTS = {
    'reference window': 'reference.window',
    'the compiled call (before the QP, DAQP through its C functions, the check, the first move)':
        'core.step_direct',
}


def _timed(f, acc: list[int]):
    """Return ``f`` that appends the ns of each call to ``acc``."""
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter_ns()
        out = f(*args, **kwargs)
        acc.append(time.perf_counter_ns() - t0)
        return out
    return wrapper


def step_parts(config: JointConfig, profile: Profile, rec: Recording, passes: int = 3) -> dict:
    """
    Median time [us] of each part of the step (:data:`STEP_PARTS`) on the replay.

    ``time.perf_counter_ns`` around each part; the step's own bookkeeping is the step's median
    (timed with the parts wrapped) minus the parts' medians, so the wrappers' cost counts there.
    """
    times: dict[str, list[int]] = {label: [] for label in STEP_PARTS}
    steps: list[int] = []
    core = controller_module.core
    module_parts = {path.split('.')[1]: label for label, path in STEP_PARTS.items()
                    if path.startswith('core.')}
    originals = {name: getattr(core, name) for name in module_parts}
    for name, label in module_parts.items():
        setattr(core, name, _timed(originals[name], times[label]))
    try:
        for _ in range(passes):
            ctrl = JointController(config.values)
            sp = ProfileSetpoints(profile, ctrl, config.sample_time,
                                  rec.samples[-1].t + config.sample_time)
            for label, path in STEP_PARTS.items():
                if not path.startswith('core.'):
                    *owners, name = path.split('.')
                    obj = ctrl
                    for owner in owners:
                        obj = getattr(obj, owner)
                    setattr(obj, name, _timed(getattr(obj, name), times[label]))
            for s in rec.samples:
                sp.apply(s.t)
                t0 = time.perf_counter_ns()
                ctrl.step(s)
                steps.append(time.perf_counter_ns() - t0)
    finally:
        for name, f in originals.items():
            setattr(core, name, f)
    out = {label: float(np.median(v)) * 1e-3 for label, v in times.items()}
    step = float(np.median(steps)) * 1e-3
    out['bookkeeping (the rest)'] = step - sum(out.values())
    out['step (parts timed)'] = step
    return out


def solver_table(config: JointConfig, profile: Profile, rec: Recording) -> dict:
    """Each solver and the naive baseline on the same replay; accuracy against the default."""
    default = config.values['mpc.solver']
    out = {}
    ref = replay(config, profile, rec, keep_qps=default == 'daqp')
    ref_duties = ref['duties']
    if default == 'daqp':
        bare = bare_daqp(ref.pop('backend'), ref.pop('qps'))
        ref['bare_daqp_ms'] = bare
        ref['step_over_bare_solve'] = ref['step_ms']['median'] / bare['warm_ms']['median']
        ref['step_parts_us'] = step_parts(config, profile, rec)
    for solver in SOLVERS:
        r = ref if solver == default else replay(config, profile, rec, mpc__solver=solver)
        out[solver] = r
    out['naive_baseline'] = replay(config, profile, rec, NaiveController)
    out['naive_baseline']['solver'] = 'naive: rebuild QP + qpsolvers.solve_qp(osqp) every step'
    base_median = out['naive_baseline']['step_ms']['median']
    for r in out.values():
        r['max_first_move_diff_duty'] = float(np.max(np.abs(r.pop('duties') - ref_duties)))
        r['speedup_vs_naive_median'] = base_median / r['step_ms']['median']
    return out


def horizon_table(config: JointConfig, profile: Profile, rec: Recording,
                  horizons=(10, 20, 50, 100)) -> dict:
    return {str(n): replay(config, profile, rec, mpc__N_p=n)['step_ms'] for n in horizons}


def offline_realtime_factor(config: JointConfig, profile: Profile) -> dict:
    """Truth plant + bridge core + MPC closed loop: simulated seconds per wall second."""
    t0 = time.perf_counter()
    result = run_profile(config, profile)
    wall = time.perf_counter() - t0
    return {'simulated_s': profile.duration, 'wall_s': wall,
            'realtime_factor': profile.duration / wall,
            'max_abs_error_deg': result.metrics['max_abs_error_deg']}
