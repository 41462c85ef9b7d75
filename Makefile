# The two commands a newcomer needs:
#   make demo   - set everything up and run the main job
#   make test   - set everything up and run every check and test (what CI runs)
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export PATH := /usr/local/go/bin:$(PATH)
export OMP_NUM_THREADS ?= 1

# The pure core, type-checked strictly.
MYPY_PATHS := cnmpc_fleet/spec cnmpc_fleet/ros cnmpc_fleet/bench fleet_app/demo fleet_app/experiment cnmpc_node \
	udp_proxy sim mission_planner \
	$(addprefix operator/fleet_operator/,partition.py resources.py plan.py desired.py ports.py adaptive.py adaptive_views.py \
	  diff.py generations.py capacity.py status.py reconcile.py events.py metrics.py) \
	cnmpc_fleet/contracts.py cnmpc_fleet/cli_support/argtypes.py cnmpc_fleet/cli_support/kubeconfig.py

.PHONY: deploy setup venv build build-ros-msgs build-host build-control-plane build-image cluster-setup \
	build-quickstart-check build-panoc-check build-native build-daqp \
	image demo experiment test lint unit crd clean

# Every slow build is an explicit setup step with progress lines, run before pytest and never
# inside a test's timeout; each is a no-op in seconds once built, and each runs under a lock
# (flock), so two runs at once wait for each other instead of building twice. `make build`
# runs them all; `make test` runs `make build` first.
SLOW_BUILDS := build-ros-msgs build-host build-control-plane build-image build-quickstart-check \
	build-panoc-check build-native build-daqp

# The venv with the ROS 2 interface package and the compiled solver rollouts: enough for
# `make demo` and most tests.
setup: venv build-ros-msgs build-native build-daqp

# The venv (pip, re-run when pyproject.toml changes).
venv: $(STAMP)

build: $(SLOW_BUILDS)

# The ROS 2 interface package cnmpc_fleet_msgs, built from the ROS wheels with cmake into the
# venv (cnmpc_fleet/ros/build_msgs.py; about a minute cold, under a second cached).
build-ros-msgs: venv
	@echo "[build] ROS 2 interface package cnmpc_fleet_msgs into $(VENV)"
	flock $(VENV)/.build-ros-msgs.lock $(BIN)/python -m cnmpc_fleet.ros.build_msgs --prefix $(VENV)

# The local Kubernetes control plane from Go modules (deploy/local-cluster/build.sh; 7-14 min
# cold on 2 cores, seconds cached; it takes its own lock and prints a line per binary).
build-control-plane: venv
	@echo "[build] local Kubernetes control plane (etcd, kube-*, kubectl, kwok, helm, kubelet, pause)"
	bash deploy/local-cluster/build.sh >/dev/null

# The Debian packages of the real node and the image build (containerd, runc, CNI plugins,
# buildah, debootstrap; deploy/local-cluster/setup-host.sh installs what is missing as root,
# else prints the one apt-get line to run).
build-host:
	bash deploy/local-cluster/setup-host.sh

# The container image without Docker (fleet image build: debootstrap base + buildah; ~11 min
# cold, about a minute after a source change, a second cached; progress lines, a lock).
build-image: venv build-host
	@echo "[build] container image (fleet image build)"
	$(BIN)/fleet image build --no-import >/dev/null

# The checker of deploy/quickstart/kind.yaml against kind's Go types (seconds; a test runs it).
build-quickstart-check:
	bash deploy/quickstart/build-check.sh >/dev/null

# The small PANOC problem the suite solves (2 agents, N = 8; cargo with crates from crates.io,
# about 2 min cold, cached in ~/.cache/cnmpc-fleet/panoc; one line and no build without cargo).
build-panoc-check: venv
	$(BIN)/python -m cnmpc_node.panoc_prebuild

# sqp-corridor's rollouts and its per-iteration kernel (cnmpc_node/condense.c) as C compiled by
# gcc (cnmpc_node/native.py; about 15 s cold, cached in ~/.cache/cnmpc-fleet/native; without gcc
# one line, and the solver runs them in CasADi's VM and numpy).
build-native: venv
	$(BIN)/python -m cnmpc_node.native

# DAQP rebuilt from its sdist for AVX2/FMA (cnmpc_node/daqp_build.py; about a minute once, then
# a no-op): sqp-corridor's QPs take about 0.6 of the PyPI wheel's time. Without AVX2 or a C
# compiler the wheel stays.
build-daqp: venv
	flock $(VENV)/.build-daqp.lock $(BIN)/python -m cnmpc_node.daqp_build

# The local cluster's real node needs both (and `make image` is the image alone).
cluster-setup: build-host build-control-plane
image: build-image

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip setuptools wheel
	$(BIN)/pip install --quiet -e '.[dev,ros-build]'
	touch $(STAMP)

demo: setup
	$(BIN)/fleet demo --out results/demo

# The paper's experiment (root): the swarm in its own network namespace over an emulated
# cloud link, Fig. 5-8 and the checks in results/experiment/.
experiment: setup
	$(BIN)/fleet experiment --out results/experiment

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy $(MYPY_PATHS)
	$(BIN)/yamllint deploy charts cnmpc_fleet tests

test: lint build
	$(BIN)/pytest

unit: setup
	$(BIN)/pytest tests/unit

# The CRD and the chart's generated files (values.schema.json, crds/) from the spec model.
crd: setup
	$(BIN)/fleet crd --write deploy/crds/fleets.cnmpc.io.yaml --chart charts/cnmpc-fleet

# deploy/ rendered from the chart with its defaults (helm from the control-plane build).
deploy: crd build-control-plane
	$(BIN)/python -m cnmpc_fleet.spec.manifests \
	  --helm "$$(bash deploy/local-cluster/build.sh --check)/helm"

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis
