# Live energy model (src/biro_dynamics): battery power measured vs modeled -> /biro/energy.
dynamics:
  ros__parameters:
    profile: biro
    publish_rate_hz: 10.0
