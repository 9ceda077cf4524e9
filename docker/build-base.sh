#!/usr/bin/env bash
# Build the local base images from Debian with debootstrap: machines here have a Docker engine but no image
# registry, so nothing can be pulled. Two of them (docker/Dockerfile's two stages):
#   mts-base:<suite>   (MTS_BASE_IMAGE)   the run stage's: Python and CA certificates, nothing else
#   mts-build:<suite>  (MTS_BUILD_IMAGE)  the builder stage's: Python with its headers, venv, C and C++ compilers
# The mirror is read from this machine's apt sources at build time (never written in the repo).
set -euo pipefail
suite=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
run_image=${MTS_BASE_IMAGE:-mts-base:$suite}
build_image=${MTS_BUILD_IMAGE:-mts-build:$suite}
todo=()
for image in "$run_image" "$build_image"; do
  if docker image inspect "$image" >/dev/null 2>&1; then echo "base image $image exists"; else todo+=("$image"); fi
done
[ ${#todo[@]} -gt 0 ] || exit 0
if ! command -v debootstrap >/dev/null 2>&1; then
  apt-get update -qq && apt-get install -y -qq debootstrap >/dev/null
fi
mirror=$(grep -hE '^URIs:.*/debian/?$' /etc/apt/sources.list.d/*.sources 2>/dev/null | head -n1 | awk '{print $2}')
if [ -z "$mirror" ]; then
  mirror=$(grep -hE '^deb .*/debian/? ' /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null | head -n1 | awk '{print $2}')
fi
[ -n "$mirror" ] || { echo "build-base: no Debian mirror found in /etc/apt sources" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir "$work/debs"  # the packages both images share are downloaded once
for image in "${todo[@]}"; do
  packages=python3,ca-certificates
  [ "$image" = "$build_image" ] && packages=$packages,python3-venv,python3-dev,gcc,g++,libc6-dev,binutils  # numba.pycc checks g++ too
  root="$work/root"
  mkdir "$root"
  echo "debootstrap $suite ($packages) from the machine's mirror for $image"
  debootstrap --variant=minbase --cache-dir="$work/debs" --include="$packages" "$suite" "$root" "$mirror" >/dev/null
  rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/* "$root"/usr/share/doc/* \
    "$root"/usr/share/man/* "$root"/usr/share/locale/*
  tar -C "$root" -c . | docker import - "$image" >/dev/null
  rm -rf "$root"
  echo "built base image $image"
done
