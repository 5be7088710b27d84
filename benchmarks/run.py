"""
``scripts/bench.sh``: every benchmark of issue 7, printed as a table with the targets.

The same figures go to ``results/bench/bench.json``. Figures only: nothing here asserts a time.

    python -m benchmarks.run [--quick] [--soak-seconds 3600] [--out results/bench]
        [--only mpc,horizon,offline,floor,lockstep,wallclock,rate,multi,scale,soak,firmware]

``scale``: joints composed into one process (``compose``, one namespace per joint): 1, 4, 8 and
16 joints on the wall clock at 25 Hz for 60 s (missed deadlines per joint), 1 and 8 in lockstep
(real-time factor), the resident memory per joint, and one joint in lockstep as separate
processes (what composing saves). The single joint is measured against middleware floors of its
own (:func:`scale_section`): the floor moves by up to 2x between runs minutes apart. The
composed single joint and the 8-joint robot are also held against a floor composed as they are
(the three roles in one process, the robot's topics): what they run slower than it is the
package's own work per sample.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
from pathlib import Path
import platform
import sys
import time
from typing import Iterator

import numpy as np

SECTIONS = ('mpc', 'horizon', 'offline', 'floor', 'lockstep', 'wallclock', 'rate', 'multi',
            'scale', 'soak', 'firmware')


def machine() -> dict:
    cpu = ''
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    import numpy
    import scipy
    return {'cpu': cpu, 'cores': os.cpu_count(), 'python': platform.python_version(),
            'numpy': numpy.__version__, 'scipy': scipy.__version__,
            'platform': platform.platform(), 'load_average_at_start': os.getloadavg()}


def log(msg: str) -> None:
    print(f'[bench] {msg}', file=sys.stderr, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--quick', action='store_true', help='short runs (a smoke check of the suite)')
    ap.add_argument('--only', default=','.join(SECTIONS), help='comma-separated sections')
    ap.add_argument('--soak-seconds', type=float, default=3600.0,
                    help='simulated seconds of the soak')
    ap.add_argument('--out', default='results/bench')
    ap.add_argument('--domain', type=int, default=120,
                    help='first ROS domain id to use (each run its own)')
    args = ap.parse_args(argv)
    only = [s.strip() for s in args.only.split(',') if s.strip()]
    unknown = set(only) - set(SECTIONS)
    if unknown:
        ap.error(f'unknown sections {sorted(unknown)}; known: {", ".join(SECTIONS)}')
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from scp_ros.config.loader import load_config
    from scp_ros.experiments.profiles import composite_sine

    from . import graph_bench as gb
    from . import middleware_floor as floor
    from . import mpc_bench as mb

    cfg = load_config()
    profile = composite_sine()
    q = args.quick
    report: dict = {'machine': machine(), 'quick': q,
                    'started': time.strftime('%Y-%m-%d %H:%M:%S')}
    domain = args.domain
    logs = out / 'logs'

    if {'mpc', 'horizon'} & set(only):
        seconds = 40.0 if q else profile.duration
        log(f'recording a closed loop of composite_sine ({seconds:.0f} s) for the replays')
        rec = mb.record_closed_loop(cfg, profile, seconds)
        if 'mpc' in only:
            log('MPC step time per solver and the naive baseline')
            report['mpc'] = mb.solver_table(cfg, profile, rec)
            report['mpc_default_solver'] = cfg.values['mpc.solver']
        if 'horizon' in only:
            log('horizon scaling')
            report['horizon'] = mb.horizon_table(cfg, profile, rec)
    if 'offline' in only:
        log('offline closed loop')
        report['offline'] = mb.offline_realtime_factor(cfg, profile)
    if 'floor' in only:
        log("middleware floor: the loop's messages with empty callbacks")
        report['floor'] = floor.measure(domain, cycles=1000 if q else 3000)
        domain += 1
    if 'lockstep' in only:
        log('lockstep graph, one joint')
        report['lockstep'] = gb.run_graphs(1, True, 40.0 if q else 200.0, domain,
                                           logs / 'lockstep')
        domain += 1
    if 'wallclock' in only:
        log('wall clock, one joint at 25 Hz')
        report['wallclock'] = gb.run_graphs(1, False, 10.0 if q else 60.0, domain,
                                            logs / 'wallclock')
        domain += 1
    if 'rate' in only:
        report['rate'] = {}
        for rate in ((50.0, 200.0) if q else (25.0, 50.0, 100.0, 200.0, 300.0, 400.0)):
            log(f'wall clock at {rate:.0f} Hz')
            r = gb.run_graphs(1, False, 10.0, domain, logs / f'rate_{rate:.0f}', sample_rate=rate)
            domain += 1
            j = next(iter(r['joints'].values()))
            report['rate'][f'{rate:.0f}'] = {
                'missed_deadlines': j['missed_deadlines'], 'samples': j['samples'],
                'missed_next_to_a_device_stall': j['missed_next_to_a_device_stall'],
                'expected_samples': int(10.0 * rate),
                'latency_ms': j['latency_ms'], 'period_ms': j['period_ms']}
    if 'multi' in only:
        report['multi'] = {}
        for n in ((1, 2) if q else (1, 2, 4, 8)):
            log(f'{n} joints, lockstep')
            lock = gb.run_graphs(n, True, 20.0 if q else 60.0, domain, logs / f'multi_lock_{n}')
            domain += n
            entry = {'lockstep_realtime_factor': [j['realtime_factor']
                                                  for j in lock['joints'].values()]}
            if n <= 4:
                log(f'{n} joints, wall clock 25 Hz')
                wall = gb.run_graphs(n, False, 10.0 if q else 60.0, domain,
                                     logs / f'multi_wall_{n}')
                domain += n
                joints = wall['joints'].values()
                entry['wallclock_missed_deadlines'] = [j['missed_deadlines'] for j in joints]
                entry['wallclock_missed_next_to_a_device_stall'] = [
                    j['missed_next_to_a_device_stall'] for j in joints]
                entry['wallclock_device_period_max_ms'] = [j['period_ms']['max'] for j in joints]
                entry['wallclock_latency_p99_ms'] = [j['latency_ms']['p99'] for j in joints]
            report['multi'][str(n)] = entry
    if 'scale' in only:
        domains = itertools.count(domain)
        report['scale'] = scale_section(gb, floor, q, domains, logs)
        domain = next(domains)
    if 'soak' in only:
        seconds = 120.0 if q else args.soak_seconds
        log(f'soak: {seconds:.0f} s of simulated time in lockstep')
        r = gb.run_graphs(1, True, seconds, domain, logs / 'soak', rss_every=10.0,
                          timeout=120.0 + seconds)
        domain += 1
        first, last = r['rss_mb'][0], r['rss_mb'][-1]
        report['soak'] = {'simulated_s': seconds, 'finished': r['finished'],
                          'realtime_factor': next(iter(r['joints'].values()))['realtime_factor'],
                          'rss_start_mb': first, 'rss_end_mb': last,
                          'rss_growth_mb': {k: last[k] - first[k] for k in first if k in last},
                          'counters': r['counters']}
    if 'firmware' in only:
        from . import firmware_bench
        log('the shipped firmware in the rig emulator: emulation speed and loop time')
        report['firmware'] = firmware_bench.measure(cfg, q)
    report['finished'] = time.strftime('%Y-%m-%d %H:%M:%S')
    (out / 'bench.json').write_text(json.dumps(report, indent=2, default=float))
    print(table(report))
    log(f'wrote {out / "bench.json"}')
    return 0


def scale_section(gb, floor, quick: bool, domains: Iterator[int], logs: Path) -> dict:
    """
    Joints composed into one process: wall clock 25 Hz and lockstep, per joint.

    Each run takes the next ROS domain of ``domains`` (a composed run needs one), so no run
    meets what the one before left in the middleware's discovery. The single joint comes
    first, between middleware floors: floor, wall clock, floor, then ``SINGLE_LOCKSTEP_RUNS``
    (1 with ``quick``) lockstep runs each followed by a floor; :func:`single_joint_vs_floor`
    gives the ratios.
    """
    out: dict = {}
    wall_s, lock_s = (10.0, 10.0) if quick else (60.0, 60.0)
    floors: list[dict] = []

    def measure_floor() -> None:
        log(f"middleware floor {len(floors) + 1} (next to the single joint's runs)")
        floors.append(floor.measure(next(domains), cycles=1000 if quick else 3000))

    def wallclock(n: int) -> None:
        log(f'{n} joint(s) composed, wall clock 25 Hz, {wall_s:.0f} s')
        r = gb.run_graphs(n, False, wall_s, next(domains), logs / f'scale_wall_{n}',
                          composed=True)
        joints = list(r['joints'].values())
        out[f'wallclock_{n}'] = {
            'seconds': wall_s, 'finished': r['finished'],
            'samples': [j['samples'] for j in joints],
            'missed_deadlines': [j['missed_deadlines'] for j in joints],
            'missed_next_to_a_device_stall': [j['missed_next_to_a_device_stall'] for j in joints],
            'latency_ms': [j['latency_ms'] for j in joints],
            'device_period_max_ms': [j['period_ms']['max'] for j in joints],
            'deadline_misses_counted': deadline_misses_per_joint(r['counters']),
            'rss_mb_per_joint': rss_per_joint(r['rss_mb'], n)}

    def lockstep(n: int, tag: str = '') -> dict:
        log(f'{n} joint(s) composed, lockstep, {lock_s:.0f} s')
        r = gb.run_graphs(n, True, lock_s, next(domains), logs / f'scale_lock_{n}{tag}',
                          composed=True)
        return {'seconds': lock_s, 'finished': r['finished'],
                'realtime_factor': [j['realtime_factor'] for j in r['joints'].values()],
                'rss_mb_per_joint': rss_per_joint(r['rss_mb'], n)}

    measure_floor()
    wallclock(1)
    measure_floor()
    runs = []
    for k in range(1 if quick else SINGLE_LOCKSTEP_RUNS):
        runs.append(lockstep(1, f'_run{k + 1}'))
        measure_floor()
    out['floors'] = floors
    out['lockstep_1_runs'] = runs
    out['single_joint_vs_floor'] = single_joint_vs_floor(out)
    cycles = 1000 if quick else 3000
    log("middleware floor composed: the single joint's messages, the three roles in one process")
    out['composed_floor_1'] = floor.measure_composed(next(domains), 0, cycles)
    for n in ((2,) if quick else (4, 8, 16)):
        wallclock(n)
    for n in ((2,) if quick else (8,)):
        out[f'lockstep_{n}'] = lockstep(n)
    # the same robots as multi-joint nodes: one process per role composed into one, a robot-wide
    # message per topic and sample instead of one graph per joint
    for n in ((2,) if quick else (8,)):
        for lockstep, seconds in ((True, lock_s), (False, wall_s)):
            mode = 'lockstep' if lockstep else 'wall clock 25 Hz'
            log(f'{n} joints as multi-joint nodes composed, {mode}, {seconds:.0f} s')
            r = gb.run_graphs(1, lockstep, seconds, next(domains),
                              logs / f'scale_robot_{n}_{"lock" if lockstep else "wall"}',
                              composed=True, robot=n)
            j = next(iter(r['joints'].values()))
            key = f'robot_{"lockstep" if lockstep else "wallclock"}_{n}'
            out[key] = {'seconds': seconds, 'finished': r['finished'],
                        'rss_mb_per_joint': rss_per_joint(r['rss_mb'], n),
                        **({'realtime_factor': j['realtime_factor']} if lockstep else
                           {'missed_deadlines': j['missed_deadlines'],
                            'latency_ms': j['latency_ms'],
                            'deadline_misses_counted': deadline_misses_per_joint(
                                r['counters'])})}
        log(f"middleware floor composed: the {n}-joint robot's messages, one process")
        out[f'composed_floor_robot_{n}'] = floor.measure_composed(next(domains), n, cycles)
    # what composing saves: the same single-joint lockstep run as separate processes
    log(f'1 joint as separate processes, lockstep, {lock_s:.0f} s (what composing saves)')
    r = gb.run_graphs(1, True, lock_s, next(domains), logs / 'scale_lock_separate_1')
    out['separate_lockstep_1'] = {
        'seconds': lock_s, 'finished': r['finished'],
        'realtime_factor': [j['realtime_factor'] for j in r['joints'].values()],
        'rss_mb_per_joint': rss_per_joint(r['rss_mb'], 1)}
    out['load_average_at_end'] = os.getloadavg()
    return out


# lockstep runs of the single composed joint, each between two middleware floors
SINGLE_LOCKSTEP_RUNS = 3


def single_joint_vs_floor(sc: dict) -> dict:
    """
    Compare the single composed joint with the middleware floors measured next to its runs.

    The statistic (docs/bench/README.md): lockstep, each run's real-time factor over the mean of
    the floors measured just before and just after it (the one that worked if the other
    failed), then the median over the runs; latency, the wall-clock run's p99
    over the p99 of every floor's paced latencies pooled (about as many samples as the
    joint's 60 s).
    """
    floors = [f for f in sc['floors'] if 'back_to_back_cycle_ms' in f]
    floor_rtf = [f.get('lockstep_realtime_factor_at_25Hz', float('nan')) for f in sc['floors']]
    # the first floor is before the wall clock run, so lockstep run k sits between k+1 and k+2
    # (a floor that failed leaves the other one; none: no ratio)
    ratios = []
    for k, run in enumerate(sc['lockstep_1_runs']):
        around = [x for x in floor_rtf[k + 1:k + 3] if np.isfinite(x)]
        ratios.append(run['realtime_factor'][0] / np.mean(around) if around else float('nan'))
    pooled = [x for f in floors for x in f['paced_latencies_ms']]
    pooled_p99 = float(np.percentile(pooled, 99)) if pooled else float('nan')
    one = sc.get('wallclock_1')
    p99 = one['latency_ms'][0]['p99'] if one else float('nan')
    return {'floor_lockstep_realtime_factor': floor_rtf,
            'floor_paced_p99_ms': [f['paced_25Hz_latency_ms']['p99'] for f in floors],
            'floor_paced_pooled_p99_ms': pooled_p99, 'floor_paced_pooled_n': len(pooled),
            'lockstep_realtime_factor': [run['realtime_factor'][0]
                                         for run in sc['lockstep_1_runs']],
            'lockstep_ratio_per_run': [float(r) for r in ratios],
            'lockstep_ratio_median': float(np.median(ratios)) if ratios else float('nan'),
            'wallclock_p99_ms': p99, 'wallclock_p99_ratio': p99 / pooled_p99}


def rss_per_joint(rss_log: list[dict[str, float]], n: int) -> float:
    """Largest resident memory [MB] of the run's processes over its samples, per joint."""
    totals = [sum(v for v in sample.values() if np.isfinite(v)) for sample in rss_log]
    return max(totals) / n if totals else float('nan')


def deadline_misses_per_joint(counters: dict[str, dict[str, float]]) -> list[float]:
    """Return each controller's ``deadline_misses`` from the nodes' counters, by name."""
    return [c['deadline_misses'] for name, c in sorted(counters.items())
            if name.endswith('/mpc_controller') and 'deadline_misses' in c]


def _f(x, nd=3):
    return 'n/a' if x is None or (isinstance(x, float) and not np.isfinite(x)) else f'{x:.{nd}f}'


def deadline_misses(counters: dict[str, dict[str, float]]) -> float:
    """Return the controller's ``deadline_misses`` from the nodes' counters (nan if absent)."""
    return next((c['deadline_misses'] for name, c in counters.items()
                 if name.endswith('/mpc_controller') and 'deadline_misses' in c), float('nan'))


def table(r: dict) -> str:
    """Format the printed summary: each figure next to its target."""
    rows = [('figure', 'measured', 'target')]
    if 'mpc' in r:
        default = r.get('mpc_default_solver')
        for name, v in r['mpc'].items():
            s = v['step_ms']
            rows.append((f'MPC step {name} median / p99 / max [ms]',
                         f"{_f(s['median'])} / {_f(s['p99'])} / {_f(s['max'])}",
                         '<= 0.1 / <= 0.5 (default)' if name == default else ''))
            rows.append(('  speed-up vs naive; max |duty diff| vs default; fallbacks',
                         f"{_f(v['speedup_vs_naive_median'], 1)}x; "
                         f"{v['max_first_move_diff_duty']:.1e}; {v['fallbacks']}",
                         '>= 10x' if name == default else ''))
            if 'bare_daqp_ms' in v:
                bare = v['bare_daqp_ms']
                rows.append(('  the same QPs in DAQP alone, in turns with the replay: Python '
                             'API warm / C functions / cold: median [ms]',
                             f"{_f(bare['warm_ms']['median'], 4)} / "
                             f"{_f(bare['c_api_ms']['median'], 4)} / "
                             f"{_f(bare['cold_ms']['median'], 4)}", ''))
                rows.append(('  step median / DAQP warm (Python API); / DAQP C functions',
                             f"{_f(v['step_over_bare_solve'], 2)}x; "
                             f"{_f(v['step_over_c_solve'], 2)}x", '<= 2x'))
                rows.append(('  DAQP route of the step', v.get('route', ''), ''))
    if 'horizon' in r:
        for n, s in r['horizon'].items():
            rows.append((f'N_p = {n} median / p99 [ms]', f"{_f(s['median'])} / {_f(s['p99'])}",
                         '< 1 median' if n == '100' else ''))
    if 'offline' in r:
        rows.append(('offline closed loop real-time factor',
                     _f(r['offline']['realtime_factor'], 0) + 'x', '>= 100x'))
    fl = r.get('floor', {})
    if 'back_to_back_cycle_ms' in fl:
        lat = fl['paced_25Hz_latency_ms']
        rows.append(('middleware floor (empty callbacks): lockstep real-time factor',
                     _f(fl['lockstep_realtime_factor_at_25Hz'], 1) + 'x', 'baseline'))
        rows.append(('middleware floor: 25 Hz latency median / p99 / max [ms]',
                     f"{_f(lat['median'])} / {_f(lat['p99'])} / {_f(lat['max'])}", 'baseline'))
    elif fl:
        rows.append(('middleware floor', fl.get('error', 'n/a'), ''))
    if 'lockstep' in r:
        j = next(iter(r['lockstep']['joints'].values()))
        rows.append(('lockstep graph real-time factor', _f(j['realtime_factor'], 1) + 'x',
                     '>= 20x'))
        if 'lockstep_realtime_factor_at_25Hz' in fl:
            rows.append(('  graph / middleware floor',
                         _f(j['realtime_factor'] / fl['lockstep_realtime_factor_at_25Hz'], 2), ''))
    if 'wallclock' in r:
        j = next(iter(r['wallclock']['joints'].values()))
        lat = j['latency_ms']
        rows.append(('wall clock 25 Hz latency median / p99 / max [ms]',
                     f"{_f(lat['median'])} / {_f(lat['p99'])} / {_f(lat['max'])}", 'p99 <= 5'))
        if 'paced_25Hz_latency_ms' in fl:
            rows.append(('  median added over the middleware floor [ms]',
                         _f(lat['median'] - fl['paced_25Hz_latency_ms']['median']), ''))
        rows.append(('wall clock 25 Hz missed deadlines (at a device stall); '
                     'longest device period [ms]',
                     f"{j['missed_deadlines']} ({j.get('missed_next_to_a_device_stall', 'n/a')}) "
                     f"of {j['samples']}; {_f(j['period_ms']['max'], 0)}", '0'))
        # the controller's own count (the bridge's watchdog trips are left out: read after the
        # run, they include the trip when plant_sim stops sending)
        misses = deadline_misses(r['wallclock'].get('counters', {}))
        rows.append(('wall clock 25 Hz: deadline misses the controller counted', _f(misses, 0),
                     '0'))
    if 'rate' in r:
        ok = [float(k) for k, v in r['rate'].items()
              if v['missed_deadlines'] == 0 and v['samples'] >= 0.98 * v['expected_samples']]
        rows.append(('highest sustained rate, no missed deadline [Hz]',
                     _f(max(ok) if ok else float('nan'), 0), '>= 200'))
        ok_stall = [float(k) for k, v in r['rate'].items()
                    if v['missed_deadlines'] - v.get('missed_next_to_a_device_stall', 0) == 0
                    and v['samples'] >= 0.98 * v['expected_samples']]
        rows.append(('  the same, not counting misses next to a stall of the device itself [Hz]',
                     _f(max(ok_stall) if ok_stall else float('nan'), 0), ''))
        for k, v in r['rate'].items():
            rows.append((f'  {k} Hz: samples / missed (at a device stall) / p99 latency / '
                         'longest device period [ms]',
                         f"{v['samples']}/{v['expected_samples']} / {v['missed_deadlines']} "
                         f"({v.get('missed_next_to_a_device_stall', 'n/a')}) / "
                         f"{_f(v['latency_ms']['p99'])} / {_f(v['period_ms']['max'], 0)}", ''))
    if 'multi' in r:
        for n, v in r['multi'].items():
            rows.append((f'{n} joints lockstep real-time factor (min)',
                         _f(min(v['lockstep_realtime_factor']), 1) + 'x', ''))
            if 'wallclock_missed_deadlines' in v:
                at_stall = v.get('wallclock_missed_next_to_a_device_stall', 'n/a')
                rows.append((f'{n} joints wall clock missed deadlines (at a device stall)',
                             f"{v['wallclock_missed_deadlines']} ({at_stall})",
                             '0 (4 joints, 60 s)' if n == '4' else ''))
    if 'scale' in r:
        rows += scale_rows(r['scale'])
    if 'soak' in r:
        s = r['soak']
        growth = max(s['rss_growth_mb'].values()) if s['rss_growth_mb'] else float('nan')
        rows.append((f"soak {s['simulated_s']:.0f} s: max RSS growth [MB]", _f(growth, 2), '< 10'))
        bad = {f'{node}:{k}': v for node, c in s['counters'].items() for k, v in c.items() if v}
        rows.append(('soak: non-zero failure counters', json.dumps(bad) if bad else 'none',
                     'none'))
    if 'firmware' in r:
        free, lock = r['firmware']['free_no_answers'], r['firmware']['lockstep_answered']
        rows.append(('firmware emulation speed, free / lockstep with a host '
                     '[emulated s per wall s]',
                     f"{_f(free['emulated_s_per_wall_s'], 2)} / "
                     f"{_f(lock['emulated_s_per_wall_s'], 2)}",
                     '> 1 (faster than real time)'))
        for label, v in (('idle host', free), ('answering host', lock)):
            if 'loop_us' in v:
                us = v['loop_us']
                rows.append((f'firmware loop time ({label}) min / median / max [us]',
                             f"{_f(us['min'], 1)} / {_f(us['median'], 1)} / {_f(us['max'], 1)}",
                             'max < 40000 (one sample), << 250000 (AVR watchdog)'))
    w = [max(len(str(row[i])) for row in rows) for i in range(3)]
    return '\n'.join(f'{a:<{w[0]}}  {b:<{w[1]}}  {c}' for a, b, c in rows)


def composed_floor_rows(what: str, cf: dict, rtf: float, whose: str
                        ) -> list[tuple[str, str, str]]:
    """
    Rows of a composed floor: ``what``'s messages between the roles as nodes of one process.

    The like-for-like baseline of a composed graph's lockstep figure ``rtf`` (``whose``): what
    the graph runs slower than it is the package's own work per sample.
    """
    if 'back_to_back_cycle_ms' not in cf:
        return [(f"middleware floor composed, {what}'s messages", cf.get('error', 'n/a'), '')]
    floor_rtf = cf['lockstep_realtime_factor_at_25Hz']
    rtf = float('nan') if rtf is None else rtf
    lat = cf['paced_25Hz_latency_ms']
    return [(f"middleware floor composed, {what}'s messages: lockstep; 25 Hz p99 [ms]",
             f"{_f(floor_rtf, 1)}x; {_f(lat['p99'])}", 'baseline (like for like)'),
            (f'  {whose} / it', f'{_f(rtf / floor_rtf, 2)}', 'reported')]


def scale_rows(sc: dict) -> list[tuple[str, str, str]]:
    """Rows of the scale section: per joint, and the single joint against its floors."""
    rows = []
    walls = sorted((int(k.split('_')[1]), v) for k, v in sc.items()
                   if k.startswith('wallclock_'))
    locks = sorted((int(k.split('_')[1]), v) for k, v in sc.items()
                   if k.startswith('lockstep_') and k != 'lockstep_1_runs')
    for n, v in walls:
        rows.append((f'composed {n} joint(s), wall clock 25 Hz {v["seconds"]:.0f} s: missed '
                     'deadlines per joint (at a device stall)',
                     ' '.join(f'{m}({a})' for m, a in zip(v['missed_deadlines'],
                                                          v['missed_next_to_a_device_stall'])),
                     '0 each' if n in (4, 8) else 'reported'))
        p99 = [lat['p99'] for lat in v['latency_ms']]
        rows.append(('  latency p99 worst joint [ms]; RSS per joint [MB]',
                     f'{_f(max(p99))}; {_f(v["rss_mb_per_joint"], 1)}', ''))
    vs = sc.get('single_joint_vs_floor')
    if vs:
        rtf = vs['floor_lockstep_realtime_factor']
        rows.append((f'middleware floors next to the single joint ({len(rtf)}): lockstep '
                     'real-time factor each',
                     ' '.join(_f(x, 1) + 'x' for x in rtf), 'baseline'))
        rows.append((f'  paced 25 Hz latency p99 each; of all {vs["floor_paced_pooled_n"]} '
                     'pooled [ms]',
                     ' '.join(_f(x) for x in vs['floor_paced_p99_ms'])
                     + f'; {_f(vs["floor_paced_pooled_p99_ms"])}', 'baseline'))
        rows.append(("composed 1 joint 25 Hz latency p99 / the floors' pooled p99 [ms]",
                     f'{_f(vs["wallclock_p99_ms"])} / {_f(vs["floor_paced_pooled_p99_ms"])} = '
                     f'{_f(vs["wallclock_p99_ratio"], 2)}x', '<= 1.5x'))
        rss = max(run['rss_mb_per_joint'] for run in sc['lockstep_1_runs'])
        rows.append(('composed 1 joint lockstep real-time factor each run; RSS [MB]',
                     ' '.join(_f(x, 1) + 'x' for x in vs['lockstep_realtime_factor'])
                     + f'; {_f(rss, 1)}', ''))
        rows.append(('  / mean of the floors before and after it: median (each run)',
                     f'{_f(vs["lockstep_ratio_median"], 2)} ('
                     + ' '.join(_f(x, 2) for x in vs['lockstep_ratio_per_run']) + ')',
                     '>= 0.6'))
    cf = sc.get('composed_floor_1')
    if cf and vs:
        rows += composed_floor_rows('the single joint', cf, float(np.median(
            vs['lockstep_realtime_factor'])), 'composed 1 joint lockstep (median of the runs)')
    for n, v in locks:
        # a joint that never started (no figure) is named, not left out of the minimum
        rates = np.asarray(v['realtime_factor'], dtype=float)
        ran = int(np.isfinite(rates).sum())
        rtf = float(np.min(rates)) if ran == rates.size else float('nan')
        rows.append((f'composed {n} joint(s) lockstep real-time factor (min); RSS per joint [MB]',
                     f'{_f(rtf, 1)}x; {_f(v["rss_mb_per_joint"], 1)}'
                     + ('' if ran == rates.size else f' (only {ran} of {rates.size} joints ran)'),
                     '>= 10x; <= 60 MB' if n == 8 else ''))
    for key, v in sorted(sc.items()):
        if not key.startswith('robot_'):
            continue
        n = int(key.rsplit('_', 1)[1])
        if 'realtime_factor' in v:
            rows.append((f'{n} joints, multi-joint nodes composed, lockstep real-time factor; '
                         'RSS per joint [MB]',
                         f"{_f(v['realtime_factor'], 1)}x; {_f(v['rss_mb_per_joint'], 1)}",
                         '>= 10x; <= 60 MB' if n == 8 else ''))
        else:
            p99 = v['latency_ms']['p99'] if isinstance(v['latency_ms'], dict) else float('nan')
            rows.append((f'{n} joints, multi-joint nodes composed, wall clock 25 Hz '
                         f"{v['seconds']:.0f} s: missed deadlines (controller-counted); p99 [ms]",
                         f"{v['missed_deadlines']} ({v['deadline_misses_counted']}); {_f(p99)}",
                         '0' if n == 8 else ''))
            continue
        cf = sc.get(f'composed_floor_robot_{n}')
        if cf:
            rows += composed_floor_rows(f'the {n}-joint robot', cf, v['realtime_factor'],
                                        f'{n} joints, multi-joint nodes composed, lockstep')
    sep = sc.get('separate_lockstep_1')
    if sep:
        rows.append(('separate processes, 1 joint lockstep real-time factor; RSS per joint [MB]',
                     f"{_f(min(sep['realtime_factor']), 1)}x; {_f(sep['rss_mb_per_joint'], 1)}",
                     'the composed figures above against these'))
    return rows


if __name__ == '__main__':
    sys.exit(main())
