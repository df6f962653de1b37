# Recorder (biro_bringup.recorder): one rosbag2 MCAP bag per ride under output_dir.
recorder:
  ros__parameters:
    output_dir: "rides"          # the launcher sets it from --record DIR
    park_speed_mps: 0.1          # below this speed the car counts as parked ...
    park_time_s: 120.0           # ... for this long: close the bag, the next motion opens a new one
    flush_interval_s: 1.0        # MCAP chunk/flush period: at most this much is lost on kill -9
    discover_topics: true        # also record other topics that appear (types known to the typestore)
    discover_period_s: 5.0       # how often the ROS graph is checked for them
    queue_depth: 5000            # subscription queue per topic (reliable)
    preroll_s: 10.0              # parked data kept for the start of the next ride
    # Bag time: header = ride topics (/biro/*) at their header stamp (bus time), others at the
    # latest ride stamp, so a bag recorded from a 20x replay replays at the ride's pace;
    # receive = arrival time at the recorder (what ros2 bag does).
    time_source: header
