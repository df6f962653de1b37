# The Biro node graph started by `biro launch`. Each node is its own process:
#   python -m MODULE --ros-args --params-file PARAMS [--params-file --params] -r __node:=NAME -r FROM:=TO
# Relative paths are relative to this file. A node whose module is not installed is skipped with
# a warning (the graph is built by several people in parallel).
# `run_state: PARAM` names a node's state-file parameter: live, the node's file applies; in a
# replay the launcher sets PARAM to a file of that run, so no replay reads another run's state.
# Every node and its relative topics (biro/...) under /NAMESPACE, e.g. car2 -> /car2/biro/energy;
# /diagnostics and /clock stay global. "" = none (/biro/...). `biro launch --namespace NS` wins.
namespace: ""

ros:
  # DDS discovery stays on this machine by default: a carsharing car is online. Widen on purpose
  # only (e.g. SUBNET to watch the car from a laptop on the same network), see docs/ros.md.
  discovery_range: LOCALHOST
  heartbeat_period_s: 0.1             # reliable writers' heartbeat (Fast DDS profile the launcher gives its nodes;
                                      #   Fast DDS's default 3 s left a restarted reader without data for 4-20+ s); 0 = DDS default
  # static_peers: ["192.168.1.20"]   # with discovery_range LOCALHOST: talk to these hosts only
  domain_id: null                     # null: $ROS_DOMAIN_ID or 0

restart:                              # for nodes that die (required or not: see required below)
  max_restarts: 3                     # within window_s; one more death stops the graph (exit 1)
  window_s: 60
  backoff_s: 0.5                      # the first death within window_s is restarted at once; then 0.5, 1 s ... doubled,
  backoff_max_s: 2.0                  #   capped at backoff_max_s (a crash loop still ends at max_restarts)
  standby: true                       # a warm standby per node (imports done, not in the graph): a restart is ~0.1 s of CPU
  standby_delay_s: 5.0                #   prepared this long after the node started (not competing with the start-up)
  standby_after_restart_s: 0.5        #   and this long after a hand-over (nothing left to import): a node killed again soon is fast too
  startup_timeout_s: 30.0             # replay: wait this long for the nodes before starting the source
  replay_start_delay_s: 3.0           # replay: the source then waits this long (DDS endpoint matching)

shutdown:
  drain_s: 1.0                        # after the replay source ends: let the others flush
  sigint_timeout_s: 5.0               # SIGINT, then SIGTERM after this, then SIGKILL
  sigterm_timeout_s: 3.0

nodes:
  - name: can_bridge
    module: biro_can_bridge.node
    params: ../../biro_can_bridge/config/can_bridge.yaml   # the CAN engineer's documented file
    parameters:
      queue_depth: 5000               # reliable KEEP_LAST: ~2 s of a 20x replay if a reader stalls
    required: true
    role: can_source                  # started with source=log at --rate when --replay LOG
    lifecycle: true                   # a managed node: the launcher configures it, activates it once the others are ready
  - name: elevation
    module: biro_elevation.node
    params: ../../biro_elevation/config/elevation.yaml   # the elevation engineer's documented file
    parameters:
      queue_depth: 5000               # as the bridge: no loss at 20x if the node stalls briefly
    ready: subscribed                 # replay starts once its subscriptions exist
    required: true
  - name: dynamics
    module: biro_dynamics.node
    params: dynamics.yaml
    ready: subscribed                 # replay starts once its subscriptions exist
    run_state: state_file             # replay: this run's own file (<record>/run_state_*/), never the car's
    required: true
  - name: recorder
    module: biro_bringup.recorder
    params: recorder.yaml
    ready: subscribed                 # replay starts once its subscriptions exist
    required: true
    role: recorder                    # started only with --record DIR
  - name: mpc
    module: biro_mpc.node               # eco-driving advice on /biro/advice (docs/mpc.md)
    required: false                     # advice is a service to the driver: the graph estimates without it (restarted like the others; one that gives up leaves the graph running)
    role: route_consumer                # started only with --route ROUTE.csv, which it gets as `route`
  - name: predictor
    module: biro_predictor.node         # the ride's energy and range on biro/range (docs/predict.md)
    # history (past rides: files or folders, ':'-separated; '' = physics-only) comes with --params FILE:
    #   predictor: {ros__parameters: {history: "/data/rides"}}
    ready: subscribed                   # it learns from the history before it subscribes: the replay waits
    run_state: state_file               # replay: this run's own file, never the car's
    required: false                     # a service to the driver: the graph estimates without it (restarted like the others; one that gives up leaves the graph running)
    role: route_consumer                # started only with --route ROUTE.csv, which it gets as `route`
  - name: view
    module: biro_bringup.view           # live view: Foxglove WebSocket server (docs/view.md)
    params: view.yaml                   # host 127.0.0.1 (this machine only), port 8765
    required: false                     # a viewer is a service: the graph estimates without it (restarted like the others; one that gives up leaves the graph running)
    ready: subscribed                   # a replay starts once it is subscribed (the first seconds are seen too)
    role: view                          # started only with --view
  - name: bag_player
    module: biro_bringup.player
    params: player.yaml
    required: false
    role: bag_source                  # started instead of can_source when --replay BAG
