#!/usr/bin/env bash
# System packages simpact needs on Debian/Ubuntu: EGL (preferred) and OSMesa for headless MuJoCo rendering,
# libusb for pyrealsense2. With --browser also Debian's Chromium, which the slow suite opens reports in
# (tests/test_report_in_browser.py) and scripts/report_screenshot.py renders docs/images/report.png with.
# Safe to re-run; does nothing when the packages are already there.
set -euo pipefail
pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libosmesa6 libusb-1.0-0)  # libusb: pyrealsense2 (simpact[realsense])
for arg in "$@"; do
  case "$arg" in
    --browser) pkgs+=(chromium) ;;
    -h|--help) echo "usage: $0 [--browser]   (--browser: also Chromium, for the report tests and screenshot)"; exit 0 ;;
    *) echo "unknown option: $arg (try --help)" >&2; exit 2 ;;
  esac
done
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
