#!/usr/bin/env bash
# Installs what a fresh Debian/Ubuntu machine lacks to run bevrt without a GPU: Mesa's lavapipe
# Vulkan driver. Does nothing when a Vulkan ICD for lavapipe is already installed.
set -euo pipefail
if ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1; then
  exit 0
fi
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
echo "installing mesa-vulkan-drivers (lavapipe, a CPU Vulkan driver) ..." >&2
$SUDO apt-get update -qq
$SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers >/dev/null
