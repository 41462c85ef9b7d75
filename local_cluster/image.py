"""`fleet image build`: the project's Dockerfile built into an image with no Docker engine.

1. The base: a Debian bookworm minbase made with ``debootstrap`` and imported into
   buildah's store under the name the Dockerfile's ``FROM`` uses, so the same Dockerfile
   builds here and with ``docker build .`` elsewhere (where the real image is pulled).
2. ``buildah bud`` builds the Dockerfile (layer cache on, host network for apt and pip).
3. ``buildah push`` writes a ``docker save`` archive, named like the Fleet's default image.
4. The archive is imported into the local cluster's containerd when that cluster runs.

Everything is cached under ``$CNMPC_FLEET_CACHE/image`` by a content hash of the inputs
(Dockerfile, .dockerignore, every file of the build context): a second build of unchanged
sources only imports. One build at a time per cache (a lock file).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import re
import shutil
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from cnmpc_fleet.spec.model import FleetSpec

Progress = Callable[[str], None]

REPO_ROOT = Path(__file__).resolve().parents[1]
DEBIAN_MIRROR = "http://deb.debian.org/debian"
SUITE = "bookworm"
BUILDER_VERSION = "1"
"""Bump to invalidate every cached image when this builder changes how it builds."""
TOOLS = {"buildah": "buildah", "debootstrap": "debootstrap"}
APT_LINE = "apt-get install -y buildah debootstrap"
DEBIAN_SOURCES = f"""Types: deb
URIs: {DEBIAN_MIRROR}
Suites: {SUITE} {SUITE}-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg

Types: deb
URIs: http://deb.debian.org/debian-security
Suites: {SUITE}-security
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
"""
"""The apt sources of the official debian:bookworm-slim image."""


class ImageError(RuntimeError):
    """The image could not be built; the message says why (or what to install)."""


def cache_dir() -> Path:
    root = os.environ.get("CNMPC_FLEET_CACHE") or str(Path.home() / ".cache/cnmpc-fleet")
    return Path(root) / "image"


def image_reference(image: str = FleetSpec().image) -> str:
    """The fully qualified name containerd gives a short Docker name (``docker.io/library/``)."""
    first = image.split("/", 1)[0]
    if "/" not in image:
        return f"docker.io/library/{image}"
    if "." in first or ":" in first or first == "localhost":
        return image
    return f"docker.io/{image}"


def from_image(dockerfile: Path) -> str:
    """The first stage's ``FROM`` image of the Dockerfile (the name the base is imported as)."""
    for line in dockerfile.read_text().splitlines():
        match = re.match(r"\s*FROM\s+(\S+)", line, re.IGNORECASE)
        if match:
            return match.group(1)
    raise ImageError(f"{dockerfile} has no FROM line")


# --- the content hash --------------------------------------------------------------


def _pattern_regex(pattern: str) -> re.Pattern[str]:
    """A .dockerignore pattern as a regex over slash-separated paths (``**``, ``*``, ``?``).

    A pattern that matches a directory matches everything under it, as in Docker.
    """
    body = pattern.strip("/")
    out, i = "", 0
    while i < len(body):
        if body.startswith("**/", i):
            out, i = out + "(?:.*/)?", i + 3
        elif body.startswith("**", i):
            out, i = out + ".*", i + 2
        elif body[i] == "*":
            out, i = out + "[^/]*", i + 1
        elif body[i] == "?":
            out, i = out + "[^/]", i + 1
        else:
            out, i = out + re.escape(body[i]), i + 1
    return re.compile(f"^{out}(?:/.*)?$")


def dockerignore_filter(dockerignore: Path) -> Callable[[str], bool]:
    """A predicate: True when a context path survives the .dockerignore (last match wins)."""
    rules: list[tuple[bool, re.Pattern[str]]] = []
    if dockerignore.exists():
        for raw in dockerignore.read_text().splitlines():
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            negate = line.startswith("!")
            rules.append((negate, _pattern_regex(line.removeprefix("!"))))

    def keep(path: str) -> bool:
        included = True
        for negate, regex in rules:
            if regex.match(path):
                included = negate
        return included

    return keep


def context_files(root: Path) -> list[str]:
    """The build context's files (git's view when it is a checkout), after .dockerignore."""
    listed = subprocess.run(
        ["git", "-C", str(root), "ls-files", "-co", "--exclude-standard", "-z"],
        capture_output=True,
        check=False,
    )
    if listed.returncode == 0:
        names = [name for name in listed.stdout.decode().split("\0") if name]
    else:
        names = [str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()]
    keep = dockerignore_filter(root / ".dockerignore")
    return sorted(name for name in names if keep(name) and (root / name).is_file())


def content_hash(root: Path) -> str:
    """sha256 of the Dockerfile, the .dockerignore and every context file (path, mode, bytes)."""
    digest = hashlib.sha256(f"builder {BUILDER_VERSION}\n".encode())
    for name in ["Dockerfile", ".dockerignore", *context_files(root)]:
        path = root / name
        if not path.exists():
            continue
        digest.update(f"{name}\0{path.stat().st_mode & 0o111:o}\0".encode())
        digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


# --- running the tools ---------------------------------------------------------------


@dataclass(frozen=True)
class Builder:
    """buildah with its own store under the cache, and the progress sink."""

    cache: Path
    progress: Progress
    started: float

    def say(self, message: str) -> None:
        self.progress(f"[image] {message} ({time.monotonic() - self.started:.0f}s)")

    def buildah(self, *args: str) -> list[str]:
        """A buildah command in a private mount namespace: its mounts never reach the host's."""
        return [
            "unshare",
            "--mount",
            "--propagation=private",
            "buildah",
            f"--root={self.cache / 'storage'}",
            f"--runroot={self.cache / 'run'}",
            "--storage-driver=overlay",
            *args,
        ]

    def run(self, argv: list[str], what: str, show: Callable[[str], bool] | None = None) -> str:
        """Run ``argv``, logging to build.log; forward lines ``show`` accepts as progress."""
        log = self.cache / "build.log"
        lines: list[str] = []
        with open(log, "a") as out:
            out.write(f"$ {' '.join(argv)}\n")
            proc = subprocess.Popen(
                argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
            )
            assert proc.stdout is not None
            for line in proc.stdout:
                out.write(line)
                lines.append(line.rstrip("\n"))
                if show is not None and show(line):
                    self.say(line.strip()[:160])
        if proc.wait() != 0:
            tail = "\n".join(lines[-15:])
            raise ImageError(f"{what} failed (exit {proc.returncode}; full log {log}):\n{tail}")
        return "\n".join(lines)


def check_tools() -> None:
    """Raise one clear line naming the apt command when buildah or debootstrap is missing."""
    missing = [package for package, binary in TOOLS.items() if shutil.which(binary) is None]
    if missing:
        raise ImageError(
            f"`fleet image build` needs {', '.join(missing)}: run `{APT_LINE}` "
            "(or `make cluster-setup`)"
        )


@contextlib.contextmanager
def _locked(cache: Path) -> Iterator[None]:
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


# --- the steps -------------------------------------------------------------------------


def _base_key() -> str:
    version = subprocess.run(
        ["debootstrap", "--version"], capture_output=True, text=True, check=False
    ).stdout.strip()
    return hashlib.sha256(f"{SUITE} minbase {version} {DEBIAN_SOURCES}".encode()).hexdigest()[:16]


def _debootstrap(builder: Builder, key: str) -> Path:
    """The minbase root filesystem (cached: a stamp file holds the key it was made for)."""
    rootfs = builder.cache / f"{SUITE}-minbase"
    stamp = rootfs.with_suffix(".done")
    if rootfs.is_dir() and stamp.exists() and stamp.read_text() == key:
        builder.say(f"debootstrap {SUITE} minbase: cached in {rootfs}")
        return rootfs
    shutil.rmtree(rootfs, ignore_errors=True)
    tmp = rootfs.with_suffix(".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    builder.say(f"debootstrap --variant=minbase {SUITE} (a few minutes)")
    builder.run(
        ["debootstrap", "--variant=minbase", SUITE, str(tmp), DEBIAN_MIRROR],
        "debootstrap",
        show=lambda line: line.startswith("I: ") and not line.startswith("I: Retrieving"),
    )
    tmp.rename(rootfs)
    stamp.write_text(key)
    return rootfs


def _has_image(builder: Builder, name: str, label: str | None = None) -> bool:
    result = subprocess.run(
        builder.buildah("inspect", "--type=image", "--format={{.Docker.Config.Labels}}", name),
        capture_output=True,
        text=True,
        check=False,
    )
    return result.returncode == 0 and (label is None or label in result.stdout)


def _import_base(builder: Builder, name: str) -> None:
    """Import the debootstrap rootfs into buildah's store under the Dockerfile's FROM name."""
    key = _base_key()
    label = f"cnmpc-fleet.base:{key}"
    if _has_image(builder, name, label):
        builder.say(f"base {name}: cached (debootstrap {SUITE} minbase {key})")
        return
    rootfs = _debootstrap(builder, key)
    sources = rootfs / "etc/apt/sources.list.d/debian.sources"
    sources.write_text(DEBIAN_SOURCES)
    (rootfs / "etc/apt/sources.list").unlink(missing_ok=True)
    for cached in (rootfs / "var/cache/apt/archives").glob("*.deb"):
        cached.unlink()
    tarball = builder.cache / f"{SUITE}-minbase.tar"
    builder.say(f"packing the root filesystem into {tarball.name}")
    builder.run(
        ["tar", "--numeric-owner", "--xattrs", "-C", str(rootfs), "-cf", str(tarball), "."],
        "tar",
    )
    container = builder.run(builder.buildah("from", "scratch"), "buildah from").splitlines()[-1]
    try:
        builder.run(builder.buildah("add", container, str(tarball), "/"), "buildah add")
        builder.run(
            builder.buildah(
                "config",
                "--env=PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
                "--cmd=bash",
                f"--label=cnmpc-fleet.base={key}",
                container,
            ),
            "buildah config",
        )
        builder.run(builder.buildah("commit", "--rm", container, name), "buildah commit")
    except ImageError:
        subprocess.run(builder.buildah("rm", container), capture_output=True, check=False)
        raise
    tarball.unlink()
    builder.say(f"base imported as {name}")


HOST_CA_IN_BUILD = "/run/cnmpc-fleet-host-ca.crt"


def host_trust_volumes(cache: Path) -> list[str]:
    """``--volume`` flags that let pip in the build trust what the host trusts.

    A host behind a TLS-inspecting proxy adds its CA to the system bundle and points pip at
    it; the build's RUN steps see that bundle (read-only, at build time only, never in a
    layer) through a pip config naming it. Nothing is mounted when the host has no bundle.
    """
    bundle = Path(
        os.environ.get("PIP_CERT")
        or os.environ.get("SSL_CERT_FILE")
        or "/etc/ssl/certs/ca-certificates.crt"
    )
    if not bundle.is_file():
        return []
    config = cache / "pip-host-ca.conf"
    config.write_text(f"[global]\ncert = {HOST_CA_IN_BUILD}\n")
    return [
        f"--volume={bundle.resolve()}:{HOST_CA_IN_BUILD}:ro",
        f"--volume={config}:/etc/pip.conf:ro",
    ]


def _build(builder: Builder, root: Path, tag: str, extras: str) -> None:
    builder.run(
        builder.buildah(
            "bud",
            *host_trust_volumes(builder.cache),
            "--layers",
            "--force-rm",
            "--network=host",
            "--isolation=chroot",
            "--pull=never",
            "--format=docker",
            f"--build-arg=EXTRAS={extras}",
            "-f",
            str(root / "Dockerfile"),
            "-t",
            tag,
            str(root),
        ),
        "buildah bud",
        show=lambda line: (
            re.match(r"(\[\d+/\d+\] )?STEP |COMMIT|Successfully tagged", line) is not None
        ),
    )


@dataclass(frozen=True)
class BuiltImage:
    """The archive of one build, the name it carries, and whether it came from the cache."""

    archive: Path
    reference: str
    key: str
    cached: bool

    @property
    def size_bytes(self) -> int:
        return self.archive.stat().st_size


def build_key(root: Path = REPO_ROOT, extras: str = "") -> str:
    """The cache key of a build: the content hash of the context, and the extras."""
    return hashlib.sha256((content_hash(root) + f"+{extras}").encode()).hexdigest()


def archive_path(key: str, cache: Path | None = None) -> Path:
    return (cache or cache_dir()) / f"cnmpc-fleet-{key[:16]}.tar"


def marker_reference(reference: str, key: str) -> str:
    """The extra tag an import gets, so a node can tell which build of ``reference`` it has."""
    return f"{reference.rsplit(':', 1)[0]}:inputs-{key[:16]}"


KEEP_ARCHIVES = 4
"""Archives kept in the cache (each about 1 GiB): several checkouts share one cache."""


BUILD_REPOSITORY = "localhost/cnmpc-fleet-build"
"""Where each build's image is tagged in buildah's storage (tag: the key's first 16 digits)."""


def _keep_newest(cache: Path, count: int) -> None:
    archives = sorted(cache.glob("cnmpc-fleet-*.tar"), key=lambda p: p.stat().st_mtime)
    for stale in archives[:-count]:
        stale.unlink(missing_ok=True)


def stale_build_tags(listing: str, kept_archives: list[Path]) -> list[str]:
    """The build images whose archive is gone, from ``buildah images`` "name tag" lines.

    Each build leaves about 1-2 GB of layers in buildah's storage; without this, a day of
    rebuilds filled the disk (38 GB) and the kubelet's eviction deleted the node's images.
    """
    kept = {path.stem.removeprefix("cnmpc-fleet-") for path in kept_archives}
    tags = (line.split() for line in listing.splitlines())
    return [
        f"{words[0]}:{words[1]}"
        for words in tags
        if len(words) == 2 and words[0] == BUILD_REPOSITORY and words[1] not in kept
    ]


def _drop_stale_builds(builder: Builder, cache: Path) -> None:
    listing = builder.run(
        builder.buildah("images", "--format", "{{.Name}} {{.Tag}}"), "buildah images"
    )
    stale = stale_build_tags(listing, sorted(cache.glob("cnmpc-fleet-*.tar")))
    if stale:
        builder.run(builder.buildah("rmi", *stale), "buildah rmi")
        builder.say(f"removed {len(stale)} superseded build image(s) from buildah's storage")


def build(
    root: Path = REPO_ROOT,
    *,
    image: str = FleetSpec().image,
    extras: str = "",
    progress: Progress = print,
) -> BuiltImage:
    """Build the Dockerfile in ``root`` into a ``docker save`` archive named ``image``."""
    check_tools()
    cache = cache_dir()
    builder = Builder(cache, progress, time.monotonic())
    with _locked(cache):
        key = build_key(root, extras)
        target = archive_path(key, cache)
        reference = image_reference(image)
        if target.exists():
            builder.say(f"cached: {target} ({target.stat().st_size / 2**20:.0f} MiB)")
            return BuiltImage(target, reference, key, cached=True)
        builder.say(f"building {reference} (inputs {key[:16]})")
        _import_base(builder, from_image(root / "Dockerfile"))
        tag = f"{BUILD_REPOSITORY}:{key[:16]}"
        _build(builder, root, tag, extras)
        tmp = target.with_suffix(".tmp")
        tmp.unlink(missing_ok=True)
        builder.say(f"writing {target.name}")
        builder.run(
            builder.buildah("push", tag, f"docker-archive:{tmp}:{reference}"), "buildah push"
        )
        tmp.rename(target)
        _keep_newest(cache, KEEP_ARCHIVES)
        _drop_stale_builds(builder, cache)
        builder.say(f"built {target} ({target.stat().st_size / 2**20:.0f} MiB)")
        return BuiltImage(target, reference, key, cached=False)
