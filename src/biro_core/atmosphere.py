"""Air: density from pressure and temperature, and the barometric relation of pressure and altitude.

Written once here; the model (aero density), the simulator (barometer signal), the elevation
fusion (barometric altitude, biro_elevation.sources and the live filter) and the virtual
barometer (biro_elevation.virtual) all use these constants and formulas.
"""

from __future__ import annotations

from typing import Any

import numpy as np

R_DRY_AIR = 287.05  # J/(kg·K)
G0 = 9.80665  # m/s², standard gravity for the barometric formula
P0_SEA_LEVEL = 101325.0  # Pa
ZERO_C_K = 273.15  # K at 0 °C
ISA_LAPSE_K_PER_M = 0.0065  # temperature lapse rate of the ISA troposphere


def air_density(pressure_pa: Any, temp_k: Any) -> Any:
    """Dry-air density, kg/m³ (ideal gas); floats in, float out (the live node calls it 50 times a second)."""
    if isinstance(pressure_pa, float) and isinstance(temp_k, float):
        return pressure_pa / (R_DRY_AIR * temp_k)
    return np.asarray(pressure_pa) / (R_DRY_AIR * np.asarray(temp_k))


def pressure_at_altitude(altitude_m: Any, temp_k: Any, p_ref_pa: float = P0_SEA_LEVEL, alt_ref_m: float = 0.0) -> Any:
    """Pressure at `altitude_m` in an isothermal layer at `temp_k` (hypsometric equation)."""
    return p_ref_pa * np.exp(-G0 * (np.asarray(altitude_m) - alt_ref_m) / (R_DRY_AIR * np.asarray(temp_k)))


def altitude_difference(p1_pa: Any, p2_pa: Any, temp_k: Any) -> Any:
    """Height (m) of the level at pressure `p2_pa` above the one at `p1_pa`, isothermal layer at `temp_k`.

    The inverse of `pressure_at_altitude`: (R·T/g)·ln(p1/p2). The elevation fusion sums it layer by
    layer with the layer's measured temperature. Floats in, float out (the live filter, 10 Hz).
    """
    if isinstance(p1_pa, float) and isinstance(p2_pa, float) and isinstance(temp_k, float):
        return (R_DRY_AIR * temp_k / G0) * float(np.log(p1_pa / p2_pa))
    return (R_DRY_AIR * np.asarray(temp_k) / G0) * np.log(np.asarray(p1_pa) / np.asarray(p2_pa))


def pressure_isa(
    altitude_m: Any, t_ref_k: Any, p_ref_pa: Any = P0_SEA_LEVEL, lapse_k_per_m: float = ISA_LAPSE_K_PER_M
) -> Any:
    """Pressure at `altitude_m` above a reference level (pressure `p_ref_pa`, temperature `t_ref_k`) in an
    atmosphere whose temperature falls by `lapse_k_per_m` (the ISA troposphere): p_ref·(1 − L·h/T_ref)^(g/(R·L)).

    A different law from the isothermal layer the fusion inverts: the virtual barometer uses it, so the
    tests do not check the estimator against its own formula.
    """
    h = np.asarray(altitude_m)
    return np.asarray(p_ref_pa) * (1.0 - lapse_k_per_m * h / np.asarray(t_ref_k)) ** (G0 / (R_DRY_AIR * lapse_k_per_m))
