"""
A simulated rig: truth plant + emulated DAQ, advanced one sample at a time.

This is the one piece both the offline runner and the ``plant_sim`` node drive, so a result
measured offline is the result the graph gives. Per sample: :meth:`frame` reports what the DAQ
measures now, :meth:`apply` holds the commanded duties for one sample period.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .daq import EmulatedDAQ
from .plant import TruthPlant

if TYPE_CHECKING:  # the config is built above this layer; only its type is used here
    from ..config.loader import JointConfig


class SimulatedRig:
    def __init__(self, config: JointConfig, substeps: int = 8):
        self.config = config
        self.Ts = config.sample_time
        self.plant = TruthPlant(config.plant, self.Ts, substeps)
        self.daq = EmulatedDAQ(config.plant, self.Ts)
        self._first = True
        self.applied_duty = np.zeros(2)

    @property
    def t(self) -> float:
        return self.plant.t

    def frame(self) -> list[float]:
        """``[t_s, encoder_counts, ir_1_degC, ir_2_degC]`` for the current instant."""
        T1, T2 = self.plant.temperatures
        f = self.daq.frame(self.plant.t, float(self.plant.x[0]), float(T1), float(T2), self._first)
        self._first = False
        return f

    def apply(self, duty) -> None:
        """Hold ``duty`` (quantised by the power stage) for one sample and advance the plant."""
        self.applied_duty = self.daq.actuate(duty)
        self.plant.step(self.applied_duty)

    def ground_truth(self) -> list[float]:
        return self.plant.ground_truth()
