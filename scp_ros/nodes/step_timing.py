"""Solve and step times of the controller node's loop, with their maxima, for /diagnostics."""
from __future__ import annotations


class StepTiming:
    """The newest and the largest QP solve time and step time [s] (receive to publish)."""

    def __init__(self):
        self.solve_s = self.max_solve_s = self.step_s = self.max_step_s = 0.0

    def solved(self, seconds: float) -> None:
        """Take the solve time [s] of the newest step."""
        self.solve_s = seconds
        self.max_solve_s = max(self.max_solve_s, seconds)

    def stepped(self, seconds: float, deadline_s: float) -> bool:
        """Take the newest step time [s]; tell whether it missed ``deadline_s``."""
        self.step_s = seconds
        self.max_step_s = max(self.max_step_s, seconds)
        return seconds > deadline_s

    def values(self) -> dict[str, str]:
        """Return the four times [s] as /diagnostics values."""
        return {'solve_time_s': f'{self.solve_s:.6f}',
                'max_solve_time_s': f'{self.max_solve_s:.6f}',
                'step_time_s': f'{self.step_s:.6f}', 'max_step_time_s': f'{self.max_step_s:.6f}'}
