"""Node helpers that need no running graph."""
import pytest

from scp_ros.nodes import diagnostics


class StubNode:
    def __init__(self):
        self.timers = []

    def create_timer(self, period, callback, clock=None):
        self.timers.append((period, callback))


def test_paced_diagnostics_follow_samples_fall_back_to_the_timer_and_report_at_once(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(diagnostics.time, 'monotonic', lambda: now[0])
    published = []
    node = StubNode()
    d = diagnostics.PacedDiagnostics(node, lambda: published.append(now[0]), period=1.0)
    (check_period, idle), = node.timers
    assert check_period == pytest.approx(0.1)
    d.after_sample()                       # first sample: at once
    for k in range(1, 60):                 # 25 Hz samples: once per second, right after one
        now[0] = 100.0 + 0.04 * k
        d.after_sample()
        idle()                             # the timer stays quiet while samples flow
    assert published == pytest.approx([100.0, 101.0, 102.0])
    now[0] = 103.05                        # samples stop: the timer takes over within 0.1 s
    idle()
    assert len(published) == 3
    now[0] = 103.11
    idle()
    assert published[-1] == pytest.approx(103.11)
    now[0] = 103.2
    d.now()                                # a trip is reported without waiting
    assert published[-1] == pytest.approx(103.2)


def test_readiness_is_reported_at_once_each_time_it_turns_true():
    """A node that falls back before the start (a subscriber found, not matched) says so again."""
    state = [False]
    published = []
    node = StubNode()
    diagnostics.ReadyReporter(node, lambda: state[0], lambda: published.append(state[0]))
    (_, check), = node.timers
    check()
    assert published == []
    state[0] = True
    check()
    check()
    assert published == [True]            # once per turn, not per check
    state[0] = False
    check()
    state[0] = True
    check()
    assert published == [True, True]


def test_a_start_waits_for_every_awaited_node_ready_in_its_newest_status():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    def msg(name, ready):
        return DiagnosticArray(status=[DiagnosticStatus(
            name=name, values=[KeyValue(key='ready', value=str(ready))])])

    awaited = diagnostics.AwaitedNodes(['/a/sensor_bridge', '/a/recorder'])
    awaited.take(msg('/a/sensor_bridge', True))
    awaited.take(msg('/b/recorder', True))        # another namespace's: not awaited
    assert not awaited.all_ready()
    awaited.take(msg('/a/recorder', True))
    assert awaited.all_ready()
    awaited.take(msg('/a/sensor_bridge', False))  # fell back (a subscriber not yet matched)
    assert not awaited.all_ready()
    awaited.take(msg('/a/sensor_bridge', True))
    assert awaited.all_ready()
