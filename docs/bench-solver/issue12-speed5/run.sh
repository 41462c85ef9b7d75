#!/bin/bash
# Issue 12, fifth session: the final benchmark of the issue (run under flock /tmp/heavy.lock,
# nice 0). The same set as issue12-speed3: all 24 files with sqp-corridor, ipopt-warm (<= 10
# agents), ipopt (7), PANOC (7 and 10) and late-safe, then the scale sweep and calibrate.
# Snapshot of main taken when the lock is acquired, so worktree edits cannot leak in. The venv
# is /work/wt/i12/.venv after `make setup` (DAQP rebuilt for AVX2/FMA: daqp.txt says so).
set -u
rm -rf /tmp/i12g-bench; mkdir -p /tmp/i12g-bench
git -C /work/main archive HEAD | tar -x -C /tmp/i12g-bench
cd /tmp/i12g-bench; export PYTHONPATH=/tmp/i12g-bench
out=/work/wt/i12/results/bench-solver/issue12-speed5
rm -rf "$out"; mkdir -p "$out"
git -C /work/main rev-parse HEAD > "$out/commit.txt"
export OMP_NUM_THREADS=1
PY=/work/wt/i12/.venv/bin/python
FLEET=/work/wt/i12/.venv/bin/fleet
$PY -m cnmpc_node.native > "$out/native.txt" 2>&1
$PY -m cnmpc_node.daqp_build > "$out/daqp.txt" 2>&1
{ date -u; uptime; lscpu | grep -E "Model name|MHz|^CPU\(s\)" ; } > "$out/load-before.txt"
$FLEET bench solver --scenario cnmpc_node/scenarios/*.yaml --horizon 20 \
  --solvers sqp-corridor,ipopt-warm,ipopt,panoc \
  --max-agents ipopt=7 --max-agents ipopt-warm=10 --max-agents panoc=10 \
  --time-budget 2 --late-safe --out "$out/scenarios" > "$out/scenarios.txt" 2>&1
{ date -u; uptime; } > "$out/load-middle.txt"
$FLEET bench solver --agents 1,2,4,7,10,14,21 --horizon 20,40 --solvers sqp-corridor \
  --steps 40 --out "$out/scale" > "$out/scale.txt" 2>&1
$FLEET calibrate --from-bench "$out/scale/bench-solver.json" --out "$out/calibrate" > "$out/calibrate.txt" 2>&1
{ date -u; uptime; } > "$out/load-after.txt"
