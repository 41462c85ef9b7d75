#!/bin/bash
# usage: run.sh LABEL ARCHIVE
set -u
label=$1; archive=$2
out=/tmp/i12bench/$label
mkdir -p $out
cd /work/wt/i12
export CNMPC_FLEET_STATE=/work/wt/i12/.state OMP_NUM_THREADS=1
{ echo "start $(date -u +%T) $(cat /proc/loadavg)"; } > $out/load.txt
unshare -n bash -c "ip link set lo up; .venv/bin/fleet bench pod-limits --agents 1,4,7,10 --seconds 30 --image-archive $archive --out $out" > $out/stdout.txt 2>&1
echo "rc=$?" >> $out/load.txt
{ echo "end $(date -u +%T) $(cat /proc/loadavg)"; } >> $out/load.txt
