#!/usr/bin/env bash
# System packages simpact needs on Debian/Ubuntu: EGL (preferred) and OSMesa for headless MuJoCo rendering,
# libusb for pyrealsense2.
# Safe to re-run; does nothing when the packages are already there.
set -euo pipefail
pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libosmesa6 libusb-1.0-0)  # libusb: pyrealsense2 (simpact[realsense])
missing=()
for p in "${pkgs[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "system packages present: ${pkgs[*]}"
  exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
echo "installing: ${missing[*]}"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
