# finray on the lab PC: the real Arduino DAQ board and the camera passed through to the container.
#   docker compose -f docker/compose.yaml up
# Set FINRAY_SERIAL (default /dev/ttyACM0) and FINRAY_CAMERA (default /dev/video0) if yours differ.
services:
  finray:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: finray:latest
    network_mode: host          # DDS discovery with the host's ROS 2 tools (ros2 topic echo, rviz)
    ipc: host                   # Fast DDS shared-memory transport between host and container
    devices:
      - "${FINRAY_SERIAL:-/dev/ttyACM0}:/dev/ttyACM0"
      - "${FINRAY_CAMERA:-/dev/video0}:/dev/video0"
      - "/dev/cpu_dma_latency:/dev/cpu_dma_latency"   # PM QoS request of the model node (docs/realtime.md)
    cap_add:
      - SYS_NICE                # SCHED_FIFO for the model node (docs/realtime.md)
    ulimits:
      rtprio: 98
    group_add:
      - dialout
      - video
    environment:
      - ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-0}
    volumes:
      - ./bags:/ws/bags          # recorded bags and replay reports land on the host
    command: >
      ros2 run finray_bringup finray-bringup --rig serial --port /dev/ttyACM0
      --camera /dev/video0 --record /ws/bags/run --cpu-dma-latency 0 --realtime-priority 50
