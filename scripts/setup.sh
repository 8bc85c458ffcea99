#!/usr/bin/env bash
# Idempotent set-up: .venv with pinned dependencies, latte_interfaces built into it, and
# latte_ros installed editable. Quick when nothing changed (stamp files keyed on inputs).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
VENV=$ROOT/.venv
PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3

quiet_pip() {  # pip's output only when it fails (its notes and build warnings are noise)
  local log status
  log=$(mktemp)
  if "$VENV/bin/python" -m pip "$@" >"$log" 2>&1; then status=0; else status=$?; fi
  if [ "$status" -ne 0 ]; then
    grep -v "is ignored: it is neither a file nor a directory" "$log" >&2
  fi
  rm -f "$log"
  return "$status"
}

hash_of() { cat "$@" | sha256sum | cut -c1-16; }

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV with $($PYTHON --version)"
  "$PYTHON" -m venv "$VENV"
fi

deps_hash=$(hash_of requirements.lock)
if [ "$(cat "$VENV/.deps-hash" 2>/dev/null)" != "$deps_hash" ]; then
  echo "[setup] installing pinned dependencies (requirements.lock)"
  quiet_pip install --disable-pip-version-check -q -r requirements.lock
  echo "$deps_hash" > "$VENV/.deps-hash"
fi

iface_hash=$(hash_of latte_interfaces/CMakeLists.txt latte_interfaces/package.xml latte_interfaces/srv/*.srv requirements.lock)
if [ "$(cat "$VENV/.interfaces-hash" 2>/dev/null)" != "$iface_hash" ] \
   || ! "$VENV/bin/python" -c "import latte_interfaces.srv" >/dev/null 2>&1; then
  echo "[setup] building latte_interfaces into the venv"
  rm -rf build/latte_interfaces
  log=build/latte_interfaces.log
  mkdir -p build
  if ! { cmake -S latte_interfaces -B build/latte_interfaces -DCMAKE_INSTALL_PREFIX="$VENV" \
           -DCMAKE_PREFIX_PATH="$VENV" -DPython3_EXECUTABLE="$VENV/bin/python" -DBUILD_TESTING=OFF \
         && cmake --build build/latte_interfaces -j2 && cmake --install build/latte_interfaces; } > "$log" 2>&1; then
    tail -40 "$log"
    echo "[setup] latte_interfaces build failed; full log: $log" >&2
    exit 1
  fi
  echo "$iface_hash" > "$VENV/.interfaces-hash"
fi

pkg_hash=$(hash_of setup.py)
if [ "$(cat "$VENV/.package-hash" 2>/dev/null)" != "$pkg_hash" ] \
   || ! "$VENV/bin/python" -c "import latte_ros" >/dev/null 2>&1; then
  echo "[setup] installing latte_ros (editable)"
  quiet_pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e .
  echo "$pkg_hash" > "$VENV/.package-hash"
fi
