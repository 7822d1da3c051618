#!/usr/bin/env bash
# Idempotent setup for a fresh Debian machine: system packages the crates link against, and the
# Python peers (written by others, from PyPI) that the tests talk to. Safe to run again and again.
# `setup.sh system` does only the first half (what the build needs), `setup.sh python` only the
# second (what the tests need), so that the test command can fetch the peers while it compiles.
set -euo pipefail
cd "$(dirname "$0")/.."
part="${1:-all}"
case "$part" in
  all | system | python) ;;
  *) echo "usage: setup.sh [system|python]" >&2; exit 2 ;;
esac

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

system_packages() {
  # clang/libclang: iceoryx2's bindgen loads libclang at build time; opencv's crate binds with it
  # too. chromium/chromium-driver: the browser test of the ground station's page.
  local packages=(build-essential pkg-config clang libclang-dev libopencv-dev python3-venv chromium chromium-driver)
  local missing=() p
  for p in "${packages[@]}"; do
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
}

python_peers() {
  # In a project-local virtual environment: the tests find it at .venv/bin/python.
  local venv=.venv req=scripts/test-requirements.txt
  if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
  fi
  if [ ! -f "$venv/.requirements.stamp" ] || ! cmp -s "$req" "$venv/.requirements.stamp"; then
    "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$req"
    cp "$req" "$venv/.requirements.stamp"
  fi
}

if [ "$part" != python ]; then system_packages; fi
if [ "$part" != system ]; then python_peers; fi
echo "setup: ok ($part)"
