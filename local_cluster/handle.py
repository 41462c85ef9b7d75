"""A handle on a running local cluster: kubectl with its admin kubeconfig (tests, scripts)."""

from __future__ import annotations

import json
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from local_cluster.local import ClusterInfo

FLEET_CRD = "crd/fleets.cnmpc.io"
NO_CONDITIONS_YET = ".status.conditions accessor error"
"""What ``kubectl wait --for=condition=...`` says at once, instead of waiting, about an object
that has no conditions yet (a CRD just applied): seen on this cluster's kubectl."""


@dataclass(frozen=True)
class KubeCluster:
    """The running cluster's kubeconfig, bin dir and a kubectl runner."""

    info: ClusterInfo

    @property
    def kubeconfig(self) -> Path:
        return self.info.kubeconfig

    @property
    def bin_dir(self) -> Path:
        return self.info.bin_dir

    def kubectl(
        self, *args: str, input: str | None = None, check: bool = True, timeout: float = 60
    ) -> subprocess.CompletedProcess[str]:
        """Run kubectl with the admin kubeconfig; raise on failure unless ``check=False``."""
        return self._run(self.info.kubectl, args, input, check, timeout)

    def helm(
        self, *args: str, check: bool = True, timeout: float = 120
    ) -> subprocess.CompletedProcess[str]:
        """Run helm (built with the control plane) against this cluster."""
        return self._run(self.bin_dir / "helm", args, None, check, timeout)

    def _run(
        self,
        binary: Path,
        args: tuple[str, ...],
        input: str | None,
        check: bool,
        timeout: float,
    ) -> subprocess.CompletedProcess[str]:
        result = subprocess.run(
            [str(binary), f"--kubeconfig={self.kubeconfig}", *args],
            input=input,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
        if check and result.returncode != 0:
            raise AssertionError(
                f"{binary.name} {' '.join(args)} failed ({result.returncode}): {result.stderr}"
            )
        return result

    def wait_established(self, crd: str = FLEET_CRD, timeout: float = 60) -> None:
        """Wait for a CRD's Established condition, asking again while it has no conditions."""
        deadline = time.monotonic() + timeout
        while True:
            left = max(deadline - time.monotonic(), 1.0)
            done = self.kubectl(
                "wait", "--for=condition=established", crd, f"--timeout={left:.0f}s",
                check=False, timeout=left + 30,
            )  # fmt: skip
            if done.returncode == 0:
                return
            if NO_CONDITIONS_YET not in done.stderr or time.monotonic() > deadline:
                raise AssertionError(f"kubectl wait for {crd} established: {done.stderr}")
            time.sleep(0.2)

    def kubectl_json(self, *args: str) -> Any:
        """``kubectl ... -o json`` parsed."""
        return json.loads(self.kubectl(*args, "-o", "json").stdout)
