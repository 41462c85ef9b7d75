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
MYPY_PATHS := cnmpc_fleet/spec cnmpc_fleet/ros cnmpc_fleet/bench cnmpc_fleet/demo cnmpc_fleet/experiment cnmpc_node \
	udp_proxy sim mission_planner \
	$(addprefix operator/fleet_operator/,partition.py resources.py plan.py desired.py ports.py \
	  diff.py generations.py capacity.py status.py reconcile.py events.py metrics.py) \
	cnmpc_fleet/contracts.py cnmpc_fleet/cli/argtypes.py cnmpc_fleet/cli/kubeconfig.py

.PHONY: setup cluster-setup image demo test lint unit crd clean

# The venv (pip, re-run when pyproject.toml changes), then the ROS 2 interface package
# cnmpc_fleet_msgs built from the ROS wheels with cmake into the venv: a no-op in well under a
# second while its inputs are unchanged (cnmpc_fleet/ros/build_msgs.py).
setup: $(STAMP)
	$(BIN)/python -m cnmpc_fleet.ros.build_msgs --prefix $(VENV)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip setuptools wheel
	$(BIN)/pip install --quiet -e '.[dev,ros-build]'
	touch $(STAMP)

# The local cluster's cold paths, each with progress lines, never inside a test's timeout:
# Debian packages (containerd, runc, CNI plugins, buildah, debootstrap), the Kubernetes
# binaries and kubelet from Go modules, and the image (debootstrap base + buildah).
cluster-setup: setup
	bash deploy/local-cluster/setup-host.sh
	bash deploy/local-cluster/build.sh > /dev/null

image: cluster-setup
	$(BIN)/fleet image build --no-import > /dev/null

demo: setup
	$(BIN)/fleet demo --out results/demo

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy $(MYPY_PATHS)
	$(BIN)/yamllint deploy charts cnmpc_fleet tests

test: lint image
	$(BIN)/pytest

unit: setup
	$(BIN)/pytest tests/unit

crd: setup
	$(BIN)/fleet crd --write deploy/crds/fleets.cnmpc.io.yaml --chart charts/cnmpc-fleet

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache .hypothesis
