"""
When the bridge sends the safety layer's output on the wall clock (no ROS).

Two rules, both about the device's samples:

* **a command at a sample's edge is held** until that sample: arriving within
  ``safety.output_edge`` before the next expected frame
  (:meth:`~scp_ros.safety.layer.SafetyLayer.at_sample_edge`), its output could reach the device
  on either side of the device's tick, and a simulator taking the newest duty at its tick would
  take it for a sample the layer did not count it in;
* **a frame without a command is answered**: the thermal cap holds a bundle for one sample, so a
  sample that brought no command since the previous frame (a commander slower than the sample
  rate, or late) has its output computed on the frame and sent when it differs from what the
  device holds. A commander at the sample rate is not answered on frames: two different outputs
  in one sample would again leave a ticking device's energy to chance.
"""
from __future__ import annotations


class OutputTiming:
    """The bridge's send decisions for one device; ``held`` counts the commands held."""

    def __init__(self):
        self.pending = False        # a command's output waits for the next frame
        self.commanded = False      # a command came since the last frame
        self.held = 0

    def command(self, at_edge: bool) -> bool:
        """Take a command; return whether its output goes out now (else with the next frame)."""
        self.commanded = True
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
