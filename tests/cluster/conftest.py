"""Session fixture for tests marked ``cluster``: a real local control plane with fake kwok nodes.

A cluster already running in the state dir is reused and left running. One the
fixture started is torn down at the end of the session unless
CNMPC_FLEET_KEEP_CLUSTER=1. The fixture never builds: the binaries are a setup
step (`make build-control-plane`, part of `make test`), since a cold build takes
longer than any test timeout.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from operator_support import new_namespace

from local_cluster import local
from local_cluster.handle import KubeCluster

ROOT = Path(__file__).resolve().parents[2]


def _show(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


@pytest.fixture(scope="session")
def kube_cluster(pytestconfig: pytest.Config) -> Iterator[KubeCluster]:
    """Bring the local cluster up (or reuse a running one) for the whole test session.

    Output capture is suspended while it starts, so a first (cold) build shows
    its progress lines instead of minutes of silence.
    """
    check = subprocess.run(
        ["bash", str(local.LOCAL_CLUSTER_DIR / "build.sh"), "--check"],
        capture_output=True,
        text=True,
        check=False,
    )
    if check.returncode != 0:
        pytest.fail(check.stderr.strip() or "control-plane binaries missing", pytrace=False)
    capture = pytestconfig.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled():
        info = local.up(progress=_show)
    yield KubeCluster(info)
    if info.started and os.environ.get("CNMPC_FLEET_KEEP_CLUSTER") != "1":
        local.down(info.state_dir, progress=lambda line: None)


@pytest.fixture
def namespace(kube_cluster: KubeCluster) -> Iterator[str]:
    """A fresh namespace with the Fleet CRD established; deleted afterwards.

    Modules that need another shape of namespace define their own fixture of this name.
    """
    kube_cluster.kubectl("apply", "-f", str(ROOT / "deploy/crds"))
    kube_cluster.wait_established()
    name = new_namespace(kube_cluster)
    yield name
    kube_cluster.kubectl("delete", "namespace", name, "--wait=false", check=False)
