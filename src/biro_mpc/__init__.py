"""biro_mpc: the `mpc` node, eco-driving advice on /biro/advice (the MPC math is biro_core.mpc)."""
