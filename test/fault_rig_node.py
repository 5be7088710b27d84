"""
A small test rig process for the wall-clock safety runs.

The truth plant with an injectable IR fault (test/fault_rig.py) offered as the device on
``device/sample`` / ``device/pwm``, with the firmware's watchdog (no duty for 0.25 s: zero
heating). Every sample's true temperatures go to ``--truth`` (CSV ``t,theta,T1,T2,duty1,duty2``,
rad and degC), so the test knows how hot the bundles really got.

    python test/fault_rig_node.py --config F --truth out.csv [--fault frozen --bundle 2 --onset 3]
        [--set plant.scale.R=0.85 ...] --ros-args -r __ns:=/scp
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fault_rig import FaultRig, KINDS, SensorFault  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402
from rclpy.node import Node  # noqa: E402
from scp_ros.config.loader import load_config  # noqa: E402
from scp_ros.layouts import DeviceSample, Duties, GroundTruth  # noqa: E402
from scp_ros.nodes.qos import SENSOR_QOS, STREAM_PUB_QOS  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

DEVICE_TIMEOUT = 0.25  # s, as the firmware's watchdog


class FaultRigNode(Node):
    def __init__(self, args):
        super().__init__('fault_rig')
        overrides = {}
        for item in args.set:
            key, value = item.split('=', 1)
            overrides[key] = float(value)
        self.config = load_config(args.config, overrides=overrides)
        self.rig = FaultRig(self.config,
                            SensorFault(args.fault, args.bundle, args.onset, args.value))
        self.duty = [0.0, 0.0]
        self.t_duty = None
        self.truth = open(args.truth, 'w', buffering=1)
        self.truth.write('t,theta,T1,T2,duty1,duty2\n')
        self.pub = self.create_publisher(Float64MultiArray, 'device/sample', STREAM_PUB_QOS)
        self.create_subscription(Float64MultiArray, 'device/pwm', self._on_pwm, SENSOR_QOS)
        self.msg = Float64MultiArray()
        self.started = None
        self.create_timer(self.config.sample_time, self._tick)

    def _on_pwm(self, msg) -> None:
        self.duty = Duties.from_array(msg.data, 'device/pwm').to_array()
        self.t_duty = time.monotonic()

    def _tick(self) -> None:
        # wait until the bridge listens, so the run starts from its first sample
        if self.started is None:
            if self.pub.get_subscription_count() == 0:
                return
            self.started = time.monotonic()
        now = time.monotonic()
        fresh = self.t_duty is not None and now - self.t_duty <= DEVICE_TIMEOUT
        duty = self.duty if fresh else [0.0, 0.0]
        self.rig.apply(duty)
        frame = DeviceSample.from_array(self.rig.frame())
        truth = GroundTruth.from_array(self.rig.rig.ground_truth())
        self.truth.write(f'{frame.t:.3f},{truth.theta:.6f},{truth.T1:.4f},{truth.T2:.4f},'
                         f'{duty[0]:.5f},{duty[1]:.5f}\n')
        self.msg.data = frame.to_array()
        self.pub.publish(self.msg)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--config', required=True)
    ap.add_argument('--truth', required=True)
    ap.add_argument('--fault', default='none', choices=KINDS)
    ap.add_argument('--bundle', type=int, default=2, choices=(1, 2))
    ap.add_argument('--onset', type=float, default=0.0)
    ap.add_argument('--value', type=float, default=0.0)
    ap.add_argument('--set', action='append', default=[],
                    help='KEY=VALUE override of the truth config')
    args, ros_args = ap.parse_known_args()
    rclpy.init(args=ros_args)
    node = FaultRigNode(args)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.truth.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
