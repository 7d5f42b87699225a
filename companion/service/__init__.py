"""The flight service: the MAVLink link, the LiDAR source, the frame-driven control loop with its
setup phases and watchdogs, the logs, the config, and ``companion doctor``."""
