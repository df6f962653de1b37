"""Energy and range prediction (contract §8): the hybrid of a learned speed profile and loads with the physics.

`hybrid` predicts before the ride, `online` refines while driving; pure (no rclpy), so the CLI, the
study and the predictor node share it.
"""

from biro_core.predict.hybrid import Estimate, HistoryRide, Plan, Predictor, history_ride
from biro_core.predict.online import CHECKPOINTS, OnlineRefiner, checkpoints, refine

__all__ = ["Estimate", "HistoryRide", "Plan", "Predictor", "history_ride", "OnlineRefiner", "refine", "checkpoints",
           "CHECKPOINTS"]
