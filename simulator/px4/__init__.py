"""The PX4 stand-in ``uav-sim`` runs: the autopilot state machine, the MAVLink protocols (commands,
parameters, missions, forwarding), telemetry, the LiDAR stream, and the main loop that ticks the world."""
