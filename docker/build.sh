#!/usr/bin/env bash
# Build the mts image (default mts:local) with no registry and no network inside the build:
# 1. the two base images from Debian with debootstrap (docker/build-base.sh), unless BASE (the run stage's) and
#    BUILD_BASE (the builder stage's, with a C compiler and the same Python) are given;
# 2. wheels of mts and its dependencies downloaded on the host (pip download) into docker/wheels;
# 3. docker build of docker/Dockerfile's two stages with BASE and BUILD_BASE as the build arguments.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
suite=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
base=${BASE:-mts-base:$suite}
build_base=${BUILD_BASE:-mts-build:$suite}
image=${MTS_IMAGE:-mts:local}
python=${PYTHON:-python3}
if [ -n "${BASE:-}" ] && [ -z "${BUILD_BASE:-}" ]; then
  echo "build.sh: BASE=$BASE needs BUILD_BASE too (an image with the same Python and a C compiler)" >&2; exit 2
fi
if [ -z "${BASE:-}" ]; then MTS_BASE_IMAGE="$base" MTS_BUILD_IMAGE="$build_base" bash "$here/build-base.sh"; fi
rm -rf "$here/wheels" && mkdir -p "$here/wheels"
"$python" -m pip wheel -q --no-deps -w "$here/wheels" "$repo"
"$python" -m pip download -q -d "$here/wheels" --only-binary=:all: \
  --python-version 3.11 --platform manylinux2014_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_31_x86_64 --implementation cp \
  "$repo"
args=(--build-arg BASE="$base" --build-arg BUILD_BASE="$build_base" "$here")
# the builder stage under a name of its own, so that it is removed after the build (not kept as a dangling image)
docker build -q --target builder -t "$image-builder" "${args[@]}" >/dev/null
docker build -q -t "$image" "${args[@]}" >/dev/null
docker image rm "$image-builder" >/dev/null
echo "built image $image from base $base (builder $build_base)"
