#!/usr/bin/env bash
# Run a command where DDS traffic cannot leave this machine: in a private network namespace with only
# loopback up, and with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. Root uses `unshare -n`; other users
# get a user namespace as well (`unshare -rn`, where the kernel allows it).
#     bash scripts/netns.sh .venv/bin/python -m pytest -q tests/test_ros_car.py
set -euo pipefail
if [ "$#" -eq 0 ]; then
    echo "usage: bash scripts/netns.sh <command> [args...]" >&2
    exit 2
fi
if [ "$(id -u)" -eq 0 ]; then ns=(unshare -n); else ns=(unshare -rn); fi
exec "${ns[@]}" env ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST sh -c 'ip link set lo up && exec "$@"' netns "$@"
