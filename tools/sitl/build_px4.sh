#!/bin/sh
# Build PX4 v1.14.3 SITL (px4_sitl_default, for SIH: no Gazebo) from a source tree outside the
# project, for the real-firmware suite (`make test-sitl`, `gcs sitl up --firmware px4`).
#
#   tools/sitl/build_px4.sh --source DIR [--venv DIR] [--jobs N]
#
# DIR is a clone made with
#   git clone --recurse-submodules --branch v1.14.3 https://github.com/PX4/PX4-Autopilot.git DIR
# (the build runs `git describe`, so keep the tag; the submodules it needs are
# src/modules/mavlink/mavlink with its pymavlink, src/lib/events/libevents and
# src/drivers/gps/devices, each a git checkout: the build's submodule stamps depend on their .git).
#
# Downloads nothing but the Python build packages (pip, into the venv, default DIR/build/gcs-venv).
# The board configuration is the tree's boards/px4/sitl/default.px4board with two modules off,
# written to the build folder (the tree's files are not changed): UXRCE_DDS_CLIENT (its CMake
# superbuild downloads Micro-XRCE-DDS) and GYRO_FFT (SITL never starts it; snapshots of the tree
# may lack its CMSIS table). Submodule updates are off (GIT_SUBMODULES_ARE_EVIL=1).
# Configure, then `nice ninja -j N` (default 2): 876 steps, about 10 min on 2 quiet cores.
# Result: DIR/build/px4_sitl_default/bin/px4. Needs cmake, ninja, g++, python3 with venv.
set -eu

usage() {
    echo "usage: $0 --source PX4_TREE [--venv DIR] [--jobs N]" >&2
    exit 2
}
fail() {
    echo "build_px4: error: $*" >&2
    exit 2
}

SRC=
VENV=
JOBS=2
while [ $# -gt 0 ]; do
    case $1 in
        --source) [ $# -ge 2 ] || usage; SRC=$2; shift 2 ;;
        --venv) [ $# -ge 2 ] || usage; VENV=$2; shift 2 ;;
        --jobs) [ $# -ge 2 ] || usage; JOBS=$2; shift 2 ;;
        -h|--help) usage ;;
        *) echo "build_px4: error: unknown argument: $1" >&2; usage ;;
    esac
done
[ -n "$SRC" ] || usage
case $JOBS in
    ''|*[!0-9]*|0) fail "--jobs: expected a positive integer, got '$JOBS'" ;;
esac
[ -d "$SRC" ] || fail "--source: no such folder: $SRC"
SRC=$(cd "$SRC" && pwd)
[ -f "$SRC/boards/px4/sitl/default.px4board" ] || fail "--source: $SRC is not a PX4-Autopilot tree (no boards/px4/sitl/default.px4board)"
for tool in cmake ninja g++ python3 git; do
    command -v "$tool" > /dev/null 2>&1 || fail "$tool is not installed"
done

# The version the project was checked against; `git describe` is what the build embeds.
VERSION=$(git -C "$SRC" describe --tags --always 2>/dev/null || true)
case $VERSION in
    v1.14.3|v1.14.3-dirty) ;;
    *) fail "--source: expected PX4 v1.14.3 (git describe says '${VERSION:-nothing}'); clone with --branch v1.14.3 and keep the tag" ;;
esac
for sub in src/modules/mavlink/mavlink src/modules/mavlink/mavlink/pymavlink \
           src/lib/events/libevents src/drivers/gps/devices; do
    [ -e "$SRC/$sub/.git" ] || fail "submodule $sub is not checked out as a git repository (clone with --recurse-submodules, or: git -C $SRC submodule update --init --recursive $sub)"
done
[ -f "$SRC/src/modules/mavlink/mavlink/message_definitions/v1.0/development.xml" ] || fail "submodule src/modules/mavlink/mavlink is empty"

BUILD="$SRC/build/px4_sitl_default"
VENV=${VENV:-$SRC/build/gcs-venv}
mkdir -p "$BUILD"

if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV" || fail "cannot create the venv $VENV (is python3-venv installed?)"
fi
# PX4's Tools/setup/requirements.txt, less what SITL's build never imports (matplotlib, pandas,
# sympy, nunavut, coverage, requests); empy 4 breaks PX4 1.14's generators.
"$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
    'empy==3.3.4' jinja2 pyyaml jsonschema kconfiglib pyros-genmsg packaging future numpy lxml \
    psutil pyserial toml six setuptools cerberus pyulog argcomplete pygments \
    || fail "pip could not install the build packages into $VENV"

BOARD="$BUILD/gcs-sitl.px4board"
sed -e 's/^CONFIG_MODULES_UXRCE_DDS_CLIENT=y$/CONFIG_MODULES_UXRCE_DDS_CLIENT=n/' \
    -e 's/^CONFIG_MODULES_GYRO_FFT=y$/CONFIG_MODULES_GYRO_FFT=n/' \
    "$SRC/boards/px4/sitl/default.px4board" > "$BOARD.new"
grep -q '^CONFIG_MODULES_UXRCE_DDS_CLIENT=n$' "$BOARD.new" \
    || fail "boards/px4/sitl/default.px4board has no CONFIG_MODULES_UXRCE_DDS_CLIENT=y line to turn off"
# Keep the file's timestamp when nothing changed: CMake reconfigures when it is touched.
if cmp -s "$BOARD.new" "$BOARD"; then rm "$BOARD.new"; else mv "$BOARD.new" "$BOARD"; fi

export GIT_SUBMODULES_ARE_EVIL=1
export PATH="$VENV/bin:$PATH"
echo "build_px4: configuring $BUILD ($VERSION)"
# PX4_CONFIG_FILE given, px4_config.cmake skips its search of boards/; label 'default' makes
# kconfig read the file as a whole defconfig (no merge with the tree's default.px4board).
nice -n 10 cmake -S "$SRC" -B "$BUILD" -G Ninja \
    -DCONFIG=px4_sitl_default \
    -DPX4_CONFIG_FILE="$BOARD" -DPX4_BOARD_DIR="$SRC/boards/px4/sitl" \
    -DVENDOR=px4 -DMODEL=sitl -DLABEL=default \
    -DPYTHON_EXECUTABLE="$VENV/bin/python" \
    || fail "cmake configure failed (see above)"
echo "build_px4: building with $JOBS jobs"
nice -n 10 ninja -C "$BUILD" -j "$JOBS" || fail "ninja failed (see above)"
[ -x "$BUILD/bin/px4" ] || fail "the build finished without $BUILD/bin/px4"
echo "build_px4: built $BUILD/bin/px4"
