"""The world and the env: the PyBullet quad and its controllers, obstacles, scenarios, the
analytic LiDAR, the faults, and ``UAVNav-v0`` (registered by ``import simulator``)."""
