# biro_can_bridge node parameters (src/biro_can_bridge/node.py), every one documented.
# Load with: python -m biro_can_bridge.node --ros-args --params-file can_bridge.yaml
# Units SI; ranges are enforced at start-up (a bad value stops the node with exit 2 naming it).
can_bridge:
  ros__parameters:
    # A lifecycle node (docs/ros.md): configure opens the buses or the log, activate publishes,
    # deactivate stops publishing and keeps the buses open. true: configure and activate at
    # start-up (`ros2 run`, tests); `biro launch` sets false and drives the transitions itself,
    # activating once the consumers are ready. Read-only.
    autostart: true
    # Where frames come from: socketcan (live car), log (replay a file), virtual (python-can,
    # one process only, tests) or udp_multicast (python-can across processes, tests in a network
    # namespace only). `biro launch --replay LOG` sets source=log, log_path and rate.
    source: socketcan
    # Buses to read. socketcan: the two 250 kbit/s interfaces, CAN_Motor then CAN_Comfort (set
    # the bitrate and listen-only mode with `ip link set can0 type can bitrate 250000 listen-only on`;
    # the bridge never transmits either way). virtual: channel names. udp_multicast: group
    # addresses (e.g. "239.74.163.2"). Each bus is supervised and recreated on errors.
    channels: ["can0", "can1"]
    # source=log: candump -L .log (optionally .log.gz), Vector .asc or .blf.
    log_path: ""
    # source=log: replay speed, x real time (bus-time pacing); 0 = as fast as possible. [0, 1000]
    rate: 1.0
    # DBC to decode with; empty = the bundled biro.dbc (docs/can.md).
    dbc_path: ""
    # A message is stale when no frame came for timeout_factor x its cycle time, but never less
    # than timeout_min_s: 20 ms messages -> 0.1 s, BME280 -> 0.3 s, GNSS and rental -> 3 s.
    timeout_factor: 3.0          # [1, 100]
    timeout_min_s: 0.1           # s, [0.01, 60]
    # source=log: end the process with exit status 0 after the last frame (what `biro launch
    # --replay` waits for). false: keep running (diagnostics then report every message stale).
    exit_at_end_of_log: true
    # source=log: publish rosgraph_msgs/Clock on /clock from bus time (for use_sim_time nodes).
    publish_clock: true
    # source=log: after activation, wait this long before the first frame (DDS endpoint matching
    # of the consumers the launcher has already seen ready) (s, [0, 60])
    start_delay_s: 1.0
    # source=log: after the last frame, keep publishing diagnostics this long before exiting (s)
    end_delay_s: 0.5
    # source=log: a file where the replay's position is kept (biro_can_bridge.resume), so that a
    # bridge killed mid-replay and started again resumes it: no frame is published twice, and what the
    # killed one had not published is a gap of at most 0.5 s of wall time (rate x 0.5 s of bus time).
    # A file for another log (path, size, modification time) is not used; it is removed at the end of
    # the log. "" = every start replays from the first frame. Read-only.
    resume_file: ""
    # Bus time read at a time (s, [0.001, 0.1]): live, how often the buses are read; replaying at
    # rate x, every poll_period_s / x of wall time but at most 100 times a second. Each read publishes
    # what came since the last, and each publication wakes every subscriber: 0.05 s costs the graph
    # about half the CPU of 0.01 s (docs/performance.md), for at most 50 ms more latency.
    # max_frames_per_poll: how many frames at most per read.
    poll_period_s: 0.05
    max_frames_per_poll: 2000    # [1, 100000]
    # /diagnostics period (s, [0.1, 60]): per message state, rate, age, range and DLC errors;
    # bus: unknown ids, error frames, bus errors and restarts, clock jumps, log issues.
    diagnostics_period_s: 1.0
    # A failed bus (open or receive error) is recreated after backoff_initial_s, doubling per
    # failure up to backoff_max_s; the first frame received resets it. (s)
    backoff_initial_s: 0.1       # [0.01, 60]
    backoff_max_s: 5.0           # [0.01, 600]
    # header.frame_id of the vehicle messages and of /biro/fix, /biro/gnss.
    frame_id: base_link
    gnss_frame_id: gnss
    # NavSatFix covariance: (pDOP x gnss_uere_m)^2 horizontal, 2.25x that vertical (m, [0.1, 100]).
    gnss_uere_m: 3.0
    # BatteryState.design_capacity (Ah): the Biro's 48 V 111 Ah LiPo.
    battery_design_capacity_ah: 111.0
    # Reliable publisher queue depth per topic ([1, 10000]).
    queue_depth: 100
