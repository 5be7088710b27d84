"""The bridge's calibration: raw device readings (encoder counts, IR readings) to SI values."""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping

from ..config.spec import ParamError


@dataclass(frozen=True)
class Calibration:
    """
    Bridge side: raw device readings -> SI.

    ``theta = sign (counts 2 pi / cpr) - offset``; ``T_i = gain_i reading_i + offset_i`` [degC].
    """

    counts_per_rev: int = 2048
    angle_offset: float = 0.0
    angle_sign: float = 1.0
    temperature_gain: tuple[float, float] = (1.0, 1.0)
    temperature_offset: tuple[float, float] = (0.0, 0.0)

    def angle(self, counts: float) -> float:
        return self.angle_sign * counts * 2.0 * math.pi / self.counts_per_rev - self.angle_offset

    def temperature(self, index: int, reading: float) -> float:
        return self.temperature_gain[index] * reading + self.temperature_offset[index]

    @property
    def angle_resolution(self) -> float:
        """One encoder count in radians."""
        return 2.0 * math.pi / self.counts_per_rev


def calibration_from_values(values: Mapping[str, Any]) -> Calibration:
    """Build the calibration from the ``bridge.*`` values; a sign other than +-1 is refused."""
    sign = values['bridge.angle_sign']
    if sign not in (-1.0, 1.0):
        raise ParamError(
            f"parameter 'bridge.angle_sign': {sign!r} is not allowed; expected -1 or 1"
        )
    return Calibration(
        counts_per_rev=values['bridge.counts_per_rev'],
        angle_offset=values['bridge.angle_offset'],
        angle_sign=sign,
        temperature_gain=(
            values['bridge.temperature_gain_1'],
            values['bridge.temperature_gain_2'],
        ),
        temperature_offset=(
            values['bridge.temperature_offset_1'],
            values['bridge.temperature_offset_2'],
        ),
    )
