#!/usr/bin/env bash
# By-hand peer check: GNSS-SDR acquires and tracks a continuous spin_att simulation
# (docs/validation/gnss-sdr.md). Not part of `make test`; needs `gnss-sdr` on PATH.
#
#   bash docs/validation/gnss_sdr_check.sh [WORK_DIR] [ANTENNA] [DURATION_S]
#
# WORK_DIR (default /tmp/spin_att_gnss_sdr) receives the bag (~30 MB), the raw IF files
# (2 x 5.7 MB per second) and the GNSS-SDR run directory; it is reused if the bag exists.
# Takes about 1 min (simulate) + 45 s (GNSS-SDR) on 2 cores for the default 15 s.
set -euo pipefail

command -v gnss-sdr >/dev/null || { echo "gnss_sdr_check: gnss-sdr is not installed (apt-get install gnss-sdr)"; exit 2; }
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
work="${1:-/tmp/spin_att_gnss_sdr}"
antenna="${2:-A}"
duration="${3:-15}"
py="$repo/.venv/bin/python"
spin_att="$repo/.venv/bin/spin-att"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST CI=true OPENBLAS_NUM_THREADS=1

mkdir -p "$work"
if [ ! -d "$work/bag" ]; then
    "$spin_att" simulate --continuous --duration "$duration" --out "$work/bag"
fi
if [ ! -f "$work/if/rawif.json" ]; then
    "$spin_att" export-if "$work/bag" --out "$work/if"
fi
run="$work/run_$antenna"
rm -rf "$run" && mkdir -p "$run"
gnss-sdr --version 2>&1 | tail -1
(cd "$run" && timeout 600 gnss-sdr --config_file="$here/gnss-sdr-continuous.conf" \
    --signal_source="$work/if/$antenna.bin" --log_dir="$run" > "$run/gnss-sdr.out" 2>&1)
grep -E "Tracking of|bit synchronization|Total GNSS-SDR run time" "$run/gnss-sdr.out" || true
"$py" "$here/gnss_sdr_compare.py" "$work/bag" "$work/if/rawif.json" "$run" --antenna "$antenna" --settle-s 3
