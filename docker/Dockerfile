# finray on the official ROS 2 Jazzy image (Ubuntu 24.04): the same colcon build as the lab PC.
# Build from the repository root:   docker build -f docker/Dockerfile -t finray .
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# Python libraries: Debian packages where Ubuntu 24.04 has them, PyPI for the rest
# (rosbags is not packaged; apt's OpenCV 4.6 lacks cv2.aruco.ArucoDetector); the AVR toolchain,
# Arduino core and simavr for `make firmware` and the firmware-in-the-loop rig (tools/apt_deps.sh).
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
       python3-numpy python3-scipy python3-yaml python3-serial python3-matplotlib \
       python3-tqdm python3-pip \
       gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev libsimavrparts1 libelf-dev \
       pkg-config make \
    && rm -rf /var/lib/apt/lists/*
RUN pip3 install --no-cache-dir --break-system-packages \
       rosbags==0.11.9 opencv-python-headless==4.10.0.84 numba==0.61.2

WORKDIR /ws
COPY src/ src/
RUN source /opt/ros/jazzy/setup.bash \
    && colcon build --event-handlers console_direct- \
    && rm -rf build log

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "run", "finray_bringup", "finray-bringup", "--help"]
