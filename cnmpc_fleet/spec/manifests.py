"""Render `deploy/` from the Helm chart, so the plain manifests and the chart say everything once.

    python -m cnmpc_fleet.spec.manifests --helm PATH/TO/helm [--out deploy]   (`make deploy`)

`deploy/` is `helm template` of `charts/cnmpc-fleet` with the chart's defaults, for the
release ``demo`` in the namespace ``fleets`` (the README's `helm install demo ... -n fleets`),
with the link and command keys from Secrets you create (``proxy.linkKeySecret=demo-link-key``,
``proxy.createCommandKey=false``: a rendered random key would change on every render) and
the example Fleet. The documents are split into
the files `kubectl apply -f deploy/...` takes; `deploy/adaptive/rbac.yaml` is the
operator's ClusterRole rendered with ``operator.adaptive=true``. A test renders again and
compares, so `deploy/` cannot drift from the chart. The CRD is not rendered here:
`fleet crd` writes the same file into `deploy/crds/` and the chart's `crds/`.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[2]
CHART = ROOT / "charts" / "cnmpc-fleet"
RELEASE = "demo"
NAMESPACE = "fleets"
LINK_KEY_SECRET = f"{RELEASE}-link-key"
COMMAND_KEY_SECRET = f"{RELEASE}-command-key"
"""the operator's name for the Secret of the fleet ``demo`` (``<fleet>-command-key``)"""
VALUES = (
    "--set",
    f"proxy.linkKeySecret={LINK_KEY_SECRET}",
    "--set",
    "proxy.createCommandKey=false",
    "--set",
    "fleet.create=true",
)
ADAPTIVE = ("--set", "operator.adaptive=true")
CLUSTER_SCOPED = {"Namespace", "ClusterRole", "ClusterRoleBinding", "CustomResourceDefinition"}

NOTES = {
    "operator/namespace.yaml": "The namespace of the release (operator, proxy, planner and the "
    "example Fleet); apply it first.",
    "operator/serviceaccount.yaml": "The operator's identity.",
    "operator/rbac.yaml": "Least privilege: exactly what the operator calls (a test checks it "
    "against the apiserver's audit log).",
    "adaptive/rbac.yaml": "Only for `fleet operator --adaptive` (the chart's "
    "operator.adaptive): the operator's ClusterRole with the pods' resize subresource too; "
    "apply it after deploy/operator/ to enable adaptation.",
    "operator/deployment.yaml": "The operator, one pod on the system node. The Fleet CRD must "
    "exist first: `kubectl apply -f deploy/crds/`.",
    "proxy/deployment.yaml": "The UDP proxy of the example Fleet; the link key and the "
    "command key (the controllers sign with it) come from Secrets you create first:\n"
    '  python -c "import secrets; print(secrets.token_hex(32))" > link.key\n'
    f"  kubectl -n {NAMESPACE} create secret generic {LINK_KEY_SECRET} --from-file=link.key\n"
    '  python -c "import secrets; print(secrets.token_hex(32))" > command.key\n'
    f"  kubectl -n {NAMESPACE} create secret generic {COMMAND_KEY_SECRET} "
    "--from-file=command.key",
    "proxy/service.yaml": "The agents reach the proxy on a node's UDP port; replies leave from "
    "the same socket (udp_proxy/README.md).",
    "planner/planner.yaml": "The mission planner of the example Fleet: get and patch on that "
    "Fleet only.",
    "discovery/discovery.yaml": "The Fast DDS discovery server of the example Fleet "
    "(`fleet discovery-server`); every ROS pod of the Fleet sets ROS_DISCOVERY_SERVER to this "
    "Service (docs/architecture.md, DDS discovery in a cluster).",
    "examples/fleet.yaml": "An example Fleet with the model's defaults (`kubectl explain "
    "fleet.spec` describes every field).",
}
"""The header note of each file, after the line that says where it comes from."""


class RenderError(RuntimeError):
    """`helm template` failed; the message has its stderr."""


def target_of(source: str, kind: str) -> str:
    """Return the `deploy/` file of one rendered document (by its template and kind)."""
    template = Path(source).stem
    if template == "fleet":
        return "examples/fleet.yaml"
    if template == "operator":
        if kind == "ServiceAccount":
            return "operator/serviceaccount.yaml"
        if kind == "Deployment":
            return "operator/deployment.yaml"
        return "operator/rbac.yaml"
    if template == "proxy":
        return f"proxy/{kind.lower()}.yaml"
    return f"{template}/{template}.yaml"


def split(rendered: str, namespace: str = NAMESPACE) -> dict[str, list[dict[str, Any]]]:
    """Split `helm template` output into `deploy/` files; namespaced objects get the namespace."""
    files: dict[str, list[dict[str, Any]]] = {}
    for chunk in rendered.split("\n---\n"):
        source = next(
            (line.removeprefix("# Source: ") for line in chunk.splitlines() if "# Source:" in line),
            "",
        )
        document = yaml.safe_load(chunk)
        if not document:
            continue
        if document["kind"] not in CLUSTER_SCOPED:
            document["metadata"] = {"namespace": namespace, **document["metadata"]}
        files.setdefault(target_of(source, document["kind"]), []).append(document)
    return files


def adaptive_role(rendered: str) -> list[dict[str, Any]]:
    """The operator's ClusterRole as rendered with ``operator.adaptive=true``."""
    return [d for d in split(rendered)["operator/rbac.yaml"] if d["kind"] == "ClusterRole"]


def to_text(relative: str, documents: Sequence[dict[str, Any]]) -> str:
    """Render one `deploy/` file: the provenance line, its note, the documents."""
    header = ["# Rendered from charts/cnmpc-fleet by `make deploy`. Do not edit by hand."]
    for paragraph in NOTES.get(relative, "").splitlines():
        lead = paragraph[: len(paragraph) - len(paragraph.lstrip())]
        lines = textwrap.wrap(paragraph.strip(), 96, initial_indent=lead, subsequent_indent=lead)
        header += [f"# {line}" for line in lines]
    body = "---\n".join(
        yaml.safe_dump(document, sort_keys=False, width=100) for document in documents
    )
    return "\n".join(header) + "\n" + body


def namespace_document(namespace: str = NAMESPACE) -> dict[str, Any]:
    """The Namespace the release lives in (Helm does not render it)."""
    return {
        "apiVersion": "v1",
        "kind": "Namespace",
        "metadata": {"name": namespace, "labels": {"app.kubernetes.io/part-of": "cnmpc-fleet"}},
    }


def helm_template(helm: Path, *extra: str) -> str:
    """Run `helm template` of the chart with :data:`VALUES`; raise RenderError on failure."""
    argv = [str(helm), "template", RELEASE, str(CHART), "--namespace", NAMESPACE, *VALUES, *extra]
    done = subprocess.run(argv, capture_output=True, text=True, check=False, timeout=120)
    if done.returncode != 0:
        raise RenderError(f"{' '.join(argv)}: {done.stderr.strip()}")
    return done.stdout


def render(helm: Path) -> dict[str, str]:
    """Return every rendered `deploy/` file's text, by its path relative to `deploy/`."""
    files = split(helm_template(helm))
    files["adaptive/rbac.yaml"] = adaptive_role(helm_template(helm, *ADAPTIVE))
    files["operator/namespace.yaml"] = [namespace_document()]
    return {relative: to_text(relative, docs) for relative, docs in sorted(files.items())}


def main(argv: Sequence[str] | None = None) -> int:
    """Write the rendered files into ``--out`` (default `deploy/`)."""
    parser = argparse.ArgumentParser(prog="python -m cnmpc_fleet.spec.manifests")
    parser.add_argument("--helm", type=Path, required=True, help="the helm binary")
    parser.add_argument("--out", type=Path, default=ROOT / "deploy", help="default: deploy/")
    args = parser.parse_args(argv)
    try:
        files = render(args.helm)
    except (RenderError, OSError) as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        return 2
    for relative, text in files.items():
        path = args.out / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    print(f"wrote {len(files)} files into {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
