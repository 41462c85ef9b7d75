"""kubectl with a local cluster's admin kubeconfig, for the benches and the node's helpers.

Tests use :class:`local_cluster.handle.KubeCluster`, which returns the completed process and
raises AssertionError; this runner returns stdout and raises :class:`KubectlError`."""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from typing import Any

from local_cluster.local import ClusterInfo


class KubectlError(RuntimeError):
    """kubectl exited non-zero; the message holds the arguments and its stderr."""


@dataclass(frozen=True)
class Kubectl:
    info: ClusterInfo
    timeout: float = 60.0

    def __call__(self, *args: str, input: str | None = None) -> str:
        result = subprocess.run(
            [str(self.info.kubectl), f"--kubeconfig={self.info.kubeconfig}", *args],
            input=input,
            capture_output=True,
            text=True,
            timeout=self.timeout,
            check=False,
        )
        if result.returncode != 0:
            raise KubectlError(f"kubectl {' '.join(args)}: {result.stderr.strip()}")
        return result.stdout

    def json(self, *args: str) -> Any:
        """``kubectl ... -o json`` parsed."""
        return json.loads(self(*args, "-o", "json"))
