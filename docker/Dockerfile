# Images for uav-sim and companion, built with the same install script as CI and the README
# (its flight-only install: neither image needs torch to fly).
#   docker build -f docker/Dockerfile --target uav-sim   -t uav-sim .
#   docker build -f docker/Dockerfile --target companion -t uav-companion .
# (or: docker compose -f docker/compose.yaml up --build — a simulated flight)
FROM python:3.11-slim AS base
ENV PYTHONUNBUFFERED=1 MAVLINK20=1 PIP_NO_CACHE_DIR=1
WORKDIR /app
COPY pyproject.toml README.md ./
COPY tools/ tools/
COPY companion/ companion/
COPY simulator/ simulator/
COPY policies/ policies/
RUN tools/install.sh flight && useradd --system --uid 1000 uav && chown -R uav /app
ENV PATH=/app/.venv/bin:$PATH
USER uav

FROM base AS uav-sim
# MAVLink to the companion, LiDAR datagrams to it; override with the usual flags
EXPOSE 14540/udp 14550/udp
ENTRYPOINT ["uav-sim"]
CMD ["--scenario", "a", "--mavlink", "udpout:companion:14540", "--lidar-out", "companion:14600"]

FROM base AS companion
EXPOSE 14540/udp 14600/udp
ENTRYPOINT ["companion"]
CMD ["--connect", "udpin:0.0.0.0:14540", "--lidar", "udp:0.0.0.0:14600", "--goal", "mission", "--takeoff"]
