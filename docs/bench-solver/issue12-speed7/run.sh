#!/bin/bash
# Issue 12, seventh session, second run: all 24 files with sqp-corridor, ipopt-warm (7 agents),
# ipopt (7), PANOC (7 and 10) and sqp-corridor late-safe, --repeats 5 flown in rounds (every
# file and solver once per round). Run under flock /tmp/heavy.lock, nice 0, nothing else
# running. ipopt-warm at 10 agents is left out (three of its files hit the 2 s cap at every
# step, 20 minutes; its arrivals, deterministic in lockstep, are in issue12-speed6).
set -u
snap=/tmp/i12s7-bench
rm -rf "$snap"; mkdir -p "$snap"
git -C /work/main archive HEAD | tar -x -C "$snap"
cd "$snap"; export PYTHONPATH="$snap"
out=/work/wt/rl/results/bench-solver/issue12-speed7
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
  --max-agents ipopt=7 --max-agents ipopt-warm=7 --max-agents panoc=10 \
  --time-budget 2 --late-safe --repeats 5 --out "$out/scenarios" > "$out/scenarios.txt" 2>&1
{ date -u; uptime; } > "$out/load-after.txt"
