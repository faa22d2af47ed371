#!/usr/bin/env bash
# Run the whole test suite: unit tests, rclpy integration tests, the ament linters and the
# colcon build test. Creates the environment first (scripts/setup.sh --no-demo) if needed.
# Extra arguments go to pytest (e.g. scripts/test.sh -k traversal).
set -euo pipefail
cd "$(dirname "$0")/.."
venv=${DFTC_VENV:-.venv}
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c 'import dftc_ros, rclpy, pytest' 2>/dev/null; then
  scripts/setup.sh --no-demo
fi
# rclpy tests fail instead of skipping when rclpy is missing.
export DFTC_REQUIRE_ROS=1
exec "$venv/bin/python" -m pytest -rs "$@"
