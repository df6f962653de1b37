"""Air: density from pressure and temperature, and the barometric relation of pressure and altitude.

Written once here; the model (aero density), the simulator (barometer signal) and the elevation
fusion (barometric altitude, biro_elevation.sources) all use its constants.
"""

from __future__ import annotations

from typing import Any

import numpy as np

R_DRY_AIR = 287.05  # J/(kg·K)
G0 = 9.80665  # m/s², standard gravity for the barometric formula
P0_SEA_LEVEL = 101325.0  # Pa
ZERO_C_K = 273.15


def air_density(pressure_pa: Any, temp_k: Any) -> Any:
    """Dry-air density, kg/m³ (ideal gas); floats in, float out (the live node calls it 50 times a second)."""
    if isinstance(pressure_pa, float) and isinstance(temp_k, float):
        return pressure_pa / (R_DRY_AIR * temp_k)
    return np.asarray(pressure_pa) / (R_DRY_AIR * np.asarray(temp_k))


def pressure_at_altitude(altitude_m: Any, temp_k: Any, p_ref_pa: float = P0_SEA_LEVEL, alt_ref_m: float = 0.0) -> Any:
    """Pressure at `altitude_m` in an isothermal layer at `temp_k` (hypsometric equation)."""
    return p_ref_pa * np.exp(-G0 * (np.asarray(altitude_m) - alt_ref_m) / (R_DRY_AIR * np.asarray(temp_k)))
