"""The virtual driver: a PID speed controller with accelerator and brake pedal outputs (paper 3.3).

The controller commands a wheel force: a feed-forward of the resistances and of the cycle's own
acceleration (a driver looks ahead), plus PID on the speed error, all scaled by the effective mass
J·m so one set of gains (in 1/s, 1/s², –) serves every cycle and crew mass, as the paper finds.
The force becomes pedal positions within the car's limits: accelerator × available drive force
(peak force, power, top speed), brake pedal × maximum braking force.
"""

from __future__ import annotations

from dataclasses import dataclass

from biro_core.profile import Profile


@dataclass
class DriveLimits:
    """What the car can do at the wheels (from the profile)."""

    max_force_n: float
    max_power_w: float
    top_speed_mps: float
    max_brake_force_n: float

    @classmethod
    def from_profile(cls, profile: Profile) -> DriveLimits:
        v = profile.vehicle
        return cls(v["max_wheel_force_n"], v["max_drive_power_w"], v["top_speed_mps"], v["max_brake_force_n"])

    def drive_force_available(self, speed: float) -> float:
        """Peak force at this speed: constant force, then constant power, fading to 0 at top speed."""
        f = min(self.max_force_n, self.max_power_w / max(speed, 1e-3))
        fade = (self.top_speed_mps - speed) / (0.02 * self.top_speed_mps)  # governor over the last 2 %
        return f * min(1.0, max(0.0, fade))


@dataclass
class PidGains:
    """Fixed across cycles (paper 3.3); chosen once on wltc1/ece15/paper-route."""

    kp: float = 2.0  # 1/s: a 1 m/s error asks for 2 m/s² of extra acceleration
    ki: float = 0.4  # 1/s²
    kd: float = 0.05  # –
    preview_s: float = 0.5  # the driver looks this far ahead on the cycle
    smoothing_s: float = 1.0  # and rounds the cycle's corners over this long (limits jerk)


class PidDriver:
    """Speed-tracking PID with anti-windup; `command` returns (accel_pedal, brake_pedal, force)."""

    def __init__(self, limits: DriveLimits, gains: PidGains | None = None) -> None:
        self.limits = limits
        self.gains = gains or PidGains()
        self.integral = 0.0
        self.prev_error: float | None = None

    def command(
        self, target_speed: float, target_accel: float, speed: float, resist_n: float, eff_mass_kg: float, dt: float
    ) -> tuple[float, float, float]:
        g = self.gains
        error = target_speed - speed
        deriv = 0.0 if self.prev_error is None else (error - self.prev_error) / dt
        self.prev_error = error
        if target_speed <= 0.0 and speed <= 0.05:
            self.integral = 0.0  # parked: hold with the brake, no wind-up
            return 0.0, 0.3, -0.3 * self.limits.max_brake_force_n
        trial_integral = self.integral + error * dt
        demand = resist_n + eff_mass_kg * (target_accel + g.kp * error + g.ki * trial_integral + g.kd * deriv)
        lim = self.limits
        if demand >= 0.0:
            avail = lim.drive_force_available(speed)
            accel = min(1.0, demand / avail) if avail > 0 else 1.0
            saturated = demand > avail
            force, brake = accel * avail, 0.0
        else:
            brake = min(1.0, -demand / lim.max_brake_force_n)
            saturated = -demand > lim.max_brake_force_n
            force, accel = -brake * lim.max_brake_force_n, 0.0
        if not saturated or error * trial_integral < 0:  # anti-windup: integrate only when it can act
            self.integral = trial_integral
        return accel, brake, force
