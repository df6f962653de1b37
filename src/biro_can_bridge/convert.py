"""Decoded CAN samples -> the fields of the graph's messages (pure; the node only copies them).

Kept out of node.py so the unit and sign conversions are tested without ROS:
- temperatures degC on the bus -> kelvin in MotorState (SI inside), degC in sensor_msgs/Temperature
  and BatteryState (as those messages define);
- pack current: bus positive = discharging -> BatteryState negative = discharging (ROS);
- SOC % -> percentage 0..1; humidity %RH -> 0..1; GNSS course deg -> rad (0 = north, clockwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from biro_can_bridge.codec import WHEEL_RADIUS_M
from biro_can_bridge.receiver import Sample
from biro_core.atmosphere import ZERO_C_K
from biro_core.signs import battery_state_current

NAN = math.nan

# sensor_msgs/BatteryState constants (repeated so this module needs no ROS)
POWER_SUPPLY_STATUS_UNKNOWN = 0
POWER_SUPPLY_STATUS_CHARGING = 1
POWER_SUPPLY_STATUS_DISCHARGING = 2
POWER_SUPPLY_STATUS_NOT_CHARGING = 3
POWER_SUPPLY_TECHNOLOGY_LIPO = 3
# sensor_msgs/NavSatStatus, NavSatFix
STATUS_NO_FIX = -1
STATUS_FIX = 0
SERVICE_GPS = 1
COVARIANCE_TYPE_UNKNOWN = 0
COVARIANCE_TYPE_APPROXIMATED = 1


def _k(celsius: float) -> float:
    return celsius + ZERO_C_K if math.isfinite(celsius) else NAN


def _uint(value: float, top: int) -> int:
    """An integer field that has no NaN: 0 when unknown."""
    return int(value) if math.isfinite(value) and 0 <= value <= top else 0


@dataclass
class _Side:
    sample: Sample
    used: bool = False


class MotorAssembler:
    """Pairs MOTOR_L and MOTOR_R frames of one 20 ms cycle into one MotorState.

    A pair is emitted as soon as both sides of a cycle are in (frames within `pair_window_s`).
    When one side is silent, the other is emitted alone (the silent side NaN) once the silent
    side's last frame is older than `side_timeout_s`, or (a side never heard of) when the next
    frame of the same side arrives: a dead inverter never holds the live one back more than a cycle.
    """

    def __init__(self, pair_window_s: float = 0.010, side_timeout_s: float = 0.030,
                 pedal_timeout_s: float = 0.100) -> None:
        self.pair_window = pair_window_s
        self.side_timeout = side_timeout_s
        self.pedal_timeout = pedal_timeout_s
        self.side: dict[str, _Side | None] = {"L": None, "R": None}
        self.pedals: Sample | None = None

    def add(self, sample: Sample) -> list[tuple[float, dict[str, float]]]:
        """Feed any sample; returns the (stamp, MotorState fields) ready to publish (0, 1 or 2)."""
        if sample.message == "PEDALS":
            self.pedals = sample
            return []
        if sample.message not in ("MOTOR_L", "MOTOR_R"):
            return []
        me = sample.message[-1]
        other = "R" if me == "L" else "L"
        out: list[tuple[float, dict[str, float]]] = []
        mine = self.side[me]
        if mine is not None and not mine.used:  # the other side missed that cycle
            mine.used = True
            out.append(self._emit(**{me: mine.sample}))
        theirs = self.side[other]
        self.side[me] = _Side(sample)
        if theirs is not None and not theirs.used and abs(sample.bus_time - theirs.sample.bus_time) <= self.pair_window:
            theirs.used = True
            self.side[me].used = True
            out.append(self._emit(**{me: sample, other: theirs.sample}))
        elif theirs is not None and sample.bus_time - theirs.sample.bus_time > self.side_timeout:
            self.side[me].used = True
            out.append(self._emit(**{me: sample}))
        return out

    def _emit(self, L: Sample | None = None, R: Sample | None = None) -> tuple[float, dict[str, float]]:  # noqa: N803
        left = L.signals if L else {}
        right = R.signals if R else {}
        stamp = max(s.bus_time for s in (L, R) if s is not None)
        wl = left.get("MotorSpeedL", NAN)
        wr = right.get("MotorSpeedR", NAN)
        speeds = [w for w in (wl, wr) if math.isfinite(w)]
        pedals = self.pedals.signals if self.pedals and stamp - self.pedals.bus_time <= self.pedal_timeout else {}
        return stamp, {
            "wheel_speed_left_radps": wl,
            "wheel_speed_right_radps": wr,
            # signed: negative only when reversing (the message's ">= 0 forward")
            "vehicle_speed_mps": sum(speeds) / len(speeds) * WHEEL_RADIUS_M if speeds else NAN,
            "motor_current_left_a": left.get("MotorCurrentL", NAN),
            "motor_current_right_a": right.get("MotorCurrentR", NAN),
            "motor_torque_left_nm": left.get("MotorTorqueL", NAN),
            "motor_torque_right_nm": right.get("MotorTorqueR", NAN),
            "inverter_temp_left_k": _k(left.get("InverterTempL", NAN)),
            "inverter_temp_right_k": _k(right.get("InverterTempR", NAN)),
            "accel_pedal": pedals.get("AccelPedal", NAN),
            "brake_pedal": pedals.get("BrakePedal", NAN),
        }


def battery_fields(s: Sample, design_capacity_ah: float = 111.0, idle_current_a: float = 0.5) -> dict[str, object]:
    """sensor_msgs/BatteryState fields from BMS_PACK. ROS sign: current NEGATIVE when discharging."""
    v = s.signals
    bus_current = v.get("PackCurrent", NAN)  # bus: positive = discharging
    current = battery_state_current(bus_current) if math.isfinite(bus_current) else NAN
    if not math.isfinite(current):
        status = POWER_SUPPLY_STATUS_UNKNOWN
    elif current < -idle_current_a:
        status = POWER_SUPPLY_STATUS_DISCHARGING
    elif current > idle_current_a:
        status = POWER_SUPPLY_STATUS_CHARGING  # plugged in, or recuperating
    else:
        status = POWER_SUPPLY_STATUS_NOT_CHARGING
    soc = v.get("PackSoc", NAN)
    t_max = v.get("BatteryTempMax", NAN)
    return {
        "voltage": v.get("PackVoltage", NAN),
        "current": current,
        "percentage": soc / 100.0 if math.isfinite(soc) else NAN,
        "temperature": t_max,  # the hottest sensor, degC as BatteryState defines
        "charge": NAN,
        "capacity": NAN,
        "design_capacity": float(design_capacity_ah),
        "power_supply_status": status,
        "power_supply_technology": POWER_SUPPLY_TECHNOLOGY_LIPO,
        "present": True,
        # per cell or none: the bus has only the pack's hottest and coldest sensor, not one per cell
        # (earlier releases held [t_min, t_max] here; the coldest stays in the CAN log and its telemetry export)
        "cell_temperature": [],
        "location": "Biro 48 V pack",
    }


def environment_fields(s: Sample) -> dict[str, float]:
    """ENV_BME280 -> pressure (Pa), temperature (degC) and relative humidity (0..1); NaN = absent."""
    v = s.signals
    rh = v.get("AmbientHumidity", NAN)
    return {
        "pressure_pa": v.get("AmbientPressure", NAN),
        "temperature_c": v.get("AmbientTemp", NAN),
        "relative_humidity": rh / 100.0 if math.isfinite(rh) else NAN,
    }


def navsatfix_fields(pos: Sample, stat: Sample | None, uere_m: float = 3.0, stat_max_age_s: float = 1.5) -> dict:
    """sensor_msgs/NavSatFix from GNSS_POS plus the latest GNSS_STAT (altitude, pDOP) if fresh.

    Covariance approximated as (pDOP x UERE)^2 horizontally and (1.5 pDOP x UERE)^2 vertically.
    """
    lat = pos.signals.get("GnssLatitude", NAN)
    lon = pos.signals.get("GnssLongitude", NAN)
    st = stat.signals if stat is not None and abs(pos.bus_time - stat.bus_time) <= stat_max_age_s else {}
    alt = st.get("GnssAltitude", NAN)
    pdop = st.get("GnssPdop", NAN)
    fix = math.isfinite(lat) and math.isfinite(lon)
    cov = [0.0] * 9
    cov_type = COVARIANCE_TYPE_UNKNOWN
    if math.isfinite(pdop) and pdop > 0:
        h = (pdop * uere_m) ** 2
        cov = [h, 0.0, 0.0, 0.0, h, 0.0, 0.0, 0.0, 2.25 * h]
        cov_type = COVARIANCE_TYPE_APPROXIMATED
    return {
        "latitude": lat,
        "longitude": lon,
        "altitude": alt,
        "status": STATUS_FIX if fix else STATUS_NO_FIX,
        "service": SERVICE_GPS,
        "position_covariance": cov,
        "position_covariance_type": cov_type,
    }


def gnss_status_fields(s: Sample) -> dict[str, object]:
    """biro_interfaces/GnssStatus from GNSS_STAT: course in rad (0 = north, clockwise)."""
    v = s.signals
    course = v.get("GnssCourse", NAN)
    return {
        "pdop": v.get("GnssPdop", NAN),
        "course_rad": math.radians(course) if math.isfinite(course) else NAN,
        "ground_speed_mps": v.get("GnssGroundSpeed", NAN),
        "satellites": _uint(v.get("GnssSatellites", NAN), 255),
    }


def rental_fields(s: Sample) -> dict[str, object]:
    """biro_interfaces/RentalInfo from RENTAL (0x44); integer fields 0 when not available."""
    v = s.signals
    return {
        "rental_id": _uint(v.get("RentalId", NAN), 2**32 - 1),
        "occupants": _uint(v.get("Occupants", NAN), 255),
        "crew_mass_kg": v.get("CrewMass", NAN),
    }
