"""Fixtures of the CAN tests."""

from __future__ import annotations

import numpy as np
import pytest
from can_rides import make_ride


@pytest.fixture
def ride() -> dict[str, np.ndarray]:
    return make_ride()
