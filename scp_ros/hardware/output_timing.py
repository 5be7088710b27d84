"""
When the bridge sends the safety layer's output on the wall clock (no ROS).

A device that takes the newest duty at its tick (a simulator) and one that applies it at once
(hardware) take the same energy from the outputs only if each output goes out at about the
same phase of the sample, sample after sample; the safety layer counts the time average. Two
rules keep it so:

* **a command near a sample's edge is held** until that sample's frame
  (:meth:`~scp_ros.safety.layer.SafetyLayer.at_sample_edge`): sent then, it could reach the
  device on either side of its tick. Once one is held, the edge reaches twice as far back
  until a command goes out at once again (hysteresis), so a commander whose phase jitters
  around the edge is held every time, not every other time: a phase that jumps between the
  two sides would leave the energy to chance just as the tick does;
* **a frame without a command is answered**: the thermal cap holds a bundle for one sample, so a
  sample that brought no command since the previous frame (a commander slower than the sample
  rate, or late) has its output computed on the frame and sent when it differs from what the
  device holds. A commander at the sample rate is not answered on frames: two different outputs
  in one sample would again leave a ticking device's energy to chance.
"""
from __future__ import annotations

HOLDING_LEAD = 2.0   # edges before the expected frame from which commands are held, once holding


class OutputTiming:
    """The bridge's send decisions for one device; ``held`` counts the commands held."""

    def __init__(self):
        self.pending = False        # a command's output waits for the next frame
        self.holding = False        # the last command was held (the wider edge applies)
        self.commanded = False      # a command came since the last frame
        self.held = 0

    @property
    def lead(self) -> float:
        """Return how many edges before the expected frame a command is held from now."""
        return HOLDING_LEAD if self.holding else 1.0

    def command(self, at_edge: bool) -> bool:
        """
        Take a command; return whether its output goes out now (else with the next frame).

        ``at_edge``: the command came within :attr:`lead` edges of the next expected frame.
        """
        self.commanded = True
        self.holding = at_edge
        if at_edge:
            if not self.pending:
                self.pending = True
                self.held += 1
            return False
        self.pending = False
        return True

    def frame(self) -> bool:
        """Take a frame; return whether the output is computed on it (sent if changed or held)."""
        answer = self.pending or not self.commanded
        self.commanded = False
        return answer

    def must_send(self) -> bool:
        """Return whether a held command waits (then the frame's output goes out in any case)."""
        return self.pending

    def sent(self) -> None:
        """Note that the output went out (a held command's too)."""
        self.pending = False
