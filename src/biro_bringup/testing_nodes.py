"""Small nodes for testing the launcher, recorder and player without the real graph.

`python -m biro_bringup.testing_nodes --ros-args -p mode:=talker ...`. Modes:
- talker: publishes std_msgs/Int64 counts on `topic` at `rate_hz`; with `exit_after_s` > 0 it
  exits with `exit_code` after that time (0 = a finished replay source, else a crash);
- stubborn: like talker but ignores SIGINT (shutdown escalation test);
- motor: publishes biro_interfaces/MotorState and BatteryState at `rate_hz` following a speed
  ramp (0 -> 10 m/s -> 0), for recorder/export tests.
Each writes its pid and start count to `marker_dir` (when set) so tests can count restarts.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from pathlib import Path

from rclpy.node import Node

from biro_core.profile import load_profile
from biro_core.signs import battery_state_current
from biro_ros.noderunner import run_node
from biro_ros.params import declare

WHEEL_RADIUS_M = float(load_profile("biro").vehicle["wheel_radius_m"])  # the wheel speeds of the motor mode


class TestNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("test_node", **kwargs)
        self.mode = declare(self, "mode", "talker", "talker | stubborn | motor",
                            choices=["talker", "stubborn", "motor"])
        self.topic = declare(self, "topic", "/test/count", "topic to publish on")
        rate = declare(self, "rate_hz", 10.0, "publish rate", min_value=0.1, max_value=1000.0)
        self.exit_after = declare(self, "exit_after_s", 0.0, "exit after this time (0: never)", min_value=0.0)
        self.exit_code_param = declare(self, "exit_code", 0, "exit status when exit_after_s elapses")
        marker = declare(self, "marker_dir", "", "folder to write pid markers into")
        self.t0 = time.monotonic()
        self.n = 0
        self.finished = False
        self.exit_code = 0
        if marker:
            Path(marker).mkdir(parents=True, exist_ok=True)
            (Path(marker) / f"{self.get_name()}.{os.getpid()}").write_text(str(time.time()))
        if self.mode == "stubborn":
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        if self.mode == "motor":
            from sensor_msgs.msg import BatteryState

            from biro_interfaces.msg import MotorState

            self.pub_motor = self.create_publisher(MotorState, "/biro/motor", 50)
            self.pub_batt = self.create_publisher(BatteryState, "/biro/battery", 50)
        else:
            from std_msgs.msg import Int64

            self.pub = self.create_publisher(Int64, self.topic, 10)
        self.timer = self.create_timer(1.0 / rate, self._tick)

    def _tick(self) -> None:
        t = time.monotonic() - self.t0
        if self.exit_after and t >= self.exit_after:
            self.exit_code = int(self.exit_code_param)
            if self.exit_code and self.exit_code < 0:
                os.kill(os.getpid(), -self.exit_code)
            self.finished = True
            return
        self.n += 1
        if self.mode == "motor":
            from sensor_msgs.msg import BatteryState

            from biro_interfaces.msg import MotorState

            v = 10.0 * math.sin(math.pi * min(t / 10.0, 1.0))
            stamp = self.get_clock().now().to_msg()
            m = MotorState()
            m.header.stamp = stamp
            m.vehicle_speed_mps = v
            m.wheel_speed_left_radps = m.wheel_speed_right_radps = v / WHEEL_RADIUS_M
            self.pub_motor.publish(m)
            b = BatteryState()
            b.header.stamp = stamp
            b.voltage = 48.0
            b.current = battery_state_current(20.0)  # discharging 20 A
            b.percentage = 0.8
            self.pub_batt.publish(b)
        else:
            from std_msgs.msg import Int64

            self.pub.publish(Int64(data=self.n))


def main(argv: list[str] | None = None) -> int:
    return run_node(TestNode, argv)


if __name__ == "__main__":
    sys.exit(main())
