"""Elevation node: thin rclpy glue over online.OnlineElevation (the pure core).

Subscribes biro/pressure (FluidPressure), biro/ambient_temperature (Temperature), biro/fix
(NavSatFix), biro/gnss (GnssStatus, pDOP), biro/motor (MotorState, vehicle_speed_mps for the
distance); publishes biro/elevation (ElevationEstimate: altitude, slope = rise over run along
travel, positive uphill, and their 1σ) after every fused barometer sample and at least at
publish_rate_hz, and /diagnostics (1 Hz, steady clock). Topic names are relative (under the
node's namespace: /biro/... without one); /diagnostics is global. Times are the messages' header
stamps (bus time), so a replay at any rate gives the same estimates. Parameters:
config/elevation.yaml (each documented there). Rates, timeouts, frame_id and the fusion noise are
tunable at runtime (the next message/step uses them); paths, the DEM cache, the queue depth and the
prior are read-only.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from biro_core.errors import BiroInputError
from biro_core.rostime import split_s, stamp_to_s
from biro_ros import diagnostics as diag
from biro_ros.noderunner import run_node
from biro_ros.params import declare

# The estimation modules (filterpy pulls in scipy: seconds on a busy machine) are imported inside
# the node, i.e. after run_node owns SIGINT/SIGTERM, so an early Ctrl-C still shuts down cleanly.

# FusionConfig field -> (description, min, max); every one becomes a parameter of the same name.
# Tunable: the filter reads its FusionConfig at every step, so a change applies to the next sample
# (the two held by a gate are copied into it as well); READ_ONLY_FUSION ones are not read live.
FUSION_PARAMS: dict[str, tuple[str, float, float]] = {
    "sigma_baro_m": ("1σ of one barometric altitude sample, m", 0.001, 10.0),
    "baro_drift_m_per_sqrt_s": ("random walk of the barometer offset (weather), m/√s", 0.0, 10.0),
    "slope_change_per_sqrt_m": ("random walk of the slope per √m travelled", 1e-5, 1.0),
    "alt_jitter_m_per_sqrt_m": ("extra altitude random walk per √m travelled, m/√m", 0.0, 10.0),
    "sigma_dem_m": ("1σ of a DEM post on the road, m", 0.01, 100.0),
    "dem_pos_sigma_per_pdop_m": ("horizontal GNSS error per unit pDOP (DEM noise x terrain gradient), m", 0.0, 100.0),
    "dem_gradient_step_m": ("finite-difference step for the terrain gradient, m", 1.0, 500.0),
    "gnss_base_m": ("1σ of GNSS altitude per unit pDOP, m", 0.1, 100.0),
    "gnss_max_pdop": ("GNSS altitude rejected above this pDOP (paper: > 7 poor)", 1.0, 50.0),
    "sigma_profile_m": ("1σ of an outside elevation profile, m", 0.01, 100.0),
    "profile_every_m": ("an unchanged profile value is fused again after this distance, m", 0.1, 10000.0),
    "sigma_accel_slope": ("1σ of one accelerometer slope sample (ride files with accel_long_mps2)", 1e-4, 1.0),
    "accel_window_s": ("accelerometer and wheel speed smoothed alike (local fit) over this, s", 0.01, 10.0),
    "accel_min_speed_mps": ("accelerometer slope used only above this speed, m/s", 0.0, 20.0),
    "gate_sigma": ("innovation gate, standard deviations", 1.0, 100.0),
    "baro_gate_floor_m": ("barometer refused by the gate only beyond this innovation, m", 0.0, 1000.0),
    "gnss_reanchor_after_s": ("GNSS may overrule the state only this long after the last DEM/profile, s", 0.0, 1e6),
    "gate_reset": ("consecutive refusals after which a source is believed again", 1, 100000),
    "init_slope_std": ("prior slope 1σ (and after a stop, for a possible U-turn)", 1e-4, 1.0),
    "init_alt_std_m": ("prior altitude and baro-offset 1σ, m", 1.0, 10000.0),
    "standstill_mps": ("below this wheel speed the car stands: distance does not advance, m/s", 0.0, 2.0),
    "standstill_baro_m_per_sqrt_s": ("extra baro-offset random walk while standing, m/√s", 0.0, 10.0),
    "stop_reopen_s": ("a stop this long re-opens the slope uncertainty, s", 0.0, 3600.0),
    "max_dt_s": ("longest gap that advances distance by speed x time, s", 0.01, 60.0),
    "frozen_baro_s": ("identical pressure readings this long = frozen barometer, s", 0.1, 600.0),
    "track_margin_m": ("GNSS fix farther than wheel distance + this from the last = a jump, m", 1.0, 10000.0),
}
READ_ONLY_FUSION = {
    "init_alt_std_m",  # the prior: read when the filter starts (or restarts after a clock jump)
    "sigma_accel_slope", "accel_window_s", "accel_min_speed_mps",  # ride files only: no accelerometer live
}


class ElevationNode(Node):
    """Wires topics, parameters and timers to OnlineElevation; no estimation code here."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("elevation", **kwargs)
        from biro_elevation.fusion import FusionConfig
        from biro_elevation.online import OnlineElevation, Timeouts

        p = self._declare_parameters()
        self.p = p
        cfg = FusionConfig(**{k: p[k] for k in FUSION_PARAMS})
        self.dem_error = ""
        dem = None
        if p["dem_dir"]:
            from biro_elevation.dem import DemSource

            try:
                dem = DemSource(p["dem_dir"], max_cache_bytes=int(p["dem_cache_mb"]) * 2**20)
                if not dem.entries:
                    self.dem_error = f"dem_dir {p['dem_dir']} holds no .hgt/.tif tiles"
            except BiroInputError as exc:  # missing folder: run on, say so on /diagnostics
                self.dem_error = str(exc)
                self.get_logger().error(f"parameter 'dem_dir': {exc}; running without DEM")
        self.profile_error = ""
        tracker = None
        if p["profile_gpx"]:
            from biro_elevation.sources import ProfileTracker, read_gpx

            try:
                tracker = ProfileTracker(*read_gpx(p["profile_gpx"]))
            except BiroInputError as exc:
                self.profile_error = str(exc)
                self.get_logger().error(f"parameter 'profile_gpx': {exc}; running without it")
        to = Timeouts(p["baro_timeout_s"], p["fix_timeout_s"], p["motor_timeout_s"], p["source_window_s"])
        self.core = OnlineElevation(cfg, dem, to, profile=tracker)
        from sensor_msgs.msg import FluidPressure, NavSatFix, NavSatStatus, Temperature

        from biro_interfaces.msg import ElevationEstimate, GnssStatus, MotorState

        self.Est = ElevationEstimate
        self.no_fix = NavSatStatus.STATUS_NO_FIX
        qos = QoSProfile(depth=p["queue_depth"], reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(ElevationEstimate, "biro/elevation", qos)
        self.create_subscription(FluidPressure, "biro/pressure", self._on_pressure, qos)
        self.create_subscription(Temperature, "biro/ambient_temperature", self._on_temperature, qos)
        self.create_subscription(NavSatFix, "biro/fix", self._on_fix, qos)
        self.create_subscription(GnssStatus, "biro/gnss", self._on_gnss, qos)
        self.create_subscription(MotorState, "biro/motor", self._on_motor, qos)
        self.period = 1.0 / p["publish_rate_hz"]
        self.last_pub_wall = 0.0
        self.last_msg_wall = time.monotonic()
        self.published = 0
        self.tick_timer = self.create_timer(self.period, self._tick)
        self.diagnostics = diag.DiagnosticsPublisher(self, self._diagnostic_statuses, p["diagnostics_period_s"])
        self.get_logger().info(
            f"dem_dir={p['dem_dir'] or '-'} ({len(dem.entries) if dem else 0} tiles), "
            f"publish_rate_hz={p['publish_rate_hz']:g}"
        )

    def _declare_parameters(self) -> dict[str, Any]:
        d = declare
        p: dict[str, Any] = {}

        def live(name: str, apply: Any = None) -> Any:
            """on_change for a tunable parameter: store it in self.p, then apply it to what reads it."""
            def on_change(value: Any) -> None:
                p[name] = value
                if apply is not None:
                    apply(value)
            return on_change

        def timeout(name: str, field: str) -> Any:
            return live(name, lambda v: setattr(self.core.to, field, v))  # online.Timeouts, read per check

        p |= {
            "dem_dir": d(self, "dem_dir", "", "folder of SRTM .hgt/.hgt.zip and GeoTIFF tiles; empty: no DEM"),
            "profile_gpx": d(
                self, "profile_gpx", "", "an outside elevation profile (route planner GPX with <ele>); empty: none"
            ),
            "dem_cache_mb": d(
                self,
                "dem_cache_mb",
                256,
                "tile cache bound, MiB (a 1-arc-second tile is 50)",
                min_value=8,
                max_value=65536,
            ),
            "publish_rate_hz": d(
                self,
                "publish_rate_hz",
                10.0,
                "least /biro/elevation rate (it is also published on every fused baro sample)",
                min_value=1.0,
                max_value=200.0,
                on_change=live("publish_rate_hz", self._set_publish_rate),
            ),
            "diagnostics_period_s": d(
                self, "diagnostics_period_s", 1.0, "/diagnostics period (steady clock), s", min_value=0.1,
                max_value=60.0, on_change=live("diagnostics_period_s", lambda v: self.diagnostics.set_period(v)),
            ),
            "baro_timeout_s": d(
                self,
                "baro_timeout_s",
                1.0,
                "no pressure for this long: barometer lost, s",
                min_value=0.05,
                max_value=600.0,
                on_change=timeout("baro_timeout_s", "baro_s"),
            ),
            "fix_timeout_s": d(
                self, "fix_timeout_s", 3.0, "no NavSatFix for this long: GNSS lost, s", min_value=0.1, max_value=600.0,
                on_change=timeout("fix_timeout_s", "fix_s"),
            ),
            "motor_timeout_s": d(
                self,
                "motor_timeout_s",
                0.5,
                "no MotorState for this long: odometry lost, s",
                min_value=0.01,
                max_value=600.0,
                on_change=timeout("motor_timeout_s", "motor_s"),
            ),
            "source_window_s": d(
                self,
                "source_window_s",
                3.0,
                "a source counts in the `sources` bitmask if fused this recently, s",
                min_value=0.1,
                max_value=600.0,
                on_change=timeout("source_window_s", "source_window_s"),
            ),
            "frame_id": d(self, "frame_id", "base_link", "header frame_id of biro/elevation (the next message's)",
                          on_change=live("frame_id")),
            "queue_depth": d(
                self, "queue_depth", 100, "subscription/publisher queue depth (reliable)", min_value=1, max_value=10000
            ),
        }
        from biro_elevation.fusion import FusionConfig

        defaults = FusionConfig()
        for name, (desc, lo, hi) in FUSION_PARAMS.items():
            default = getattr(defaults, name)
            change = None if name in READ_ONLY_FUSION else live(name, lambda v, n=name: self._set_fusion(n, v))
            p[name] = d(self, name, default, desc, min_value=lo, max_value=hi, on_change=change)
        return p

    # ---- runtime parameter changes (validated by biro_ros.params before they get here) ------------
    def _set_publish_rate(self, rate_hz: float) -> None:
        """A new least rate: the tick timer is recreated with the new period."""
        self.period = 1.0 / rate_hz
        self.destroy_timer(self.tick_timer)
        self.tick_timer = self.create_timer(self.period, self._tick)

    def _set_fusion(self, name: str, value: Any) -> None:
        """The filter, its step and the DEM sampler share one FusionConfig and read it per sample;
        the two gates copy their threshold at construction, so they get it too."""
        setattr(self.core.cfg, name, value)
        if name == "frozen_baro_s":
            self.core.step.baro.frozen_s = value
        elif name == "track_margin_m":
            self.core.step.track.margin_m = value

    # ---- callbacks: convert and hand over -------------------------------------------------------
    def _seen(self) -> None:
        self.last_msg_wall = time.monotonic()

    def _on_motor(self, m: Any) -> None:
        self._seen()
        self.core.on_motor(stamp_to_s(m.header.stamp), m.vehicle_speed_mps)

    def _on_temperature(self, m: Any) -> None:
        self._seen()
        self.core.on_temperature(stamp_to_s(m.header.stamp), m.temperature)

    def _on_gnss(self, m: Any) -> None:
        self._seen()
        self.core.on_gnss(stamp_to_s(m.header.stamp), m.pdop, m.ground_speed_mps)

    def _on_fix(self, m: Any) -> None:
        self._seen()
        self.core.on_fix(
            stamp_to_s(m.header.stamp), m.latitude, m.longitude, m.altitude, has_fix=m.status.status > self.no_fix
        )

    def _on_pressure(self, m: Any) -> None:
        self._seen()
        if self.core.on_pressure(stamp_to_s(m.header.stamp), m.fluid_pressure):
            self._publish()

    # ---- outputs -----------------------------------------------------------------------------------
    def _publish(self) -> None:
        e = self.core.estimate()
        if e is None:
            return
        msg = self.Est(
            distance_m=float(e.distance_m),
            altitude_m=float(e.altitude_m),
            altitude_std_m=float(e.altitude_std_m),
            slope=float(e.slope),
            slope_std=float(e.slope_std),
            sources=int(e.sources) & 0xFF,
        )
        msg.header.stamp.sec, msg.header.stamp.nanosec = split_s(e.t)
        msg.header.frame_id = self.p["frame_id"]
        self.pub.publish(msg)
        self.published += 1
        self.last_pub_wall = time.monotonic()

    def _tick(self) -> None:
        """Keep the least rate when the barometer is silent (the estimate then holds/extrapolates)."""
        if time.monotonic() - self.last_pub_wall >= 0.9 * self.period:
            self._publish()

    def _diagnostic_statuses(self) -> list[Any]:
        # bus time runs on while nothing arrives, as wall time does (live); a stopped replay times out
        t = self.core.t_latest + (time.monotonic() - self.last_msg_wall)
        statuses = [
            diag.status(h.name, h.level, h.message, h.values, hardware_id="biro_elevation")
            for h in self.core.health(t if math.isfinite(t) else None)
        ]
        if self.dem_error:
            statuses = [s for s in statuses if s.name != "elevation: dem"]
            statuses.append(diag.status("elevation: dem", diag.WARN, self.dem_error, hardware_id="biro_elevation"))
        if self.profile_error:
            statuses.append(
                diag.status("elevation: profile", diag.WARN, self.profile_error, hardware_id="biro_elevation")
            )
        statuses.append(
            diag.status(
                "elevation: output",
                diag.OK,
                f"{self.published} estimates published",
                {"published": self.published},
                hardware_id="biro_elevation",
            )
        )
        return statuses


def main(argv: list[str] | None = None) -> int:
    return run_node(ElevationNode, argv)  # a bad parameter: run_node prints one line and exits 2


if __name__ == "__main__":
    sys.exit(main())
