"""The view node binds this machine only unless told otherwise, and a port it cannot take is a
configuration error naming it (run_node: one line, exit 2), not a traceback."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.ros
VIEW_YAML = Path(__file__).resolve().parents[2] / "src" / "biro_bringup" / "config" / "view.yaml"


def _view(ctx, **params):
    from rclpy.parameter import Parameter

    from biro_bringup.view import ViewNode

    return ViewNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def test_binds_localhost_by_default_and_refuses_a_taken_port(ros_context) -> None:
    assert yaml.safe_load(VIEW_YAML.read_text())["view"]["ros__parameters"]["host"] == "127.0.0.1"
    node = _view(ros_context, port=0)  # 0: any free port
    try:
        port = node.server.port
        assert port > 0 and node.url == f"ws://127.0.0.1:{port}"
        assert node.get_parameter("host").value == "127.0.0.1"  # the node's own default, without view.yaml
        with socket.create_connection(("127.0.0.1", port), timeout=2.0):
            pass
        with pytest.raises(ValueError, match=rf"'host'/'port'.*127\.0\.0\.1:{port}"):
            _view(ros_context, port=port)  # taken by the first server
    finally:
        node.close()
        node.destroy_node()
