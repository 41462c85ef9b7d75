"""Load the Kubernetes client configuration, or fail with one line and exit 2."""

from __future__ import annotations

from cnmpc_fleet.cli_support.errors import fail


def load_or_fail(prog: str) -> None:
    """Use the in-cluster config in a pod, else ``KUBECONFIG`` / ``~/.kube/config``.

    A missing or unreadable kubeconfig is a usage error of the command, not a crash: the
    message says where it looked and how to point it at a cluster.
    """
    from kubernetes import config

    try:
        config.load_incluster_config()  # type: ignore[no-untyped-call]
        return
    except config.ConfigException:
        pass
    try:
        config.load_kube_config()  # type: ignore[no-untyped-call]
    except (config.ConfigException, OSError, ValueError) as error:
        fail(
            prog,
            f"no usable Kubernetes configuration (not in a pod, and KUBECONFIG or "
            f'~/.kube/config: {error}); set KUBECONFIG, e.g. eval "$(fleet cluster env)"',
        )
