"""Load the per-fleet link key from a file or the environment, refusing weak keys.

A key is refused, with one line saying why, when it is shorter than 32 bytes, when it has
fewer than 16 distinct byte values (16 zero bytes, ``passwordpassword``: a random 32-byte key
has about 30), or when it comes from a file that group or others may read or write.

This is the one module of the wire package that touches the outside world (a file and the
environment); it returns plain bytes for the pure codec.
"""

from __future__ import annotations

import os
import stat
import string
from collections.abc import Mapping
from pathlib import Path

from udp_proxy.wire.frames import MIN_KEY_BYTES

ENV_KEY = "FLEET_LINK_KEY"
"""Environment variable holding the key as hexadecimal text."""

ENV_KEY_FILE = "FLEET_LINK_KEY_FILE"
"""Environment variable naming a file that holds the key."""

MIN_DISTINCT_BYTES = 16
"""Fewest distinct byte values a key may have; a random 32-byte key has 30 on average and
fewer than 16 with a probability below 10^-12."""

_HEX_DIGITS = frozenset(string.hexdigits)
_NOT_OWNER = stat.S_IRWXG | stat.S_IRWXO


class LinkKeyError(ValueError):
    """The link key is missing, unreadable, not hexadecimal where it must be, or weak."""


def load_key(
    path: str | Path | None = None,
    environ: Mapping[str, str] | None = None,
    *,
    env_key: str = ENV_KEY,
    env_file: str = ENV_KEY_FILE,
    flag: str = "--key",
    what: str = "link key",
) -> bytes:
    """Return the link key from ``path``, else $FLEET_LINK_KEY_FILE, else $FLEET_LINK_KEY.

    A key file holds either hexadecimal text (``openssl rand -hex 32 > key``) or raw bytes
    (``head -c 32 /dev/urandom > key``); it is read as hex when its stripped content is an
    even number of hex digits. The variable FLEET_LINK_KEY must be hex. ``env_key``,
    ``env_file`` and ``flag`` name another key's sources (the command key's).
    """
    env = os.environ if environ is None else environ
    if path is not None:
        return _key_from_file(Path(path), source=str(path))
    if env.get(env_file):
        file_name = env[env_file]
        return _key_from_file(Path(file_name), source=f"{env_file}={file_name}")
    if env.get(env_key):
        return check_key(_from_hex(env[env_key].strip(), env_key), env_key)
    raise LinkKeyError(
        f"no {what}: pass {flag} FILE, or set {env_file} to a key file, or {env_key} to "
        f"at least {MIN_KEY_BYTES} bytes of hex (e.g. `openssl rand -hex 32`)"
    )


def load_optional_key(
    path: str | Path | None,
    environ: Mapping[str, str] | None,
    env_key: str,
    env_file: str,
) -> bytes | None:
    """Return a key from ``path``, else $``env_file``, else hex in $``env_key``, or None
    when none is configured; a configured key gets every check of the link key."""
    env = os.environ if environ is None else environ
    if path is None and not env.get(env_file) and not env.get(env_key):
        return None
    return load_key(path, env, env_key=env_key, env_file=env_file, what="command key")


def check_key(key: bytes, source: str) -> bytes:
    """Return ``key`` if it is long and varied enough, else raise naming ``source`` and why."""
    if len(key) < MIN_KEY_BYTES:
        raise LinkKeyError(
            f"{source}: link key is {len(key)} bytes; at least {MIN_KEY_BYTES} are required "
            f"(e.g. `openssl rand -hex 32`)"
        )
    distinct = len(set(key))
    if distinct < MIN_DISTINCT_BYTES:
        raise LinkKeyError(
            f"{source}: link key has only {distinct} distinct byte values; at least "
            f"{MIN_DISTINCT_BYTES} are required, so it is not random (e.g. `openssl rand -hex 32`)"
        )
    return key


def _key_from_file(path: Path, source: str) -> bytes:
    try:
        mode = path.stat().st_mode
        raw = path.read_bytes()
    except OSError as error:
        raise LinkKeyError(f"{source}: cannot read the link key: {error.strerror}") from error
    if mode & _NOT_OWNER:
        raise LinkKeyError(
            f"{source}: the key file is open to group or others (mode "
            f"{stat.S_IMODE(mode):04o}); `chmod 600` it, or pass the key in ${ENV_KEY}"
        )
    text = raw.strip()
    if text and len(text) % 2 == 0 and all(chr(byte) in _HEX_DIGITS for byte in text):
        return check_key(bytes.fromhex(text.decode("ascii")), source)
    return check_key(raw, source)


def _from_hex(text: str, source: str) -> bytes:
    try:
        return bytes.fromhex(text)
    except ValueError as error:
        raise LinkKeyError(f"{source}: the link key is not hexadecimal ({error})") from error
