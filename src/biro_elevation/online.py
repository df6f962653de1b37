"""The elevation node's brain, without ROS: sensor events in, estimate and health out.

Events arrive per topic in bus time (the header stamps): wheel speed (50 Hz) integrates the
distance travelled; each barometer, fix and profile sample goes to `step.FusionStep` with its
time and distance, the same step `biro elevation` (fusion.fuse_ride) runs per row, so the node and
the offline causal filter agree sample for sample. Nothing here raises on bad data: it is counted,
remembered for /diagnostics, and skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from biro_elevation import sources as S
from biro_elevation.step import SRC_BARO, SRC_DEM, SRC_GNSS, SRC_PROFILE, FusionConfig, FusionStep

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
    """Feed it `on_*` events (bus time t in s); read `estimate()` and `health(t)`.

    `absolute=False` pins the barometer offset (a car that will never see a DEM, GNSS altitude or
    profile): what the offline fusion does for a ride without absolute sources.
    """

    def __init__(
        self,
        cfg: FusionConfig | None = None,
        dem=None,
        timeouts: Timeouts | None = None,
        profile: S.ProfileTracker | None = None,
        absolute: bool = True,
    ):
        self.cfg = cfg or FusionConfig()
        self.dem = dem
        self.profile = profile  # an outside profile (route planner GPX), matched at every accepted fix
        self.absolute = absolute
        self.to = timeouts or Timeouts()
        self.reset("start")
        self.resets = 0

    def reset(self, why: str) -> None:
        """Start over (first use, or the bus clock jumped backwards: a new replay)."""
        if self.profile is not None:
            self.profile.pos = None  # re-search the whole profile after a reset
        self.step = FusionStep(self.cfg, absolute=self.absolute, dem=self.dem, profile=self.profile)
        self.dist = 0.0
        self.t_motor: float | None = None
        self.v_motor = 0.0
        self.t_gspeed: float | None = None  # GNSS ground-speed odometry (fallback)
        self.v_gspeed = 0.0
        self.gnss_odometry = False
        self.pdop: float | None = None
        self.last_seen: dict[str, float] = {}
        self.fix_refused = 0
        self.last_reset_reason = why
        self.t_latest = -math.inf

    @property
    def f(self):
        """The Kalman filter (step.ElevationFilter)."""
        return self.step.f

    @property
    def counts(self) -> dict[str, int]:
        """Refusals so far, for /diagnostics."""
        st = self.step
        return {
            "baro_refused": st.baro.refused - st.baro.frozen_samples,
            "baro_frozen": st.baro.frozen_samples,
            "fix_refused": self.fix_refused + st.track.refused + st.track.invalid,
            "track_jumps": st.track.jumps,
            "gnss_poor": st.fixes.gnss_refused,
            "dem_missing": st.fixes.dem_missing,
            "late": st.late,
        }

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

    # ----------------------------------------------------------------------------- sources
    def on_temperature(self, t: float, temp_c: float) -> None:
        if self._clock(t) and self.step.temperature(temp_c):
            self.last_seen["temperature"] = t

    def on_pressure(self, t: float, p: float) -> bool:
        """Barometer sample (Pa); True if it was fused."""
        if not self._clock(t):
            return False
        self.last_seen["pressure"] = t
        return self.step.pressure(t, self._distance_at(t), p)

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

    def on_fix(self, t: float, lat: float, lon: float, alt: float, has_fix: bool = True) -> None:
        """NavSatFix: its position (track gate, outside profile, DEM) and GNSS altitude (MSL)."""
        if not self._clock(t):
            return
        self.last_seen["fix"] = t
        if not has_fix:
            self.fix_refused += 1
            return
        pdop = self.pdop if self.pdop is not None else math.nan
        self.step.fix(t, self._distance_at(t), lat, lon, alt, pdop)

    # ----------------------------------------------------------------------------- outputs
    def estimate(self) -> Estimate | None:
        """Latest estimate, extrapolated to the current distance (None before any measurement)."""
        st = self.step
        if not st.f.initialized or st.t is None:
            return None
        h, hs = st.f.altitude
        s, ss = st.f.slope
        t = max(st.t, self.t_motor or -math.inf)
        d = max(self._distance_at(self.t_latest), st.d)
        ds = d - st.d
        sine = float(st.f.kf.x[1, 0])
        mask = 0
        for k in (SRC_BARO, SRC_DEM, SRC_GNSS, SRC_PROFILE):
            if t - st.last_used[k] <= self.to.source_window_s:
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
        elif self.step.baro.frozen:
            out.append(
                Health(
                    "elevation: barometer",
                    ERROR,
                    f"pressure frozen at {self.step.baro.run_p:.2f} Pa",
                    {"frozen_samples": self.counts["baro_frozen"]},
                )
            )
        elif t - self.step.last_used[SRC_BARO] > self.to.source_window_s:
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
        elif self.step.track.pending:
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
        elif self.step.fixes.dem_missing_tile:
            out.append(
                Health(
                    "elevation: dem",
                    WARN,
                    f"DEM tile missing here: {self.step.fixes.dem_missing_tile}",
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
