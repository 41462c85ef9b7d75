"""A handle on a running local cluster: kubectl with its admin kubeconfig (tests, scripts)."""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from local_cluster.local import ClusterInfo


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

    def kubectl_json(self, *args: str) -> Any:
        """``kubectl ... -o json`` parsed."""
        return json.loads(self.kubectl(*args, "-o", "json").stdout)
