#!/usr/bin/env bash
# Debian packages seeme_ros needs on this machine:
#   libusb-1.0-0          open3d 0.20 links against libusb-1.0.so.0 and fails to import without it
#   libgomp1              OpenMP runtime used by open3d and torch
#   cmake, make, g++      building the seeme_msgs interface package (msg_schemas/) into the venv
# Installs them when running as root; otherwise prints the exact command and stops.
set -euo pipefail

missing=()
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || missing+=(libusb-1.0-0)
ldconfig -p 2>/dev/null | grep -q 'libgomp.so.1' || missing+=(libgomp1)
command -v cmake >/dev/null || missing+=(cmake)
command -v make >/dev/null || missing+=(make)
command -v g++ >/dev/null || missing+=(g++)

if [ ${#missing[@]} -eq 0 ]; then
  echo "system_deps: all present"
  exit 0
fi

if [ "$(id -u)" -eq 0 ]; then
  echo "system_deps: installing ${missing[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  echo "system_deps: installed ${missing[*]}"
else
  echo "system_deps: missing Debian packages: ${missing[*]}" >&2
  echo "Install them, then run 'make setup' again:" >&2
  echo "  sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
  exit 1
fi
