#!/usr/bin/env bash
# Create/refresh the project venv with ROS 2 Jazzy from pip wheels and the project (editable).
# Idempotent: an existing venv is kept and only added to (others may be using it), so this is
# safe to run in a shared tree. Build tools missing on a fresh Debian/Ubuntu are apt-installed.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}

log() { echo "[setup] $*"; }

need_apt=()
command -v cmake >/dev/null 2>&1 || need_apt+=(cmake)
command -v g++ >/dev/null 2>&1 || need_apt+=(g++)
command -v make >/dev/null 2>&1 || need_apt+=(make)
if ! command -v "$PYTHON" >/dev/null 2>&1; then
  need_apt+=(python3 python3-dev python3-venv)
else
  "$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
    || { echo "[setup] $PYTHON is $("$PYTHON" -V 2>&1); Python >= 3.11 is required" >&2; exit 2; }
  if [ ! -x "$VENV/bin/python" ]; then
    "$PYTHON" -c 'import ensurepip, venv' >/dev/null 2>&1 || need_apt+=(python3-venv)
  fi
  "$PYTHON" -c 'import os, sys, sysconfig; sys.exit(0 if os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")) else 1)' \
    || need_apt+=(python3-dev)
fi
if [ ${#need_apt[@]} -gt 0 ]; then
  log "installing build tools with apt-get: ${need_apt[*]}"
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -q || log "apt-get update failed; trying the install anyway"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${need_apt[@]}"
fi

[ -n "${SETUP_TOOLS_ONLY:-}" ] && exit 0  # (tests: stop after the build-tool check)

if [ ! -x "$VENV/bin/python" ]; then
  log "creating $VENV"
  "$PYTHON" -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --upgrade pip
fi
log "installing ROS 2 Jazzy wheels, interface generators and the project (editable)"
"$VENV/bin/python" -m pip install -q -e '.[ros,ros-build,test]'
