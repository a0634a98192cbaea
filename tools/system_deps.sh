#!/usr/bin/env bash
# Ensure the Debian system libraries drake_twin needs are present.
#   libusb-1.0-0   : `import open3d` fails without it
#   libegl1 libgl1 libgomp1 : Drake's headless RenderEngineVtk (EGL) and open3d's OpenMP
#   chromium       : the headless-browser check of Meshcat review pages (tests only)
# Usage: tools/system_deps.sh [--with-browser]
set -euo pipefail
pkgs=(libusb-1.0-0 libegl1 libgl1 libgomp1)
if [ "${1:-}" = "--with-browser" ]; then pkgs+=(chromium); fi
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if ! command -v apt-get >/dev/null 2>&1; then
  echo "drake_twin needs these system libraries: ${missing[*]} (Debian/Ubuntu package names)." >&2
  echo "Install them with your system's package manager, then run the command again." >&2
  exit 1
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "drake_twin needs these Debian packages: ${missing[*]}" >&2
  echo "Run:  sudo apt-get update && sudo apt-get install -y ${missing[*]}" >&2
  exit 1
fi
echo "Installing system packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}"
