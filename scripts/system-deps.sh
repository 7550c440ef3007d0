#!/usr/bin/env bash
# Debian packages the tests need: Mesa's software EGL for MuJoCo rendering
# (MUJOCO_GL=egl). Installs only what is missing; needs root or sudo for that.
set -euo pipefail
packages=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2)
missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
echo "system-deps: installing ${missing[*]}"
sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"
$sudo apt-get update -q
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
