"""A controller's plan over its horizon, and the error a controller raises when it has none."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class SolveFailure(RuntimeError):
    """No usable plan this step (solver status, iterations, time budget): the driver falls back."""


@dataclass
class Plan:
    """Wheel forces F[k] held over [t0 + k·dt, t0 + (k+1)·dt), and the speeds v[0..N] they give (SI)."""

    t0: float
    dt: float
    force: np.ndarray  # N, positive propelling
    speed: np.ndarray  # m/s, N + 1 values, speed[0] the measured speed at t0

    def shifted(self, steps: int) -> Plan | None:
        """The same plan `steps` control steps later (the fallback), None once it is used up."""
        if steps >= self.force.size:
            return None
        return Plan(self.t0 + steps * self.dt, self.dt, self.force[steps:], self.speed[steps:])
