"""The simulator's commands: ``uav-sim``, ``uav-fly``, ``uav-soak``, ``uav-sim-bench``."""
