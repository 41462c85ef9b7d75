"""Certificates, keys and kubeconfigs for the local control plane.

Uses the ``openssl`` command line (part of every Debian image) so the package
needs no crypto library. Every certificate is signed by one throw-away CA that
lives in the cluster state directory and disappears with ``down``.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import dataclass
from pathlib import Path

CERT_DAYS = 3650
KEY_BITS = 2048


@dataclass(frozen=True)
class ClientIdentity:
    """A client certificate identity: file stem, common name (user) and groups."""

    name: str
    user: str
    groups: tuple[str, ...] = ()


ADMIN = ClientIdentity("admin", "kubernetes-admin", ("system:masters",))
CONTROLLER_MANAGER = ClientIdentity("kube-controller-manager", "system:kube-controller-manager")
SCHEDULER = ClientIdentity("kube-scheduler", "system:kube-scheduler")
KUBELET = ClientIdentity("kubelet", "system:node:real-worker", ("system:nodes",))
"""The real node's kubelet (the Node authorizer grants it its own node and pods)."""
APISERVER_KUBELET_CLIENT = ClientIdentity("apiserver-kubelet-client", "kube-apiserver")
"""What the apiserver presents to the kubelet for logs, exec and port-forward."""
CLIENT_IDENTITIES = (ADMIN, CONTROLLER_MANAGER, SCHEDULER, KUBELET, APISERVER_KUBELET_CLIENT)
FRONT_PROXY_CLIENT = "front-proxy-client"

APISERVER_DNS_NAMES = (
    "localhost",
    "kubernetes",
    "kubernetes.default",
    "kubernetes.default.svc",
    "kubernetes.default.svc.cluster.local",
)


def _openssl(*args: str) -> None:
    subprocess.run(["openssl", *args], check=True, capture_output=True, text=True)


def _subject(common_name: str, groups: tuple[str, ...] = ()) -> str:
    return "".join(f"/O={group}" for group in groups) + f"/CN={common_name}"


def _new_key(path: Path) -> None:
    _openssl(
        "genpkey", "-algorithm", "RSA", "-pkeyopt", f"rsa_keygen_bits:{KEY_BITS}", "-out", str(path)
    )
    path.chmod(0o600)


def _create_ca(pki: Path, name: str, common_name: str) -> None:
    _new_key(pki / f"{name}.key")
    _openssl(
        "req",
        "-x509",
        "-new",
        "-key",
        str(pki / f"{name}.key"),
        "-out",
        str(pki / f"{name}.crt"),
        "-days",
        str(CERT_DAYS),
        "-subj",
        _subject(common_name),
        "-addext",
        "basicConstraints=critical,CA:TRUE",
        "-addext",
        "keyUsage=critical,keyCertSign,cRLSign,digitalSignature",
    )


def _sign(pki: Path, name: str, subject: str, extensions: str, ca: str = "ca") -> None:
    """Create ``name.key`` and a ``name.crt`` signed by CA ``ca`` with these x509v3 extensions."""
    key, csr, ext = pki / f"{name}.key", pki / f"{name}.csr", pki / f"{name}.ext"
    _new_key(key)
    _openssl("req", "-new", "-key", str(key), "-subj", subject, "-out", str(csr))
    ext.write_text(extensions)
    _openssl(
        "x509",
        "-req",
        "-in",
        str(csr),
        "-CA",
        str(pki / f"{ca}.crt"),
        "-CAkey",
        str(pki / f"{ca}.key"),
        "-CAcreateserial",
        "-days",
        str(CERT_DAYS),
        "-extfile",
        str(ext),
        "-out",
        str(pki / f"{name}.crt"),
    )
    csr.unlink()
    ext.unlink()


def _leaf_extensions(usage: str, alt_names: str = "") -> str:
    lines = [
        "basicConstraints=critical,CA:FALSE",
        "keyUsage=critical,digitalSignature,keyEncipherment",
        f"extendedKeyUsage={usage}",
    ]
    if alt_names:
        lines.append(f"subjectAltName={alt_names}")
    return "\n".join(lines) + "\n"


def _apiserver_alt_names(ips: tuple[str, ...]) -> str:
    names = [f"DNS:{name}" for name in APISERVER_DNS_NAMES]
    return ",".join([*names, "IP:127.0.0.1", *(f"IP:{ip}" for ip in ips)])


def _create_service_account_keys(pki: Path) -> None:
    """The key pair that signs (private) and verifies (public) ServiceAccount tokens."""
    _new_key(pki / "sa.key")
    _openssl("pkey", "-in", str(pki / "sa.key"), "-pubout", "-out", str(pki / "sa.pub"))


def _create_front_proxy(pki: Path) -> None:
    """The request-header CA and the client cert the apiserver uses towards aggregated APIs.

    Without ``--requestheader-client-ca-file`` the controller-manager and the
    scheduler log an error about the missing CA bundle every few seconds.
    """
    _create_ca(pki, "front-proxy-ca", "cnmpc-fleet-front-proxy-ca")
    _sign(
        pki,
        FRONT_PROXY_CLIENT,
        _subject(FRONT_PROXY_CLIENT),
        _leaf_extensions("clientAuth"),
        ca="front-proxy-ca",
    )


def create_pki(pki: Path, service_ip: str, node_ip: str) -> None:
    """Write CAs, serving and client certs and the ServiceAccount key pair to ``pki``.

    The apiserver's certificate is valid for 127.0.0.1, the ``kubernetes`` Service address
    (in-cluster clients) and the node address (host-network pods that dial the node).
    """
    pki.mkdir(parents=True, exist_ok=True)
    pki.chmod(0o700)
    _create_ca(pki, "ca", "cnmpc-fleet-local-ca")
    _sign(
        pki,
        "apiserver",
        _subject("kube-apiserver"),
        _leaf_extensions("serverAuth", _apiserver_alt_names((service_ip, node_ip))),
    )
    for identity in CLIENT_IDENTITIES:
        _sign(
            pki,
            identity.name,
            _subject(identity.user, identity.groups),
            _leaf_extensions("clientAuth"),
        )
    _create_front_proxy(pki)
    _create_service_account_keys(pki)


def write_kubeconfig(path: Path, server: str, pki: Path, identity: ClientIdentity) -> None:
    """Write a kubeconfig that authenticates as ``identity`` with its client certificate.

    Strings are JSON-quoted, which is valid YAML, so no YAML library is needed.
    """
    q = json.dumps
    text = f"""apiVersion: v1
kind: Config
clusters:
- name: cnmpc-fleet-local
  cluster:
    server: {q(server)}
    certificate-authority: {q(str(pki / "ca.crt"))}
users:
- name: {q(identity.user)}
  user:
    client-certificate: {q(str(pki / f"{identity.name}.crt"))}
    client-key: {q(str(pki / f"{identity.name}.key"))}
contexts:
- name: cnmpc-fleet-local
  context:
    cluster: cnmpc-fleet-local
    user: {q(identity.user)}
    namespace: default
current-context: cnmpc-fleet-local
"""
    path.write_text(text)
    path.chmod(0o600)
