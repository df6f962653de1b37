"""The elevation node's brain, without ROS: sensor events in, estimate and health out.

Events arrive per topic in bus time (the header stamps): wheel speed (50 Hz) integrates the
distance travelled; each barometer, fix and profile sample first advances the filter to its
time and distance, then updates it. The checks are the online twins of the offline ones in
`sources` (range, frozen, spike; pDOP; track jumps) so that the node and `biro elevation` agree.
Nothing here raises on bad data: it is counted, remembered for /diagnostics, and skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from biro_elevation import sources as S
from biro_elevation.fusion import (
    SRC_BARO,
    SRC_DEM,
    SRC_GNSS,
    SRC_PROFILE,
    ElevationFilter,
    FusionConfig,
    dem_sigma,
)

OK, WARN, ERROR, STALE = 0, 1, 2, 3
GNSS_STANDSTILL_MPS = 0.3  # GNSS ground speed wanders this much while parked


@dataclass
class Timeouts:
    """Seconds of bus time without a message before a source counts as lost."""

    baro_s: float = 1.0
    fix_s: float = 3.0
    motor_s: float = 0.5
    source_window_s: float = 3.0  # a source is in the `sources` bitmask if it updated this recently


@dataclass
class Estimate:
    t: float
    distance_m: float
    altitude_m: float
    altitude_std_m: float
    slope: float  # rise over run along travel, positive uphill
    slope_std: float
    sources: int  # bitmask 1 baro, 2 DEM, 4 GNSS altitude, 8 outside profile


@dataclass
class Health:
    name: str
    level: int
    message: str
    values: dict = field(default_factory=dict)


class OnlineElevation:
    """Feed it `on_*` events (bus time t in s); read `estimate()` and `health(t)`."""

    def __init__(
        self,
        cfg: FusionConfig | None = None,
        dem=None,
        timeouts: Timeouts | None = None,
        profile: S.ProfileTracker | None = None,
    ):
        self.cfg = cfg or FusionConfig()
        self.dem = dem
        self.profile = profile  # an outside profile (route planner GPX), matched at every accepted fix
        self.to = timeouts or Timeouts()
        self.reset("start")
        self.resets = 0

    def reset(self, why: str) -> None:
        """Start over (first use, or the bus clock jumped backwards: a new replay)."""
        self.f = ElevationFilter(self.cfg, absolute=True)
        self.t_filter: float | None = None
        self.dist = 0.0
        self.dist_at_filter = 0.0
        self.t_motor: float | None = None
        self.v_motor = 0.0
        self.t_gspeed: float | None = None  # GNSS ground-speed odometry (fallback)
        self.v_gspeed = 0.0
        self.gnss_odometry = False
        self.temp_c: float | None = None
        self.pdop: float | None = None
        self.p_last: float | None = None  # last accepted pressure (Pa) and its time
        self.t_p_last = -math.inf
        self.p_run_value: float | None = None  # frozen detection: value and start of the run
        self.t_p_run = 0.0
        self.frozen = False
        self.p_res = math.inf  # smallest pressure step seen: the logger's resolution
        self.z_baro = 0.0
        self.anchor: tuple[float, float, float] | None = None  # track gate: lat, lon, distance
        self.pending: list[tuple[float, float, float]] = []
        self.last_seen: dict[str, float] = {}
        self.last_used = {SRC_BARO: -math.inf, SRC_DEM: -math.inf, SRC_GNSS: -math.inf, SRC_PROFILE: -math.inf}
        self.counts = {
            "baro_refused": 0,
            "baro_frozen": 0,
            "fix_refused": 0,
            "track_jumps": 0,
            "gnss_poor": 0,
            "dem_missing": 0,
            "late": 0,
        }
        self.dem_missing_tile: str | None = None
        if getattr(self, "profile", None) is not None:
            self.profile.pos = None  # re-search the whole profile after a reset
        self.last_reset_reason = why
        self.t_latest = -math.inf

    # ----------------------------------------------------------------------------- time & distance
    def _clock(self, t: float) -> bool:
        """False if the sample is unusable in time; resets on a large backward jump."""
        if not math.isfinite(t):
            return False
        if t < self.t_latest - 5.0:
            self.resets += 1
            self.reset(f"bus clock jumped back {self.t_latest - t:.1f} s")
        self.t_latest = max(self.t_latest, t)
        return True

    def on_motor(self, t: float, speed_mps: float) -> None:
        """Wheel speed (m/s, ≥ 0 forward): integrates the distance travelled (trapezoid)."""
        if not self._clock(t) or not math.isfinite(speed_mps):
            return
        v = max(speed_mps, 0.0)
        v = 0.0 if v < self.cfg.standstill_mps else v
        if self.t_motor is not None and t > self.t_motor:
            dt = min(t - self.t_motor, self.cfg.max_dt_s)
            self.dist += 0.5 * (v + self.v_motor) * dt
        if self.t_motor is None or t >= self.t_motor:
            self.t_motor, self.v_motor = t, v
        self.last_seen["motor"] = t

    def _distance_at(self, t: float) -> float:
        """Distance travelled at bus time t; with GNSS odometry (1 Hz) dead-reckoned between fixes,
        so the 10 Hz barometer does not see nine standstills and a jump every second."""
        if self.gnss_odometry and self.t_gspeed is not None and t > self.t_gspeed:
            return self.dist + self.v_gspeed * min(t - self.t_gspeed, self.cfg.max_dt_s)
        return self.dist

    def _advance(self, t: float) -> bool:
        """Predict the filter to bus time t (False: sample older than the filter, dropped)."""
        d = self._distance_at(t)
        if self.t_filter is None:
            self.t_filter, self.dist_at_filter = t, d
            return True
        if t < self.t_filter - 0.5:
            self.counts["late"] += 1
            return False
        dt = max(t - self.t_filter, 0.0)
        ds = max(d - self.dist_at_filter, 0.0)
        self.f.predict(min(dt, 3600.0), ds)
        self.t_filter = max(self.t_filter, t)
        self.dist_at_filter = max(self.dist_at_filter, d)
        return True

    # ----------------------------------------------------------------------------- sources
    def on_temperature(self, t: float, temp_c: float) -> None:
        if self._clock(t) and math.isfinite(temp_c) and S.TEMP_RANGE_C[0] <= temp_c <= S.TEMP_RANGE_C[1]:
            self.temp_c = temp_c
            self.last_seen["temperature"] = t

    def on_pressure(self, t: float, p: float) -> bool:
        """Barometer sample (Pa); True if it was fused."""
        if not self._clock(t):
            return False
        self.last_seen["pressure"] = t
        if not (math.isfinite(p) and S.PRESSURE_RANGE_PA[0] <= p <= S.PRESSURE_RANGE_PA[1]):
            self.counts["baro_refused"] += 1
            return False
        # frozen: identical readings for longer than frozen_baro_s
        if self.p_run_value is not None and p == self.p_run_value:
            # longer for a coarsely quantized logger, as sources.check_pressure does
            if t - self.t_p_run > self.cfg.frozen_baro_s * max(
                1.0, (self.p_res if math.isfinite(self.p_res) else 0.0) / 0.2
            ):
                if not self.frozen:
                    self.frozen = True
                self.counts["baro_frozen"] += 1
                return False
            return False if self.frozen else self._baro(t, p)
        if self.p_run_value is not None:
            self.p_res = min(self.p_res, abs(p - self.p_run_value))
        self.p_run_value, self.t_p_run = p, t
        self.frozen = False
        return self._baro(t, p)

    def _baro(self, t: float, p: float) -> bool:
        if self.p_last is not None:
            dt = max(t - self.t_p_last, 1e-3)
            if abs(p - self.p_last) > 150.0 * dt + 5.0 and dt < 3.0:
                self.counts["baro_refused"] += 1
                return False
            temp = (self.temp_c if self.temp_c is not None else 15.0) + 273.15
            self.z_baro += (S.R_DRY * temp / S.G0) * math.log(self.p_last / p)
        self.p_last, self.t_p_last = p, t
        if not self._advance(t):
            return False
        if self.f.update(SRC_BARO, self.z_baro, self.cfg.sigma_baro_m, t):
            self.last_used[SRC_BARO] = t
            return True
        return False

    def on_gnss(self, t: float, pdop: float, ground_speed_mps: float = math.nan) -> None:
        """GnssStatus: pDOP; its ground speed carries the distance while wheel speed is lost."""
        if not self._clock(t):
            return
        if math.isfinite(pdop) and pdop > 0:
            self.pdop = pdop
            self.last_seen["gnss"] = t
        motor_lost = t - self.last_seen.get("motor", -math.inf) > self.to.motor_s
        if math.isfinite(ground_speed_mps) and motor_lost:
            v = ground_speed_mps if ground_speed_mps >= GNSS_STANDSTILL_MPS else 0.0
            if self.t_gspeed is not None and t > self.t_gspeed and (self.pdop or 5.0) <= self.cfg.gnss_max_pdop:
                # rectangle rule, the same as the dead reckoning between samples (_distance_at)
                self.dist += self.v_gspeed * min(t - self.t_gspeed, self.cfg.max_dt_s)
                self.gnss_odometry = True
            self.t_gspeed, self.v_gspeed = t, v
        elif not motor_lost:
            self.t_gspeed, self.gnss_odometry = None, False

    def _track_ok(self, t: float, lat: float, lon: float) -> bool:
        """Online twin of sources.gate_track."""
        if self.anchor is None:
            self.anchor = (lat, lon, self.dist)
            return True
        a_lat, a_lon, a_d = self.anchor
        x, y = S.local_xy(np.array([lat]), np.array([lon]), a_lat, a_lon)
        jump = math.hypot(float(x[0]), float(y[0]))
        if jump <= 1.3 * (self.dist - a_d) + self.cfg.track_margin_m:
            self.anchor = (lat, lon, self.dist)
            self.pending = []
            return True
        if not self.pending:
            self.counts["track_jumps"] += 1
        self.pending.append((lat, lon, self.dist))
        if len(self.pending) >= 5:
            p0 = self.pending[0]
            xs, ys = S.local_xy(
                np.array([q[0] for q in self.pending]), np.array([q[1] for q in self.pending]), p0[0], p0[1]
            )
            span = 1.3 * (self.pending[-1][2] - p0[2]) + self.cfg.track_margin_m
            if np.all(np.hypot(xs, ys) <= span):
                self.anchor = self.pending[-1]
                self.pending = []
                return True
        return False

    def on_fix(self, t: float, lat: float, lon: float, alt: float, has_fix: bool = True) -> None:
        """NavSatFix: DEM height at the position and GNSS altitude (MSL), both gated."""
        if not self._clock(t):
            return
        self.last_seen["fix"] = t
        if (
            not has_fix
            or not (math.isfinite(lat) and math.isfinite(lon))
            or abs(lat) > 90
            or abs(lon) > 180
            or (lat == 0.0 and lon == 0.0)
        ):
            self.counts["fix_refused"] += 1
            return
        if not self._track_ok(t, lat, lon):
            self.counts["fix_refused"] += 1
            return
        if not self._advance(t):
            return
        pdop = self.pdop if self.pdop is not None else math.nan
        if self.dem is not None:
            from biro_elevation import dem as D

            h, reason = self.dem.lookup_detailed(lat, lon)
            if reason[0] == D.OK:
                sd = float(dem_sigma(self.dem, np.array([lat]), np.array([lon]), np.array([pdop]), self.cfg)[0])
                if self.f.update(SRC_DEM, float(h[0]), sd, t):
                    self.last_used[SRC_DEM] = t
                self.dem_missing_tile = None
            else:
                self.counts["dem_missing"] += 1
                self.dem_missing_tile = f"{D.tile_name(lat, lon)} ({D.REASONS[int(reason[0])]})"
        if self.profile is not None:
            z = self.profile.match(lat, lon, self.dist)
            if math.isfinite(z) and self.f.update(SRC_PROFILE, z, self.cfg.sigma_profile_m, t):
                self.last_used[SRC_PROFILE] = t
        sd_g = float(S.gnss_sigma(np.array([pdop]), 1, self.cfg.gnss_base_m, self.cfg.gnss_max_pdop)[0])
        if not math.isfinite(sd_g):
            self.counts["gnss_poor"] += 1
        elif math.isfinite(alt) and self.f.update(SRC_GNSS, alt, sd_g, t):
            self.last_used[SRC_GNSS] = t

    def on_profile(self, t: float, elevation_m: float) -> None:
        """An outside profile's elevation at the current position (m)."""
        if self._clock(t) and math.isfinite(elevation_m) and self._advance(t):
            if self.f.update(SRC_PROFILE, elevation_m, self.cfg.sigma_profile_m, t):
                self.last_used[SRC_PROFILE] = t

    # ----------------------------------------------------------------------------- outputs
    def estimate(self) -> Estimate | None:
        """Latest estimate, extrapolated to the current distance (None before any measurement)."""
        if not self.f.initialized or self.t_filter is None:
            return None
        h, hs = self.f.altitude
        s, ss = self.f.slope
        t = max(self.t_filter, self.t_motor or -math.inf)
        d = max(self._distance_at(self.t_latest), self.dist_at_filter)
        ds = d - self.dist_at_filter
        sine = float(self.f.kf.x[1, 0])
        mask = 0
        for k, tl in self.last_used.items():
            if t - tl <= self.to.source_window_s:
                mask |= k
        return Estimate(t, d, h + sine * ds, hs, s, ss, mask)

    def health(self, t: float | None = None) -> list[Health]:
        """Statuses for /diagnostics: each source alive/lost, DEM tile missing, GNSS poor."""
        t = self.t_latest if t is None else t
        out: list[Health] = []

        def age(name: str) -> float:
            return t - self.last_seen.get(name, -math.inf)

        a = age("pressure")
        if not math.isfinite(a) or a > self.to.baro_s:
            out.append(Health("elevation: barometer", ERROR, "no pressure messages (timeout)", {"age_s": a}))
        elif self.frozen:
            out.append(
                Health(
                    "elevation: barometer",
                    ERROR,
                    f"pressure frozen at {self.p_run_value:.2f} Pa",
                    {"frozen_samples": self.counts["baro_frozen"]},
                )
            )
        elif t - self.last_used[SRC_BARO] > self.to.source_window_s:
            out.append(
                Health(
                    "elevation: barometer",
                    WARN,
                    "pressure refused (range, spike or gate)",
                    {"refused": self.counts["baro_refused"]},
                )
            )
        else:
            out.append(Health("elevation: barometer", OK, "alive", {"refused": self.counts["baro_refused"]}))
        if age("temperature") > 10 * self.to.baro_s:
            out.append(Health("elevation: temperature", WARN, "no ambient temperature: 15 °C assumed"))
        a = age("fix")
        if not math.isfinite(a) or a > self.to.fix_s:
            out.append(
                Health("elevation: gnss", WARN, "no GNSS fix messages (garage? timeout): barometer only", {"age_s": a})
            )
        elif self.pdop is not None and self.pdop > self.cfg.gnss_max_pdop:
            out.append(
                Health(
                    "elevation: gnss",
                    WARN,
                    f"GNSS poor (pDOP {self.pdop:.1f} > {self.cfg.gnss_max_pdop:g}): altitude rejected",
                    {"pdop": self.pdop},
                )
            )
        elif self.pending:
            out.append(
                Health(
                    "elevation: gnss",
                    WARN,
                    "GNSS position jumped off the odometry track: fixes refused",
                    {"jumps": self.counts["track_jumps"]},
                )
            )
        else:
            out.append(
                Health(
                    "elevation: gnss",
                    OK,
                    "alive",
                    {"pdop": self.pdop if self.pdop else float("nan"), "jumps": self.counts["track_jumps"]},
                )
            )
        if self.dem is None:
            out.append(Health("elevation: dem", WARN, "no DEM configured (dem_dir empty)"))
        elif self.dem_missing_tile:
            out.append(
                Health(
                    "elevation: dem",
                    WARN,
                    f"DEM tile missing here: {self.dem_missing_tile}",
                    {"missing": self.counts["dem_missing"]},
                )
            )
        else:
            out.append(Health("elevation: dem", OK, "tiles cover the track", {"issues": len(self.dem.issues)}))
        if age("motor") > self.to.motor_s:
            if self.gnss_odometry:
                out.append(Health("elevation: odometry", WARN, "no wheel speed: distance from GNSS ground speed"))
            else:
                out.append(Health("elevation: odometry", WARN, "no wheel speed: distance frozen, slope held"))
        est = self.estimate()
        if est is None:
            out.append(Health("elevation: fusion", WARN, "no estimate yet"))
        else:
            out.append(
                Health(
                    "elevation: fusion",
                    OK if est.sources else WARN,
                    f"sources mask {est.sources}",
                    {
                        "slope": est.slope,
                        "slope_std": est.slope_std,
                        "altitude_m": est.altitude_m,
                        "resets": self.resets,
                    },
                )
            )
        return out
