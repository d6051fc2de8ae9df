#!/bin/sh
# Build ArduCopter SITL from an ArduPilot source tree you cloned (README "Flying real SITL"):
#
#   git clone --branch Copter-4.5.4 --depth 1 --recurse-submodules --shallow-submodules \
#       https://github.com/ArduPilot/ardupilot.git ~/ardupilot
#   tools/sitl/build_arducopter.sh --source ~/ardupilot [--opt 1] [--jobs 2] [--venv DIR]
#
# Prints the binary's path (SOURCE/build/sitl/bin/arducopter) on its last line: the value of
# ARDUPILOT_SITL_BIN for `make test-sitl` and of --binary for `gcs sitl up`.
#
# What it does, and nothing more (it downloads nothing but the build venv's pip packages):
#  1. checks the tree and the submodules the SITL build needs (modules/waf, modules/mavlink with
#     pymavlink inside, modules/DroneCAN/{DSDL,dronecan_dsdlc,libcanard,pydronecan}; modules/lwip
#     is not needed with networking disabled);
#  2. makes a build venv (default SOURCE/.sitl-venv) with empy==3.3.4 pexpect future setuptools
#     pymavlink, unless it has them already;
#  3. sets the SITL board's optimisation in Tools/ardupilotwaf/boards.py (class sitl: upstream
#     -O3; --opt 1, the default, sets -O1: a SITL binary flies the same, and -O3 takes hours on
#     2 busy cores). `git -C SOURCE diff` shows the one-line change; --opt 3 puts it back;
#  4. ./waf configure --board sitl --no-submodule-update --disable-scripting --disable-networking
#  5. ./waf copter -j JOBS  (default 2)
# Run again on a built tree it is an incremental no-op (a few seconds of waf checking).
#
# How long: on 2 cores at -O1, 1217 waf steps, about 15 min on quiet cores and 30-35 min on
# cores shared with other work (at -O3: ~100 steps per 11 min on busy cores, i.e. over 2 h).
# The binary is ~4 MB; the build dir ~250 MB.
set -eu

SOURCE=""
OPT=1
JOBS=2
VENV=""
PY=${PYTHON:-python3}
usage() {
    echo "usage: $0 --source ARDUPILOT_TREE [--opt 0|1|2|3|s] [--jobs N] [--venv DIR]" >&2
    exit 2
}
while [ $# -gt 0 ]; do
    case $1 in
        --source) [ $# -ge 2 ] || usage; SOURCE=$2; shift 2 ;;
        --opt) [ $# -ge 2 ] || usage; OPT=$2; shift 2 ;;
        --jobs) [ $# -ge 2 ] || usage; JOBS=$2; shift 2 ;;
        --venv) [ $# -ge 2 ] || usage; VENV=$2; shift 2 ;;
        -h|--help) sed -n '2,27p' "$0"; exit 0 ;;
        *) echo "$0: unknown argument '$1'" >&2; usage ;;
    esac
done
[ -n "$SOURCE" ] || usage
case $OPT in 0|1|2|3|s) ;; *) echo "$0: --opt: one of 0 1 2 3 s, got '$OPT'" >&2; exit 2 ;; esac
case $JOBS in ''|*[!0-9]*) echo "$0: --jobs: a positive integer, got '$JOBS'" >&2; exit 2 ;; esac
[ "$JOBS" -ge 1 ] || { echo "$0: --jobs: a positive integer, got '$JOBS'" >&2; exit 2; }
[ -d "$SOURCE" ] || { echo "$0: --source: $SOURCE is not a folder" >&2; exit 2; }
SOURCE=$(cd "$SOURCE" && pwd)
VENV=${VENV:-$SOURCE/.sitl-venv}

# 1. the tree and its submodules
for f in wscript waf ArduCopter/Copter.cpp Tools/ardupilotwaf/boards.py; do
    [ -e "$SOURCE/$f" ] || { echo "$0: --source: $SOURCE is not an ArduPilot tree (no $f)" >&2; exit 2; }
done
missing=""
for f in modules/waf/waf-light modules/mavlink/message_definitions/v1.0/ardupilotmega.xml \
         modules/mavlink/pymavlink/generator/mavgen.py modules/DroneCAN/DSDL/uavcan \
         modules/DroneCAN/dronecan_dsdlc/dronecan_dsdlc.py modules/DroneCAN/libcanard/canard.c \
         modules/DroneCAN/pydronecan/dronecan; do
    [ -e "$SOURCE/$f" ] || missing="$missing $f"
done
if [ -n "$missing" ]; then
    echo "$0: --source: submodules missing from $SOURCE:$missing" >&2
    echo "  clone with --recurse-submodules, or in the tree: git submodule update --init --recursive" >&2
    exit 2
fi

# 2. the build venv
if ! "$VENV/bin/python" -c 'import em, pexpect, future, setuptools, pymavlink; assert em.__version__ == "3.3.4"' 2>/dev/null; then
    echo "build_arducopter: making the build venv $VENV" >&2
    "$PY" -m venv "$VENV"
    "$VENV/bin/pip" install --quiet empy==3.3.4 pexpect future setuptools pymavlink
fi
PATH="$VENV/bin:$PATH"
export PATH

# 3. the SITL board's optimisation (class sitl in boards.py; every other board untouched)
"$VENV/bin/python" - "$SOURCE/Tools/ardupilotwaf/boards.py" "$OPT" <<'PYEOF'
import re
import sys
path, opt = sys.argv[1], sys.argv[2]
text = open(path).read()
start = text.index("class sitl(Board):")
end = text.find("\nclass ", start + 1)
end = len(text) if end < 0 else end
body, n = re.subn(r"'-O[0-3s]',", f"'-O{opt}',", text[start:end], count=1)
if n != 1:
    sys.exit(f"build_arducopter: no '-O<level>' flag in class sitl of {path}: an ArduPilot version this script does not know")
if body != text[start:end]:
    open(path, "w").write(text[:start] + body + text[end:])
    print(f"build_arducopter: class sitl of {path} now builds at -O{opt}", file=sys.stderr)
PYEOF

# 4-5. configure and build
cd "$SOURCE"
t0=$(date +%s)
./waf configure --board sitl --no-submodule-update --disable-scripting --disable-networking
./waf copter -j "$JOBS"
t1=$(date +%s)
BIN="$SOURCE/build/sitl/bin/arducopter"
[ -x "$BIN" ] || { echo "$0: the build ended without $BIN" >&2; exit 1; }
echo "build_arducopter: configure + build took $((t1 - t0)) s" >&2
echo "$BIN"
