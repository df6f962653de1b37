"""biro_predictor: the `predictor` node publishes the ride's energy and range on biro/range (contract §8)."""
