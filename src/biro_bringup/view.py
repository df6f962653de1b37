"""Live view: the graph's topics on a Foxglove WebSocket server (`biro launch --view`).

A driver, a mechanic or a researcher at the car opens the Foxglove app ("Open connection",
ws://127.0.0.1:8765) with the layout src/biro_bringup/config/foxglove-layout.json and watches the
energy balance, the energy by effect (by name: EnergyEstimate.effects), the advice, the range,
the battery and the slope as the car drives. The same layout opens the recorded MCAP bags.

The node subscribes raw (no decoding, as the recorder does) and forwards every message's CDR
bytes on a Foxglove channel with its schema: encoding `cdr`, schema `ros2msg` = the full message
definition (the same text rosbag2 stores in the MCAP), so Foxglove decodes the fields itself.
The server binds 127.0.0.1 unless `host` says otherwise (a carsharing car is online); it is its
own process, so a slow viewer never stalls an estimating node.
"""

from __future__ import annotations

import struct
import sys
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from biro_bringup.bagio import cdr_header_stamp_ns, typestore
from biro_bringup.recorder import message_class
from biro_ros import diagnostics as diag
from biro_ros.noderunner import run_node
from biro_ros.params import declare

# relative names (moved by a namespace) -> type: what the layout shows; /diagnostics stays global
VIEW_TOPICS: dict[str, str] = {
    "biro/energy": "biro_interfaces/msg/EnergyEstimate",
    "biro/advice": "biro_interfaces/msg/Advice",
    "biro/range": "biro_interfaces/msg/Range",
    "biro/battery": "sensor_msgs/msg/BatteryState",
    "biro/elevation": "biro_interfaces/msg/ElevationEstimate",
    "biro/motor": "biro_interfaces/msg/MotorState",
    "biro/fix": "sensor_msgs/msg/NavSatFix",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
DEFAULT_PORT = 8765  # the Foxglove app's default connection


def ros2msg_schema(msgtype: str, store: Any = None) -> bytes:
    """The `ros2msg` schema Foxglove (and rosbag2's MCAP) use: the type's .msg text followed by each
    dependency as `MSG: pkg/Name` blocks."""
    text, _digest = (store or typestore()).generate_msgdef(msgtype, ros_version=2)
    return text.encode()


class ViewNode(Node):
    """Forwards the live topics to Foxglove clients; all of it runs in the Foxglove SDK's server."""

    def __init__(self, **kwargs: Any) -> None:
        import foxglove

        super().__init__("view", **kwargs)
        self.host = declare(self, "host", "127.0.0.1", "address the WebSocket server binds (127.0.0.1: this "
                            "machine only; 0.0.0.0 opens it to the network, on purpose)")
        self.port = declare(self, "port", DEFAULT_PORT, "WebSocket port (0: any free one, logged)",
                            min_value=0, max_value=65535)
        depth = declare(self, "queue_depth", 100, "subscription queue per topic", min_value=1, max_value=10000)
        self.fox = foxglove.Context()  # our own: channels and server of this node only
        store = typestore()
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.channels: dict[str, Any] = {}
        self.forwarded: dict[str, int] = {}  # sent to at least one client
        self.received: dict[str, int] = {}
        self.subs = []
        for rel, msgtype in VIEW_TOPICS.items():
            topic = self.resolve_topic_name(rel)  # /biro/energy, or /car2/biro/energy under a namespace
            schema = foxglove.Schema(name=msgtype, encoding="ros2msg", data=ros2msg_schema(msgtype, store))
            self.channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="cdr",
                                                    context=self.fox)
            self.forwarded[topic] = self.received[topic] = 0
            self.subs.append(self.create_subscription(
                message_class(msgtype), rel, lambda data, t=topic, m=msgtype: self._forward(t, m, data), qos,
                raw=True))
        # the server last: a client connecting now gets every channel in its first advertise
        try:
            self.server = foxglove.start_server(name="biro", host=self.host, port=self.port, context=self.fox)
        except Exception as exc:  # port taken, bad address: a configuration problem, one line
            raise ValueError(f"parameter 'host'/'port': cannot serve on {self.host}:{self.port} ({exc})") from exc
        self.url = f"ws://{self.host}:{self.server.port}"
        self.diagnostics = diag.DiagnosticsPublisher(self, self._statuses)
        self.get_logger().info(f"Foxglove WebSocket server on {self.url}: open it in the Foxglove app "
                               "(Open connection), layout src/biro_bringup/config/foxglove-layout.json")

    def _forward(self, topic: str, msgtype: str, data: bytes) -> None:
        self.received[topic] += 1
        channel = self.channels[topic]
        if not channel.has_sinks():  # nobody watching this topic: skip the copy
            return
        try:
            log_ns = cdr_header_stamp_ns(data, msgtype)  # ride time, as in the bags
        except struct.error:
            log_ns = None
        channel.log(bytes(data), log_time=log_ns or self.get_clock().now().nanoseconds)
        self.forwarded[topic] += 1

    def _statuses(self) -> list[Any]:
        values = {"url": self.url, **{f"forwarded {t}": n for t, n in self.forwarded.items()},
                  **{f"received {t}": n for t, n in self.received.items()}}
        return [diag.status(f"{self.get_name()}: server", diag.OK, f"serving on {self.url}", values)]

    def close(self) -> None:
        """Called by run_node before destruction: stop the server (clients see it close)."""
        self.server.stop()


def main(argv: list[str] | None = None) -> int:
    return run_node(ViewNode, argv)


if __name__ == "__main__":
    sys.exit(main())
