"""Fixtures of the elevation tests (helpers live in elevation_helpers.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from elevation_helpers import real_data_dir


@pytest.fixture
def real_dem_dir() -> Path:
    d = real_data_dir()
    if d is None or not (d / "dem").is_dir():
        pytest.skip("real data not found: set BIRO_REAL_DATA to the shared data folder (with dem/)")
    return d / "dem"
