# Bag player (biro_bringup.player): publishes a recorded bag through the graph with /clock.
bag_player:
  ros__parameters:
    bag_path: ""
    rate: 1.0
    publish_clock: true
    start_delay_s: 1.0           # wait for subscribers to be discovered before the first message
    wait_subscribers_s: 10.0     # then wait up to this for a first subscriber
    skip_topics: ["/diagnostics", "/clock"]   # recorded, but not republished
    max_gap_s: 300.0             # skip bag-time gaps longer than this (e.g. between two rides)
