#!/usr/bin/env bash
# Debian's ROS 1 (roscore, rosbag play, rospy and the message modules) for `dnbv live --ros1` and
# tests/io/ros/test_ros1_transport.py. Nothing when they are there; ≈20 s and ≈60 MB otherwise.
#   bash scripts/ros1-deps.sh             install if missing and possible; else say so (the tests skip)
#   bash scripts/ros1-deps.sh --required  the same, but fail if they cannot be installed (CI)
set -euo pipefail
# shellcheck source=scripts/apt-deps.sh
source "$(dirname "$0")/apt-deps.sh"
have() {
    command -v roscore >/dev/null 2>&1 && command -v rosbag >/dev/null 2>&1 || return 1
    for module in rospy sensor_msgs trajectory_msgs tf2_msgs visualization_msgs std_msgs; do
        [ -d "/usr/lib/python3/dist-packages/$module" ] || return 1
    done
}
apt_deps ros1-deps "ROS 1" "ros-core python3-rospy python3-rosbag python3-sensor-msgs python3-trajectory-msgs python3-tf2-msgs python3-visualization-msgs python3-std-msgs" "${1:-}"
