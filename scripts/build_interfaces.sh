#!/usr/bin/env bash
# Build src/biro_interfaces (our .msg files) with plain CMake and install it into the venv, so
# `from biro_interfaces.msg import EnergyEstimate` works with no setup.bash.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=$(cd "${VENV:-.venv}" && pwd)
BUILD=${BUILD_DIR:-build/biro_interfaces}
# ament's resource index (which type supports exist) is looked up through AMENT_PREFIX_PATH.
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
mkdir -p "$(dirname "$BUILD")"
jobs=$(nproc 2>/dev/null || echo 2)
echo "[interfaces] configure"
cmake -S src/biro_interfaces -B "$BUILD" -DCMAKE_PREFIX_PATH="$VENV" -DCMAKE_INSTALL_PREFIX="$VENV" \
  -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release >"$BUILD.configure.log" 2>&1 \
  || { tail -30 "$BUILD.configure.log" >&2; exit 1; }
echo "[interfaces] build"
cmake --build "$BUILD" -j "$jobs" >"$BUILD.build.log" 2>&1 || { tail -30 "$BUILD.build.log" >&2; exit 1; }
cmake --install "$BUILD" >"$BUILD.install.log" 2>&1 || { tail -30 "$BUILD.install.log" >&2; exit 1; }
# Check from outside the source tree that the generated package imports in the venv's Python.
(cd / && "$VENV/bin/python" -c 'from biro_interfaces.msg import EnergyEstimate, MotorState, GnssStatus, RentalInfo, ElevationEstimate; EnergyEstimate()') \
  || { echo "[interfaces] built but 'from biro_interfaces.msg import EnergyEstimate' fails" >&2; exit 1; }
echo "[interfaces] installed into $VENV"
