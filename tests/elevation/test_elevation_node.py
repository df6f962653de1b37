"""The elevation node in-process: virtual-drive topics in, /biro/elevation and /diagnostics out."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from elevation_helpers import ROOT, real_data_dir

from biro_elevation.dem import DemSource
from biro_elevation.virtual import virtual_drive

pytestmark = pytest.mark.ros


def _stamp(msg, t: float):
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000
    return msg


@pytest.fixture(scope="module")
def dem_dir():
    d = real_data_dir()
    if d is None or not (d / "dem" / "N49E011.hgt.zip").is_file():
        pytest.skip("real data not found: set BIRO_REAL_DATA to the shared data folder (dem/N49E011.hgt.zip)")
    return d / "dem"


def test_node_publishes_slope_and_diagnostics(ros_context, dem_dir):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import FluidPressure, NavSatFix, NavSatStatus, Temperature

    from biro_elevation.node import ElevationNode
    from biro_interfaces.msg import ElevationEstimate, GnssStatus, MotorState

    vd = virtual_drive(DemSource(dem_dir), seed=0)
    c = vd.columns
    node = ElevationNode(
        context=ros_context,
        parameter_overrides=[Parameter("dem_dir", value=str(dem_dir)), Parameter("diagnostics_period_s", value=0.2)],
    )
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    io = Node("elevation_test_io", context=ros_context)
    pubs = {
        "motor": io.create_publisher(MotorState, "/biro/motor", qos),
        "p": io.create_publisher(FluidPressure, "/biro/pressure", qos),
        "temp": io.create_publisher(Temperature, "/biro/ambient_temperature", qos),
        "fix": io.create_publisher(NavSatFix, "/biro/fix", qos),
        "gnss": io.create_publisher(GnssStatus, "/biro/gnss", qos),
    }
    est: list = []
    diags: list = []
    io.create_subscription(ElevationEstimate, "/biro/elevation", est.append, qos)
    io.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 100)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(io)
    deadline = time.monotonic() + 30
    while io.count_subscribers("/biro/pressure") < 1 or node.count_subscribers("/biro/elevation") < 1:
        ex.spin_once(timeout_sec=0.05)
        assert time.monotonic() < deadline

    def feed(i: int, with_fix: bool = True) -> None:
        t = float(c["t_s"][i])
        pubs["motor"].publish(_stamp(MotorState(vehicle_speed_mps=float(c["speed_mps"][i])), t))
        pubs["temp"].publish(_stamp(Temperature(temperature=float(c["ambient_temp_c"][i])), t))
        if with_fix and np.isfinite(c["lat_deg"][i]):
            pubs["gnss"].publish(_stamp(GnssStatus(pdop=float(c["pdop"][i])), t))
            f = NavSatFix(
                latitude=float(c["lat_deg"][i]), longitude=float(c["lon_deg"][i]), altitude=float(c["gnss_alt_m"][i])
            )
            f.status.status = NavSatStatus.STATUS_FIX
            pubs["fix"].publish(_stamp(f, t))
        pubs["p"].publish(_stamp(FluidPressure(fluid_pressure=float(c["pressure_pa"][i])), t))
        until = time.monotonic() + 2.0
        while node.core.last_seen.get("pressure") != t and time.monotonic() < until:
            ex.spin_once(timeout_sec=0.01)

    t = c["t_s"]
    rows = np.flatnonzero((t >= 60.0) & (t <= 180.0))
    try:
        for i in rows:
            feed(i)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.02)
        n_est = len(est)
        ts = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in est])
        span = t[rows[-1]] - t[rows[0]]
        print(f"{n_est} estimates over {span:.0f} s of bus time ({n_est / span:.1f} Hz)")
        assert n_est / span >= 9.5
        slope = np.array([m.slope for m in est])
        truth = np.interp(ts, t, vd.truth_slope)
        moving = np.interp(ts, t, c["speed_mps"]) > 0.05
        rmse = float(np.sqrt(np.mean((slope - truth)[moving] ** 2)))
        print(f"node slope RMSE {rmse:.4f} against the terrain truth")
        assert rmse < 0.012
        masks = np.array([m.sources for m in est])
        assert np.mean(masks[-300:] & 3 == 3) > 0.95  # barometer + DEM fused
        assert all(np.isfinite(m.slope_std) and m.slope_std > 0 for m in est)
        levels = {s.name: s.level for s in diags[-1].status}
        assert levels["elevation: barometer"] == b"\x00" and levels["elevation: dem"] == b"\x00"
        # GNSS lost (a garage, a tunnel): the estimate goes on from the barometer, diagnostics say so
        more = np.flatnonzero((t > 180.0) & (t <= 190.0))
        for i in more:
            feed(i, with_fix=False)
        diags.clear()
        until = time.monotonic() + 5
        while not diags and time.monotonic() < until:
            ex.spin_once(timeout_sec=0.05)
        gn = next(s for s in diags[-1].status if s.name == "elevation: gnss")
        assert gn.level == b"\x01" and "no GNSS fix" in gn.message
        assert len(est) > n_est + 90
        assert est[-1].sources & 1 and not est[-1].sources & 2
    finally:
        ex.shutdown()
        node.destroy_node()
        io.destroy_node()


def _env() -> dict[str, str]:
    env = dict(os.environ)  # tests/conftest.py already set domain id, LOCALHOST and the log dir
    env["PYTHONUNBUFFERED"] = "1"
    return env


def test_node_process_sigint_and_bad_parameter(tmp_path):
    cfg = ROOT / "src" / "biro_elevation" / "config" / "elevation.yaml"
    cmd = [
        sys.executable,
        "-m",
        "biro_elevation.node",
        "--ros-args",
        "--params-file",
        str(cfg),
        "-p",
        f"dem_dir:={tmp_path / 'no_such_dir'}",
    ]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        time.sleep(2.0)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "Traceback" not in out
    bad = subprocess.run(cmd[:-2] + ["-p", "gate_sigma:=0.1"], env=_env(), capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert "gate_sigma" in bad.stderr and bad.stderr.strip().count("\n") == 0
