#!/usr/bin/env bash
# The optional ROS 2 Jazzy extra (env=ros): rclpy with Fast DDS and the message packages from PyPI,
# then ackermann_msgs built locally from the project's own message files (no wheel exists; needs
# cmake and g++). Run after scripts/setup.sh; idempotent (nothing is rebuilt while it is current).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
    echo "no .venv: run bash scripts/setup.sh first" >&2
    exit 1
fi
.venv/bin/python -m pip install -q -e ".[test,ros]"
.venv/bin/python -m envs.ros.build
