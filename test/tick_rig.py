"""
The safety layer on a simulated device that takes the newest duty at its own tick.

A simulator (plant_sim, test/fault_rig_node.py, most rigs a lab writes) applies, at each tick,
the newest duty it has received for one whole sample. Hardware applies a duty at once. This loop
puts :class:`~scp_ros.safety.layer.SafetyLayer` between such a device and a commander on a
clock of its own, the way sensor_bridge sees them on the wall clock: each frame arrives a
random latency after its tick, each command at a fixed phase of its period plus jitter, and
each output reaches the device a random latency after it is sent. ``bridge`` sends as the
bridge does (:class:`~scp_ros.hardware.output_timing.OutputTiming`: a command at a sample's edge
held to the next frame, a frame without a command answered); without it every command's output
is sent at once and nothing else.
"""
from __future__ import annotations

import heapq
import random

from fault_rig import FaultRig, SensorFault
from scp_ros.hardware.output_timing import OutputTiming
from scp_ros.layouts import DeviceSample
from scp_ros.safety.layer import SafetyLayer


def run_ticks(config, phase: float, seconds: float, *, seed: int = 0, bridge: bool,
              period: float | None = None, fault: SensorFault = SensorFault(),
              latency=(0.0005, 0.003), jitter=0.005, duty=(1.0, 1.0),
              ) -> tuple[FaultRig, SafetyLayer, list[tuple[float, str]]]:
    """
    Run ``seconds`` of commands of ``duty``, every ``period`` s (default: Ts) from ``phase`` Ts.

    Returns the rig (its ``true_max``), the layer and the layer's sensor trips (time, text).
    """
    rng = random.Random(seed)
    rig = FaultRig(config, fault)
    layer = SafetyLayer(config.values)
    Ts = rig.rig.Ts
    events: list[tuple[float, float, str, object]] = []

    def at(t: float, kind: str, data=None) -> None:
        heapq.heappush(events, (t, len(events) + rng.random(), kind, data))

    for k in range(1, int(round(seconds / Ts)) + 1):
        at(k * Ts + rng.uniform(0.0, 0.001), 'tick')
    t = phase * Ts
    while t < seconds:
        at(t + rng.uniform(0.0, jitter), 'command')
        t += period or Ts
    timing = OutputTiming() if bridge else None
    applied, sent = [0.0, 0.0], None
    trips = []

    def send(now: float, duties) -> None:
        nonlocal sent
        sent = list(duties)
        at(now + rng.uniform(*latency), 'duty', sent)

    while events:
        t, _, kind, data = heapq.heappop(events)
        if kind == 'tick':                # the newest duty for one sample, then the frame
            rig.apply(applied)
            at(t + rng.uniform(*latency), 'frame', DeviceSample.from_array(rig.frame()))
        elif kind == 'frame':
            layer.observe(data.ir_1, data.ir_2, t)
            trips += [(t, w) for w in layer.pop_warnings() if 'sensor' in w]
            if timing is not None and timing.frame():
                duties = layer.output(t).tolist()
                if timing.must_send() or duties != sent:
                    send(t, duties)
                timing.sent()
        elif kind == 'command':
            layer.command(list(duty), t)
            if timing is None or timing.command(layer.at_sample_edge(t, timing.lead)):
                send(t, layer.output(t).tolist())
        else:
            applied = data
    return rig, layer, trips
