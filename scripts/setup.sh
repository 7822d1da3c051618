#!/usr/bin/env bash
# Idempotent setup for a fresh Debian machine: system packages the crates link against, and the
# Python peers (written by others, from PyPI) that the tests talk to. Safe to run again and again.
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

# clang/libclang: iceoryx2's bindgen loads libclang at build time; opencv's crate binds with it too.
# chromium/chromium-driver: the browser test of the ground station's page.
APT_PACKAGES=(build-essential pkg-config clang libclang-dev libopencv-dev python3-venv chromium chromium-driver)
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
    -o Dpkg::Use-Pty=0 "${missing[@]}" > /tmp/trackdrop-apt.log 2>&1 ||
    { cat /tmp/trackdrop-apt.log; exit 1; }
fi
command -v cargo > /dev/null || { echo "setup: cargo not found; install Rust (rustup) first" >&2; exit 1; }

# Python test peers in a project-local virtual environment (tests find it at .venv/bin/python).
VENV=.venv
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
REQ=scripts/test-requirements.txt
STAMP="$VENV/.requirements.stamp"
if [ ! -f "$STAMP" ] || ! cmp -s "$REQ" "$STAMP"; then
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$REQ"
  cp "$REQ" "$STAMP"
fi
echo "setup: ok"
