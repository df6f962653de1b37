"""Vehicle profiles as data (YAML), validated on load.

A profile names a vehicle's constants (mass, wheel radius, limits), its battery, its default model
(a list of catalog effects) and the parameter values of those effects. A missing, negative,
out-of-range or unknown key is an error that names it and the file.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from biro_core.effects import CATALOG, effect_class
from biro_core.errors import BiroInputError, printable, read_utf8

PROFILE_DIR = Path(__file__).resolve().parent / "profiles"

# key: (lower, upper, doc) — every vehicle and battery key is required
VEHICLE_KEYS: dict[str, tuple[float, float, str]] = {
    "mass_kg": (50.0, 40000.0, "vehicle mass without crew"),
    "crew_mass_kg": (0.0, 1000.0, "default crew mass (driver + passengers)"),
    "wheel_radius_m": (0.1, 1.0, "dynamic wheel radius"),
    "top_speed_mps": (1.0, 100.0, "speed above which the drive gives no more force"),
    "max_wheel_force_n": (10.0, 50000.0, "peak traction force at the wheels"),
    "max_drive_power_w": (100.0, 1e6, "peak mechanical drive power"),
    "max_brake_force_n": (10.0, 100000.0, "braking force at full brake pedal"),
    "standstill_speed_mps": (0.0, 1.0, "below this the brakes hold the car"),
    "air_density_kg_m3": (0.5, 1.6, "air density when pressure/temperature are unknown"),
}
BATTERY_KEYS: dict[str, tuple[float, float, str]] = {
    "cells_in_series": (1, 1000, "cells in series"),
    "capacity_ah": (0.1, 10000.0, "capacity"),
    "nominal_voltage_v": (1.0, 1500.0, "nominal pack voltage (capacity x this = E_b)"),
    "min_voltage_v": (1.0, 1500.0, "lowest allowed terminal voltage"),
    "max_voltage_v": (1.0, 1500.0, "highest allowed terminal voltage"),
    "max_discharge_current_a": (0.1, 10000.0, "largest discharge current"),
    "max_charge_current_a": (0.0, 10000.0, "largest charge (recuperation) current"),
}


@dataclass
class Profile:
    """A validated vehicle profile. Units SI; `ocv_soc` fraction 0..1, `ocv_cell_v` volts per cell."""

    name: str
    description: str
    vehicle: dict[str, float]
    battery: dict[str, float]
    ocv_soc: np.ndarray
    ocv_cell_v: np.ndarray
    model: list[str]
    effects: dict[str, dict[str, float]] = field(default_factory=dict)
    source: str = ""

    @property
    def energy_j(self) -> float:
        """E_b of paper eq. 7, in joules: nominal voltage × capacity."""
        return self.battery["nominal_voltage_v"] * self.battery["capacity_ah"] * 3600.0

    def effect_values(self, name: str) -> dict[str, float]:
        """Parameter values of effect `name`: the profile's, else the catalog defaults."""
        values = effect_class(name).defaults()
        values.update(self.effects.get(name, {}))
        return values

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "vehicle": dict(self.vehicle),
            "battery": {
                **{k: (int(v) if k == "cells_in_series" else v) for k, v in self.battery.items()},
                "ocv_cell_v": {round(float(s) * 100, 6): float(v) for s, v in zip(self.ocv_soc, self.ocv_cell_v)},
            },
            "model": list(self.model),
            "effects": copy.deepcopy(self.effects),
        }

    def save(self, path: str | Path, comment: str = "") -> None:
        text = yaml.safe_dump(self.to_dict(), sort_keys=False, allow_unicode=True)
        head = "".join(f"# {line}\n" for line in comment.splitlines())
        Path(path).write_text(head + text, encoding="utf-8")


def _number(where: str, key: str, value: Any, lower: float, upper: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BiroInputError(f"{where}: '{key}' must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise BiroInputError(f"{where}: '{key}' is not finite")
    if x < 0 and lower >= 0:
        raise BiroInputError(f"{where}: '{key}' = {x:g} is negative")
    if not lower <= x <= upper:
        raise BiroInputError(f"{where}: '{key}' = {x:g} is outside [{lower:g}, {upper:g}]")
    return x


def _section(where: str, data: Any, spec: dict[str, tuple[float, float, str]], extra: set[str] = frozenset()):
    if not isinstance(data, dict):
        raise BiroInputError(f"{where}: expected a mapping")
    unknown = set(data) - set(spec) - set(extra)
    if unknown:
        raise BiroInputError(
            f"{where}: unknown key(s) {printable(', '.join(map(str, sorted(unknown, key=str))), 200)}; "
            f"known: {', '.join(spec)}"
        )
    missing = [k for k in spec if k not in data]
    if missing:
        raise BiroInputError(f"{where}: missing key(s) {', '.join(missing)}")
    return {k: _number(where, k, data[k], lo, hi) for k, (lo, hi, _doc) in spec.items()}


def profile_from_dict(data: Any, source: str = "<profile>") -> Profile:
    """Validate a profile mapping; every error names the file and the offending key."""
    if not isinstance(data, dict):
        raise BiroInputError(f"{source}: a profile must be a YAML mapping")
    known = {"name", "description", "vehicle", "battery", "model", "effects"}
    unknown = set(data) - known
    if unknown:
        raise BiroInputError(
            f"{source}: unknown top-level key(s) {printable(', '.join(map(str, sorted(unknown, key=str))), 200)}"
        )
    for key in ("name", "vehicle", "battery", "model"):
        if key not in data:
            raise BiroInputError(f"{source}: missing '{key}'")
    vehicle = _section(f"{source}: vehicle", data["vehicle"], VEHICLE_KEYS)
    battery_raw = data["battery"]
    battery = _section(f"{source}: battery", battery_raw, BATTERY_KEYS, extra={"ocv_cell_v"})
    if battery["min_voltage_v"] >= battery["max_voltage_v"]:
        raise BiroInputError(f"{source}: battery min_voltage_v must be below max_voltage_v")
    ocv = battery_raw.get("ocv_cell_v")
    if not isinstance(ocv, dict) or len(ocv) < 2:
        raise BiroInputError(f"{source}: battery: 'ocv_cell_v' must map SOC % to cell volts (≥ 2 points)")
    where = f"{source}: ocv_cell_v"
    pts = sorted((_number(where, str(k), k, 0, 100), _number(where, str(k), v, 0.5, 10)) for k, v in ocv.items())
    soc = np.array([p[0] for p in pts]) / 100.0
    cell_v = np.array([p[1] for p in pts])
    if soc[0] > 0 or soc[-1] < 1:
        raise BiroInputError(f"{source}: ocv_cell_v must cover SOC 0 % and 100 %")
    if np.any(np.diff(cell_v) <= 0):
        raise BiroInputError(f"{source}: ocv_cell_v must rise with SOC")
    model = data["model"]
    if not isinstance(model, list) or not model:
        raise BiroInputError(f"{source}: 'model' must be a non-empty list of effect names")
    try:
        for name in model:
            effect_class(str(name))
    except BiroInputError as exc:
        raise BiroInputError(f"{source}: model: {exc}") from None
    effects: dict[str, dict[str, float]] = {}
    given = data.get("effects") or {}
    if not isinstance(given, dict):
        raise BiroInputError(f"{source}: 'effects' must be a mapping EFFECT: {{param: value}}")
    for name, values in given.items():
        try:
            cls = effect_class(str(name))
        except BiroInputError as exc:
            raise BiroInputError(f"{source}: effects: {exc}") from None
        if not isinstance(values, dict):
            raise BiroInputError(f"{source}: effects.{name} must be a mapping of parameter values")
        effects[cls.name] = {}
        for key, val in values.items():
            try:
                prm = cls.param(str(key))
            except BiroInputError as exc:
                raise BiroInputError(f"{source}: effects.{name}: {exc}") from None
            effects[cls.name][prm.name] = _number(f"{source}: effects.{name}", prm.name, val, prm.lower, prm.upper)
    return Profile(
        name=str(data["name"]),
        description=str(data.get("description", "")),
        vehicle=vehicle,
        battery=battery,
        ocv_soc=soc,
        ocv_cell_v=cell_v,
        model=[str(n) for n in model],
        effects=effects,
        source=source,
    )


def available_profiles() -> list[str]:
    return sorted(p.stem for p in PROFILE_DIR.glob("*.yaml"))


def load_profile(name_or_path: str | Path = "biro") -> Profile:
    """A bundled profile by name (`biro`, `bmw_i3`) or a user profile from a YAML file."""
    path = Path(name_or_path)
    if not path.suffix:
        bundled = PROFILE_DIR / f"{name_or_path}.yaml"
        if bundled.exists():
            path = bundled
        elif not path.exists():
            raise BiroInputError(
                f"unknown profile '{name_or_path}': bundled are {', '.join(available_profiles())}, "
                "or give a path to a YAML file"
            )
    text = read_utf8(path, "profile file")  # a folder, a binary or latin-1 file: one line, no traceback
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise BiroInputError(
            f"{printable(path, 200)}:{where} is not valid YAML ({printable(getattr(exc, 'problem', exc))})"
        ) from None
    return profile_from_dict(data, source=printable(path, 200))


__all__ = ["Profile", "load_profile", "profile_from_dict", "available_profiles", "CATALOG"]
