# CAN bridge (src/biro_can_bridge): decodes CAN_Motor and CAN_Comfort into the graph's topics.
can_bridge:
  ros__parameters:
    source: socketcan            # socketcan | log | virtual | udp_multicast (launcher sets log for --replay)
    channels: ["can0", "can1"]   # CAN_Motor, CAN_Comfort (250 kbit/s)
    log_path: ""                 # candump log for source=log
    rate: 1.0                    # replay speed, x real time
