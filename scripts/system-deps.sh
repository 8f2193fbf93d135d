#!/usr/bin/env bash
# System libraries the Python wheels need but do not ship (Debian package names).
#   libusb-1.0-0: Open3D's wheel links it (for RealSense support) and fails to import without it.
# Installs only what is missing; needs root (or sudo) when something is.
set -euo pipefail
missing=()
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || missing+=(libusb-1.0-0)
[ ${#missing[@]} -eq 0 ] && exit 0
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
echo "installing system packages: ${missing[*]}"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
