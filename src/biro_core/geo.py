"""The Earth, locally: one radius and one flat-earth projection for every lat/lon <-> metres.

A ride covers a few kilometres, so an equirectangular projection about a reference point is exact
to well under a millimetre per kilometre; every module that turns GNSS fixes into local metres
(route recreation, sensor noise, the elevation fusion, the heading of a GNSS track) uses these.
The reference point may be an array (one per sample): then each sample is offset about its own.
"""

from __future__ import annotations

from typing import Any

import numpy as np

EARTH_RADIUS_M = 6_371_008.8  # mean radius (IUGG)


def to_local_m(lat_deg: Any, lon_deg: Any, lat0_deg: Any, lon0_deg: Any) -> tuple[Any, Any]:
    """(east, north) in metres of lat/lon about (lat0, lon0)."""
    east = np.radians(np.asarray(lon_deg, dtype=float) - lon0_deg) * EARTH_RADIUS_M * np.cos(np.radians(lat0_deg))
    north = np.radians(np.asarray(lat_deg, dtype=float) - lat0_deg) * EARTH_RADIUS_M
    return east, north


def from_local_m(east_m: Any, north_m: Any, lat0_deg: Any, lon0_deg: Any) -> tuple[Any, Any]:
    """lat/lon (degrees) of local (east, north) metres about (lat0, lon0): the inverse of `to_local_m`."""
    lat = lat0_deg + np.degrees(np.asarray(north_m, dtype=float) / EARTH_RADIUS_M)
    lon = lon0_deg + np.degrees(np.asarray(east_m, dtype=float) / (EARTH_RADIUS_M * np.cos(np.radians(lat0_deg))))
    return lat, lon
