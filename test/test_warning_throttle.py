"""The controller's warning throttles on the sample clock."""
from scp_ros.control.warning_throttle import ClampWarningThrottle, WarningThrottle


def test_a_warning_goes_out_at_most_once_per_period_until_reset():
    w = WarningThrottle(10.0)
    assert w.due(0.0) and not w.due(9.9) and w.due(10.0)
    w.reset()
    assert w.due(10.5)


def test_a_lasting_clamp_warns_again_only_on_a_new_command_or_a_moved_kappa():
    w = ClampWarningThrottle(10.0, 0.05)
    assert w.due(0.0, False, 0.45, 3.0)                 # the clamp starts
    assert not w.due(20.0, True, 0.45, 3.1)             # same command, kappa within 5 %
    assert not w.due(5.0, True, 0.46, 3.0)              # a new command, but within 10 s
    assert w.due(20.0, True, 0.46, 3.0)                 # a new command
    assert w.due(30.0, True, 0.46, 3.2)                 # kappa moved by more than 5 %
    assert not w.due(45.0, True, 0.46, 3.3)             # within 5 % of the last warning's 3.2
    assert w.due(50.0, False, 0.46, 3.2)                # the clamp ended and starts again
    w.reset()
    assert w.due(51.0, True, 0.46, 3.2)


def test_quiet_says_no_warning_can_go_out_and_counts_nothing():
    """The step skips a lasting clamp's warning work while the throttle is quiet."""
    w = ClampWarningThrottle(10.0, 0.05)
    assert not w.quiet(0.0)
    assert w.due(0.0, False, 0.45, 3.0)
    assert w.quiet(9.9) and w.quiet(9.9)                # asking changes nothing
    for command, kappa in [(0.46, 3.0), (0.45, 9.0)]:   # whatever the subject, nothing goes out
        assert not w.due(9.9, True, command, kappa)
    assert not w.quiet(10.0) and w.due(10.0, True, 0.46, 3.0)
