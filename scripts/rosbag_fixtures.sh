#!/usr/bin/env bash
# Regenerate the ROS 2 bag fixtures of crates/logs/tests/fixtures with the `rosbags` Python
# package (an independent rosbag2 writer), installed from PyPI into a virtual environment.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${ROSBAGS_VENV:-target/rosbags-venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet "rosbags==0.11.9" "numpy>=1.26"
fi
"$venv/bin/python" scripts/rosbag_fixtures.py crates/logs/tests/fixtures
echo "wrote crates/logs/tests/fixtures/trot_bag/ and trot_bag.csv"
