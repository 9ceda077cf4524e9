#!/usr/bin/env bash
# Build the mts image (default mts:local) with no registry and no network inside the build:
# 1. the base image from Debian with debootstrap (docker/build-base.sh), unless BASE is given;
# 2. wheels of mts and its dependencies downloaded on the host (pip download) into docker/wheels;
# 3. docker build with BASE as the build argument.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
suite=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
base=${BASE:-mts-base:$suite}
image=${MTS_IMAGE:-mts:local}
python=${PYTHON:-python3}
if [ -z "${BASE:-}" ]; then MTS_BASE_IMAGE="$base" bash "$here/build-base.sh"; fi
rm -rf "$here/wheels" && mkdir -p "$here/wheels"
"$python" -m pip wheel -q --no-deps -w "$here/wheels" "$repo"
"$python" -m pip download -q -d "$here/wheels" --only-binary=:all: \
  --python-version 3.11 --platform manylinux2014_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_31_x86_64 --implementation cp \
  "$repo"
docker build -q -t "$image" --build-arg BASE="$base" "$here" >/dev/null
echo "built image $image from base $base"
