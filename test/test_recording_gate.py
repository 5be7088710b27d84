"""The lockstep wait for a recorder that falls behind (scp_ros.sim.recording_gate)."""
from scp_ros.sim.recording_gate import RecordingGate


def test_holds_while_the_recorder_is_behind_and_goes_on_when_it_catches_up():
    gate = RecordingGate(lag=200, timeout=2.0)
    assert gate.check(published=200, now=0.0) == 'go'
    assert gate.check(published=201, now=0.0) == 'hold'
    assert gate.check(published=201, now=1.0) == 'hold'
    gate.recorded = 10
    assert gate.check(published=201, now=1.5) == 'go'
    assert (gate.holds, gate.timeouts) == (1, 0)


def test_gives_up_holding_one_sample_after_the_timeout_and_counts_it():
    gate = RecordingGate(lag=5, timeout=2.0)
    assert gate.check(published=10, now=0.0) == 'hold'
    assert gate.check(published=10, now=2.5) == 'late'
    assert gate.check(published=11, now=2.6) == 'hold'   # the next sample is held anew
    assert (gate.holds, gate.timeouts) == (2, 1)


def test_a_lag_of_zero_never_holds():
    assert RecordingGate(lag=0, timeout=2.0).check(published=10**6, now=0.0) == 'go'
