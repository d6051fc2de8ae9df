#!/bin/sh
# Start N PX4 v1.14 SITL instances (SIH quad, no Gazebo) homed at the bases of a mission config,
# for the station's `gcs run` (facts: ../shared/SITL.md). The firmware is built outside the project:
#
#   tools/sitl/px4_sih.sh PX4_SOURCE_TREE CONFIG.yaml WORKDIR
#
# Instance i is system id i+1 (the config's vehicles in order), its GCS link UDP 18570+i ->
# 127.0.0.1:14550. Battery as a 3S bench pack (BAT1_N_CELLS 3, 4.05/3.3 V a cell, SIM_BAT_DRAIN
# 300 s, SIM_BAT_MIN_PCT 0). Each instance runs under a waiting parent shell (setsid) and `nice`;
# the script prints their pids and returns; stop them with `kill -- -PGID` of each.
set -eu
SRC=$1
CONFIG=$2
WORK=$3
PY=${PYTHON:-python3}
BIN="$SRC/build/px4_sitl_default/bin/px4"
ETC="$SRC/build/px4_sitl_default/etc"
[ -x "$BIN" ] || { echo "no $BIN: build px4_sitl_default first (SITL.md)" >&2; exit 2; }
mkdir -p "$WORK"
# one line per vehicle: "<system_id> <lat_deg*1e7> <lon_deg*1e7>" from the config's origin and bases
"$PY" - "$CONFIG" > "$WORK/homes.txt" <<'PYEOF'
import sys
from gcs.common.geo import GeoOrigin, ned_m_to_latlon
from gcs.config.loader import load_config
cfg = load_config(sys.argv[1])
if cfg.origin is None:
    sys.exit("the config needs an origin: (the SIH homes are geodetic)")
origin = GeoOrigin(cfg.origin.lat_deg, cfg.origin.lon_deg, cfg.origin.alt_m)
for v in cfg.vehicles:
    lat, lon = ned_m_to_latlon(v.base_ned_m, origin)
    print(v.system_id, round(float(lat) * 1e7), round(float(lon) * 1e7))
PYEOF
i=0
while read -r sysid lat lon; do
    dir="$WORK/$i"
    mkdir -p "$dir"
    cat > "$dir/px4-rc.params" <<PEOF
param set MAV_SYS_ID $sysid
param set BAT1_N_CELLS 3
param set BAT1_V_CHARGED 4.05
param set BAT1_V_EMPTY 3.3
param set SIM_BAT_DRAIN 300
param set SIM_BAT_MIN_PCT 0
PEOF
    PATH="$dir:$PATH" PX4_SYS_AUTOSTART=10040 PX4_SIMULATOR=sihsim PX4_SIM_MODEL=sihsim_quadx \
        PX4_HOME_LAT="$lat" PX4_HOME_LON="$lon" \
        setsid sh -c "nice -n 10 '$BIN' -i $i -d -w '$dir' '$ETC' > '$dir/px4.log' 2>&1; wait" &
    echo "instance $i sysid $sysid pid $! home $lat $lon"
    i=$((i + 1))
done < "$WORK/homes.txt"
