#!/usr/bin/env bash
# System libraries the Python wheels need on a fresh Debian machine.
# open3d's wheel links libusb-1.0 (ImportError: libusb-1.0.so.0) and libgomp.
set -euo pipefail
need=()
for pkg in libusb-1.0-0 libgomp1; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  echo "installing system packages: ${need[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi
