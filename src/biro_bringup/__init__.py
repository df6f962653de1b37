"""ROS 2 bring-up of the Biro graph: launcher, recorder, bag replay, export, node helpers.

Only `noderunner`, `recorder`, `player` and the test nodes import rclpy; the launcher's process
supervision, the bag writing/reading and the export are plain Python.
"""
