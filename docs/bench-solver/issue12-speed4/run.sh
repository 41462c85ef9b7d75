#!/bin/bash
# Issue 12, fourth session: the 7- and 10-agent files again after the REFINE_STAGES change
# (run under flock /tmp/heavy.lock, nice 0). Snapshot of branch issue-12 taken when the lock
# is acquired, so worktree edits cannot leak in. ipopt-warm is left out on the three 10-agent
# files where it hit its 2 s cap at every step in issue12-speed3 (circle, line and opposing
# flows: 200 of 200 solves), to keep the run short.
set -u
rm -rf /tmp/i12f-bench; mkdir -p /tmp/i12f-bench
git -C /work/wt/i12 archive issue-12 | tar -x -C /tmp/i12f-bench
cd /tmp/i12f-bench; export PYTHONPATH=/tmp/i12f-bench
out=/work/wt/i12/results/bench-solver/issue12-speed4
rm -rf "$out"; mkdir -p "$out"
git -C /work/wt/i12 rev-parse issue-12 > "$out/commit.txt"
export OMP_NUM_THREADS=1
S=cnmpc_node/scenarios
{ date -u; uptime; lscpu | grep -E "Model name|MHz" ; } > "$out/load-before.txt"
/work/wt/i12/.venv/bin/fleet bench solver --horizon 20 --solvers sqp-corridor,ipopt-warm,panoc \
  --scenario $S/*-7.yaml $S/close-goals-10.yaml $S/dense-grid-10.yaml $S/layered-swap-10.yaml \
  $S/random-planar-10.yaml $S/stacked-swap-10.yaml \
  --time-budget 2 --out "$out/with-ipopt" > "$out/with-ipopt.txt" 2>&1
{ date -u; uptime; } > "$out/load-middle.txt"
/work/wt/i12/.venv/bin/fleet bench solver --horizon 20 --solvers sqp-corridor,panoc \
  --scenario $S/circle-swap-10.yaml $S/line-swap-10.yaml $S/opposing-flows-10.yaml \
  --time-budget 2 --out "$out/without-ipopt" > "$out/without-ipopt.txt" 2>&1
{ date -u; uptime; } > "$out/load-after.txt"
