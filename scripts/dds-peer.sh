#!/usr/bin/env bash
# Install the independent DDS peer of the ROS 2 interop test: Eclipse Cyclone DDS through
# PyPI's `cyclonedds` package (its wheel carries the C library), in a virtual environment:
#
#   scripts/dds-peer.sh            # into target/dds-peer (or $1)
#   target/dds-peer/bin/python tools/dds_peer.py --help
#
# Needs python3 with venv and pip. The default build and tests need none of this.
set -euo pipefail
dest_arg=${1:+$(realpath -m "$1")}
cd "$(dirname "$0")/.."
version=11.0.1
dest=${dest_arg:-$(realpath -m target/dds-peer)}
if "$dest/bin/python" -c "import importlib.metadata as m, sys; sys.exit(m.version('cyclonedds') != '$version')" 2>/dev/null; then
  echo "cyclonedds $version already in $dest"
  exit 0
fi
python3 -m venv "$dest"
"$dest/bin/python" -m pip install --quiet --disable-pip-version-check --only-binary=:all: \
  "cyclonedds==$version"
"$dest/bin/python" -c "import importlib.metadata as m, cyclonedds.domain; print('cyclonedds', m.version('cyclonedds'), 'in $dest')"
