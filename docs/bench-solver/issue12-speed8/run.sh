#!/bin/bash
# Issue 12, eighth session: the final benchmark (run under flock /tmp/heavy.lock, nice 0,
# nothing else running). All 24 files with sqp-corridor, ipopt-warm (<= IPOPT_WARM_MAX agents),
# ipopt 7, PANOC 7 and 10, late-safe; --repeats 5 flown in rounds; then the scale sweep and
# calibrate. Snapshot of main taken when the lock is acquired. Venv: /work/wt/rl/.venv after
# `make setup` (DAQP rebuilt for x86-64-v3: daqp.txt; PANOC built for the same target).
set -u
IPOPT_WARM_MAX=${IPOPT_WARM_MAX:-10}
snap=/tmp/i12s8-bench
rm -rf "$snap"; mkdir -p "$snap"
git -C /work/main archive HEAD | tar -x -C "$snap"
cd "$snap"; export PYTHONPATH="$snap"
out=/work/wt/rl/results/bench-solver/issue12-speed8
rm -rf "$out"; mkdir -p "$out"
git -C /work/main rev-parse HEAD > "$out/commit.txt"
export OMP_NUM_THREADS=1
PY=/work/wt/rl/.venv/bin/python
FLEET=/work/wt/rl/.venv/bin/fleet
$PY -m cnmpc_node.native > "$out/native.txt" 2>&1
$PY -m cnmpc_node.daqp_build > "$out/daqp.txt" 2>&1
{ date -u; uptime; lscpu | grep -E "Model name|MHz|^CPU\(s\)" ; } > "$out/load-before.txt"
$FLEET bench solver --scenario cnmpc_node/scenarios/*.yaml --horizon 20 \
  --solvers sqp-corridor,ipopt-warm,ipopt,panoc \
  --max-agents ipopt=7 --max-agents ipopt-warm=$IPOPT_WARM_MAX --max-agents panoc=10 \
  --time-budget 2 --late-safe --repeats 5 --out "$out/scenarios" > "$out/scenarios.txt" 2>&1
{ date -u; uptime; } > "$out/load-middle.txt"
$FLEET bench solver --agents 1,2,4,7,10,14,21 --horizon 20,40 --solvers sqp-corridor \
  --steps 40 --repeats 5 --out "$out/scale" > "$out/scale.txt" 2>&1
$FLEET calibrate --from-bench "$out/scale/bench-solver.json" --out "$out/calibrate" > "$out/calibrate.txt" 2>&1
{ date -u; uptime; } > "$out/load-after.txt"
