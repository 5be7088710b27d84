"""When the bridge sends the safety output on the wall clock (OutputTiming, no ROS)."""
from scp_ros.hardware.output_timing import HOLDING_LEAD, OutputTiming


def test_a_commander_at_the_sample_rate_sends_on_its_commands_only():
    timing = OutputTiming()
    assert timing.frame()              # before any command: answered (the layer's zero)
    for _ in range(5):
        assert timing.command(at_edge=False)
        assert not timing.frame()
    assert timing.held == 0


def test_a_frame_without_a_command_since_the_last_is_answered():
    timing = OutputTiming()
    timing.command(at_edge=False)
    assert not timing.frame()          # this sample had its command
    assert timing.frame()              # the next had none: answered
    assert not timing.must_send()      # sent only if the output changed
    assert timing.frame()


def test_a_command_at_the_edge_waits_for_the_frame_once():
    timing = OutputTiming()
    timing.frame()
    assert not timing.command(at_edge=True)
    assert not timing.command(at_edge=True)     # a second one in the same edge: still one wait
    assert timing.held == 1 and timing.must_send()
    assert timing.frame()                       # the frame takes it, and sends
    timing.sent()
    assert not timing.must_send()
    assert timing.command(at_edge=False)        # the next command goes at once
    assert not timing.frame()


def test_once_holding_the_edge_reaches_further_back_until_a_command_goes_at_once():
    """A commander jittering around the edge's start is held every time, not every other."""
    timing = OutputTiming()
    assert timing.lead == 1.0
    timing.command(at_edge=True)
    assert timing.lead == HOLDING_LEAD > 1.0
    timing.frame()
    timing.sent()
    timing.command(at_edge=True)       # judged with the wider edge by the caller
    assert timing.lead == HOLDING_LEAD
    timing.frame()
    timing.sent()
    assert timing.command(at_edge=False)
    assert timing.lead == 1.0
