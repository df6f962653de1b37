"""Eco-driving MPC math (paper 2.3, 3.3; contract §7): plain Python on the core's `Model`, no ROS.

- `physics`: the profile's model compiled to CasADi functions through the `ops` namespace;
- `reference`: the cycle (or route) as the controller sees it: speed, band, stops, distance, slope;
- `boxqp`: a dense box-constrained QP (active set) for the condensed tracking problem;
- `tracking`: speed tracking by real-time iteration (one linearised, condensed QP per step);
- `eco`: least cell energy within the band, stops and distance kept (IPOPT, warm-started); the same
  problem over a whole cycle is the offline optimum;
- `driver`: the controller as a driver of the virtual car, with a time budget and a fallback;
- `closedloop`: `biro mpc`'s closed loop, the PID beside it, and the contract's figures.
"""
