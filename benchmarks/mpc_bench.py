"""
Controller benchmarks: MPC step time per solver, horizon scaling and the offline speed.

Measured: the MPC step time per solver on a real closed-loop sequence, a naive baseline measured
in the same run, horizon scaling, and the offline closed loop's real-time factor.

Every solver replays the same recorded sequence of samples and setpoints (taken from a closed
loop of the default controller on the truth plant), so the figures compare like with like; the
first moves are compared against the default solver's to show equal accuracy. Next to the default
(DAQP) step, :class:`BareDaqp` solves each QP the step solved again, right after it, with
nothing but DAQP's own ``update`` + ``solve`` on one workspace (through its Python API, and
through its C functions as the step calls them; and cold, ``daqp.solve`` from scratch): the
step's cost beyond the solve is the package's own; :func:`step_parts` says where it goes.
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
           bare: bool = False, **overrides) -> dict:
    """
    Time ``controller.step`` (vector update + TDE + solve) over the recorded samples.

    ``bare``: then also solve each QP the steps solved with DAQP alone (:class:`BareDaqp`:
    ``bare_daqp_ms``), all of them after the replay (each loop with its own data in the
    caches, as the step's are between its samples here).
    """
    cfg = config.with_values(**overrides) if overrides else config
    ctrl = controller_cls(cfg.values)
    sp = ProfileSetpoints(profile, ctrl, cfg.sample_time, rec.samples[-1].t + cfg.sample_time)
    mpc = ctrl.mpc
    qps: list[tuple[np.ndarray, ...]] = []
    step_s, solve_s, duties = [], [], []
    for s in rec.samples:
        sp.apply(s.t)
        t0 = time.perf_counter_ns()
        res = ctrl.step(s)
        step_s.append((time.perf_counter_ns() - t0) * 1e-9)
        solve_s.append(res.solve_time_s)
        duties.append(res.duty)
        if bare:    # the QP the step solved: nothing changes its data after the solve
            qps.append((mpc.f.copy(), mpc.bu.copy(), mpc.bl.copy()))
    out = {'solver': ctrl.solver, 'step_ms': stats_ms(step_s), 'solve_ms': stats_ms(solve_s),
           'fallbacks': ctrl.fallback_count, 'duties': np.array(duties), 'step_s': step_s}
    if bare:
        baseline = BareDaqp(mpc.H, mpc.G)
        for f, bu, bl in qps:
            baseline.time(f, bu, bl)
        out['bare_s'] = baseline.times
        out['route'] = getattr(mpc.backend, 'route', '')
    return out


def replay_with_baseline(config: JointConfig, profile: Profile, rec: Recording,
                         rounds: int = 3) -> dict:
    """
    :func:`replay` of the default controller and :class:`BareDaqp` in turn, ``rounds`` times.

    The step's and the baseline's times are pooled over the rounds (the machine's speed drifts
    within a run; taking turns keeps both at the same moments of it).
    """
    step_s, bare_s = [], {}
    for _ in range(rounds):
        out = replay(config, profile, rec, bare=True)
        step_s += out.pop('step_s')
        for label, seconds in out.pop('bare_s').items():
            bare_s.setdefault(label, []).extend(seconds)
    out['step_ms'] = stats_ms(step_s)
    out['bare_daqp_ms'] = {f'{label}_ms': stats_ms(seconds) for label, seconds in bare_s.items()}
    out['rounds'] = rounds
    return out


class BareDaqp:
    """
    DAQP alone on the controller's QPs (its H and G; f, bu, bl as each step left them).

    Warm: one workspace, per QP only DAQP's ``update`` + ``solve`` through its Python API are
    timed (the least a step can spend on its QP through it: the baseline). C: the same two
    calls through DAQP's C functions (:class:`~scp_ros.control.daqp_direct.DaqpDirect`, as the
    compiled step calls them), timed around one compiled call from Python. Cold:
    ``daqp.solve`` with every matrix, a workspace built per call.
    """

    def __init__(self, H: np.ndarray, G: np.ndarray):
        import daqp
        from scp_ros.control.daqp_direct import DaqpDirect
        self._daqp = daqp
        self.H, self.G = np.ascontiguousarray(H), np.ascontiguousarray(G)
        n, m = H.shape[0], H.shape[0] + G.shape[0]
        self.f, self.bu, self.bl = np.zeros(n), np.full(m, np.inf), np.full(m, -1e30)
        self.direct = DaqpDirect(self.H, self.G, self.f, self.bu, self.bl)
        self.sense = np.zeros(m, dtype=np.int32)
        self.model = None
        self.times: dict[str, list[float]] = {'warm': [], 'c_api': [], 'cold': []}   # s

    def time(self, f: np.ndarray, bu: np.ndarray, bl: np.ndarray) -> None:
        """Solve the QP ``f``, ``bu``, ``bl`` each way; keep the times [s]."""
        if self.model is None:
            self.model = self._daqp.Model()
            self.model.setup(self.H, f, self.G, bu, bl)
        t0 = time.perf_counter_ns()
        self.model.update(f=f, bupper=bu, blower=bl)
        self.model.solve()
        self.times['warm'].append((time.perf_counter_ns() - t0) * 1e-9)
        self.f[:], self.bu[:], self.bl[:] = f, bu, bl
        t0 = time.perf_counter_ns()
        self.direct.solve()
        self.times['c_api'].append((time.perf_counter_ns() - t0) * 1e-9)
        t0 = time.perf_counter_ns()
        self._daqp.solve(self.H, f, self.G, bu, bl, self.sense)
        self.times['cold'].append((time.perf_counter_ns() - t0) * 1e-9)


# the parts of JointController.step timed by step_parts: label -> attribute path from the
# controller ('core.' a function of step_core)
STEP_PARTS = {
    'reference sample (window and schedule, one compiled call)': 'reference.sample',
    'the compiled call (before the QP, DAQP through its C functions, the check, the first move)':
        'core.step_direct_call',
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
    ref = (replay_with_baseline(config, profile, rec) if default == 'daqp' else
           replay(config, profile, rec))
    ref.pop('step_s', None)
    ref_duties = ref['duties']
    if default == 'daqp':
        bare = ref['bare_daqp_ms']
        ref['step_over_bare_solve'] = ref['step_ms']['median'] / bare['warm_ms']['median']
        ref['step_over_c_solve'] = ref['step_ms']['median'] / bare['c_api_ms']['median']
        ref['step_parts_us'] = step_parts(config, profile, rec)
    for solver in SOLVERS:
        r = ref if solver == default else replay(config, profile, rec, mpc__solver=solver)
        r.pop('step_s', None)
        out[solver] = r
    out['naive_baseline'] = replay(config, profile, rec, NaiveController)
    out['naive_baseline'].pop('step_s')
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
