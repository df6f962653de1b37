"""biro_predictor: the `predictor` node publishes the ride's energy and range (contract §8), thin rclpy glue
over `biro_core.predict` (the code of `biro predict`).

At start it learns from the history (parameter `history`: ride files or folders of them, separated by
':'; '' = none, a physics-only prediction, said on /diagnostics) and plans the route (`route`, given by
`biro launch --route`); its subscription exists only then, so a replay waits for it (`ready: subscribed`).
It subscribes biro/energy (EnergyEstimate of the dynamics node: measured − modelled battery power, the
road-load effects' power, distance, measured energy, at the sample's bus time) and feeds each sample to
`biro_core.predict.live.LiveFeed`, which forms the 15 s windows of `biro predict --ride` and applies them
through the same filter step, so a replay gives that command's checkpoints. It publishes biro/range
(biro_interfaces/Range, SI: J and m) once a second of bus time, and once a second of wall time the
before-the-ride prediction until the first sample comes. /diagnostics (1 Hz, steady clock): how the
prediction was made (physics-only or learned from N rides), the latest estimate, the state restored.
The filter's state is saved to `state_file` and restored at the first sample only when sane and made
for this route, profile and history (`LiveFeed.restore`).
"""

from __future__ import annotations

import math
import os
import sys
import time
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from biro_core.errors import BiroInputError, printable
from biro_core.model import Model
from biro_core.predict.live import MAX_STATE_AGE_S
from biro_core.predict.online import FilterNoise
from biro_core.profile import load_profile
from biro_core.rostime import split_s, stamp_to_s
from biro_core.routefile import read_route
from biro_ros import diagnostics as diag
from biro_ros.noderunner import run_node
from biro_ros.params import declare

CLOCK_JUMP_S = 1.0  # a stamp this far behind the last one starts a new ride (a new replay)
# tunable filter noise: parameter -> (FilterNoise field, min, max, description); the defaults are the core's
NOISE_PARAMS = {
    "filter_q_aux_w2_per_s": ("q_aux_w2_per_s", 0.0, 1e7, "process noise of the extra auxiliary power, W^2 per "
                              "second (larger: a heater switched on is followed faster, the estimate is noisier)"),
    "filter_q_road_per_s": ("q_road_per_s", 0.0, 1e-2, "process noise of the road-load factor, 1/s"),
    "filter_q_speed_per_s": ("q_speed_per_s", 0.0, 1e-2, "process noise of the pace factor, 1/s"),
    "filter_r_speed": ("r_speed", 1e-6, 100.0, "variance of one minute's measured pace against the plan "
                       "(smaller: the pace state follows each minute more)"),
}


class PredictorNode(Node):
    """Wires biro/energy to the LiveFeed and publishes its estimates; no prediction code here."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("predictor", **kwargs)
        # read-only: they build the prediction at start; tunable: the periods, the state's age limit, the
        # filter's noise (all read again at each sample or window)
        route_path = declare(self, "route", "", "route file (contract §8); '' = no route, no prediction")
        history = declare(self, "history", "", "past rides (files or folders of them) separated by ':'; "
                          "'' = none: a physics-only prediction")
        profile = declare(self, "profile", "", "vehicle profile: a bundled name or a YAML path; '' = the route's "
                          "'vehicle', else biro")
        family = declare(self, "family", "knn", "speed-model family learned from the history",
                         choices=("knn", "gbt", "linear"))
        self.period = declare(self, "period_s", 1.0, "biro/range every this many seconds of bus time",
                              min_value=0.1, max_value=60.0, on_change=lambda v: setattr(self, "period", v))
        self.state_file = declare(self, "state_file", "", "where the filter's state is saved ('' = nowhere)")
        self.save_period = declare(self, "state_save_period_s", 5.0, "how often the state is saved, s",
                                   min_value=0.5, max_value=3600.0, on_change=lambda v: setattr(self, "save_period", v))
        self.max_state_age = declare(self, "max_state_age_s", MAX_STATE_AGE_S, "a saved state older than this (bus "
                                     "time at the first sample) is not restored, s", min_value=1.0, max_value=86400.0,
                                     on_change=lambda v: setattr(self, "max_state_age", v))
        # the filter's noise: one object every LiveFeed of this node reads at each window, so a change acts at once
        self.noise = FilterNoise()
        for name, (field, lo, hi, text) in NOISE_PARAMS.items():
            setattr(self.noise, field, declare(self, name, getattr(self.noise, field), text, min_value=lo,
                                               max_value=hi, on_change=lambda v, f=field: setattr(self.noise, f, v)))
        self.feed = None
        self.notes: list[str] = []
        self.skipped: list[str] = []
        self.n_history = 0
        self.restore_msg = "state not persisted" if not self.state_file else "waiting for the first sample"
        self._restored = not self.state_file
        self._last_pub = -math.inf
        self._last_save = time.monotonic()
        self._save_failed = False
        self.published = 0
        self.samples = 0
        self.latest = None  # the last estimate published
        self.no_route = "no route: no prediction (biro launch --route ROUTE.csv)"

        from biro_interfaces.msg import EnergyEstimate, Range

        self.Range = Range
        self.pub = self.create_publisher(Range, "biro/range", 10)  # relative: under the graph's namespace
        self.diagnostics = diag.DiagnosticsPublisher(self, self.statuses)
        if route_path:
            try:
                self._learn(route_path, history, profile, family)
                self.no_route = ""
            except BiroInputError as exc:
                raise ValueError(f"parameter 'route', 'history' or 'profile': {exc}") from exc
            # deep queue: a 10x replay on a busy machine delivers bursts; a dropped sample is a lost window share
            qos = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
            self.create_subscription(EnergyEstimate, "biro/energy", self.on_energy, qos)
        self.create_timer(1.0, self.before_the_ride, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _learn(self, route_path: str, history: str, profile: str, family: str) -> None:
        from biro_core.predict import Predictor, history_ride
        from biro_core.predict.live import LiveFeed, fingerprint, history_paths
        from biro_core.readers import load_ride

        route = read_route(route_path)
        name = profile or route.vehicle or "biro"
        model = Model(load_profile(name))
        paths = history_paths([h for h in history.split(os.pathsep) if h.strip()])
        rides = []
        for p in paths:
            try:
                rides.append(history_ride(load_ride(p), model))
            except BiroInputError as exc:  # one unusable past ride costs only itself (as `biro predict`)
                self.skipped.append(f"{printable(p, 120)}: {printable(exc, 160)}")
                self.get_logger().warning(f"history {self.skipped[-1]} left out")
        predictor = Predictor(model, family=family).fit(rides)
        plan = predictor.plan(route)
        self.n_history = len(rides)
        self.notes = list(plan.notes) + [f"route: {len(route.issues)} row(s) reported and skipped"] * bool(route.issues)
        self.feed = LiveFeed(predictor, plan, fingerprint(route_path, name, paths), noise=self.noise)
        b = plan.before
        self.get_logger().info(f"route {route.length_m:.0f} m, {len(rides)} history ride(s): before the ride "
                               f"{b.energy_j / 3600:.0f} Wh [{b.p05_j / 3600:.0f}, {b.p95_j / 3600:.0f}]")

    @property
    def physics_only(self) -> bool:
        return self.feed is not None and self.feed.predictor.speed is None

    def on_energy(self, msg: Any) -> None:
        from biro_core.predict.live import LiveFeed, road_power_w

        t = stamp_to_s(msg.header.stamp)
        feed = self.feed
        if feed.prev is not None and t < feed.stamp_s - CLOCK_JUMP_S:  # a new ride on a new time line
            # the dynamics node keeps its counters across a clock jump: this ride counts from its first sample
            self.feed = feed = LiveFeed(feed.predictor, feed.plan, feed.fingerprint, zero_at_first=True,
                                        noise=self.noise)
            self._last_pub = -math.inf
        if not self._restored:  # restore at the first sample: its bus time tells whether the state is ours
            self._restored = True
            self.restore_msg = feed.restore(self.state_file, now_s=t, max_age_s=self.max_state_age)
            self.get_logger().info(self.restore_msg)
        ok = feed.push(t, float(msg.measured_power_w) - float(msg.modeled_power_w),
                       road_power_w(list(msg.effect_names), list(msg.effect_power_w)), float(msg.distance_m),
                       float(msg.measured_energy_j))
        if not ok:
            return
        self.samples += 1
        if t >= self._last_pub + self.period - 1e-6:
            self._last_pub = t
            self.publish(t)
        if self.state_file and time.monotonic() - self._last_save >= self.save_period:
            self._last_save = time.monotonic()
            self._save()

    def _save(self) -> None:
        """A failed save is logged once, not at every period, and retried."""
        problem = self.feed.try_save(self.state_file)
        if problem and not self._save_failed:
            self.get_logger().warning(problem)
        self._save_failed = problem is not None

    def publish(self, stamp_s: float | None) -> None:
        """One Range message: the feed's estimate (stamped with its newest sample), else the before-ride one."""
        feed = self.feed
        e = feed.estimate()
        used = feed.used_j if feed.prev is not None else 0.0
        msg = self.Range()
        if stamp_s is None:
            msg.header.stamp = self.get_clock().now().to_msg()
        else:
            msg.header.stamp.sec, msg.header.stamp.nanosec = split_s(stamp_s)
        msg.header.frame_id = "base_link"
        msg.fraction = float(e.fraction)
        msg.distance_m = feed.d_now
        msg.route_distance_m = feed.plan.route.length_m
        msg.total_energy_j, msg.total_p05_j, msg.total_p95_j = float(e.energy_j), float(e.p05_j), float(e.p95_j)
        msg.used_energy_j = used
        msg.remaining_energy_j = max(0.0, e.energy_j - used)
        msg.remaining_p05_j = max(0.0, e.p05_j - used)
        msg.remaining_p95_j = max(0.0, e.p95_j - used)
        msg.range_m = math.nan if e.range_km is None else 1000.0 * e.range_km
        msg.physics_only = self.physics_only
        self.pub.publish(msg)
        self.published += 1
        self.latest = e

    def before_the_ride(self) -> None:
        """Once a second of wall time until the first sample: the prediction from the route and the history.
        Not while the clock reads 0 (sim time before the first /clock): a message stamped 0 is no ride time."""
        if self.feed is not None and self.feed.prev is None and self.get_clock().now().nanoseconds > 0:
            self.publish(None)

    def statuses(self) -> list:
        if self.feed is None:
            return [diag.status("predictor: range", diag.WARN, self.no_route)]
        e = self.latest or self.feed.plan.before
        how = ("physics-only: no history (an assumed speed, no learned loads, a stated interval)"
               if self.physics_only else f"learned from {self.n_history} history ride(s)")
        level = diag.WARN if self.physics_only or self.skipped else diag.OK
        text = how + (f"; {len(self.skipped)} history ride(s) left out" if self.skipped else "")
        values = {"history_rides": self.n_history, "samples": self.samples, "rejected": self.feed.rejected,
                  "published": self.published, "fraction": e.fraction, "energy_wh": e.energy_j / 3600.0,
                  "p05_wh": e.p05_j / 3600.0, "p95_wh": e.p95_j / 3600.0, "state": self.restore_msg,
                  "notes": " | ".join(self.notes + self.skipped)[:1000]}
        return [diag.status("predictor: range", level, text, values)]


def main(argv: list[str] | None = None) -> int:
    return run_node(PredictorNode, argv)


if __name__ == "__main__":
    sys.exit(main())
