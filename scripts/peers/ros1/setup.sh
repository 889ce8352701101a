#!/usr/bin/env bash
# Installs Debian's ROS 1 core (ros_comm 1.15, the Noetic-era wire protocol): rosmaster, rospy,
# genmsg/genpy, std_msgs and sensor_msgs, rostopic. The peers of the ROS 1 interop tests
# (drivers/tests/ros1_interop.rs, bridge/tests/scenario_transport_ros1.rs) and the generator
# of protocol/tests/data/ros1_golden.txt. Needs root (apt-get). Idempotent.
# Usage: bash scripts/peers/ros1/setup.sh
set -euo pipefail
pkgs=(python3-genmsg python3-genpy python3-rosmaster python3-rospy python3-sensor-msgs
      ros-std-msgs ros-sensor-msgs python3-rostopic)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
test -x /usr/bin/rosmaster || { echo "rosmaster missing after install" >&2; exit 1; }
/usr/bin/python3 -c 'import rospy, genpy, genmsg, std_msgs.msg, sensor_msgs.msg, rostopic; print("ros1: rospy", "ok")'
