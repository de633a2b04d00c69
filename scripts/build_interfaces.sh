#!/usr/bin/env bash
# Build ROS 2 interface packages (rosidl: .msg/.action -> C libraries and Python classes)
# from the PyPI ros-jazzy-* wheels of a venv, with Debian's cmake and compiler, and install
# them into that venv: its python then imports them, and the wheels' bootstrapper puts the
# venv's lib/ on LD_LIBRARY_PATH. On a full ROS install colcon builds them instead.
# Usage: scripts/build_interfaces.sh VENV BUILD_DIR PACKAGE_DIR...
set -euo pipefail
venv=$(realpath "$1"); build=$(realpath -m "$2"); shift 2
py="$venv/bin/python"
for tool in cmake make c++; do
  command -v "$tool" >/dev/null || { echo "$tool is missing: sudo apt-get install cmake g++ make" >&2; exit 1; }
done
# The wheels' exported CMake targets name the include paths of the interpreter they were
# built with (/opt/python/cpXY-cpXY/... on manylinux), which do not exist here: point them
# at this venv's (Python.h, numpy).
read -r tag ver inc npinc < <("$py" -c 'import sys, sysconfig, numpy
v = sys.version_info
print("cp%d%d" % v[:2], "%d.%d" % v[:2], sysconfig.get_paths()["include"], numpy.get_include())')
[ -f "$inc/Python.h" ] || { echo "no Python.h in $inc: install python$ver-dev" >&2; exit 1; }
{ grep -rl "/opt/python/$tag-$tag/" "$venv/share" --include='*.cmake' || true; } | xargs -r sed -i \
  -e "s#/opt/python/$tag-$tag/include/python$ver#$inc#g" \
  -e "s#/opt/python/$tag-$tag/lib/python$ver/site-packages/numpy/_core/include#$npinc#g"
export PATH="$venv/bin:$PATH" CMAKE_PREFIX_PATH="$venv" AMENT_PREFIX_PATH="$venv"
export LD_LIBRARY_PATH="$venv/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"  # the generators' libs
for src in "$@"; do
  pkg=$(basename "$src"); b="$build/$pkg"
  rm -rf "$b"; mkdir -p "$b"
  if ! { cmake -S "$src" -B "$b" -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX="$venv" \
           -DPython3_EXECUTABLE="$py" -DBUILD_TESTING=OFF \
         && cmake --build "$b" -j"$(nproc)" && cmake --install "$b"; } > "$b/build.log" 2>&1; then
    tail -40 "$b/build.log" >&2; echo "building $pkg failed: $b/build.log" >&2; exit 1
  fi
  echo "built and installed $pkg into $venv"
done
