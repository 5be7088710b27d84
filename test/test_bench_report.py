"""The benchmark report's table (figures only; nothing here measures a time)."""
import math
import re

from benchmarks.run import single_joint_vs_floor, table
import pytest
import ros_domains


def test_table_puts_each_figure_next_to_its_target_and_the_floor_ratios():
    lat = {'median': 2.0, 'p99': 4.0, 'max': 6.0}
    report = {
        'mpc_default_solver': 'daqp',
        'mpc': {
            'daqp': {
                'step_ms': {'median': 0.09, 'p99': 0.2, 'max': 0.5},
                'speedup_vs_naive_median': 60.0,
                'max_first_move_diff_duty': 0.0,
                'fallbacks': 0,
            }
        },
        'offline': {'realtime_factor': 200.0},
        'floor': {
            'lockstep_realtime_factor_at_25Hz': 40.0,
            'back_to_back_cycle_ms': lat,
            'paced_25Hz_latency_ms': {'median': 1.5, 'p99': 3.0, 'max': 4.0},
        },
        'lockstep': {'joints': {'/bench/j0': {'realtime_factor': 20.0}}},
        'wallclock': {
            'joints': {
                '/bench/j0': {
                    'latency_ms': lat,
                    'missed_deadlines': 0,
                    'samples': 1500,
                    'period_ms': {'median': 40.0, 'max': 45.0},
                }
            },
            'counters': {'/bench/j0/mpc_controller': {'deadline_misses': 2.0, 'fallbacks': 0.0},
                         '/bench/j0/sensor_bridge': {'watchdog_trips': 1.0}},
        },
        'rate': {
            '25': {
                'missed_deadlines': 0,
                'samples': 250,
                'expected_samples': 250,
                'latency_ms': lat,
                'period_ms': {'max': 45.0},
                'missed_next_to_a_device_stall': 0,
            },
            '200': {
                'missed_deadlines': 3,
                'samples': 2000,
                'expected_samples': 2000,
                'latency_ms': lat,
                'period_ms': {'max': 300.0},
                'missed_next_to_a_device_stall': 3,
            },
        },
    }
    text = table(report)
    rows = {line.strip().split('  ')[0]: line for line in text.splitlines()}
    assert '0.090 / 0.200 / 0.500' in rows['MPC step daqp median / p99 / max [ms]']
    assert '<= 0.1 / <= 0.5' in rows['MPC step daqp median / p99 / max [ms]']
    assert '200x' in rows['offline closed loop real-time factor']
    assert '0.50' in rows['graph / middleware floor']                      # 20x of a 40x floor
    assert '0.500' in rows['median added over the middleware floor [ms]']  # 2.0 - 1.5 ms
    assert (
        re.split(r'\s{2,}', rows['highest sustained rate, no missed deadline [Hz]'].strip())[1]
        == '25'
    )
    stall_row = rows['the same, not counting misses next to a stall of the device itself [Hz]']
    assert re.split(r'\s{2,}', stall_row.strip())[1] == '200'
    own = rows['wall clock 25 Hz: deadline misses the controller counted']
    assert re.split(r'\s{2,}', own.strip())[1:] == ['2', '0']


def test_a_miss_next_to_a_stall_of_the_device_is_counted_apart():
    from benchmarks.graph_bench import JointTrace, latencies
    Ts = 0.04
    tr = JointTrace()
    t = 0.0
    for k in range(20):
        t += 0.4 if k == 10 else Ts            # the device held up for 0.4 s before sample 10
        tr.sample_wall.append(t)
        if k not in (9, 15):                   # no answer to samples 9 and 15
            tr.pwm_wall.append(t + 0.002)
    r = latencies(tr, Ts)
    assert r['missed_deadlines'] == 2 and r['missed_next_to_a_device_stall'] == 1


def test_table_shows_the_firmware_emulation_speed_and_loop_time():
    us = {'min': 85.6, 'median': 89.2, 'max': 1957.0}
    report = {'firmware': {'free_no_answers': {'emulated_s_per_wall_s': 2.5, 'loop_us': us},
                           'lockstep_answered': {'emulated_s_per_wall_s': 1.8, 'loop_us': us}}}
    rows = {line.strip().split('  ')[0]: line for line in table(report).splitlines()}
    speed = 'firmware emulation speed, free / lockstep with a host [emulated s per wall s]'
    assert '2.50 / 1.80' in rows[speed]
    loop_time = 'firmware loop time (answering host) min / median / max [us]'
    assert '85.6 / 89.2 / 1957.0' in rows[loop_time]


def test_scale_section_rows_per_joint_and_against_the_floor():
    lat = {'median': 2.0, 'p99': 4.0, 'max': 6.0}
    wall = {'seconds': 60.0, 'finished': True, 'samples': [1500] * 4,
            'missed_deadlines': [0, 1, 0, 2], 'missed_next_to_a_device_stall': [0, 1, 0, 0],
            'latency_ms': [lat, lat, {**lat, 'p99': 7.5}, lat], 'device_period_max_ms': [45.0] * 4,
            'deadline_misses_counted': [0.0] * 4, 'rss_mb_per_joint': 60.0}
    one = {**wall, 'samples': [1500], 'missed_deadlines': [0],
           'missed_next_to_a_device_stall': [0], 'latency_ms': [lat], 'rss_mb_per_joint': 105.0}

    def floor(rtf, latencies):
        return {'lockstep_realtime_factor_at_25Hz': rtf, 'back_to_back_cycle_ms': lat,
                'paced_25Hz_latency_ms': {'median': 1.5, 'p99': max(latencies), 'max': 4.0},
                'paced_latencies_ms': latencies}
    sc = {'wallclock_1': one, 'wallclock_4': wall,
          # floors around the runs: 30x between 20 and 40, 45x between 40 and 50 (the middle
          # run's floors), 20x between 50 and a floor that failed
          'floors': [floor(60.0, [1.0] * 99), floor(20.0, [1.0] * 99), floor(40.0, [1.0] * 99),
                     floor(50.0, [1.0] * 99 + [2.0] * 5), {'error': 'no result'}],
          'lockstep_1_runs': [{'seconds': 60.0, 'finished': True, 'realtime_factor': [r],
                               'rss_mb_per_joint': 105.0} for r in (30.0, 45.0, 20.0)],
          'lockstep_8': {'seconds': 60.0, 'finished': True,
                         'realtime_factor': [9.0, 8.0] + [10.0] * 6, 'rss_mb_per_joint': 40.0}}
    sc['single_joint_vs_floor'] = single_joint_vs_floor(sc)
    report = {'scale': sc}
    rows = {re.split(r'\s{2,}', line.strip())[0]: re.split(r'\s{2,}', line.strip())[1:]
            for line in table(report).splitlines()}
    four = ('composed 4 joint(s), wall clock 25 Hz 60 s: missed deadlines per joint '
            '(at a device stall)')
    assert rows[four] == ['0(0) 1(1) 0(0) 2(0)', '0 each']
    # 401 pooled latencies, the top 5 at 2 ms: the 99th percentile is 2 ms (the top 4: 1 ms)
    assert rows["composed 1 joint 25 Hz latency p99 / the floors' pooled p99 [ms]"] == [
        '4.000 / 2.000 = 2.00x', '<= 1.5x']
    assert rows['composed 8 joint(s) lockstep real-time factor (min); RSS per joint [MB]'] == [
        '8.0x; 40.0', '>= 10x; <= 60 MB']
    # each run over the mean of its floors: 30/30, 45/45, 20/50 (the floor after it failed)
    assert rows['/ mean of the floors before and after it: median (each run)'] == [
        '1.00 (1.00 1.00 0.40)', '>= 0.6']
    sc['floors'][-1] = floor(10.0, [1.0])
    sc['single_joint_vs_floor'] = single_joint_vs_floor(sc)
    assert sc['single_joint_vs_floor']['lockstep_ratio_per_run'] == [1.0, 1.0, 20.0 / 30.0]
    assert sc['single_joint_vs_floor']['lockstep_ratio_median'] == 1.0
    report['scale']['separate_lockstep_1'] = {'seconds': 60.0, 'finished': True,
                                              'realtime_factor': [20.0], 'rss_mb_per_joint': 370.0}
    sep = [line for line in table(report).splitlines() if line.startswith('separate processes')]
    assert '20.0x; 370.0' in sep[0]
    report['scale']['lockstep_8']['realtime_factor'][3] = float('nan')    # one never started
    rows8 = [line for line in table(report).splitlines() if 'composed 8 joint(s) lockstep' in line]
    assert 'n/ax; 40.0 (only 7 of 8 joints ran)' in rows8[0]
    worst = [v for k, v in rows.items() if k.startswith('latency p99 worst joint')]
    assert ['7.500; 60.0'] in worst
    # the like-for-like floors: the roles in one process, the single joint's and the robot's
    sc['composed_floor_1'] = {**floor(120.0, [0.5]), 'paced_25Hz_latency_ms': {
        'median': 0.4, 'p99': 0.9, 'max': 1.0}}
    sc['robot_lockstep_8'] = {'seconds': 60.0, 'finished': True, 'realtime_factor': 5.0,
                              'rss_mb_per_joint': 20.0}
    sc['composed_floor_robot_8'] = {'error': 'no result (exit 1): ...'}
    lines = table(report).splitlines()
    at = next(k for k, line in enumerate(lines) if "the single joint's messages" in line)
    assert re.split(r'\s{2,}', lines[at].strip())[1:] == ['120.0x; 0.900',
                                                          'baseline (like for like)']
    # the runs' median, 30x, over the composed floor's 120x
    assert re.split(r'\s{2,}', lines[at + 1].strip()) == [
        'composed 1 joint lockstep (median of the runs) / it', '0.25', 'reported']
    failed = [line for line in lines if "the 8-joint robot's messages" in line]
    assert 'no result (exit 1)' in failed[0]
    sc['composed_floor_robot_8'] = floor(80.0, [0.5])
    lines = table(report).splitlines()
    at = next(k for k, line in enumerate(lines) if "the 8-joint robot's messages" in line)
    assert lines[at + 1].split()[-2:] == ['0.06', 'reported']
    assert 'multi-joint nodes composed, lockstep real-time factor' in lines[at - 1]


def test_composed_joints_memory_is_the_largest_total_per_joint():
    from benchmarks.run import rss_per_joint
    assert rss_per_joint([{'compose': 200.0}, {'compose': 240.0, 'gone': float('nan')}], 4) == 60.0


@pytest.mark.ros
@pytest.mark.timeout(150)
def test_composed_joints_bench_runs_every_joint_at_once(tmp_path):
    """The scale section's run: two joints in one compose process, each with its figures."""
    from benchmarks.graph_bench import run_graphs
    r = run_graphs(2, True, 2.0, ros_domains.claim(), tmp_path, composed=True)
    assert r['finished'] and sorted(r['joints']) == ['/bench/j0', '/bench/j1']
    for j in r['joints'].values():
        assert j['samples'] == 50 and math.isfinite(j['realtime_factor']), j
    assert r['rss_mb'] and all('compose' in sample for sample in r['rss_mb'][:1])


@pytest.mark.ros
@pytest.mark.timeout(150)
@pytest.mark.parametrize('joints', [None, 0, 3])
def test_middleware_floor_runs_every_layout(joints):
    """The floors: three processes (None), one process with the joint's or a robot's topics."""
    from benchmarks import middleware_floor as floor
    r = (floor.measure(ros_domains.claim(), cycles=200, paced_s=1.0) if joints is None else
         floor.measure_composed(ros_domains.claim(), joints, cycles=200, paced_s=1.0))
    assert 'error' not in r, r
    # every sample was answered, back to back and paced
    assert r['back_to_back_cycle_ms']['n'] == 200
    assert r['paced_25Hz_latency_ms']['n'] >= 15
    assert 0.0 < r['back_to_back_cycle_ms']['median'] <= r['back_to_back_cycle_ms']['max']
    assert r['lockstep_realtime_factor_at_25Hz'] == r['back_to_back_cycles_per_s'] / 25.0
