"""Loading the per-fleet link key and the sender's sequence numbers."""

from __future__ import annotations

import secrets
from pathlib import Path

import pytest

from udp_proxy.wire import LinkKeyError, SequenceCounter, initial_sequence, load_key

HEX_KEY = "00112233445566778899aabbccddeeff102132435465768798a9bacbdcedfe0f"


def private(path: Path) -> Path:
    path.chmod(0o600)
    return path


def test_key_from_hex_environment_variable() -> None:
    assert load_key(environ={"FLEET_LINK_KEY": HEX_KEY}) == bytes.fromhex(HEX_KEY)


def test_key_file_from_environment_holds_hex_text(tmp_path: Path) -> None:
    path = tmp_path / "key"
    path.write_text(HEX_KEY + "\n")
    private(path)
    env = {"FLEET_LINK_KEY_FILE": str(path), "FLEET_LINK_KEY": "00" * 32}
    assert load_key(environ=env) == bytes.fromhex(HEX_KEY), "the file wins over the variable"


def test_explicit_path_wins_and_may_hold_raw_bytes(tmp_path: Path) -> None:
    raw = bytes(range(200, 232))
    path = tmp_path / "raw.key"
    path.write_bytes(raw)
    private(path)
    env = {"FLEET_LINK_KEY": HEX_KEY}
    assert load_key(path, environ=env) == raw


def test_short_key_is_refused_with_its_length_and_the_minimum() -> None:
    with pytest.raises(LinkKeyError, match=r"FLEET_LINK_KEY: link key is 16 bytes; at least 32"):
        load_key(environ={"FLEET_LINK_KEY": HEX_KEY[:32]})


def test_short_key_file_is_refused_naming_the_file(tmp_path: Path) -> None:
    path = tmp_path / "short"
    path.write_bytes(b"tiny")
    private(path)
    with pytest.raises(LinkKeyError, match=r"short: link key is 4 bytes"):
        load_key(path, environ={})


@pytest.mark.parametrize(
    ("key", "distinct"),
    [(bytes(32), 1), (b"passwordpassword" * 2, 7), (bytes(range(15)) * 3, 15)],
)
def test_a_key_with_few_distinct_bytes_is_refused(key: bytes, distinct: int) -> None:
    """F7: 16 (or 32) zero bytes and `passwordpassword` are not keys."""
    with pytest.raises(LinkKeyError, match=rf"only {distinct} distinct byte values") as error:
        load_key(environ={"FLEET_LINK_KEY": key.hex()})
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o644, 0o620])
def test_a_key_file_open_to_group_or_others_is_refused(tmp_path: Path, mode: int) -> None:
    """F7: a world- or group-readable key file is refused in one line naming its mode."""
    path = tmp_path / "link.key"
    path.write_text(HEX_KEY)
    path.chmod(mode)
    with pytest.raises(LinkKeyError, match=rf"open to group or others \(mode {mode:04o}\)"):
        load_key(path, environ={})
    path.chmod(0o400)
    assert load_key(path, environ={}) == bytes.fromhex(HEX_KEY)


def test_random_keys_pass() -> None:
    for _ in range(200):
        assert load_key(environ={"FLEET_LINK_KEY": secrets.token_hex(32)})


def test_missing_and_malformed_keys_are_explained(tmp_path: Path) -> None:
    with pytest.raises(LinkKeyError, match="no link key"):
        load_key(environ={})
    with pytest.raises(LinkKeyError, match="not hexadecimal"):
        load_key(environ={"FLEET_LINK_KEY": "zz" * 16})
    with pytest.raises(LinkKeyError, match="cannot read"):
        load_key(tmp_path / "absent", environ={})


def test_sequences_start_from_the_clock_and_increase() -> None:
    counter = SequenceCounter(initial_sequence(1_700_000_000_000_000_000))
    assert counter.take() == 1_700_000_000_000_000
    assert counter.take() == 1_700_000_000_000_001
    assert initial_sequence(-5) == 0
