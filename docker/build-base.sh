#!/usr/bin/env bash
# Build the local base image (default mts-base:<suite>) from Debian with debootstrap.
# Machines here have a Docker engine but no image registry, so nothing can be pulled.
# The mirror is read from this machine's apt sources at build time (never written in the repo).
set -euo pipefail
suite=$(. /etc/os-release && echo "${VERSION_CODENAME:-bookworm}")
image=${MTS_BASE_IMAGE:-mts-base:$suite}
if docker image inspect "$image" >/dev/null 2>&1; then
  echo "base image $image exists"; exit 0
fi
if ! command -v debootstrap >/dev/null 2>&1; then
  apt-get update -qq && apt-get install -y -qq debootstrap >/dev/null
fi
mirror=$(grep -hE '^URIs:.*/debian/?$' /etc/apt/sources.list.d/*.sources 2>/dev/null | head -n1 | awk '{print $2}')
if [ -z "$mirror" ]; then
  mirror=$(grep -hE '^deb .*/debian/? ' /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null | head -n1 | awk '{print $2}')
fi
[ -n "$mirror" ] || { echo "build-base: no Debian mirror found in /etc/apt sources" >&2; exit 2; }
root=$(mktemp -d)
trap 'rm -rf "$root"' EXIT
echo "debootstrap $suite from the machine's mirror into $root"
debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates "$suite" "$root" "$mirror" >/dev/null
rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
tar -C "$root" -c . | docker import - "$image" >/dev/null
echo "built base image $image"
