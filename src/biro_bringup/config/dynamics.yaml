# Live energy model (src/biro_dynamics): battery power measured vs modeled -> /biro/energy.
# Every parameter is declared with its range in biro_dynamics/node.py; a bad value stops the node
# with a message naming it.
dynamics:
  ros__parameters:
    profile: biro                 # vehicle profile: bundled name (biro, bmw_i3) or a YAML path
    publish_rate_hz: 10.0         # /biro/energy rate [0.5, 100]
    crew_mass_kg: -1.0            # until /biro/rental reports it; < 0 = the profile's default (80 kg)
    # SOC and energy counters survive a restart ('' = off). On the car: the persistent state folder
    # of the systemd unit (StateDirectory=biro -> /var/lib/biro, owned by the service user). A replay
    # or `make demo` never uses it: the launcher gives the node a file of that run (graph.yaml run_state).
    state_file: /var/lib/biro/dynamics_state.json
    state_save_period_s: 1.0      # how often they are saved [0.1, 3600]
    battery_timeout_s: 0.5        # BatteryState older than this (bus time): measured power unknown
    elevation_timeout_s: 2.0      # ElevationEstimate older than this: flat road assumed (WARN)
    ambient_timeout_s: 5.0        # temperature/pressure older than this: profile air density
    pairing_wait_s: 1.0           # a motor sample waits this long (bus time) for its battery data
