#!/usr/bin/env bash
# Generates rospy classes for the project's intera_core_msgs (protocol/ros1/intera_core_msgs,
# which Debian does not ship) into OUT/intera_core_msgs with Debian's genpy; put OUT on
# PYTHONPATH. Usage: bash scripts/peers/ros1/genmsgs.sh OUT
set -euo pipefail
out=${1:?usage: genmsgs.sh OUT}
here="$(cd "$(dirname "$0")/../../.." && pwd)"
dir="$here/protocol/ros1/intera_core_msgs/msg"
mkdir -p "$out/intera_core_msgs/msg"
/usr/bin/python3 /usr/lib/genpy/genmsg_py.py -p intera_core_msgs \
  -Istd_msgs:/usr/share/std_msgs/msg -Iintera_core_msgs:"$dir" \
  -o "$out/intera_core_msgs/msg" "$dir"/*.msg
/usr/bin/python3 /usr/lib/genpy/genmsg_py.py --initpy -p intera_core_msgs \
  -o "$out/intera_core_msgs/msg"
touch "$out/intera_core_msgs/__init__.py"
