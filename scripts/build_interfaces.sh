#!/usr/bin/env bash
# Builds interfaces/control_msgs (the four control_msgs interfaces motion_control uses) with
# the PyPI ROS build tools, and installs it into PREFIX (default: the venv).
#
#   scripts/build_interfaces.sh [--if-needed] [PREFIX]
#
# Skips the build when PREFIX holds a build of the same definitions (a stamp). With
# --if-needed (what scripts/env.sh runs) it also skips it when the venv's python imports a
# control_msgs from elsewhere (a ROS machine's, or another prefix on PYTHONPATH): that one is
# used. Needs CMake, a C and a C++ compiler, and the venv of scripts/env.sh.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
src="$root/interfaces/control_msgs"
venv="${MC_VENV:-$root/.venv}"
if_needed=0
if [ "${1:-}" = "--if-needed" ]; then if_needed=1; shift; fi
prefix="$(mkdir -p "${1:-$venv}" && cd "${1:-$venv}" && pwd)"
python="$venv/bin/python"
stamp="$prefix/share/control_msgs/motion_control.stamp"

die() { echo "[interfaces] $*" >&2; exit 1; }
[ -x "$python" ] || die "no venv at $venv: source scripts/env.sh first"
want="$(cd "$root/interfaces" && cat requirements.txt python_fixup.cmake \
        control_msgs/CMakeLists.txt control_msgs/package.xml control_msgs/msg/* \
        control_msgs/action/* | sha256sum | cut -c1-16) $(readlink -f "$python")"
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
if [ "$if_needed" = 1 ]; then
  found="$("$python" -c 'import control_msgs.action, control_msgs.msg, os
print(os.path.dirname(control_msgs.__file__))' 2>/dev/null || true)"
  case "$found" in
    "" | "$prefix"/*) ;;  # none, or a build of ours that is not current: build
    *) echo "[interfaces] using control_msgs from $found" >&2; exit 0 ;;
  esac
fi

cmake="${CMAKE:-cmake}"
command -v "$cmake" >/dev/null 2>&1 || die "CMake not found ($cmake): install cmake (>= 3.19), e.g. 'apt install cmake' or 'pip install cmake', or set CMAKE"
cc="${CC:-$(command -v cc || command -v gcc || true)}"
cxx="${CXX:-$(command -v c++ || command -v g++ || true)}"
{ [ -n "$cc" ] && command -v "$cc" >/dev/null 2>&1; } || die "no C compiler found${cc:+ ($cc)}: install gcc, or set CC"
{ [ -n "$cxx" ] && command -v "$cxx" >/dev/null 2>&1; } || die "no C++ compiler found${cxx:+ ($cxx)}: install g++, or set CXX"
generator=()
if command -v ninja >/dev/null 2>&1; then generator=(-G Ninja); fi

echo "[interfaces] building control_msgs into $prefix" >&2
"$python" -m pip install -q --disable-pip-version-check -r "$root/interfaces/requirements.txt" \
  || die "pip could not install interfaces/requirements.txt"
read -r py_inc np_inc < <("$python" -c \
  'import sysconfig, numpy; print(sysconfig.get_paths()["include"], numpy.get_include())')
[ -f "$py_inc/Python.h" ] || die "no Python.h in $py_inc: install this Python's headers (python3-dev)"

build="$(mktemp -d "${TMPDIR:-/tmp}/mc-control-msgs.XXXXXX")"
trap 'rm -rf "$build"' EXIT
export AMENT_PREFIX_PATH="$prefix:$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export PATH="$venv/bin:$PATH"
"$cmake" -S "$src" -B "$build" "${generator[@]}" -Wno-dev \
  -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_C_COMPILER="$cc" -DCMAKE_CXX_COMPILER="$cxx" \
  -DCMAKE_INSTALL_PREFIX="$prefix" \
  -DCMAKE_PREFIX_PATH="$prefix;$venv" \
  -DCMAKE_PROJECT_INCLUDE="$root/interfaces/python_fixup.cmake" \
  -DMC_PYTHON_INCLUDE="$py_inc" -DMC_NUMPY_INCLUDE="$np_inc" \
  -DPython3_EXECUTABLE="$python" -DPYTHON_EXECUTABLE="$python" \
  -DBUILD_TESTING=OFF > "$build/configure.log" 2>&1 \
  || { tail -40 "$build/configure.log" >&2; die "CMake configure failed (log above)"; }
"$cmake" --build "$build" -j "$(nproc)" > "$build/build.log" 2>&1 \
  || { tail -40 "$build/build.log" >&2; die "build failed (log above)"; }
"$cmake" --install "$build" > "$build/install.log" 2>&1 \
  || { tail -20 "$build/install.log" >&2; die "install failed (log above)"; }
echo "$want" > "$stamp"
echo "[interfaces] control_msgs installed into $prefix" >&2
