#!/bin/bash
# Issue 12, the speed goals in one benchmark run (run under flock /tmp/heavy.lock).
# Snapshot of branch issue-12 taken when the lock is acquired, so worktree edits cannot leak in.
set -u
rm -rf /tmp/i12e-bench; mkdir -p /tmp/i12e-bench
git -C /work/wt/i12 archive issue-12 | tar -x -C /tmp/i12e-bench
cd /tmp/i12e-bench; export PYTHONPATH=/tmp/i12e-bench
out=/work/wt/i12/results/bench-solver/issue12-speed3
rm -rf "$out"; mkdir -p "$out"
git -C /work/wt/i12 rev-parse issue-12 > "$out/commit.txt"
export OMP_NUM_THREADS=1
/work/wt/i12/.venv/bin/python -m cnmpc_node.native > "$out/native.txt" 2>&1
{ date -u; uptime; nproc; lscpu | grep -E "Model name|MHz" ; } > "$out/load-before.txt"
/work/wt/i12/.venv/bin/fleet bench solver --scenario cnmpc_node/scenarios/*.yaml --horizon 20 \
  --solvers sqp-corridor,ipopt-warm,ipopt,panoc \
  --max-agents ipopt=7 --max-agents ipopt-warm=10 --max-agents panoc=10 \
  --time-budget 2 --late-safe --out "$out/scenarios" > "$out/scenarios.txt" 2>&1
{ date -u; uptime; } > "$out/load-middle.txt"
/work/wt/i12/.venv/bin/fleet bench solver --agents 1,2,4,7,10,14,21 --horizon 20,40 --solvers sqp-corridor \
  --steps 40 --out "$out/scale" > "$out/scale.txt" 2>&1
/work/wt/i12/.venv/bin/fleet calibrate --from-bench "$out/scale/bench-solver.json" --out "$out/calibrate" > "$out/calibrate.txt" 2>&1
{ date -u; uptime; } > "$out/load-after.txt"
