# sonia-control beside SONIA's containers, declared as sonia-deploy's docker-compose.auv8.yml declares theirs.
# On the sub (SONIA's ros-master already runs there):
#   ADRESS_IP=$(hostname -I | cut -d' ' -f1) AUV=AUV8 docker compose -f docker/compose.yaml --profile sub up -d
# On a laptop, with a ros-master:   ADRESS_IP=127.0.0.1 AUV=LOCAL docker compose -f docker/compose.yaml --profile local up
# Closed loop against the simulator: ADRESS_IP=127.0.0.1 AUV=LOCAL docker compose -f docker/compose.yaml --profile simulation up
name: sonia-control
# Container names carry the prefix sonia-control-: SONIA's own containers are called proc_control, provider_imu, ...
# and run beside these on the same host.

# ADRESS_IP is required (as in sonia-deploy) in every profile: Compose interpolates every service before it filters
# profiles, so a default here would silently point the sub's containers at 127.0.0.1.
x-sonia-env: &sonia-env
  ROS_MASTER_URI: "http://${ADRESS_IP:?set ADRESS_IP to the ROS address of this machine (sub: hostname -I; laptop: 127.0.0.1)}:11311"
  ROS_IP: "${ADRESS_IP:?set ADRESS_IP to the ROS address of this machine (sub: hostname -I; laptop: 127.0.0.1)}"
  AUV: ${AUV:-LOCAL}
  LOCAL_AUV: ${LOCAL_AUV:-AUV8}

x-sonia-image: &sonia-image
  image: sonia-control:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile

services:
  proc_control:
    <<: *sonia-image
    container_name: sonia-control-proc_control
    network_mode: host
    environment: *sonia-env
    restart: unless-stopped
    profiles: ["sub", "local"]

  # The driver services run the drivers package instead of the image's entrypoint. The image's HEALTHCHECK asks
  # proc_control for its health, which says nothing about a driver: it is disabled for them.
  provider_imu:
    <<: *sonia-image
    container_name: sonia-control-provider_imu
    network_mode: host
    environment: *sonia-env
    privileged: true
    devices:
      - /dev/IMU:/dev/IMU
    entrypoint: ["python", "-m", "drivers", "stream", "vn100", "--port", "/dev/IMU", "--baud", "115200",
                 "--ros1", "--quiet"]
    healthcheck:
      disable: true
    restart: unless-stopped
    profiles: ["sub"]

  provider_depth:
    <<: *sonia-image
    container_name: sonia-control-provider_depth
    network_mode: host
    environment: *sonia-env
    privileged: true
    devices:
      - /dev/DEPTH:/dev/DEPTH
    entrypoint: ["python", "-m", "drivers", "stream", "depth", "--port", "/dev/DEPTH", "--baud", "115200",
                 "--ros1", "--quiet"]
    healthcheck:
      disable: true
    restart: unless-stopped
    profiles: ["sub"]

  # The PathFinder on Ethernet (SONIA: 192.168.0.32, commands TCP 1033, PD4 ensembles UDP 1035): no device.
  provider_dvl:
    <<: *sonia-image
    container_name: sonia-control-provider_dvl
    network_mode: host
    environment: *sonia-env
    entrypoint: ["python", "-m", "drivers", "stream", "pathfinder", "--udp", "0.0.0.0:1035",
                 "--tcp", "192.168.0.32:1033", "--configure", "pd4", "--ros1", "--quiet"]
    healthcheck:
      disable: true
    restart: unless-stopped
    profiles: ["sub"]

  # thruster_pwm from ROS -> RS-485 frames; the board's slave comes from the vehicle, which the command takes from
  # AUV / LOCAL_AUV (as the entrypoint does). On `docker stop` (SIGTERM) it sends one neutral frame before exiting.
  provider_thruster:
    <<: *sonia-image
    container_name: sonia-control-provider_thruster
    network_mode: host
    environment: *sonia-env
    privileged: true
    devices:
      - /dev/RS485:/dev/RS485
    entrypoint: ["python", "-m", "drivers", "thrusters", "--port", "/dev/RS485", "--baud", "115200",
                 "--ros1", "--quiet"]
    healthcheck:
      disable: true
    restart: unless-stopped
    profiles: ["sub"]

  ros-master:
    image: ros:noetic-ros-core
    container_name: sonia-control-ros-master
    network_mode: host
    command: ["roscore"]
    restart: unless-stopped
    profiles: ["local", "simulation"]

  proc_control_sim:
    <<: *sonia-image
    container_name: sonia-control-proc_control_sim
    network_mode: host
    environment:
      <<: *sonia-env
      SIM_SCENARIO: ${SIM_SCENARIO:-simulation1}
    depends_on:
      - ros-master
    profiles: ["simulation"]
