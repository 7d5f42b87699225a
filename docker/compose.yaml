# A simulated flight in two containers: uav-sim (scenario a, instance 0, episode 7, lockstep,
# the episode goal preloaded as a mission) and the companion with the shipped weights, which
# downloads that mission and flies it; both exit when the episode ends.
#   docker compose -f docker/compose.yaml up --build --abort-on-container-exit
services:
  sim:
    build: {context: .., dockerfile: docker/Dockerfile, target: uav-sim}
    command: ["--scenario", "a", "--instance", "0", "--episode-seed", "7", "--lockstep", "--goal-mission",
              "--exit-after-episode", "--mavlink", "udpout:companion:14540", "--lidar-out", "companion:14600",
              "--outcome-json", "/tmp/outcome.json"]
    depends_on: [companion]  # the sim resolves the companion's name when it starts
  companion:
    build: {context: .., dockerfile: docker/Dockerfile, target: companion}
    # The sim sends from another container, so the LiDAR port listens on every interface
    # (the companion's default is loopback, udp:127.0.0.1:14600) and the companion logs a
    # warning saying so; on a shared network add --lidar-key FILE to both commands.
    command: ["--connect", "udpin:0.0.0.0:14540", "--lidar", "udp:0.0.0.0:14600", "--goal", "mission",
              "--takeoff", "--log-dir", "/tmp/flight"]
