# Source this file to use the finray workspace by hand (bash):   source env.sh
# Venv path (PyPI ROS 2 wheels): activates .venv, then the colcon install space.
# Lab-PC path (apt ROS 2 Jazzy): sources /opt/ros/jazzy, then the colcon install space.
_finray_root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if [ -x "$_finray_root/.venv/bin/python" ] && [ -z "${FINRAY_USE_SYSTEM_ROS:-}" ]; then
  . "$_finray_root/.venv/bin/activate"
  export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
elif [ -f /opt/ros/jazzy/setup.bash ]; then
  . /opt/ros/jazzy/setup.bash
else
  echo "env.sh: no .venv (run 'make venv') and no /opt/ros/jazzy" >&2
fi
if [ -f "$_finray_root/install/setup.bash" ]; then
  . "$_finray_root/install/setup.bash"
  # console scripts of the ament_python packages (what `ros2 run` finds) also on PATH
  for _d in "$_finray_root"/install/finray_*/lib/finray_*; do
    [ -d "$_d" ] && PATH="$_d:$PATH"
  done
  export PATH
fi
# Stay on this machine unless told otherwise: no DDS traffic leaves loopback.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
unset _finray_root _d
