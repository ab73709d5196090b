#!/usr/bin/env bash
# Installs what vip-review needs to build and test on Debian 12 / Ubuntu, if it is missing:
# FFmpeg's development libraries (ffmpeg-next links against them), clang for bindgen,
# pkg-config, a C toolchain, and the ffmpeg/ffprobe commands the tests compare against.
# With --test, also Debian's chromium and chromedriver for the report's browser test, and
# PostgreSQL's server (the many-machine tests start a throwaway cluster of their own).
# Idempotent: installs nothing when everything is there. As root it uses apt-get; otherwise it
# names the missing packages and the command to install them.
set -euo pipefail

packages=(
  build-essential pkg-config clang libclang-dev
  libavcodec-dev libavformat-dev libavutil-dev libswscale-dev
  libavfilter-dev libavdevice-dev libswresample-dev
  ffmpeg
)
if [ "${1:-}" = "--test" ]; then
  packages+=(chromium chromium-driver postgresql)
fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ]; then
    echo "setup: installing ${missing[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
  elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    echo "setup: installing ${missing[*]} (sudo)" >&2
    sudo DEBIAN_FRONTEND=noninteractive apt-get update -qq
    sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
  else
    echo "setup: missing system packages: ${missing[*]}" >&2
    echo "setup: install them with: sudo apt-get install ${missing[*]}" >&2
    exit 1
  fi
fi

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found: install Rust (https://rustup.rs), then run this again" >&2
  exit 1
fi
