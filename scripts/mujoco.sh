#!/usr/bin/env bash
# Fetch MuJoCo's shared library for the `mujoco` feature (the second physics engine) from
# PyPI's `mujoco` package, whose wheel ships libmujoco.so.3.17.0, and write an environment
# file that points the build and the loader at it:
#
#   scripts/mujoco.sh            # into target/mujoco (or $1)
#   . target/mujoco/env.sh       # sets MUJOCO_DYNAMIC_LINK_DIR and LD_LIBRARY_PATH
#   cargo build --release --features mujoco
#
# Needs python3 with pip, on Linux; the default build needs none of this.
set -euo pipefail
# A destination given is taken from where the script was called; the default, in the project.
dest_arg=${1:+$(realpath -m "$1")}
cd "$(dirname "$0")/.."
version=3.17.0
dest=${dest_arg:-$(realpath -m target/mujoco)}
lib="$dest/lib"
if [ -e "$lib/libmujoco.so.$version" ]; then
  echo "MuJoCo $version already in $lib"
else
  mkdir -p "$dest/wheel" "$lib"
  echo "fetching PyPI's mujoco==$version (the wheel carries the library) into $dest/wheel"
  python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
    "mujoco==$version" -d "$dest/wheel"
  wheel=$(ls "$dest"/wheel/mujoco-"$version"-*.whl | head -n 1)
  python3 - "$wheel" "$lib" "$version" <<'PY'
import sys, zipfile, pathlib
wheel, lib, version = sys.argv[1], pathlib.Path(sys.argv[2]), sys.argv[3]
name = f"mujoco/libmujoco.so.{version}"
with zipfile.ZipFile(wheel) as z:
    if name not in z.namelist():
        sys.exit(f"{wheel} holds no {name}: this script knows the Linux wheels only")
    (lib / pathlib.Path(name).name).write_bytes(z.read(name))
PY
  rm -rf "$dest/wheel"
fi
# mujoco-rs links `-lmujoco`: the unversioned name points at the library.
ln -sf "libmujoco.so.$version" "$lib/libmujoco.so"
cat > "$dest/env.sh" <<ENV
# Source this: the build (mujoco-rs) and the loader find MuJoCo $version here.
export MUJOCO_DYNAMIC_LINK_DIR="$lib"
export LD_LIBRARY_PATH="$lib\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}"
ENV
echo "MuJoCo $version: $lib; now: . $dest/env.sh"
