"""Rides with known truth for the diagnosis tests: simulated, written as the car logs them, read back."""

from pathlib import Path

import numpy as np
import pytest

from biro_core.commands.simulate import simulated_ride
from biro_core.telemetry import write_telemetry


def hilly_cycle(path: Path, climb_m: float = 25.0, seed: int = 0) -> Path:
    """A user cycle (CSV with elevation_m) over rolling hills: 3 climbs and descents, stops between."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 600.0, 1.0)
    cruise = 8.0 + 2.0 * np.sin(2 * np.pi * t / 170.0 + rng.uniform(0, 6))
    ramp = np.clip(np.minimum(t / 8.0, (t[-1] - t) / 8.0), 0, 1)
    stops = np.ones_like(t)
    for c in (200.0, 400.0):
        stops *= np.clip(np.abs(t - c) / 10.0 - 0.5, 0, 1)
    v = cruise * ramp * stops
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]))])
    z = 250.0 + 0.5 * climb_m * (1 - np.cos(2 * np.pi * d / (d[-1] / 3)))
    path.write_text("t_s,speed_mps,elevation_m\n" + "\n".join(f"{a:.1f},{b:.4f},{c:.3f}" for a, b, c in zip(t, v, z)))
    return path


@pytest.fixture(scope="session")
def ride_factory(tmp_path_factory):
    """make(cycle, effects=(), seed=0, noise=True, **kw) -> path of the telemetry CSV."""
    root = tmp_path_factory.mktemp("rides")
    count = [0]

    def make(cycle: str, effects=(), seed: int = 0, noise: bool = True, **kw) -> Path:
        if cycle == "hilly":
            cycle = str(hilly_cycle(root / f"hilly{seed}.csv", seed=seed))
        tel, _sim, _model = simulated_ride(cycle, list(effects), seed=seed, noise=noise, **kw)
        count[0] += 1
        out = root / f"ride{count[0]}.csv"
        write_telemetry(out, tel)
        return out

    return make
