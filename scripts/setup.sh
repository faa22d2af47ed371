#!/usr/bin/env bash
# Create the Python environment, install dftc_ros with everything it needs, then run the demo.
#
#   scripts/setup.sh             # environment in .venv, then `dftc demo`
#   scripts/setup.sh --no-demo   # environment only (what scripts/test.sh and CI use)
#   scripts/setup.sh --bench     # also the benchmarks' extra (PyBullet, MuJoCo, py-spy, ...)
#
# Without ROS: rclpy and the standard messages come from the PyPI wheels
# (ros-jazzy-rclpy[fastrtps], ros-jazzy-common-interfaces). With ROS 2 Jazzy sourced
# (`source /opt/ros/jazzy/setup.bash` first), the environment sees the system rclpy
# (--system-site-packages) and the wheels are not installed.
# Environment variables: PYTHON (interpreter, default python3), DFTC_VENV (default .venv).
set -euo pipefail
cd "$(dirname "$0")/.."

run_demo=1
bench=0
for arg in "$@"; do
  case "$arg" in
    --no-demo) run_demo=0 ;;
    --bench) bench=1 ;;
    *) echo "usage: scripts/setup.sh [--no-demo] [--bench]" >&2; exit 2 ;;
  esac
done

python=${PYTHON:-python3}
venv=${DFTC_VENV:-.venv}

if ! "$python" -c 'import sys; sys.exit(sys.version_info < (3, 10))' 2>/dev/null; then
  echo "dftc_ros needs Python 3.10 or newer; $python is $("$python" --version 2>&1)." >&2
  echo "Set PYTHON=/path/to/python3.10+ and run again." >&2
  exit 1
fi

if [ -n "${ROS_DISTRO:-}" ] && "$python" -c 'import rclpy' 2>/dev/null; then
  echo "ROS 2 ${ROS_DISTRO} is sourced: using its rclpy and messages."
  venv_flags=(--system-site-packages)
  extras="test"
else
  echo "No sourced ROS 2: rclpy and the messages come from the PyPI wheels."
  venv_flags=()
  extras="ros-wheels,test"
fi
if [ "$bench" = 1 ]; then
  # the peers of `dftc bench fem` (PyBullet, MuJoCo) and the profiler: setup.py's bench extra
  extras="${extras},bench"
fi

if [ ! -x "$venv/bin/python" ]; then
  if ! "$python" -m venv "${venv_flags[@]}" "$venv"; then
    echo "Could not create a virtual environment. On Debian/Ubuntu: sudo apt install python3-venv" >&2
    exit 1
  fi
fi

"$venv/bin/python" -m pip install --quiet --upgrade pip
"$venv/bin/python" -m pip install --quiet -e ".[${extras}]"
echo "Installed dftc_ros into $venv ($("$venv/bin/python" --version))."

if [ "$run_demo" = 1 ]; then
  "$venv/bin/dftc" demo
fi
