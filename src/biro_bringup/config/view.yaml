# The live view node (src/biro_bringup/view.py, `biro launch --view`): a Foxglove WebSocket server
# forwarding the graph's topics with their schemas (docs/view.md). Read at start-up (read-only).
view:
  ros__parameters:
    # Address the server binds. 127.0.0.1: this machine only (a carsharing car is online). To
    # watch from a laptop, use an SSH tunnel (ssh -L 8765:127.0.0.1:8765 car), or set 0.0.0.0 on
    # a dedicated, firewalled network only: the protocol has no authentication.
    host: 127.0.0.1
    # WebSocket port: 8765 is the Foxglove app's default connection (0: any free port, logged).
    port: 8765
    # Subscription queue per topic (reliable).
    queue_depth: 100
